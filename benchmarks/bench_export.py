#!/usr/bin/env python
"""Export benchmarks: the RFC 7946 writer against GDAL's GeoJSON driver (RFC7946=YES), the
styled GeoPackage against a plain pyogrio write, and a whole export of the fixture run folder.

    python benchmarks/bench_export.py [--quick] [--scaling] [--share RUN_DIR ...] [--phases WORKFLOW.yaml OUT]
                                      [--again WORKFLOW.yaml RUN_DIR [REPEAT]]

``--scaling`` times both writers and their GDAL peers on 1 000 ... 30 000 polygons, fits the
exponent of seconds against features (log-log least squares) and draws
``docs/img/benchmarks/export.png``. ``--share`` prints each run folder's step seconds (from its
``manifest.json``) and the export step's share of the steps' total. ``--phases`` reruns only the
export step of a workflow (``geofire run WORKFLOW --from export --out OUT``, the earlier steps
from the cache) and prints the wall seconds of each of its phases: the files, each quicklook,
the web map, the QGIS child's start and the wait for it at the end (it runs beside the rest:
its own seconds, from its work to its end, are ``sld.seconds`` in ``validation.json``).
``--again`` runs the export step of a finished run folder again, REPEAT times, each time on a
fresh copy of the folder, with the step's own arguments (the workflow's ``outputs`` section, the
earlier steps' products from the manifest), and prints the seconds of each: run it with another
checkout of ``geofire`` first on ``PYTHONPATH`` to time two versions on the same data.
"""

from __future__ import annotations

import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np
from _scaling import FIGURES, loglog_figure
from _timing import best_of


def _polygons(n: int) -> Any:
    import geopandas as gpd
    import shapely

    rng = np.random.default_rng(1)
    x = 634000 + rng.random(n) * 20000
    y = 3300000 + rng.random(n) * 20000
    geoms = [shapely.Point(a, b).buffer(20 + 50 * r, quad_segs=8) for a, b, r in zip(x, y, rng.random(n), strict=True)]
    return gpd.GeoDataFrame({"minutes": rng.random(n) * 360, "id": np.arange(n)}, geometry=geoms, crs="EPSG:32648")


def cases(quick: bool) -> list[dict[str, Any]]:
    import pyogrio

    from geofire.export.geojson import write_geojson
    from geofire.export.gpkg import write_styled_gpkg
    from geofire.export.run import ExportOptions, export_run
    from geofire.export.styles import vector_style
    from geofire.testing.run_folder import REFERENCE_TIME, make_fixture_run

    rows = []
    n = 2_000 if quick else 20_000
    gdf = _polygons(n)
    with tempfile.TemporaryDirectory() as td:
        d = Path(td)
        ours = best_of(lambda: write_geojson(gdf, d / "a.geojson"), 3)
        base = best_of(lambda: pyogrio.write_dataframe(gdf.to_crs(4326), d / "b.geojson", driver="GeoJSON",
                                                     layer_options={"RFC7946": "YES", "COORDINATE_PRECISION": 7}), 3)
        rows.append({"name": "write_geojson (incl. validation)", "size": f"{n} polygons x 33 vertices",
                     "geofire_s": ours, "baseline": "GDAL GeoJSON RFC7946=YES", "baseline_s": base,
                     "ratio": base / ours})
        style = {"iso": vector_style("fire_isochrones", gdf)}
        ours = best_of(lambda: write_styled_gpkg(d / "s.gpkg", {"iso": gdf}, style), 3)
        base = best_of(lambda: pyogrio.write_dataframe(gdf, d / "p.gpkg", layer="iso", driver="GPKG"), 3)
        rows.append({"name": "styled GeoPackage", "size": f"{n} polygons", "geofire_s": ours,
                     "baseline": "pyogrio GPKG, no style", "baseline_s": base, "ratio": base / ours})
        fx = make_fixture_run(d / "run")
        opts = ExportOptions(animation=not quick)
        t = time.perf_counter()
        export_run(fx.run_dir, "fixture", reference_time=REFERENCE_TIME, synthetic=True, options=opts)
        full = time.perf_counter() - t
        t = time.perf_counter()
        export_run(fx.run_dir, "fixture", reference_time=REFERENCE_TIME, synthetic=True,
                   options=ExportOptions(quicklooks=False))
        data_only = time.perf_counter() - t
        rows.append({"name": "export_run fixture (all outputs)" + (" no GIF" if quick else ""),
                     "size": "320x320 px, 12 layers, 9 rasters", "geofire_s": full,
                     "baseline": "same without quicklooks", "baseline_s": data_only, "ratio": data_only / full})
    return rows


