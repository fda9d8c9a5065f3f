"""Road condition from NDVI: vegetation on the carriageway = poor road (the paper, Sect. II.B).

NDVI = (NIR - Red) / (NIR + Red) (Rouse et al. 1974), from the UAV's NIR and red bands or from
Sentinel-2 B08 / B04 resampled (bilinear) to the road grid. Per edge, the NDVI pixels inside a
buffer around the centreline (``buffer_m``, default the edge's ``width_m`` / 2 when known,
else 2 m, the SpaceNet road-mask half-width; at least half a pixel) give the **median** (the
typical surface) and the **80th percentile** (the greenest fifth: a grass centre strip or
overgrown verges). An edge is ``poor`` when median >= ``poor_median`` (0.25) or P80 >=
``poor_p80`` (0.40), else ``good``; ``unknown`` without NDVI pixels.

Default thresholds from the usual NDVI ranges (USGS / NASA Earth Observatory: bare rock, sand
and built surfaces below ~0.1-0.2, shrub and grassland ~0.2-0.3 upwards, dense vegetation above
~0.6): a median of 0.25 says most of the road surface is vegetated; a P80 of 0.40 says a fifth
of it carries grass or canopy.

Speeds (configurable): driving keeps the edge's speed on good roads and halves it on poor ones
(``drive_factor_poor`` 0.5: OSRM's car profile caps unpaved / gravel / grass surfaces at
10-40 km/h, against 50-90 km/h on paved classes); walking at 1.4 m/s (preferred adult walking
speed, Browning et al. 2006) times 0.8 on poor roads (``walk_factor_poor``).

Edge attributes written: ``ndvi`` (median, NaN if unknown), ``ndvi_p80``, ``condition``,
``base_speed_mps`` (the speed before condition), ``speed_mps``, ``travel_time_s``,
``walk_speed_mps``, ``walk_time_s``, and osmnx's ``speed_kph`` (``speed_mps`` * 3.6) and
``travel_time`` (s, = ``travel_time_s``) so that osmnx functions (``osmnx.routing.shortest_path``
with ``weight="travel_time"``...) work on the graph as it is.

Slope (:func:`apply_walk_slope`, with a DEM): walking speed follows Tobler's hiking function
W = 6 exp(-3.5 |dh/dx + 0.05|) km/h (Tobler 1993, *Three presentations on geographical analysis
and modeling*, NCGIA technical report 93-1), scaled so that flat ground keeps the condition's
walking speed: each edge is cut into pieces about a DEM pixel long, each piece walked at
``walk_speed_mps`` * W(grade) / W(0), the times summed. It writes ``walk_speed_mps`` /
``walk_time_s`` for the edge's direction (its geometry's) and ``walk_speed_reverse_mps`` for
walking it the other way.
"""

from __future__ import annotations

import logging
import math
import os
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import networkx as nx
import numpy as np

from geofire.errors import ConfigError, InputDataError, MissingBandsError

__all__ = ["ConditionParams", "ndvi", "ndvi_from_s2_stack", "write_ndvi_raster", "assess_condition",
           "edge_ndvi_stats", "tobler_speed_kmh", "apply_walk_slope"]

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class ConditionParams:
    buffer_m: float | None = None
    poor_median: float = 0.25
    poor_p80: float = 0.40
    drive_factor_good: float = 1.0
    drive_factor_poor: float = 0.5
    walk_speed_mps: float = 1.4
    walk_factor_good: float = 1.0
    walk_factor_poor: float = 0.8

    def __post_init__(self) -> None:
        for n in ("drive_factor_good", "drive_factor_poor", "walk_speed_mps", "walk_factor_good", "walk_factor_poor"):
            v = getattr(self, n)
            if not (v > 0 and math.isfinite(v)):
                raise ConfigError(f"road condition parameter {n} must be > 0, got {v}")
        for n in ("poor_median", "poor_p80"):
            v = getattr(self, n)
            if not -1.0 <= v <= 1.0:
                raise ConfigError(f"road condition threshold {n} must be an NDVI in [-1, 1], got {v}")
        if self.buffer_m is not None and not self.buffer_m > 0:
            raise ConfigError(f"buffer_m must be > 0, got {self.buffer_m}")


