"""Reproduce the *kind* of comparison in the paper's Figures 8-10 on real data.

The paper's Chongqing road image is not available; this uses the real Copernicus EMS road
network of EMSR408 AOI05 (Nymboida, NSW, 2019) rasterised to a classified grid (primary,
secondary and local roads = green "good"; cart tracks = white "poor"), a fire cellular
automaton (:class:`geofire.spread.ca.CellularAutomaton`) lit at a real NASA FIRMS hotspot, and
the paper's weighted A* (:mod:`geofire.routing.grid_astar`): for three start/goal pairs it plans
once without fire and once in dynamic mode (fire advancing while the walker moves, replanning
every step), and reports both f values and a two-panel PNG per pair, like the paper.

Run: ``python benchmarks/paper_figures.py --out docs/routing`` (writes
``fig8.png``, ``fig9.png``, ``fig10.png`` and ``paper_figures.json``).
"""

from __future__ import annotations

import argparse
import json
import logging
import math
from pathlib import Path
from typing import Any

import numpy as np

from geofire.routing.grid_astar import GOOD, OBSTACLE, POOR, dynamic_escape, grid_astar

log = logging.getLogger(__name__)

DATA = Path(__file__).resolve().parents[1] / "tests" / "data" / "cems"
ROADS = DATA / "EMSR408_AOI05_DEL_PRODUCT_transportationL.json.gz"
FIRMS = DATA.parent / "firms" / "DERIVED_firms_modis_in_EMSR408_AOI05.csv"  # the fire-spread test data


def read_roads(roads: Path = ROADS) -> Any:
    """The EMS road lines (obj_type 211) as a GeoDataFrame in lon/lat."""
    import geopandas as gpd

    df = gpd.read_file(f"/vsigzip/{roads}")
    return df[df["obj_type"].astype(str).str.startswith("211")]


def classified_grid(centre_lonlat: tuple[float, float], half_size_m: float = 8000.0, res_m: float = 25.0,
                    roads: Any = None) -> tuple[np.ndarray, Any]:
    """Rasterise EMS roads around ``centre_lonlat``: 1 green (primary/secondary/local), 2 white
    (cart tracks), 0 black. Returns (classes, GeoGrid)."""
    from pyproj import Transformer
    from rasterio.features import rasterize

    from geofire.aoi import utm_crs_for
    from geofire.grid import GeoGrid

    crs = utm_crs_for(*centre_lonlat)
    cx, cy = Transformer.from_crs(4326, crs, always_xy=True).transform(*centre_lonlat)
    grid = GeoGrid.from_bounds((cx - half_size_m, cy - half_size_m, cx + half_size_m, cy + half_size_m), res_m, crs)
    df = (read_roads() if roads is None else roads).to_crs(crs)
    poor = df["info"].astype(str).str.startswith("21124")
    out = np.zeros(grid.shape, dtype=np.uint8)
    for mask, val in ((poor, POOR), (~poor, GOOD)):  # good roads drawn last: they win at crossings
        shapes = [(g, val) for g in df[mask].geometry if g is not None]
        if shapes:
            r = rasterize(shapes, out_shape=grid.shape, transform=grid.transform, fill=0, all_touched=True,
                          dtype="uint8")
            out[r > 0] = val
    return out, grid


def _largest_component(classes: np.ndarray) -> np.ndarray:
    from scipy import ndimage

    lab, n = ndimage.label(classes > 0, structure=np.ones((3, 3)))
    if n == 0:
        return classes > 0
    sizes = np.bincount(lab.ravel())
    sizes[0] = 0
    return lab == sizes.argmax()


def _seg_dist(p: tuple[float, float], a: tuple[int, int], b: tuple[int, int]) -> float:
    """Distance from point p to the segment a-b (row/col units)."""
    ax, ay, bx, by, px, py = a[1], a[0], b[1], b[0], p[1], p[0]
    L2 = (bx - ax) ** 2 + (by - ay) ** 2
    t = 0.0 if L2 == 0 else max(0.0, min(1.0, ((px - ax) * (bx - ax) + (py - ay) * (by - ay)) / L2))
    return math.hypot(px - (ax + t * (bx - ax)), py - (ay + t * (by - ay)))