def scaling(sizes: list[int], figure: Path = FIGURES / "export.png") -> dict[str, float]:
    """Best-of-2 seconds of each writer per feature count; writes the log-log figure, returns the exponents."""
    import pyogrio

    from geofire.export.geojson import write_geojson
    from geofire.export.gpkg import write_styled_gpkg
    from geofire.export.styles import vector_style

    writers: dict[str, Any] = {
        "geofire GeoJSON (incl. validation)": lambda g, d: write_geojson(g, d / "a.geojson"),
        "GDAL GeoJSON RFC7946=YES": lambda g, d: pyogrio.write_dataframe(
            g.to_crs(4326), d / "b.geojson", driver="GeoJSON",
            layer_options={"RFC7946": "YES", "COORDINATE_PRECISION": 7}),
        "geofire styled GeoPackage": lambda g, d: write_styled_gpkg(
            d / "s.gpkg", {"iso": g}, {"iso": vector_style("fire_isochrones", g)}),
        "pyogrio GPKG, no style": lambda g, d: pyogrio.write_dataframe(g, d / "p.gpkg", layer="iso", driver="GPKG"),
    }
    series: dict[str, tuple[list[float], list[float]]] = {name: ([], []) for name in writers}
    for n in sizes:
        gdf = _polygons(n)
        with tempfile.TemporaryDirectory() as td:
            for name, write in writers.items():
                sec = best_of(lambda w=write, g=gdf: w(g, Path(td)), 2)
                series[name][0].append(n)
                series[name][1].append(sec)
                print(f"{n:7d} features  {name:36s} {sec:8.4f} s", flush=True)
    return loglog_figure(figure, series, xlabel="polygons written (33 vertices each)",
                         title="Export writers against GDAL (best of 2; fitted exponent in the legend)")


def export_share(run_dir: Path) -> dict[str, Any]:
    """Step -> seconds of one run folder (its ``manifest.json``) and the export step's share of their sum."""
    import json

    manifest = run_dir / "manifest.json"
    if not manifest.is_file():
        raise FileNotFoundError(f"{run_dir} is not a run folder (no manifest.json)")
    m = json.loads(manifest.read_text())
    steps = {s["name"]: float(s["seconds"]) for s in m["steps"] if s["status"] == "ran"}
    total = sum(steps.values())
    if "export" not in steps or total <= 0:
        raise ValueError(f"{run_dir}: no export step ran")
    return {"run": m["name"], "steps": steps, "total_s": total, "export_share": steps["export"] / total}


#: (module, attribute, phase) of what ``--phases`` times; the quicklook figures are looked up
#: in their module when drawn, so wrapping the module attribute times each of them.
PHASES = (
    ("", "", "imports of the export's modules (matplotlib, ...)"),
    ("geofire.export.run", "_export_vectors", "vectors + GeoPackage"),
    ("geofire.export.run", "_export_geojson", "fire.geojson + checks"),
    ("geofire.export.run", "_export_rasters", "COG checks + .qml"),
    ("geofire.export.qgis_render", "qgis_python", "QGIS probe (child process; no longer in the export)"),
    ("geofire.export.qgis_sld", "export_sld", "SLD styles (a QGIS child of their own: older versions)"),
    ("geofire.export.qgis_project", "write_qgis_project", "QGIS project .qgz"),
    ("geofire.export.qgis_render", "export_layout", "map print (a QGIS child of its own: older versions)"),
    ("geofire.export.qgis_child", "QgisWork.__init__", "QGIS child: start (QGIS starts beside the rest)"),
    ("geofire.export.qgis_child", "QgisWork.collect", "QGIS child: wait for SLD + map print, check"),
    ("geofire.export.run", "_export_quicklooks", "quicklooks, all"),
    ("geofire.export.quicklooks", "s2_views", "  quicklook s2_views"),
    ("geofire.export.quicklooks", "road_condition", "  quicklook road_condition"),
    ("geofire.export.quicklooks", "fire_spread", "  quicklook fire_spread"),
    ("geofire.export.quicklooks", "routes_figure", "  quicklook routes"),
    ("geofire.export.quicklooks", "overview", "  quicklook overview"),
    ("geofire.export.quicklooks", "fire_route_gif", "  animation GIF"),
    ("geofire.export.webmap", "write_web_map", "web map"),
    ("geofire.export.run", "_write_validation", "validation.json"),
    ("geofire.export.run", "export_run", "export_run, all"),
)