def ndvi(red: np.ndarray, nir: np.ndarray) -> np.ndarray:
    """(NIR - Red) / (NIR + Red) as float32; NaN where NIR + Red <= 0 or either is NaN."""
    r = np.asarray(red, dtype=np.float32)
    n = np.asarray(nir, dtype=np.float32)
    s = n + r
    with np.errstate(divide="ignore", invalid="ignore"):
        out = np.where(s > 0, (n - r) / s, np.nan)
    return out.astype(np.float32)


def write_ndvi_raster(src: str | os.PathLike[str], dst: str | os.PathLike[str], *, red_band: int, nir_band: int,
                      block_rows: int = 1024) -> Path:
    """Stream NDVI of a multi-band ortho (band numbers 1-based) to a float32 COG on the same
    grid, ``block_rows`` rows at a time (NaN where the ortho has no data)."""
    import tempfile

    import rasterio
    from rasterio.windows import Window

    from geofire.grid import GeoGrid, atomic_output, cog_copy, open_raster

    dst = Path(dst)
    with open_raster(src) as ds:
        for b in (red_band, nir_band):
            if not 1 <= b <= ds.count:
                raise InputDataError(f"{src}: band {b} requested for NDVI but the ortho has {ds.count} band(s)")
        grid = GeoGrid.from_dataset(ds)
        prof = grid.profile(dtype="float32", nodata=float("nan"))
        prof.update(compress="deflate", predictor=3, BIGTIFF="IF_SAFER")
        if grid.width >= 256 and grid.height >= 256:
            prof.update(tiled=True, blockxsize=256, blockysize=256)
        with tempfile.TemporaryDirectory(dir=dst.parent) as td:
            tmp_src = Path(td) / "ndvi.tif"
            with rasterio.open(tmp_src, "w", **prof) as out:
                for r0 in range(0, ds.height, block_rows):
                    n = min(block_rows, ds.height - r0)
                    w = Window(0, r0, ds.width, n)
                    red = ds.read(red_band, window=w).astype(np.float32)
                    nir = ds.read(nir_band, window=w).astype(np.float32)
                    v = ds.read_masks(red_band, window=w) > 0
                    out.write(np.where(v, ndvi(red, nir), np.nan).astype(np.float32), 1, window=w)
                out.set_band_description(1, "ndvi")
            with atomic_output(dst) as tmp:
                cog_copy(tmp_src, tmp, is_float=True)
    return dst


def ndvi_from_s2_stack(path: str | os.PathLike[str], grid: Any) -> np.ndarray:
    """NDVI from a Sentinel-2 band stack (band descriptions ``B04``, ``B08``) on ``grid``
    (bilinear resampling of the reflectances, then NDVI)."""
    from geofire.grid import open_raster, read_to_grid

    with open_raster(path) as ds:
        names = [d or "" for d in ds.descriptions]
    idx = {n.upper(): i + 1 for i, n in enumerate(names)}
    if "B04" not in idx or "B08" not in idx:
        raise MissingBandsError(["B04", "B08"], [n for n in names if n], what="road-condition NDVI")
    a = read_to_grid(path, grid, bands=[idx["B04"], idx["B08"]], resampling="bilinear")
    return ndvi(a[0], a[1])


def edge_ndvi_stats(geoms: Sequence[Any], buffers: Sequence[float], ndvi_arr: np.ndarray, grid: Any) -> np.ndarray:
    """(n, 2) array of (median, P80) of the NDVI pixels whose centres lie within each line's
    buffer (pixels touched by the buffer when it is thinner than a pixel); NaN if none."""
    from rasterio.features import geometry_mask
    from rasterio.windows import Window
    from rasterio.windows import transform as wtransform

    out = np.full((len(geoms), 2), np.nan)
    H, W = ndvi_arr.shape
    px = grid.cell_size
    for i, (g, b) in enumerate(zip(geoms, buffers, strict=True)):
        if g is None or g.is_empty:
            continue
        poly = g.buffer(max(float(b), 0.5 * px), cap_style="flat")
        try:
            win = grid.window_for_bounds(poly.bounds, margin=px)
        except InputDataError:
            continue
        win = win.round_offsets().round_lengths()
        if win.width <= 0 or win.height <= 0:
            continue
        r0, c0 = int(win.row_off), int(win.col_off)
        h, w = int(win.height), int(win.width)
        if r0 >= H or c0 >= W:
            continue
        h, w = min(h, H - r0), min(w, W - c0)
        t = wtransform(Window(c0, r0, w, h), grid.transform)
        inside = geometry_mask([poly], out_shape=(h, w), transform=t, invert=True, all_touched=bool(b < px))
        if not inside.any():
            inside = geometry_mask([poly], out_shape=(h, w), transform=t, invert=True, all_touched=True)
        vals = ndvi_arr[r0:r0 + h, c0:c0 + w][inside]
        vals = vals[np.isfinite(vals)]
        if vals.size:
            out[i] = (float(np.median(vals)), float(np.percentile(vals, 80)))
    return out