def _ca(shape: tuple[int, int], fire_rc: tuple[float, float], seed: int, res_m: float) -> Any:
    from geofire.spread.ca import CellularAutomaton

    # fire radius +0.3 cell (7.5 m) per minute-step against the walker's 1 cell (25 m): a
    # forest fire of ~0.45 km/h and a person on foot at ~1.5 km/h; wind from WSW
    return CellularAutomaton(np.ones(shape, dtype=bool), spread_probability=0.55, wind_from_deg=250.0,
                             wind_speed_mps=1.0, fire_rc=fire_rc, initial_radius_cells=8.0,
                             rotation_std_deg=8.0, seed=seed, cell_size_m=res_m, step_duration_s=60.0,
                             radius_growth_cells=0.3)


def _choose_window(firms: Any, half_m: float = 8000.0) -> tuple[tuple[float, float], tuple[float, float], str]:
    """The 16 km window (on a 2 km lattice) whose road network has the most independent loops
    (cyclomatic number E - N + C of the routable graph: a fire can only force a detour where
    there is one) among windows with >= 5 FIRMS hotspots within 3 km of their centre. Returns
    the window centre, the fire source (median of those hotspots) and their most common date."""
    import networkx as nx
    from pyproj import Transformer

    from geofire.roads.vector import graph_from_vectors

    G = graph_from_vectors(ROADS)
    U = nx.Graph(G.to_undirected())
    ids = list(U)
    xs = np.array([U.nodes[n]["x"] for n in ids])
    ys = np.array([U.nodes[n]["y"] for n in ids])
    tr = Transformer.from_crs(4326, G.graph["crs"], always_xy=True)
    fx, fy = tr.transform(firms["longitude"].to_numpy(), firms["latitude"].to_numpy())
    best = None
    for cx in np.arange(xs.min(), xs.max(), 2000.0):
        for cy in np.arange(ys.min(), ys.max(), 2000.0):
            near = (np.abs(fx - cx) < 3000) & (np.abs(fy - cy) < 3000)
            m = (np.abs(xs - cx) < half_m) & (np.abs(ys - cy) < half_m)
            if near.sum() < 5 or m.sum() < 20:
                continue
            H = U.subgraph([ids[i] for i in np.flatnonzero(m)])
            cyc = H.number_of_edges() - H.number_of_nodes() + nx.number_connected_components(H)
            if best is None or cyc > best[0]:
                best = (cyc, cx, cy, near)
    assert best is not None
    _, cx, cy, near = best
    centre = tr.transform(cx, cy, direction="INVERSE")
    fire = (float(np.median(firms["longitude"][near])), float(np.median(firms["latitude"][near])))
    day = str(firms["acq_date"][near].mode().iloc[0])
    return (float(centre[0]), float(centre[1])), fire, day


