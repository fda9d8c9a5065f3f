"""The two road steps as plain functions (the workflow stage only maps its YAML onto these).

* :func:`segment_ortho`: UAV ortho -> ``road_probability.tif``, ``road_mask.tif`` (and
  ``uav_ndvi.tif`` when the ortho has red + NIR), all on the ortho's grid;
* :func:`build_road_graph`: road mask and/or road vectors -> cleaned, merged, condition-rated
  road graph GeoPackage (+ a quicklook).
"""

from __future__ import annotations

import functools
import logging
import math
import os
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import networkx as nx
import numpy as np

from geofire.errors import ConfigError, InputDataError

__all__ = ["resolve_bands", "segment_ortho", "build_road_graph", "mask_on_metric_grid", "metric_grid",
           "plot_road_graph", "VectorOptions", "dem_elevation"]

log = logging.getLogger(__name__)

_BAND_ALIASES = {"r": "red", "g": "green", "b": "blue", "n": "nir", "nir": "nir", "red": "red", "green": "green",
                 "blue": "blue", "alpha": "alpha", "a": "alpha", "near-infrared": "nir", "nearinfrared": "nir"}


def resolve_bands(src: str | os.PathLike[str], bands: Sequence[str] | None) -> dict[str, int]:
    """Band name -> 1-based band number of an ortho. ``bands`` names the bands in file order
    (``[red, green, blue, nir]``); default: the band descriptions when they name colours, else
    bands 1-3 = red, green, blue and band 4 = NIR when it is not an alpha band."""
    from rasterio.enums import ColorInterp

    from geofire.grid import open_raster

    with open_raster(src) as ds:
        n = ds.count
        if bands is not None:
            if len(bands) != n:
                raise ConfigError(f"{src}: `bands` names {len(bands)} bands ({list(bands)}) but the ortho has {n}")
            names = [_BAND_ALIASES.get(str(b).strip().lower(), str(b).strip().lower()) for b in bands]
        else:
            desc = [(_BAND_ALIASES.get((d or "").strip().lower())) for d in ds.descriptions]
            if {"red", "green", "blue"} <= set(filter(None, desc)):
                names = [d or f"band{i + 1}" for i, d in enumerate(desc)]
            else:
                ci = ds.colorinterp
                names = ["red", "green", "blue"][: min(3, n)] + [f"band{i + 1}" for i in range(3, n)]
                if n >= 4:
                    names[3] = "alpha" if ci[3] == ColorInterp.alpha else "nir"
    out = {nm: i + 1 for i, nm in enumerate(names)}
    missing = {"red", "green", "blue"} - set(out)
    if missing:
        raise InputDataError(
            f"{src}: the ortho needs red, green and blue bands; missing {sorted(missing)} "
            f"(bands are {names}). Name them with `bands: [red, green, blue, nir]` in the roads section.")
    return out