def assess_condition(G: nx.MultiDiGraph, ndvi_arr: np.ndarray | None, grid: Any | None,
                     params: ConditionParams | None = None) -> nx.MultiDiGraph:
    """Attach NDVI statistics, condition and speeds to every edge of ``G`` (in place; also
    returned). With ``ndvi_arr`` None every edge is ``unknown`` and keeps its speed."""
    import shapely
    from pyproj import CRS, Transformer

    prm = params or ConditionParams()
    edges = list(G.edges(keys=True, data=True))
    geoms = _edge_geometries(G, edges)
    stats = np.full((len(edges), 2), np.nan)
    if ndvi_arr is not None and grid is not None and edges:
        if ndvi_arr.shape != grid.shape:
            raise InputDataError(f"NDVI array {ndvi_arr.shape} does not match its grid {grid.shape}")
        gcrs = G.graph.get("crs")
        if gcrs is not None and CRS.from_user_input(gcrs) != grid.crs:
            tr = Transformer.from_crs(CRS.from_user_input(gcrs), grid.crs, always_xy=True)
            geoms = [shapely.ops.transform(tr.transform, g) for g in geoms]
        # one computation per physical road (the reversed twin shares it)
        key_of: dict[tuple[Any, Any, float], int] = {}
        uniq: list[int] = []
        slot = np.empty(len(edges), dtype=np.int64)
        for i, (u, v, _k, _d) in enumerate(edges):
            k = (min(u, v, key=repr), max(u, v, key=repr), round(float(geoms[i].length), 6))
            j = key_of.get(k)
            if j is None:
                j = key_of[k] = len(uniq)
                uniq.append(i)
            slot[i] = j
        bufs = []
        for i in uniq:
            d = edges[i][3]
            b = prm.buffer_m
            if b is None:
                wm = d.get("width_m")
                b = 0.5 * float(wm) if isinstance(wm, int | float) and wm > 0 else 2.0
            bufs.append(b)
        ust = edge_ndvi_stats([geoms[i] for i in uniq], bufs, ndvi_arr, grid)
        stats = ust[slot]
    counts = {"good": 0, "poor": 0, "unknown": 0}
    for (_u, _v, _k, d), (med, p80) in zip(edges, stats, strict=True):
        if math.isnan(med):
            cond = "unknown"
        elif med >= prm.poor_median or p80 >= prm.poor_p80:
            cond = "poor"
        else:
            cond = "good"
        counts[cond] += 1
        base = float(d.get("base_speed_mps", d.get("speed_mps", 25.0 / 3.6)))
        fd = prm.drive_factor_poor if cond == "poor" else prm.drive_factor_good
        fw = prm.walk_factor_poor if cond == "poor" else prm.walk_factor_good
        length = float(d.get("length", 0.0))
        d["ndvi"] = float(med)
        d["ndvi_p80"] = float(p80)
        d["condition"] = cond
        d["base_speed_mps"] = base
        d["speed_mps"] = base * fd
        d["travel_time_s"] = length / d["speed_mps"]
        d["speed_kph"] = d["speed_mps"] * 3.6
        d["travel_time"] = d["travel_time_s"]
        d["walk_speed_mps"] = prm.walk_speed_mps * fw
        d["walk_time_s"] = length / d["walk_speed_mps"]
    log.info("road condition: %s", counts)
    return G


def tobler_speed_kmh(grade: np.ndarray | float) -> np.ndarray:
    """Tobler's hiking function: walking speed on a slope (Tobler 1993).

    Parameters
    ----------
    grade : numpy.ndarray or float
        Rise over run, dh/dx (dimensionless; negative downhill).

    Returns
    -------
    numpy.ndarray
        W = 6 exp(-3.5 |grade + 0.05|), km/h (6 km/h at a 5 % downhill grade, 5.04 km/h on
        flat ground).
    """
    return 6.0 * np.exp(-3.5 * np.abs(np.asarray(grade, dtype=np.float64) + 0.05))