def export_phases(workflow: Path, out: Path) -> dict[str, float]:
    """Rerun only the export step of ``workflow`` into ``out`` (the earlier steps from its cache)
    and return phase -> wall seconds (summed over calls; see :data:`PHASES`)."""
    import importlib

    from geofire.workflow.runner import run_workflow

    seconds: dict[str, float] = {}
    patched: list[tuple[Any, str, Any]] = []

    def timed(fn: Any, phase: str) -> Any:
        def wrapper(*a: Any, **k: Any) -> Any:
            t = time.perf_counter()
            try:
                return fn(*a, **k)
            finally:
                seconds[phase] = seconds.get(phase, 0.0) + time.perf_counter() - t
        if hasattr(fn, "cache_clear"):  # keep functools.cache's interface (tests and callers clear it)
            wrapper.cache_clear = fn.cache_clear  # type: ignore[attr-defined]
        return wrapper

    # the modules that import a timed name with "from x import name" see the wrapper too
    users = ("geofire.export.qgis_sld", "geofire.export.qgis_child", "geofire.export.run",
             "geofire.stages.outputs_steps")
    t0 = time.perf_counter()
    present = {}
    for mod_name in dict.fromkeys(m for m, _a, _p in PHASES if m):  # what the export would import
        try:
            present[mod_name] = importlib.import_module(mod_name)
        except ModuleNotFoundError:  # a module of another version of geofire
            pass
    seconds[PHASES[0][2]] = time.perf_counter() - t0
    for mod_name, attr, phase in PHASES[1:]:
        mod = present.get(mod_name)
        if mod is None or not hasattr(mod, attr.split(".")[0]):
            continue
        if "." in attr:  # a method: wrapped on its class
            cls_name, meth = attr.split(".")
            cls = getattr(mod, cls_name)
            fn = cls.__dict__[meth]
            patched.append((cls, meth, fn))
            setattr(cls, meth, timed(fn, phase))
            continue
        fn = getattr(mod, attr)
        w = timed(fn, phase)
        for m in {mod_name, *users}:
            try:
                um = importlib.import_module(m)
            except ModuleNotFoundError:
                continue
            if getattr(um, attr, None) is fn:
                patched.append((um, attr, fn))
                setattr(um, attr, w)
    try:
        run_workflow(workflow, out_root=out, from_step="export")
    finally:
        for m, attr, fn in reversed(patched):
            setattr(m, attr, fn)
    return {phase: seconds[phase] for _m, _a, phase in PHASES if phase in seconds}


def export_again(workflow: Path, run_dir: Path, repeat: int = 1) -> list[float]:
    """Seconds of the export step run again on ``repeat`` fresh copies of ``run_dir``."""
    import json
    import shutil

    from geofire.stages.outputs_steps import run_export
    from geofire.workflow.loader import load_workflow
    from geofire.workflow.runner import make_context

    wf = load_workflow(workflow)
    steps = json.loads((run_dir / "manifest.json").read_text())["steps"]
    seconds = []
    for _ in range(repeat):
        with tempfile.TemporaryDirectory() as td:
            copy = Path(td) / run_dir.resolve().name
            shutil.copytree(run_dir, copy, symlinks=True)
            inputs = {k: copy / v for s in steps if s["name"] != "export" for k, v in s.get("outputs", {}).items()}
            ctx = make_context(wf, "export", run_dir=copy, inputs=inputs)
            t = time.perf_counter()
            run_export(ctx)
            seconds.append(time.perf_counter() - t)
    return seconds


if __name__ == "__main__":
    if "--again" in sys.argv:
        i = sys.argv.index("--again")
        n = int(sys.argv[i + 3]) if len(sys.argv) > i + 3 else 1
        sec = export_again(Path(sys.argv[i + 1]), Path(sys.argv[i + 2]), n)
        print("export step again: " + "  ".join(f"{v:.2f}" for v in sec) + " s")
        sys.exit(0)
    if "--phases" in sys.argv:
        i = sys.argv.index("--phases")
        for phase, sec in export_phases(Path(sys.argv[i + 1]), Path(sys.argv[i + 2])).items():
            print(f"{phase:45s} {sec:7.2f} s")
        sys.exit(0)
    if "--share" in sys.argv:
        for folder in sys.argv[sys.argv.index("--share") + 1:]:
            r = export_share(Path(folder))
            steps = "  ".join(f"{k}={v:.2f}" for k, v in r["steps"].items())
            print(f"{r['run']}: {steps}  total={r['total_s']:.2f}  export share={r['export_share']:.1%}")
        sys.exit(0)
    if "--scaling" in sys.argv:
        scaling([1_000, 3_000, 10_000, 30_000])
        sys.exit(0)
    for row in cases("--quick" in sys.argv):
        print("  ".join(f"{k}={v:.4g}" if isinstance(v, float) else f"{k}={v}" for k, v in row.items()))
