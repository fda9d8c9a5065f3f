"""Export one run folder: gather what the earlier steps wrote and write the GIS outputs.

:func:`export_run` is what the workflow step ``export`` calls; it takes plain arguments, so
it works on any run folder.
Missing products are skipped (a workflow need not run every stage); what was found, written
and checked is recorded in ``validation.json``.
"""

from __future__ import annotations

import json
import logging
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from datetime import UTC, datetime, timedelta
from pathlib import Path
from typing import TYPE_CHECKING, Any

from geofire import layers as L
from geofire.grid import atomic_output
from geofire.jsonio import write_json

if TYPE_CHECKING:
    from geofire.export.styles import Style

__all__ = ["ExportOptions", "export_run", "find_rasters"]

log = logging.getLogger(__name__)

FIRE_GEOJSON_LAYERS = ("active_fire", "burned_area", "smoke", "fire_source", "plume", L.FIRE_ISOCHRONES)
GROUPS = {"Evacuation": (L.SHELTERS, L.EVACUEES, L.TRIGGER_POINTS, L.ROUTES, L.ROAD_LOAD, L.EVACUATION_ZONES),
          "Fire": ("fire_source", "plume", "active_fire", "burned_area", L.BURN_SEVERITY, "smoke"),
          "Roads": (L.ROAD_NODES, L.ROAD_EDGES),
          "Fire spread": (L.FIRE_ISOCHRONES,)}
TITLES = {"active_fire": "Active fire", "burned_area": "Burned area", "smoke": "Smoke", "fire_source": "Fire source",
          "plume": "Smoke plume", L.FIRE_ISOCHRONES: "Fire isochrones", L.ROAD_EDGES: "Roads (condition)",
          L.ROAD_NODES: "Road nodes", L.ROUTES: "Escape routes", L.SHELTERS: "Shelters",
          L.TRIGGER_POINTS: "Trigger points", L.EVACUEES: "People to evacuate", L.BURN_SEVERITY: "Burn severity",
          L.ROAD_LOAD: "Traffic (queue per road)", L.EVACUATION_ZONES: "Evacuation zones (when to leave)"}


@dataclass(frozen=True)
class ExportOptions:
    """What :func:`export_run` writes.

    Parameters
    ----------
    gpkg : bool
        The styled GeoPackage ``NAME.gpkg``.
    geojson : bool
        ``fire.geojson`` (RFC 7946) of the fire layers.
    qgis_project : bool
        The QGIS project ``NAME.qgz``.
    quicklooks : bool
        The quicklook figures.
    animation : bool
        The fire/route animation (GIF) among the quicklooks.
    animation_frames : int
        Frames of the animation.
    frame_ms : int
        Duration of one frame (ms).
    stac : bool
        The STAC catalog (``item.json``, ``catalog.json``).
    fix_cogs : bool
        Rewrite rasters that fail the COG check as COGs (not those whose nodata is wrong).
    strict : bool
        Raise when an output check fails.
    dpi : int
        Resolution of the quicklooks (dots per inch).
    geojson_precision : int
        Decimal places of the GeoJSON coordinates (degrees).
    place : str
        The place named in the map sheet's title (default: the workflow name).
    print_map : bool
        Print the project's map sheet to ``map.pdf`` and ``map.png`` with QGIS, where PyQGIS
        is installed (the layout is in the project either way).
    web_map : bool
        The offline web map ``map.html`` (+ ``web/``).
    sld : bool
        SLD versions of the styles, exported by QGIS where PyQGIS is installed:
        ``styles/<layer>.sld`` and the GeoPackage's ``styleSLD`` column for the vector layers,
        ``rasters/<name>.sld`` beside each raster's ``.qml``.
    """

    gpkg: bool = True
    geojson: bool = True
    qgis_project: bool = True
    quicklooks: bool = True
    animation: bool = True
    animation_frames: int = 12
    frame_ms: int = 500
    stac: bool = True  # the workflow step leaves this to its ON_SUCCESS hook
    fix_cogs: bool = False
    strict: bool = False
    dpi: int = 120
    geojson_precision: int = 7
    place: str = ""
    print_map: bool = False  # the workflow's outputs section turns it on
    web_map: bool = True
    sld: bool = True