def _tobler_factor(grade: np.ndarray) -> np.ndarray:
    """W(grade) / W(0): 1 on flat ground, about 1.19 at -5 %, about 0.71 at +10 %."""
    return tobler_speed_kmh(grade) / (6.0 * math.exp(-3.5 * 0.05))


def _edge_geometries(G: nx.MultiDiGraph, edges: Sequence[tuple[Any, Any, Any, dict[str, Any]]]) -> list[Any]:
    """Each edge's geometry, the straight ``u``->``v`` line where it has none."""
    import shapely

    geoms = []
    for u, v, _k, d in edges:
        g = d.get("geometry")
        if g is None:
            g = shapely.linestrings([(G.nodes[u]["x"], G.nodes[u]["y"]), (G.nodes[v]["x"], G.nodes[v]["y"])])
        geoms.append(g)
    return geoms


def apply_walk_slope(G: nx.MultiDiGraph, elevation: Callable[[np.ndarray, np.ndarray], np.ndarray],
                     spacing_m: float) -> int:
    """Walking speeds and times from slope (Tobler's hiking function) on every edge, in place.

    Run it after :func:`assess_condition`: an edge's ``walk_speed_mps`` then is its walking
    speed on flat ground, which W(grade) / W(0) (:func:`tobler_speed_kmh`) scales per piece of the
    edge. Pieces whose ends have no elevation count as flat.

    Parameters
    ----------
    G : networkx.MultiDiGraph
        The road graph (projected CRS, metres), edges with ``length`` (m) and ``walk_speed_mps``
        (m/s, flat ground).
    elevation : callable
        ``elevation(x, y)``: ground height in metres at arrays of graph coordinates, NaN where
        unknown.
    spacing_m : float
        Length of the pieces, metres (about a DEM pixel); an edge has at least one piece.

    Returns
    -------
    int
        The number of edges with at least one piece on the DEM (the others keep flat speeds).

    Raises
    ------
    ConfigError
        If ``spacing_m`` is not > 0.
    """
    import shapely

    if not (spacing_m > 0 and math.isfinite(spacing_m)):
        raise ConfigError(f"the slope sampling spacing must be > 0 m, got {spacing_m}")
    edges = list(G.edges(keys=True, data=True))
    if not edges:
        return 0
    geoms = np.array(_edge_geometries(G, edges), dtype=object)
    glen = shapely.length(geoms)
    n_pieces = np.maximum(1, np.ceil(glen / spacing_m)).astype(np.int64)
    first = np.r_[0, np.cumsum(n_pieces + 1)[:-1]]
    frac = np.arange(int((n_pieces + 1).sum())) - np.repeat(first, n_pieces + 1)
    frac = frac / np.repeat(n_pieces, n_pieces + 1)
    pts = shapely.line_interpolate_point(np.repeat(geoms, n_pieces + 1), frac, normalized=True)
    xy = shapely.get_coordinates(pts)
    z = np.asarray(elevation(xy[:, 0], xy[:, 1]), dtype=np.float64)
    dz = np.diff(z)
    keep = np.ones(dz.size, dtype=bool)
    keep[(first + n_pieces)[:-1]] = False  # the step from one edge's last point to the next edge's first
    dz = dz[keep]
    length = np.array([float(d["length"]) for *_, d in edges])
    dx = np.repeat(length / n_pieces, n_pieces)
    known = np.isfinite(dz)
    grade = np.where(known, dz / np.maximum(dx, 1e-9), 0.0)
    starts = np.r_[0, np.cumsum(n_pieces)[:-1]]
    flat = np.repeat([float(d["walk_speed_mps"]) for *_, d in edges], n_pieces)
    t_fwd = np.add.reduceat(dx / (flat * _tobler_factor(grade)), starts)
    t_rev = np.add.reduceat(dx / (flat * _tobler_factor(-grade)), starts)
    on_dem = np.add.reduceat(known.astype(np.int64), starts) > 0
    for (*_, d), ln, tf, tr in zip(edges, length, t_fwd, t_rev, strict=True):
        d["walk_time_s"] = float(tf)
        d["walk_speed_mps"] = float(ln / tf)
        d["walk_speed_reverse_mps"] = float(ln / tr)
    n_on = int(on_dem.sum())
    if n_on < len(edges):
        log.warning("walking slope: %d of %d road edges lie outside the DEM (or on its no-data): walked as "
                    "flat ground", len(edges) - n_on, len(edges))
    return n_on