def segment_ortho(
    ortho: str | os.PathLike[str],
    probability_path: str | os.PathLike[str],
    mask_path: str | os.PathLike[str],
    *,
    ndvi_path: str | os.PathLike[str] | None = None,
    bands: Sequence[str] | None = None,
    model: str = "bundled",
    tile: int = 512,
    overlap: int = 64,
    tta: bool = False,
    threshold: float = 0.5,
    batch_size: int = 4,
    device: str = "auto",
    threads: int | None = None,
    stretch: str = "auto",
    progress: Callable[[float], None] | None = None,
    fan_out: Any = None,
) -> dict[str, Path]:
    """Segment roads in an ortho (``model``: ``"bundled"``, ``"classical"`` or a checkpoint
    path) and write probability, mask and (with a NIR band) NDVI rasters. ``stretch``:
    ``"auto"`` (1-99 % percentile stretch, what the bundled model was trained with) or
    ``"none"`` (8-bit data fed as is, like the DeepGlobe reference code).

    Parameters
    ----------
    ortho
        UAV orthomosaic GeoTIFF (RGB, optionally NIR).
    probability_path
        Output road probability raster (0-1), on the ortho's grid.
    mask_path
        Output binary road mask raster, on the ortho's grid.
    ndvi_path
        Output NDVI raster, written only when the ortho has red and NIR bands.
    bands
        Band names in file order (e.g. ``["red", "green", "blue", "nir"]``); default: see
        :func:`resolve_bands`.
    model
        ``"bundled"`` (the shipped network), ``"classical"`` (no network) or a checkpoint path.
    tile
        Inference tile size, pixels (at least 1024 for ``"classical"``).
    overlap
        Overlap between tiles, pixels (at least 128 for ``"classical"``).
    tta
        Average predictions over the 8 flips and rotations of each tile (test-time
        augmentation).
    threshold
        Probability above which a pixel is road.
    batch_size
        Tiles per network forward pass.
    device
        ``"auto"``, ``"cpu"`` or a torch device such as ``"cuda"``.
    threads
        CPU threads for inference; default the library's choice.
    stretch
        ``"auto"`` or ``"none"``, see above.
    progress
        Callable given the fraction done (0-1).
    fan_out
        Where the image's strips of tiles are predicted: ``None`` as Dask tasks when a
        cluster is active (inside a Dask task, e.g. ``geofire run --executor dask``, or a Dask
        client in this process), else here; a ``distributed.Client``: on that cluster;
        ``False``: here. Each worker reads its own windows of ``ortho`` and runs the model with
        one torch thread; the bytes written equal a serial run's with ``threads=1``. See
        :func:`geofire.roads.infer.predict_raster`.

    Returns
    -------
    dict of str to Path
        ``road_probability`` and ``road_mask`` paths, plus ``uav_ndvi`` when written.

    Raises
    ------
    ConfigError
        If ``stretch`` is unknown or ``bands`` does not match the band count.
    InputDataError
        If the ortho lacks red, green and blue bands, or the bands the model takes.
    """
    from geofire.grid import GeoGrid
    from geofire.roads.condition import write_ndvi_raster
    from geofire.roads.infer import predict_raster

    if stretch not in ("auto", "none"):
        raise ConfigError(f"stretch must be 'auto' or 'none', got {stretch!r}")
    b = resolve_bands(ortho, bands)
    has_nir = "nir" in b
    out: dict[str, Path] = {}
    if model == "classical":
        from geofire.roads.classical import ClassicalExtractor

        grid = GeoGrid.from_file(ortho)
        res = _metric_res(grid)
        order = [b["red"], b["green"], b["blue"]] + ([b["nir"]] if has_nir else [])
        pred: Any = ClassicalExtractor(res_m=res, nir_index=3 if has_nir else None)
        factory: Any = functools.partial(ClassicalExtractor, res_m=res, nir_index=3 if has_nir else None)
        tile = max(tile, 1024)
        overlap = max(overlap, 128)
    else:
        from geofire.roads.checkpoints import is_bundled, load_predictor

        pred = load_predictor(model, device=device, tta=tta, batch_size=batch_size, threads=threads)
        # what a worker needs to build the same predictor (an absolute path: its cwd may differ)
        factory = functools.partial(load_predictor, model if is_bundled(model) else os.fspath(Path(model).resolve()),
                                    device=pred.device, tta=tta, batch_size=batch_size)
        n_in = pred.model.in_channels
        order = [b["red"], b["green"], b["blue"]]
        if n_in == 4:
            if not has_nir:
                raise InputDataError(f"the road model takes RGB+NIR but {ortho} has no NIR band; "
                                     "name it with `bands:` or use an RGB model")
            order.append(b["nir"])
        elif n_in != 3:
            raise InputDataError(f"the road model takes {n_in} bands; geofire feeds RGB (3) or RGB+NIR (4)")
    prob, mask = predict_raster(ortho, pred, probability_path, mask_path=mask_path, threshold=threshold,
                                bands=order, tile=tile, overlap=overlap, progress=progress,
                                stretch="auto" if stretch == "auto" else None, fan_out=fan_out,
                                predictor_factory=factory)
    out["road_probability"] = prob
    out["road_mask"] = mask  # type: ignore[assignment]
    if ndvi_path is not None and has_nir:
        out["uav_ndvi"] = write_ndvi_raster(ortho, ndvi_path, red_band=b["red"], nir_band=b["nir"])
    return out


