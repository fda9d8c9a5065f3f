"""Graph building from a real OSM PBF: geofire against pyrosm and osmnx.

Every tool goes from the same ``.osm.pbf`` file to a routable ``networkx.MultiDiGraph``:

* geofire: :func:`geofire.roads.vector.graph_from_vectors` (GDAL's OSM driver, its ``lines``
  layer; one edge per drivable direction, degree-2 chains merged);
* pyrosm: ``OSM(path).get_network(network_type, nodes=True)`` then
  ``osm.to_graph(nodes, edges, graph_type="networkx", retain_all=True)`` (``retain_all`` so
  that every connected part stays, as in geofire's graph);
* osmnx: osmnx cannot read PBF, so its graph is built from pyrosm's GeoDataFrames (read with
  the same ``network_type``): one edge per segment and drivable direction after osmnx's own
  one-way rule (``osmnx.graph._add_paths``: its one-way and reversed ``oneway`` values,
  roundabouts one-way),
  then ``ox.graph_from_gdfs`` and ``ox.simplify_graph``. Its time includes pyrosm's read.

Filters (``filter`` column): ``all`` is geofire's default :data:`DEFAULT_HIGHWAY_TYPES` (a list
of road, track and foot/cycle way classes) against pyrosm's ``network_type="all"`` (every
``highway`` way except a short exclusion list, ``area=yes`` dropped); ``driving`` is
geofire with ``highway_types`` set to the classes pyrosm's ``"driving"`` keeps (motorway to
``living_street`` and ``road``; no ``service``, ``track`` or foot ways) against pyrosm's
``"driving"``, which also drops ways whose access tags close them to cars.

Each build runs in a fresh process (best of ``repeat``), timed from the file to the graph
with the libraries already imported; ``peak_rss_mb`` is that process's ``ru_maxrss``, so it
includes the imported libraries. Lengths (km) count each physical stretch once
(``osmnx.convert.to_undirected`` on every tool's graph: a two-way road's twin edge is
dropped); ``directed_km`` is the plain sum over edges (two-way roads twice). ``common_km``
sums the classes both graphs hold (the common tag set); for ``driving`` geofire's side keeps
only the edges its access rules open to cars. Rows: ``build_<extract>_<filter>_<peer>``
with ``ratio`` = peer time / geofire time.

    python benchmarks/bench_graph_build.py [--quick] [--scaling] [--repeat N]

``--scaling`` crops the Andorra extract to boxes of growing size around its centre (pyrosm's
``to_pbf``, complete ways), times every tool on each crop and draws time against the number
of ways (log-log, fitted exponent in the legend) to ``docs/img/benchmarks/graph_build.png``.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

HERE = Path(__file__).resolve().parent
REPO = HERE.parent
sys.path.insert(0, str(REPO))

#: the shared data folder beside the repository (as tests/conftest.py finds it)
SHARED_OSM = REPO.parent / "shared" / "data" / "roads" / "osm"
EXTRACTS = ("andorra", "aguascalientes")
PEERS = ("pyrosm", "osmnx")
FILTERS = ("all", "driving")
FIGURE = REPO / "docs" / "img" / "benchmarks" / "graph_build.png"

#: the highway classes pyrosm's "driving" network keeps (its exclusion list, inverted over
#: geofire's classes)
DRIVING_CLASSES = frozenset({
    "motorway", "motorway_link", "trunk", "trunk_link", "primary", "primary_link", "secondary",
    "secondary_link", "tertiary", "tertiary_link", "unclassified", "residential", "living_street",
    "road",
})

#: osmnx's one-way rule (``osmnx.graph._add_paths``, osmnx 2.x): these ``oneway`` values make a
#: way one-way, the second set against its digitised direction
OSMNX_ONEWAY = frozenset({"yes", "true", "1", "-1", "reverse", "T", "F"})
OSMNX_REVERSED = frozenset({"-1", "reverse", "T"})


def extract_path(name: str) -> Path:
    """The shared extract ``<name>.osm.pbf``; FileNotFoundError when the folder lacks it."""
    p = SHARED_OSM / f"{name}.osm.pbf"
    if not p.exists():
        raise FileNotFoundError(f"{p}: OSM extract not found (the shared data folder is missing)")
    return p


# ---- one build, in the worker process ----------------------------------------------------------


def _geofire_build(path: str, filt: str) -> tuple[Any, dict[str, Any]]:
    import geopandas  # noqa: F401  (imports out of the timing, as for the peers)
    import pyogrio  # noqa: F401
    import shapely  # noqa: F401

    from geofire.roads.vector import graph_from_vectors

    t = time.perf_counter()
    G = graph_from_vectors(path, highway_types=DRIVING_CLASSES if filt == "driving" else None)
    return G, {"build_s": time.perf_counter() - t}


def _pyrosm_build(path: str, filt: str) -> tuple[Any, dict[str, Any]]:
    from pyrosm import OSM

    t = time.perf_counter()
    osm = OSM(path)
    nodes, edges = osm.get_network(network_type=filt, nodes=True)
    G = osm.to_graph(nodes, edges, graph_type="networkx", retain_all=True)
    return G, {"build_s": time.perf_counter() - t}


def _osmnx_build(path: str, filt: str) -> tuple[Any, dict[str, Any]]:
    import numpy as np
    import osmnx as ox
    import pandas as pd
    from pyrosm import OSM

    t = time.perf_counter()
    nodes, edges = OSM(path).get_network(network_type=filt, nodes=True)
    gn = nodes.set_index("id")[["lon", "lat", "geometry"]].rename(columns={"lon": "x", "lat": "y"})
    gn.index.name = "osmid"
    ow = edges["oneway"].astype("string").str.strip()
    junction = edges["junction"].astype("string") if "junction" in edges.columns else None
    one = ow.isin(list(OSMNX_ONEWAY)).fillna(False).to_numpy(dtype=bool, copy=True)
    if junction is not None:
        one |= junction.isin(["roundabout"]).fillna(False).to_numpy()
    rev = ow.isin(list(OSMNX_REVERSED)).fillna(False).to_numpy() & one
    cols = ["id", "highway", "name", "oneway", "maxspeed", "length", "geometry"]
    base = edges[[c for c in cols if c in edges.columns]].rename(columns={"id": "osmid"})
    u, v = edges["u"].to_numpy(), edges["v"].to_numpy()
    fwd = base[~rev].assign(u=u[~rev], v=v[~rev], reversed=False)
    back = base[~one | rev].assign(u=v[~one | rev], v=u[~one | rev], reversed=~rev[~one | rev])
    ge = pd.concat([fwd, back], ignore_index=True)
    ge["oneway"] = np.concatenate([one[~rev], one[~one | rev]])
    ge["key"] = ge.groupby(["u", "v"]).cumcount()
    ge = ge.set_index(["u", "v", "key"])
    G = ox.graph_from_gdfs(gn, ge, graph_attrs={"crs": "epsg:4326"})
    G = ox.simplify_graph(G, edge_attrs_differ=["highway"])  # per-class lengths stay exact
    return G, {"build_s": time.perf_counter() - t}


def _lengths(G: Any, tool: str, filt: str) -> dict[str, Any]:
    """km once per stretch, directed km and km per highway class (see the module docstring)."""
    import osmnx as ox

    und = ox.convert.to_undirected(G)
    by_class: dict[str, float] = {}
    drive_by_class: dict[str, float] = {}
    for *_, d in und.edges(data=True):
        hw = d.get("highway")
        hw = hw[0] if isinstance(hw, list) else str(hw)
        km = float(d["length"]) / 1000.0
        by_class[hw] = by_class.get(hw, 0.0) + km
        if d.get("access_drive", True):
            drive_by_class[hw] = drive_by_class.get(hw, 0.0) + km
    out = {
        "km": sum(by_class.values()),
        "directed_km": sum(float(d["length"]) for *_, d in G.edges(data=True)) / 1000.0,
        "km_by_class": drive_by_class if (tool == "geofire" and filt == "driving") else by_class,
    }
    if tool == "geofire":
        from geofire.roads.vector import total_length_km

        out["geofire_total_length_km"] = total_length_km(G)
    return out


BUILDERS = {"geofire": _geofire_build, "pyrosm": _pyrosm_build, "osmnx": _osmnx_build}


def _worker(tool: str, path: str, filt: str) -> dict[str, Any]:
    import warnings

    warnings.simplefilter("ignore")
    if tool != "geofire":
        import pyrosm  # noqa: F401
    if tool == "osmnx":
        import osmnx  # noqa: F401
    G, res = BUILDERS[tool](path, filt)
    res["peak_rss_mb"] = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0
    res["nodes"] = G.number_of_nodes()
    res["edges"] = G.number_of_edges()
    res.update(_lengths(G, tool, filt))
    return res


# ---- the driver ---------------------------------------------------------------------------------


def run_fresh(tool: str, path: Path, filt: str, repeat: int = 1, lengths: bool = True) -> dict[str, Any]:
    """Build in ``repeat`` fresh processes; the fastest run's numbers (RSS: the largest)."""
    best: dict[str, Any] | None = None
    rss = 0.0
    for _ in range(repeat):
        cmd = [sys.executable, str(Path(__file__).resolve()), "--worker", tool, str(path), filt]
        env = dict(os.environ, PYTHONWARNINGS="ignore")
        r = subprocess.run(cmd, capture_output=True, text=True, env=env, timeout=1800)
        if r.returncode != 0:
            raise RuntimeError(f"{tool} on {path.name} ({filt}) failed:\n{r.stderr[-3000:]}")
        res = json.loads(r.stdout.strip().splitlines()[-1])
        rss = max(rss, res["peak_rss_mb"])
        if best is None or res["build_s"] < best["build_s"]:
            best = res
    assert best is not None
    best["peak_rss_mb"] = rss
    return best