def find_rasters(run_dir: Path, inputs: Mapping[str, Path] | None = None) -> list[Path]:
    """The raster products of a run folder.

    Parameters
    ----------
    run_dir : Path
        The run folder.
    inputs : mapping of str to Path or None, optional
        Logical product name -> path; ``.tif``/``.tiff`` files among them that exist in a
        folder named ``rasters`` count too.

    Returns
    -------
    list of Path
        ``rasters/*.tif`` plus those inputs, each file once, sorted by file name.
    """
    found = {p.resolve(): p for p in sorted((run_dir / "rasters").glob("*.tif"))}
    for p in (inputs or {}).values():
        pp = Path(p)
        if pp.suffix.lower() in (".tif", ".tiff") and pp.parent.name == "rasters" and pp.exists():
            found.setdefault(pp.resolve(), pp)
    return sorted(found.values(), key=lambda p: p.name)


@dataclass(frozen=True)
class _RasterInfo:
    """What the export needs of a raster, from one open: value range (decimated read), band
    descriptions, band count, dtype, CRS (WKT) and bounds."""

    lo: float | None
    hi: float | None
    descriptions: list[str]
    count: int
    dtype: str
    crs_wkt: Any
    bounds: tuple[float, float, float, float]


def _raster_info(path: Path) -> _RasterInfo:
    import numpy as np

    from geofire.grid import open_raster

    with open_raster(path) as ds:
        f = max(1, max(ds.width, ds.height) // 1024)
        a = ds.read(1, out_shape=(max(1, ds.height // f), max(1, ds.width // f)), masked=True).astype("float64")
        vals = a.compressed()
        vals = vals[np.isfinite(vals)]
        lo, hi = (float(vals.min()), float(vals.max())) if vals.size else (None, None)
        b = ds.bounds
        return _RasterInfo(lo, hi, [d or "" for d in ds.descriptions], ds.count, ds.dtypes[0],
                           ds.crs.to_wkt() if ds.crs else None,
                           (b.left, b.bottom, b.right, b.top))


def read_json(p: Path) -> dict[str, Any]:
    """A JSON file's content, or an empty dict when it is missing or not valid JSON.

    Parameters
    ----------
    p : Path
        The JSON file.

    Returns
    -------
    dict
        The parsed content.
    """
    try:
        return json.loads(p.read_text())
    except (OSError, ValueError):
        return {}


def parse_time(v: Any) -> datetime | None:
    """An ISO 8601 time (``Z`` allowed) as an aware datetime; naive times are taken as UTC.

    Parameters
    ----------
    v : Any
        The time: a string, a datetime or anything whose ``str`` is ISO 8601; empty or None
        gives None.

    Returns
    -------
    datetime or None
        The time, or None when ``v`` is empty or not a time.
    """
    if not v:
        return None
    try:
        t = datetime.fromisoformat(str(v).replace("Z", "+00:00"))
    except ValueError:
        return None
    return t if t.tzinfo else t.replace(tzinfo=UTC)


@dataclass
class _Export:
    """One export in progress: the run folder, the options, what was written (logical name ->
    path) and the validation report."""

    run: Path
    name: str
    synthetic: bool
    reference_time: datetime
    inputs: dict[str, Path]
    opts: ExportOptions
    say: Callable[[str], None]
    out: dict[str, Path] = field(default_factory=dict)
    report: dict[str, Any] = field(default_factory=dict)


def export_run(run_dir: str | Path, name: str, *, reference_time: datetime, synthetic: bool,
               crs: Any = None, inputs: Mapping[str, Path] | None = None,
               options: ExportOptions | None = None, progress: Callable[[str], None] | None = None,
               aoi_lonlat: Any = None) -> dict[str, Path]:
    """Write the GIS outputs of one run folder.

    ``NAME.gpkg`` (styled layers), ``fire.geojson``, ``NAME.qgz``, ``.qml`` sidecars of the
    rasters, SLD styles written by QGIS where it is installed (``styles/*.sld``,
    ``rasters/*.sld``), quicklooks, the STAC catalog and ``validation.json`` (what was found,
    written and checked) go into ``run_dir``. Products the run lacks are skipped.

    Parameters
    ----------
    run_dir : str or Path
        The run folder (``work/``, ``rasters/``, ... as the earlier steps wrote them).
    name : str
        The workflow name: the stem of the GeoPackage and of the QGIS project.
    reference_time : datetime
        The run's reference time (UTC): the origin of arrival times and of the time range.
    synthetic : bool
        The inputs are synthetic (recorded in the outputs and stamped on the figures).
    crs : Any, optional
        The project CRS; default: the CRS of the first vector layer.
    inputs : mapping of str to Path or None, optional
        Logical product name -> path, overriding the default locations in the run folder.
    options : ExportOptions or None, optional
        What to write; default :class:`ExportOptions`.
    progress : callable or None, optional
        Called with a message before each long step.
    aoi_lonlat : shapely geometry or None, optional
        The STAC item's footprint (lon/lat); default: the data extent.

    Returns
    -------
    dict of str to Path
        Logical name -> path of everything written (``gpkg``, ``fire_geojson``,
        ``qgis_project``, the quicklooks, ``export_validation``, ``stac_item``, ``stac_catalog``;
        ``sld_<layer>`` and ``sld_raster_<name>`` for each SLD QGIS wrote).

    Raises
    ------
    InputDataError
        With ``options.strict``, when an output check failed (after ``validation.json`` is written).
    """
    ex = _Export(Path(run_dir), name, synthetic, reference_time, dict(inputs or {}), options or ExportOptions(),
                 progress or (lambda msg: None))
    ex.report = {"name": name, "synthetic": synthetic, "layers": {}, "geojson": {}, "cogs": {}, "written": {}}
    summary = read_json(Path(ex.inputs.get("fire_summary") or ex.run / "work/fire_summary.json"))
    observed_at = parse_time(summary.get("observed_at"))

    # QGIS (SLD styles, map print) works in a child process started first: QGIS starts while the
    # files it reads are written, gets its work once they are, runs beside the quicklooks and
    # the web map, and is waited for before validation.json
    work = _qgis_work(ex)
    try:
        layers, styles = _export_vectors(ex, observed_at)
        if crs is None and layers:
            crs = next(iter(layers.values())).crs
        _export_geojson(ex, layers)
        rasters, raster_styles, infos, s2 = _export_rasters(ex)
        extent = _extent(layers, [i.bounds for i in infos.values()])
        if ex.opts.qgis_project and (layers or raster_styles) and crs is not None and extent is not None:
            _export_project(ex, layers, styles, raster_styles, infos, crs, extent, observed_at)
        qgis = _send_qgis(ex, work, list(layers), rasters)
        if ex.opts.quicklooks:
            _export_quicklooks(ex, layers, rasters, s2, observed_at)
        if ex.opts.web_map and layers:
            from geofire.export.webmap import write_web_map

            ex.say("writing map.html")
            ex.out.update(write_web_map(ex.run, layers, title=ex.opts.place or ex.name, synthetic=ex.synthetic,
                                        reference_time=ex.reference_time, s2_stack=s2))
        _join_qgis(ex, qgis)
    finally:
        if work is not None:
            work.close()  # stops a child that got no work (or whose export failed)
    problems = _write_validation(ex)
    if ex.opts.stac:
        _export_stac(ex, aoi_lonlat, crs, extent, observed_at)
    if problems and ex.opts.strict:
        from geofire.errors import InputDataError

        raise InputDataError(f"{len(problems)} output check(s) failed in {ex.run} (see validation.json): "
                             + "; ".join(problems[:5]))
    return ex.out


def _export_vectors(ex: _Export, observed_at: datetime | None) -> tuple[dict[str, Any], dict[str, Style]]:
    """Collect the vector layers and style them; write the GeoPackage (``gpkg``)."""
    from geofire.export.gpkg import collect_vectors, prepare_layers, write_styled_gpkg
    from geofire.export.styles import vector_style

    ex.say("collecting vector layers")
    raw = collect_vectors(ex.run, ex.inputs)
    layers = prepare_layers(raw, reference_time=ex.reference_time, observed_at=observed_at)
    styles = {n: vector_style(n, g) for n, g in layers.items()}
    ex.report["layers"] = {n: {"features": len(g), "crs": g.crs.to_string(), "renderer": styles[n].renderer,
                               "temporal_field": styles[n].temporal_field, "label_field": styles[n].label_field}
                           for n, g in layers.items()}
    gpkg_path = ex.run / f"{ex.name}.gpkg"
    if ex.opts.gpkg and layers:
        ex.say(f"writing {gpkg_path.name}")
        ex.out["gpkg"] = write_styled_gpkg(gpkg_path, layers, styles,
                                           metadata={"workflow": ex.name, "synthetic": ex.synthetic})
    return layers, styles


def _export_geojson(ex: _Export, layers: Mapping[str, Any]) -> None:
    """Write ``fire.geojson`` (``fire_geojson``) and validate it and ``routes.geojson``."""
    from geofire.export import geojson as gj

    meta = {"name": ex.name, "synthetic": ex.synthetic, "reference_time": gj.iso_utc(ex.reference_time)}
    fire_layers = {n: layers[n] for n in FIRE_GEOJSON_LAYERS if n in layers}
    if ex.opts.geojson and fire_layers:
        ex.out["fire_geojson"] = gj.write_geojson(fire_layers, ex.run / "fire.geojson",
                                                  precision=ex.opts.geojson_precision, foreign_members=meta,
                                                  index_ids=True)
    for f in ("fire.geojson", "routes.geojson"):
        p = ex.run / f
        if f == "fire.geojson" and "fire_geojson" in ex.out:
            # checked before it was written, against at most as many decimals: nothing to find
            ex.report["geojson"][f] = []
        elif p.exists():
            ex.report["geojson"][f] = gj.validate_geojson(p)


def _export_rasters(ex: _Export) -> tuple[list[Path], dict[Path, Style], dict[Path, _RasterInfo], Path | None]:
    """Check the raster products as COGs (rewriting them with ``fix_cogs``) and write their
    ``.qml`` sidecars; style the Sentinel-2 stack too. Returns the products, the styles and
    infos (products and stack) and the stack (None if absent)."""
    from geofire.export import cog as cogmod
    from geofire.export.styles import raster_style

    rasters = find_rasters(ex.run, ex.inputs)
    raster_styles: dict[Path, Style] = {}
    infos: dict[Path, _RasterInfo] = {}
    for p in rasters:
        rep = cogmod.validate_cog(p)
        if not rep.valid and ex.opts.fix_cogs and not any("nodata" in e for e in rep.errors):
            cogmod.ensure_cog(p)
            rep = cogmod.validate_cog(p)
            rep.warnings.append("rewritten as COG by the export step")
        ex.report["cogs"][f"rasters/{p.name}"] = rep.as_dict()
        info = infos[p] = _raster_info(p)
        st = raster_style(p.stem, dtype=info.dtype, vmin=info.lo, vmax=info.hi, band_names=info.descriptions,
                          count=info.count)
        raster_styles[p] = st
        with atomic_output(p.with_suffix(".qml")) as tmp:
            tmp.write_text(st.qml, encoding="utf-8")
    s2 = Path(ex.inputs.get("s2_stack") or ex.run / "work/s2_stack.tif")
    if not s2.exists():
        return rasters, raster_styles, infos, None
    info = infos[s2] = _raster_info(s2)
    raster_styles[s2] = raster_style(s2.stem, dtype=info.dtype, vmin=info.lo, vmax=info.hi,
                                     band_names=info.descriptions, count=info.count)
    return rasters, raster_styles, infos, s2


def _export_project(ex: _Export, layers: Mapping[str, Any], styles: Mapping[str, Style],
                    raster_styles: Mapping[Path, Style], infos: Mapping[Path, _RasterInfo], crs: Any,
                    extent: tuple[float, float, float, float], observed_at: datetime | None) -> None:
    """Write the QGIS project ``NAME.qgz`` (``qgis_project``): the GeoPackage's layers by group,
    then the rasters."""
    from geofire.export.qgis_project import ProjectLayer, write_qgis_project

    ex.say(f"writing {ex.name}.qgz")
    plist: list[ProjectLayer] = []
    if "gpkg" in ex.out:
        for group, names in GROUPS.items():
            for n in (n for n in names if n in layers):
                g = layers[n]
                geom, wkb = _geom_kind(g, n)
                plist.append(ProjectLayer(n, "vector", f"./{ex.name}.gpkg|layername={n}", "ogr", styles[n], g.crs,
                                          _bounds4(g.total_bounds) if len(g) else extent, group, TITLES.get(n, n),
                                          geom, wkb))
    titles = _raster_titles({p.stem: st.description for p, st in raster_styles.items()})
    for p, st in raster_styles.items():
        rel = p.resolve().relative_to(ex.run.resolve()).as_posix()
        # isochrones (vector, time-aware) show the forecast; the arrival raster only without them
        vis = p.stem == "s2_stack" or (p.stem == "fire_arrival" and L.FIRE_ISOCHRONES not in layers)
        plist.append(ProjectLayer(p.stem, "raster", f"./{rel}", "gdal", st, infos[p].crs_wkt,
                                  infos[p].bounds, "Rasters", titles[p.stem], visible=vis))
    title = f"geofire: {ex.name}" + (" (synthetic inputs)" if ex.synthetic else "")
    time_range = _time_range(ex.reference_time, layers, observed_at)
    ex.out["qgis_project"] = write_qgis_project(ex.run / f"{ex.name}.qgz", plist, title=title, crs=crs, extent=extent,
                                                groups=[*GROUPS, "Rasters"], time_range=time_range,
                                                layouts=_layouts(ex, crs, extent, layers, infos, observed_at, plist))


def _layouts(ex: _Export, crs: Any, extent: tuple[float, float, float, float], layers: Mapping[str, Any],
             infos: Mapping[Path, _RasterInfo], observed_at: datetime | None, plist: Sequence[Any]) -> Any:
    """The project's print layout: the A3 map sheet of the run."""
    from pyproj import CRS

    import geofire
    from geofire.export.qgis_layout import MapSheet, default_credits, layout_element
    from geofire.export.qgis_project import layer_tree_element, srs_element

    valid_to = ex.reference_time + timedelta(hours=3)
    if L.FIRE_ISOCHRONES in layers and "valid_at" in layers[L.FIRE_ISOCHRONES] and len(layers[L.FIRE_ISOCHRONES]):
        valid_to = layers[L.FIRE_ISOCHRONES]["valid_at"].max().to_pydatetime()
    stems = {p.stem for p in infos}
    sources = [s for s, present in (
        ("Sentinel-2 L2A reflectance", "s2_stack" in stems),
        ("UAV orthomosaic (road extraction)", "road_probability" in stems),
        ("road network", L.ROAD_EDGES in layers),
        ("evacuees and shelters as given in the workflow", L.EVACUEES in layers or L.SHELTERS in layers)) if present]
    c = CRS.from_user_input(crs)
    auth = c.to_authority()
    sheet = MapSheet(place=ex.opts.place or ex.name, valid_from=ex.reference_time, valid_to=valid_to,
                     observed_at=observed_at, synthetic=ex.synthetic,
                     credits=default_credits(crs_authid=f"{auth[0]}:{auth[1]}" if auth else c.name,
                                             synthetic=ex.synthetic, sources=sources))
    inset = [lyr.layer_id for lyr in plist if lyr.name in (L.FIRE_ISOCHRONES, L.ROAD_EDGES, "s2_stack")]
    # the legend lists what the map draws (the backdrop's bands are no legend)
    shown = [lyr for lyr in plist if lyr.visible and lyr.name != "s2_stack"]
    return layout_element(sheet, extent=extent, crs=srs_element(crs), inset_crs=srs_element(crs), inset_layers=inset,
                          legend_tree=layer_tree_element(shown, [*GROUPS, "Rasters"]),
                          version=getattr(geofire, "__version__", ""))


def _qgis_work(ex: _Export) -> Any:
    """The QGIS child (:class:`geofire.export.qgis_child.QgisWork`), started when the options
    ask for SLD styles or the map print; None otherwise."""
    if not (ex.opts.sld or (ex.opts.print_map and ex.opts.qgis_project)):
        return None
    from geofire.export import qgis_child

    return qgis_child.QgisWork()


@dataclass
class _Qgis:
    """The export's QGIS work under way: the child, the keys of ``ex.out`` written before it got
    its work, and whether it exports SLDs and prints the map."""

    work: Any
    before: list[str]
    sld: bool
    print_map: bool


def _send_qgis(ex: _Export, work: Any, layers: Sequence[str], rasters: Sequence[Path]) -> _Qgis | None:
    """Give the QGIS child its work: the SLD export (with ``sld``: vector layers of the
    GeoPackage, rasters with their ``.qml``) and the map sheet print (with ``print_map`` and a
    project); None when there is nothing to do."""
    gpkg = ex.out.get("gpkg")
    names = list(layers) if gpkg is not None else []
    sld = ex.opts.sld and bool(names or rasters)
    project = ex.out.get("qgis_project") if ex.opts.print_map else None
    if work is None or (not sld and project is None):
        return None
    ex.say(" and ".join([w for w, on in (("writing SLD styles", sld), ("printing the map sheet", project))
                         if on]) + " with QGIS")
    work.send(gpkg=gpkg, layers=names, styles_dir=ex.run / "styles", rasters=rasters, sld=sld, project=project,
              pdf=ex.run / "map.pdf", png=ex.run / "map.png")
    return _Qgis(work, list(ex.out), sld, project is not None)


def _join_qgis(ex: _Export, q: _Qgis | None) -> None:
    """Wait for the QGIS child and record what it wrote: the SLDs
    (``sld_<layer>``, ``sld_raster_<name>``, also put into the GeoPackage's ``styleSLD`` column)
    and ``map.pdf``/``map.png`` (``map_pdf``, ``map_png``), in ``ex.out`` where they would be had
    they been written one after the other; what happened goes into ``validation.json`` (``sld``,
    ``map_sheet``)."""
    if q is None:
        return
    reps = q.work.collect()
    slds: dict[str, Path] = {}
    if q.sld:
        slds = _record_sld(ex, reps["sld"])
    maps: dict[str, Path] = {}
    if q.print_map:
        rep = ex.report["map_sheet"] = reps["map_sheet"]
        for key, f in (("map_pdf", "map.pdf"), ("map_png", "map.png")):
            if rep.get("written") and (ex.run / f).exists():
                maps[key] = ex.run / f
    # the SLDs came before the project, the print right after it
    before = [k for k in q.before if k != "qgis_project"]
    project = [k for k in q.before if k == "qgis_project"]
    order = [*before, *slds, *project, *maps, *(k for k in ex.out if k not in q.before)]
    merged = {**ex.out, **slds, **maps}
    ex.out = {k: merged[k] for k in order}


def _record_sld(ex: _Export, rep: dict[str, Any]) -> dict[str, Path]:
    """Put the SLDs QGIS exported into the GeoPackage's ``styleSLD`` column and the report;
    returns them as outputs (``sld_<layer>``, ``sld_raster_<name>``)."""
    from geofire.export.gpkg import set_layer_sld

    gpkg = ex.out.get("gpkg")
    if gpkg is not None and rep["vectors"]:
        texts = {n: Path(p).read_text(encoding="utf-8") for n, p in rep["vectors"].items()}
        rep["gpkg_rows"] = set_layer_sld(gpkg, texts)
    out = {f"sld_{n}": Path(p) for n, p in rep["vectors"].items()}
    for n, p in rep["rasters"].items():
        # an input raster outside the run folder gets its SLD beside it, but that is no output of the run
        if Path(p).resolve().is_relative_to(ex.run.resolve()):
            out[f"sld_raster_{n}"] = Path(p)
    ex.report["sld"] = {**rep, "vectors": {n: _rel(ex.run, p) for n, p in rep["vectors"].items()},
                        "rasters": {n: _rel(ex.run, p) for n, p in rep["rasters"].items()}}
    return out


def _rel(run: Path, p: Path) -> str:
    """``p`` relative to the run folder where it is inside it, else as it is."""
    rp, rr = Path(p).resolve(), run.resolve()
    return rp.relative_to(rr).as_posix() if rp.is_relative_to(rr) else str(p)


_QUANTILES = {"p10": "10th percentile (early)", "p50": "median", "p90": "90th percentile (late)"}


def _raster_titles(descriptions: Mapping[str, str]) -> dict[str, str]:
    """One distinct layer title per raster stem: the style's description, told apart by what
    differs (ensemble quantile, probability horizon), else by the file stem."""
    import re

    out: dict[str, str] = {}
    for stem, desc in descriptions.items():
        if stem == "s2_stack":
            title = "Sentinel-2 true colour"
        elif m := re.fullmatch(r"fire_arrival_(p\d+)", stem):
            title = f"Fire arrival, ensemble {_QUANTILES.get(m[1], m[1])} (minutes since reference time)"
        elif m := re.fullmatch(r"burn_probability_(\d+(?:\.\d+)?)h", stem):
            title = f"Burn probability within {m[1]} h"
        else:
            title = desc or stem
        out[stem] = title
    counts: dict[str, int] = {}
    for t in out.values():
        counts[t] = counts.get(t, 0) + 1
    return {stem: f"{t} ({stem})" if counts[t] > 1 else t for stem, t in out.items()}


def _time_range(reference_time: datetime, layers: Mapping[str, Any],
                observed_at: datetime | None) -> tuple[datetime, datetime]:
    """The Temporal Controller's range: from the observation (or the reference time) to the
    last isochrone or the end of the last traffic interval, at least three hours after the
    reference time."""
    t0 = reference_time
    t1 = reference_time + timedelta(hours=3)
    for name, column in ((L.FIRE_ISOCHRONES, "valid_at"), (L.ROAD_LOAD, "t_end")):
        g = layers.get(name)
        last = parse_time(g[column].max()) if g is not None and column in g and len(g) else None
        if last is not None:
            t1 = max(t1, last)
    if observed_at:
        t0 = min(t0, observed_at)
    return t0, t1


def _export_quicklooks(ex: _Export, layers: Mapping[str, Any], rasters: list[Path], s2: Path | None,
                       observed_at: datetime | None) -> None:
    """Draw the quicklook figures (and the animation) into ``quicklooks/``."""
    from geofire.export import quicklooks

    ex.say("drawing quicklooks")
    ex.out.update(quicklooks.draw_all(ex.run, layers, rasters=rasters, s2_stack=s2, name=ex.opts.place or ex.name,
                                      synthetic=ex.synthetic, reference_time=ex.reference_time,
                                      observed_at=observed_at, dpi=ex.opts.dpi, animation=ex.opts.animation,
                                      frames=ex.opts.animation_frames, frame_ms=ex.opts.frame_ms))


def _export_stac(ex: _Export, aoi_lonlat: Any, crs: Any, extent: tuple[float, float, float, float] | None,
                 observed_at: datetime | None) -> None:
    """Write the STAC catalog of the run folder (``stac_item``, ``stac_catalog``)."""
    from geofire.export import stac

    ex.say("writing the STAC catalog")
    stac.catalog_run_folder(ex.run, ex.name, geometry=_footprint(aoi_lonlat, crs, extent), synthetic=ex.synthetic,
                            reference_time=ex.reference_time, observed_at=observed_at)
    ex.out["stac_item"] = ex.run / "item.json"
    ex.out["stac_catalog"] = ex.run / "catalog.json"


def _write_validation(ex: _Export) -> list[str]:
    """Write ``validation.json`` (``export_validation``); returns the failed checks (also logged)."""
    run = ex.run.resolve()
    ex.report["written"] = {k: str(Path(v).resolve().relative_to(run)) if Path(v).resolve().is_relative_to(run)
                            else str(v) for k, v in ex.out.items()}
    problems = [f"{f}: {p}" for f, ps in ex.report["geojson"].items() for p in ps]
    problems += [f"{f}: {e}" for f, r in ex.report["cogs"].items() for e in r["errors"]]
    ex.report["problems"] = problems
    vpath = write_json(ex.run / "validation.json", ex.report, indent=1)
    ex.out["export_validation"] = vpath
    for msg in problems:
        log.warning("export check failed: %s", msg)
    return problems


def _bounds4(b: Any) -> tuple[float, float, float, float]:
    return (float(b[0]), float(b[1]), float(b[2]), float(b[3]))


def _footprint(aoi_lonlat: Any, crs: Any, extent: Any) -> Any:
    """The item footprint in lon/lat: the AOI if given, else the data extent."""
    if aoi_lonlat is not None or crs is None or extent is None:
        return aoi_lonlat
    import geopandas as gpd
    import shapely

    return gpd.GeoSeries([shapely.box(*extent)], crs=crs).to_crs("OGC:CRS84").iloc[0]


def _geom_kind(gdf: Any, name: str) -> tuple[str, str]:
    types = set(gdf.geometry.geom_type.dropna().unique()) if len(gdf) else set()
    if types & {"Polygon", "MultiPolygon"}:
        return "Polygon", "MultiPolygon" if "MultiPolygon" in types else "Polygon"
    if types & {"LineString", "MultiLineString"}:
        return "Line", "MultiLineString" if "MultiLineString" in types else "LineString"
    if types & {"Point", "MultiPoint"}:
        return "Point", "MultiPoint" if "MultiPoint" in types else "Point"
    return ("Line", "LineString") if name in (L.ROUTES, L.ROAD_EDGES, "plume") else ("Point", "Point")


def _extent(layers: Mapping[str, Any], raster_bounds: list[tuple[float, float, float, float]]
            ) -> tuple[float, float, float, float] | None:
    boxes = [tuple(g.total_bounds) for g in layers.values() if len(g)]
    boxes += raster_bounds
    if not boxes:
        return None
    return (min(b[0] for b in boxes), min(b[1] for b in boxes), max(b[2] for b in boxes), max(b[3] for b in boxes))