def _metric_res(grid: Any) -> float:
    """Pixel size in metres (geographic grids: metres at the grid centre)."""
    if not grid.crs.is_geographic:
        return float(grid.cell_size)
    b = grid.bounds
    lat = 0.5 * (b[1] + b[3])
    rx, ry = grid.res
    return float(0.5 * (rx * 111320.0 * math.cos(math.radians(lat)) + ry * 110540.0))


def mask_on_metric_grid(mask_path: str | os.PathLike[str], crs: Any) -> tuple[np.ndarray, Any]:
    """Read a road mask; if it is not in ``crs`` (e.g. a lon/lat ortho), warp it (nearest) to
    ``crs`` at the same pixel size in metres. Returns (mask uint8, grid)."""
    from geofire.grid import GeoGrid, open_raster, reproject_array

    with open_raster(mask_path) as ds:
        grid = GeoGrid.from_dataset(ds)
        m = ds.read(1)
    g2 = metric_grid(grid, crs)
    if g2 is grid:
        return m, grid
    out = reproject_array(m, grid, g2, resampling="nearest", src_nodata=255, dst_nodata=255, dtype="uint8")
    return out, g2


def metric_grid(grid: Any, crs: Any) -> Any:
    """The grid a road mask on ``grid`` is traced on: ``grid`` itself when it is in ``crs``, else
    ``crs`` over the same bounds at the same pixel size in metres.

    Parameters
    ----------
    grid : GeoGrid
        The mask's own grid.
    crs : Any
        Processing CRS (projected, metres).

    Returns
    -------
    GeoGrid
    """
    from pyproj import CRS
    from rasterio.warp import calculate_default_transform

    from geofire.grid import GeoGrid

    dst = CRS.from_user_input(crs)
    if grid.crs == dst:
        return grid
    t, w, h = calculate_default_transform(grid.crs, dst, grid.width, grid.height, *grid.bounds,
                                          resolution=_metric_res(grid))
    return GeoGrid(int(w), int(h), t, dst)