def experiments(*, seed: int = 0, n_candidates: int = 40, heuristic: str = "paper") -> dict[str, Any]:
    """Run candidate start/goal pairs; pick one per paper figure: 8 = the fire forces a much
    costlier route, 9 = the fire does not change the route, 10 = a moderate detour."""
    import pandas as pd

    from geofire.grid import GeoGrid  # noqa: F401 (type only)

    firms = pd.read_csv(FIRMS)
    roads = read_roads()
    centre, fire_lonlat, day = _choose_window(firms)
    classes, grid = classified_grid(centre, roads=roads)
    classes = np.where(_largest_component(classes), classes, OBSTACLE).astype(np.uint8)
    h, w = classes.shape
    from pyproj import Transformer

    fx, fy = Transformer.from_crs(4326, grid.crs, always_xy=True).transform(*fire_lonlat)
    fr, fc = grid.map_to_pixel(fx, fy)
    fire_rc = (float(fr), float(fc))
    rng = np.random.default_rng(seed)
    cells = np.argwhere(classes > 0)
    runs: list[dict[str, Any]] = []
    for i in range(n_candidates):
        ja, jb = rng.choice(len(cells), 2, replace=False)
        a = (int(cells[ja][0]), int(cells[ja][1]))
        b = (int(cells[jb][0]), int(cells[jb][1]))
        if math.hypot(a[0] - b[0], a[1] - b[1]) < 0.5 * h:
            continue
        if min(math.hypot(p[0] - fire_rc[0], p[1] - fire_rc[1]) for p in (a, b)) < 30:
            continue  # start and goal outside the initial fire area
        if i % 2 == 0 and _seg_dist(fire_rc, a, b) > 80:
            continue  # half of the pairs face the fire: it lies near the straight line between them
        calm = grid_astar(classes, a, b, heuristic=heuristic)
        if not calm.found:
            continue
        dyn = dynamic_escape(classes, a, b, _ca(classes.shape, fire_rc, seed + i, grid.cell_size), heuristic=heuristic)
        runs.append({"start": a, "goal": b, "calm": calm, "dyn": dyn, "seed": seed + i})
    reached = [r for r in runs if r["dyn"].status == "reached"]
    if not reached:
        raise RuntimeError("no candidate reached its goal under fire; widen the search")
    for r in reached:
        calm_cells = set(r["calm"].cells)
        r["changed"] = 1.0 - len(calm_cells & set(r["dyn"].cells)) / max(len(calm_cells), 1)
        r["extra"] = r["dyn"].f - r["calm"].f
    changed = [r for r in reached if r["changed"] > 0.2]
    same = sorted((r for r in reached if r["dyn"].cells == r["calm"].cells), key=lambda r: -len(r["calm"].cells))
    # Figure 8: the reached run whose route the fire changed most (then the costliest);
    # Figure 9: the fire does not touch the route; Figure 10: the fire cuts the network (the
    # trapped run that got farthest) -- or, without one, another changed route
    fig8 = max(changed or reached, key=lambda r: (r["changed"], r["extra"]))
    fig9 = same[0] if same else min(reached, key=lambda r: r["changed"])
    trapped = [r for r in runs if r["dyn"].status == "trapped"]
    for r in trapped:
        r["changed"] = 1.0 - len(set(r["calm"].cells) & set(r["dyn"].cells)) / max(len(r["calm"].cells), 1)
        r["extra"] = math.nan
    if trapped:
        fig10 = max(trapped, key=lambda r: len(r["dyn"].cells))
    else:
        rest = [r for r in reached if r is not fig8]
        fig10 = max(rest or reached, key=lambda r: r["changed"])
    return {"classes": classes, "grid": grid, "fire_rc": fire_rc, "centre_lonlat": centre, "firms_day": day,
            "figures": {"fig8": fig8, "fig9": fig9, "fig10": fig10}, "n_runs": len(runs),
            "n_reached": len(reached),
            "status_counts": {s: sum(r["dyn"].status == s for r in runs) for s in ("reached", "caught", "trapped")}}


def _rgb(classes: np.ndarray, burnt: np.ndarray | None) -> np.ndarray:
    img = np.zeros((*classes.shape, 3), dtype=float)
    img[classes == GOOD] = (0.0, 0.75, 0.0)
    img[classes == POOR] = (1.0, 1.0, 1.0)
    if burnt is not None:
        img[burnt] = img[burnt] * 0.3 + np.array([0.9, 0.0, 0.0]) * 0.7
        img[burnt & (classes > 0)] = (1.0, 0.0, 0.0)
    return img


def plot_pair(path: Path, classes: np.ndarray, run: dict[str, Any], title: str) -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from geofire.grid import atomic_output

    fig, axes = plt.subplots(1, 2, figsize=(12, 6.3), dpi=100)
    for ax, (label, cells, f, burnt) in zip(axes, (
            ("without fire", run["calm"].cells, run["calm"].f, None),
            (f"dynamic fire ({run['dyn'].status}, {run['dyn'].replans} replans)", run["dyn"].cells, run["dyn"].f,
             run["dyn"].burnt)), strict=True):
        ax.imshow(_rgb(classes, burnt), interpolation="nearest")
        c = np.asarray(cells)
        # the path in magenta (the paper draws it red, but here the fire is red)
        ax.plot(c[:, 1], c[:, 0], color="#ff00ff", lw=2.0)
        ax.plot(c[-1, 1], c[-1, 0], "x", ms=10, mew=3, color="#ff00ff")
        ax.plot(run["start"][1], run["start"][0], "o", ms=11, mfc="none", mec="#2080ff", mew=3)
        ax.plot(run["goal"][1], run["goal"][0], "o", ms=11, mfc="none", mec="yellow", mew=3)
        ax.set_title(f"{label}: f = {f:.1f}" + (" (walked so far)" if "trapped" in label else ""), fontsize=10)
        ax.set_xticks([])
        ax.set_yticks([])
    fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    with atomic_output(path) as tmp:
        fig.savefig(tmp, format="png")
    plt.close(fig)
    return path