def _common_km(a: dict[str, float], b: dict[str, float]) -> tuple[float, float, list[str]]:
    common = sorted(set(a) & set(b))
    return sum(a[c] for c in common), sum(b[c] for c in common), common


def _gap_pct(g: float, b: float) -> float:
    return 100.0 * (b - g) / g if g else math.nan


def compare(extract: str, filt: str, repeat: int) -> list[dict[str, Any]]:
    """One row per peer on one extract and filter."""
    path = extract_path(extract)
    gf = run_fresh("geofire", path, filt, repeat)
    rows = []
    for peer in PEERS:
        pr = run_fresh(peer, path, filt, repeat)
        g_common, p_common, classes = _common_km(gf["km_by_class"], pr["km_by_class"])
        only_peer = {c: round(pr["km_by_class"][c], 2) for c in sorted(set(pr["km_by_class"]) - set(classes))}
        only_gf = {c: round(gf["km_by_class"][c], 2) for c in sorted(set(gf["km_by_class"]) - set(classes))}
        rows.append({
            "name": f"build_{extract}_{filt}_{peer}", "size": f"{extract}.osm.pbf", "filter": filt,
            "geofire_s": gf["build_s"], "baseline": peer, "baseline_s": pr["build_s"],
            "ratio": pr["build_s"] / gf["build_s"],
            "peak_rss_mb": gf["peak_rss_mb"], "baseline_rss_mb": pr["peak_rss_mb"],
            "nodes": gf["nodes"], "edges": gf["edges"], "baseline_nodes": pr["nodes"], "baseline_edges": pr["edges"],
            "km": gf["km"], "baseline_km": pr["km"], "km_gap_pct": _gap_pct(gf["km"], pr["km"]),
            "directed_km": gf["directed_km"], "baseline_directed_km": pr["directed_km"],
            "common_km": g_common, "baseline_common_km": p_common,
            "common_gap_pct": _gap_pct(g_common, p_common),
            "geofire_total_length_km": gf["geofire_total_length_km"],
            "note": f"classes only in {peer}: {only_peer or '-'}; only in geofire: {only_gf or '-'}",
        })
    return rows