def dem_elevation(dem_path: str | os.PathLike[str], crs: Any,
                  bounds: tuple[float, float, float, float]) -> tuple[Callable[[np.ndarray, np.ndarray], np.ndarray],
                                                                       float]:
    """Ground height from a DEM at points in another CRS, bilinear between pixel centres.

    Reads only the DEM window around ``bounds`` (2 pixels of margin); points are carried into
    the DEM's CRS, so the DEM may be in any CRS (geographic included) and is not resampled.

    Parameters
    ----------
    dem_path : str or os.PathLike
        DEM raster, heights in metres (its nodata and NaN are unknown).
    crs : Any
        CRS of the points (the road graph's, projected, metres).
    bounds : tuple of float
        (minx, miny, maxx, maxy) of the points, in ``crs``.

    Returns
    -------
    tuple of (callable, float)
        ``elevation(x, y)`` (arrays in ``crs`` -> heights in metres, NaN outside the DEM or on
        its no-data) and the DEM's pixel size in metres.

    Raises
    ------
    InputDataError
        If the file is not a raster, is truncated or corrupt, or does not overlap ``bounds``.
    """
    from pyproj import CRS, Transformer

    from geofire.grid import GeoGrid, open_raster, reading_pixels

    src = CRS.from_user_input(crs)
    with open_raster(dem_path) as ds, reading_pixels(dem_path):
        full = GeoGrid.from_dataset(ds)
        tr = Transformer.from_crs(src, full.crs, always_xy=True) if full.crs != src else None
        b = tr.transform_bounds(*bounds, densify_pts=21) if tr is not None else bounds
        try:
            win = full.window_for_bounds(b, margin=2 * max(full.res))
        except InputDataError as exc:
            raise InputDataError(f"roads.dem {dem_path} does not cover the road graph: {exc}") from exc
        grid = full.window_grid(win)
        arr = ds.read(1, window=win, masked=True).astype(np.float64).filled(np.nan)
    H, W = arr.shape
    if H == 0 or W == 0:
        raise InputDataError(f"roads.dem {dem_path} does not cover the road graph (bounds {bounds})")
    pixel_m = _metric_res(grid)

    def elevation(x: np.ndarray, y: np.ndarray) -> np.ndarray:
        if tr is not None:
            x, y = tr.transform(np.asarray(x, dtype=np.float64), np.asarray(y, dtype=np.float64))
        r, c = grid.map_to_pixel(x, y)
        outside = (r < -0.5) | (r > H - 0.5) | (c < -0.5) | (c > W - 0.5) | ~np.isfinite(r) | ~np.isfinite(c)
        r = np.clip(np.nan_to_num(r), 0.0, H - 1.0)
        c = np.clip(np.nan_to_num(c), 0.0, W - 1.0)
        r0 = np.minimum(np.floor(r).astype(np.int64), max(H - 2, 0))
        c0 = np.minimum(np.floor(c).astype(np.int64), max(W - 2, 0))
        r1, c1 = np.minimum(r0 + 1, H - 1), np.minimum(c0 + 1, W - 1)
        fr, fc = r - r0, c - c0
        z = ((arr[r0, c0] * (1 - fc) + arr[r0, c1] * fc) * (1 - fr)
             + (arr[r1, c0] * (1 - fc) + arr[r1, c1] * fc) * fr)
        return np.where(outside, np.nan, z)

    return elevation, pixel_m


@dataclass
class VectorOptions:
    """Road vector input of :func:`build_road_graph` (see
    :func:`geofire.roads.vector.graph_from_vectors`).

    Parameters
    ----------
    path
        ``.osm.pbf`` / ``.osm`` or any GDAL line layer (GeoJSON, GPKG...).
    highway_types
        Road classes to keep (OSM ``highway`` values); default the library's list.
    default_speeds
        ``{highway: m/s}`` overriding the default speeds (key ``default`` for unknown classes).
    layer
        Layer to read; default ``lines`` for OSM, the first layer otherwise.
    highway_field
        Column holding the road class in generic files; default ``highway`` if present.
    clip
        Shapely geometry in the graph CRS: keep only the parts of roads inside it.
    """

    path: Path
    highway_types: Sequence[str] | None = None
    default_speeds: dict[str, float] | None = None
    layer: str | None = None
    highway_field: str | None = None
    clip: Any = None