def heuristic_study(classes: np.ndarray, *, n: int = 200, seed: int = 1) -> dict[str, Any]:
    """Paper vs admissible heuristic vs Dijkstra on random pairs of road cells of the grid."""
    rng = np.random.default_rng(seed)
    cells = np.argwhere(classes > 0)
    rows = []
    for _ in range(n):
        ja, jb = rng.choice(len(cells), 2, replace=False)
        a = (int(cells[ja][0]), int(cells[ja][1]))
        b = (int(cells[jb][0]), int(cells[jb][1]))
        d = grid_astar(classes, a, b, heuristic="zero")
        if not d.found:
            continue
        p = grid_astar(classes, a, b, heuristic="paper")
        q = grid_astar(classes, a, b, heuristic="admissible")
        rows.append((d.f, p.f, q.f, d.expanded, p.expanded, q.expanded))
    arr = np.array(rows)
    excess = arr[:, 1] / arr[:, 0] - 1.0
    return {
        "pairs": int(arr.shape[0]),
        "paper_suboptimal_fraction": float(np.mean(excess > 1e-9)),
        "paper_mean_excess_pct": float(100 * excess.mean()),
        "paper_median_excess_pct_when_suboptimal": (float(100 * np.median(excess[excess > 1e-9]))
                                                    if np.any(excess > 1e-9) else 0.0),
        "paper_max_excess_pct": float(100 * excess.max()),
        "admissible_equals_optimum": bool(np.allclose(arr[:, 2], arr[:, 0], rtol=1e-12)),
        "expanded_median": {"dijkstra": float(np.median(arr[:, 3])), "paper": float(np.median(arr[:, 4])),
                            "admissible": float(np.median(arr[:, 5]))},
    }


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description="Figures 8-10 style comparison on EMSR408 AOI05 roads")
    ap.add_argument("--out", default="docs/routing")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--candidates", type=int, default=40)
    args = ap.parse_args(argv)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    ex = experiments(seed=args.seed, n_candidates=args.candidates)
    classes = ex["classes"]
    numbers: dict[str, Any] = {"centre_lonlat": ex["centre_lonlat"], "firms_day": ex["firms_day"],
                               "grid": {"shape": list(classes.shape), "cell_m": ex["grid"].cell_size,
                                        "crs": ex["grid"].crs.to_string()},
                               "candidates_run": ex["n_runs"], "status_counts": ex["status_counts"]}
    captions = {"fig8": "comparison 1: the route the fire changed most",
                "fig9": "comparison 2: the fire does not change the route",
                "fig10": "comparison 3: the fire cuts the road network (walker trapped)"}
    for key, run in ex["figures"].items():
        plot_pair(out / f"{key}.png", classes, run,
                  f"EMSR408 AOI05 roads (green good, white poor), fire CA from FIRMS {ex['firms_day']} "
                  f"- {captions[key]}")
        numbers[key] = {"start_rc": list(run["start"]), "goal_rc": list(run["goal"]),
                        "f_without_fire": round(run["calm"].f, 1), "f_with_fire": round(run["dyn"].f, 1),
                        "status": run["dyn"].status, "replans": run["dyn"].replans,
                        "same_path": run["dyn"].cells == run["calm"].cells,
                        "path_changed_fraction": round(run["changed"], 3)}
    numbers["heuristics"] = heuristic_study(classes)
    (out / "paper_figures.json").write_text(json.dumps(numbers, indent=2))
    print(json.dumps(numbers, indent=2))


if __name__ == "__main__":
    main()