def cases(quick: bool, repeat: int | None = None) -> list[dict[str, Any]]:
    """The benchmark rows (``--quick``: Andorra only)."""
    repeat = repeat or (2 if quick else 3)
    rows = []
    for extract in EXTRACTS[:1] if quick else EXTRACTS:
        for filt in FILTERS:
            rows.extend(compare(extract, filt, repeat))
    return rows


# ---- scaling ------------------------------------------------------------------------------------


def _crops(folder: Path, steps: int = 8) -> list[tuple[Path, int]]:
    """Andorra cropped to boxes around its centre, from ~1 % of its area to all of it (ways
    whole, relations left out), with the number of road ways (geofire's classes) in each."""
    import pyogrio
    from pyrosm import OSM

    from geofire.roads.vector import DEFAULT_HIGHWAY_TYPES

    src = extract_path("andorra")
    info = pyogrio.read_info(str(src), layer="lines")
    x0, y0, x1, y1 = info["total_bounds"]
    cx, cy = 0.5 * (x0 + x1), 0.5 * (y0 + y1)
    out = []
    for k in range(steps):
        f = 0.09 * (1 / 0.09) ** (k / (steps - 1))  # half-side fraction, 9 % .. 100 %
        if k == steps - 1:
            path = src
        else:
            bbox = [cx - f * (cx - x0), cy - f * (cy - y0), cx + f * (x1 - cx), cy + f * (y1 - cy)]
            crop = OSM(str(src), bounding_box=bbox).to_pbf(str(folder / f"andorra_{k}.osm.pbf"), keep_relations=False)
            path = Path(crop)
        df = pyogrio.read_dataframe(str(path), layer="lines", columns=["highway"], read_geometry=False)
        out.append((path, int(df["highway"].isin(DEFAULT_HIGHWAY_TYPES).sum())))
    return out