def build_road_graph(
    out_path: str | os.PathLike[str],
    crs: Any,
    *,
    mask_path: str | os.PathLike[str] | None = None,
    vectors: VectorOptions | None = None,
    graph_params: Any = None,
    merge_tolerance_m: float = 8.0,
    ndvi: tuple[np.ndarray, Any] | None = None,
    condition_params: Any = None,
    quicklook_path: str | os.PathLike[str] | None = None,
    synthetic: bool = False,
    title: str = "",
    dem_path: str | os.PathLike[str] | None = None,
    valid_time: Any = None,
) -> tuple[Path, dict[str, Any]]:
    """Road graph from a mask and/or vectors, rated by NDVI, written with ``write_graph``.

    Where both are given, the vector network wins and segmented roads it lacks are added
    (:func:`geofire.roads.merge.merge_graphs`).

    Parameters
    ----------
    out_path
        Output road graph GeoPackage.
    crs
        Graph CRS (projected, metres).
    mask_path
        Road mask raster (from :func:`segment_ortho`).
    vectors
        Road vector input.
    graph_params
        Skeletonisation settings (:class:`geofire.roads.skeleton.GraphParams`); default theirs.
    merge_tolerance_m
        Distance within which a segmented road is the same road as a vector one, metres.
    ndvi
        (NDVI array, its GeoGrid) used to rate road condition; without it every edge is
        ``unknown``.
    condition_params
        Condition thresholds (:class:`geofire.roads.condition.ConditionParams`); default theirs.
    quicklook_path
        Output PNG of the graph coloured by condition.
    synthetic
        Mark the graph (and quicklook) as built from synthetic input.
    title
        Quicklook title.
    dem_path
        DEM raster (heights in metres, any CRS): walking speeds per edge and direction from
        slope (:func:`geofire.roads.condition.apply_walk_slope`, Tobler's hiking function);
        without it walking is on flat ground.
    valid_time : datetime, optional
        The time the quicklook's title names (UTC); the workflow's reference time.

    Returns
    -------
    tuple of (Path, dict)
        The written graph and a summary: ``nodes``, ``edges``, ``length_km``,
        ``components``, ``conditions`` (edge count per condition) and
        ``length_km_by_source``; with a DEM also ``walk_slope`` (``edges_on_dem``,
        ``sample_spacing_m``).

    Raises
    ------
    ConfigError
        If neither ``mask_path`` nor ``vectors`` is given.
    InputDataError
        If the DEM does not cover the road graph.
    """
    from geofire.roads.condition import apply_walk_slope, assess_condition
    from geofire.roads.graph_io import write_graph
    from geofire.roads.merge import merge_graphs, physical_edges, reproject_graph
    from geofire.roads.skeleton import mask_file_to_graph
    from geofire.roads.vector import graph_from_vectors

    if mask_path is None and vectors is None:
        raise ConfigError("the road graph needs a road mask (ortho) or road vectors")
    G_seg = G_vec = None
    if mask_path is not None:
        # read a strip of rows at a time: memory follows the strip, not the mask
        G_seg, _ = mask_file_to_graph(mask_path, crs, graph_params)
        G_seg = reproject_graph(G_seg, crs)
    if vectors is not None:
        G_vec = graph_from_vectors(vectors.path, crs=crs, highway_types=vectors.highway_types,
                                   default_speeds=vectors.default_speeds, layer=vectors.layer,
                                   highway_field=vectors.highway_field, clip=vectors.clip)
        for *_, d in G_vec.edges(data=True):
            d.setdefault("source", "vector")
    if G_seg is not None and G_vec is not None:
        G = merge_graphs(G_vec, G_seg, tolerance_m=merge_tolerance_m,
                         default_speeds=vectors.default_speeds if vectors else None)
    else:
        G = G_seg if G_seg is not None else G_vec
    assert G is not None
    ndvi_arr, ndvi_grid = ndvi if ndvi is not None else (None, None)
    assess_condition(G, ndvi_arr, ndvi_grid, condition_params)
    slope: dict[str, Any] | None = None
    if dem_path is not None and G.number_of_edges():
        import shapely

        pts = shapely.points([(float(d["x"]), float(d["y"])) for _, d in G.nodes(data=True)])
        lines = [d["geometry"] for *_, d in G.edges(data=True) if d.get("geometry") is not None]
        x0, y0, x1, y1 = (float(b) for b in shapely.total_bounds(np.array([*pts, *lines], dtype=object)))
        elevation, pixel_m = dem_elevation(dem_path, crs, (x0, y0, x1, y1))
        slope = {"edges_on_dem": apply_walk_slope(G, elevation, pixel_m), "sample_spacing_m": round(pixel_m, 3)}
    if synthetic:
        G.graph["synthetic"] = True
    path = write_graph(G, out_path)
    phys = physical_edges(G)
    cond: dict[str, int] = {}
    src_km: dict[str, float] = {}
    for *_, d in phys:
        cond[d["condition"]] = cond.get(d["condition"], 0) + 1
        s = str(d.get("source", "unknown"))
        src_km[s] = src_km.get(s, 0.0) + d["length"] / 1000.0
    summary = {
        "nodes": G.number_of_nodes(), "edges": G.number_of_edges(),
        "length_km": round(sum(d["length"] for *_, d in phys) / 1000.0, 3),
        "components": nx.number_weakly_connected_components(G) if G.number_of_nodes() else 0,
        "conditions": cond, "length_km_by_source": {k: round(v, 3) for k, v in src_km.items()},
        **({"walk_slope": slope} if slope is not None else {}),
    }
    if quicklook_path is not None:
        plot_road_graph(G, quicklook_path, title=title, synthetic=synthetic, background=ndvi, valid_time=valid_time)
    return path, summary


def plot_road_graph(G: nx.MultiDiGraph, path: str | os.PathLike[str], *, title: str = "", synthetic: bool = False,
                    background: tuple[np.ndarray, Any] | None = None, valid_time: Any = None) -> Path:
    """PNG of the road graph coloured by condition, in the cartography of the export's maps.

    The paper's Fig. 1 colours (green good, white poor, grey unknown; as ``map_road_condition``),
    over the NDVI when given (its grey scale on a colour bar); ticks in km, scale bar, north
    arrow, the synthetic/real stamp below the map.

    Parameters
    ----------
    G : networkx.MultiDiGraph
        The rated road graph (``G.graph["crs"]``, edge ``condition`` and ``geometry``).
    path : path-like
        The PNG.
    title : str, optional
        The title (``valid_time`` is added, UTC).
    synthetic : bool, optional
        Synthetic inputs (stamp).
    background : tuple, optional
        (NDVI array, its GeoGrid).
    valid_time : datetime, optional
        When the imagery that rated the roads was taken.

    Returns
    -------
    pathlib.Path
    """
    import shapely

    from geofire import cartography as C
    from geofire.roads.merge import physical_edges

    geoms, conds = [], []
    for u, v, _k, d in physical_edges(G):
        g = d.get("geometry")
        if g is None:
            g = shapely.LineString([(G.nodes[u]["x"], G.nodes[u]["y"]), (G.nodes[v]["x"], G.nodes[v]["y"])])
        geoms.append(g)
        conds.append(d.get("condition", "unknown"))
    segs = C.road_segments(geoms, conds)
    counts = {k: len(v) for k, v in segs.items()}
    if geoms:
        x0, y0, x1, y1 = (float(b) for b in shapely.total_bounds(np.array(geoms, dtype=object)))
    elif background is not None:
        x0, y0, x1, y1 = background[1].bounds
    else:
        x0, y0, x1, y1 = 0.0, 0.0, 1000.0, 1000.0
    pad = 0.03 * max(x1 - x0, y1 - y0, 1.0)
    head = title or "road graph"
    fig, ax = C.map_axes(extent=(x0 - pad, y0 - pad, x1 + pad, y1 + pad), crs=G.graph.get("crs"),
                         title=f"{head}, {C.utc(valid_time)}" if valid_time is not None else head,
                         facecolor="black", figsize=(8.0, 8.0))
    ndvi = None
    if background is not None:
        arr, grid = background
        ndvi = ax.imshow(arr, extent=C.imshow_extent(grid.bounds), cmap="Greys_r", vmin=-0.2, vmax=0.9, alpha=0.6,
                         zorder=1)
    C.draw_roads(ax, segs, lw=1.5, counts=counts)
    C.add_scale_bar(ax)
    C.add_north_arrow(ax, crs=G.graph.get("crs"))
    C.add_legend(ax, C.road_handles(tuple(segs), counts=counts), outside=True)
    if ndvi is not None:
        C.add_colorbar(ax, ndvi, label="NDVI (background)")
    C.label_inputs(fig, synthetic=synthetic)
    return C.save_figure(fig, path, dpi=100)