def scaling(repeat: int = 2, figure: Path = FIGURE) -> list[dict[str, Any]]:
    """Time every tool (filter ``all``) on growing crops and draw the log-log figure."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    rows = []
    with tempfile.TemporaryDirectory(prefix="graph-build-") as td:
        for path, n_ways in _crops(Path(td)):
            for tool in ("geofire", *PEERS):
                r = run_fresh(tool, path, "all", repeat)
                rows.append({"tool": tool, "ways": n_ways, "build_s": r["build_s"], "km": r["km"],
                             "peak_rss_mb": r["peak_rss_mb"]})
                print(f"  {tool:8s} ways={n_ways:6d} build_s={r['build_s']:.3f} km={r['km']:.1f}", flush=True)
    fig, ax = plt.subplots(figsize=(6.4, 4.6), layout="constrained")
    for tool, colour in zip(("geofire", *PEERS), ("tab:red", "tab:blue", "tab:green"), strict=True):
        n = np.array([r["ways"] for r in rows if r["tool"] == tool], float)
        t = np.array([r["build_s"] for r in rows if r["tool"] == tool], float)
        slope = np.polyfit(np.log(n), np.log(t), 1)[0]
        ax.loglog(n, t, "o-", color=colour, label=f"{tool} (time ~ ways^{slope:.2f})")
    ax.set_xlabel("road ways in the extract (Andorra cropped around its centre)")
    ax.set_ylabel(f"file -> routable graph (s, best of {repeat} fresh processes)")
    ax.set_title("Graph building from OSM PBF, highway filter 'all'")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend()
    figure.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(figure, dpi=120)
    plt.close(fig)
    return rows


def _print_row(row: dict[str, Any]) -> None:
    print("  ".join(f"{k}={v:.4g}" if isinstance(v, float) else f"{k}={v}" for k, v in row.items()), flush=True)


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    if argv[:1] == ["--worker"]:
        print(json.dumps(_worker(*argv[1:4])))
        return 0
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--quick", action="store_true", help="Andorra only")
    ap.add_argument("--repeat", type=int, help="fresh processes per build (default 3, quick 2)")
    ap.add_argument("--scaling", action="store_true", help="time vs ways on crops; draws the figure")
    args = ap.parse_args(argv)
    if args.scaling:
        scaling(args.repeat or 2)
        print(f"figure: {FIGURE}")
        return 0
    for row in cases(args.quick, args.repeat):
        _print_row(row)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
