"""Routing benchmarks: the CSR kernels on a road-like graph against networkx.

Cases (printed as a table with ratios; ``--quick`` uses a ~100k-node graph):

* ``csr_build``: CSR view from edge arrays (geofire) vs building the ``networkx.Graph``;
* ``static_p2p``: point-to-point shortest path by length (A*, straight-line heuristic), median
  over random pairs, vs ``networkx.astar_path`` with the same heuristic; costs must be identical;
  ``static_p2p_alt``: the same with ALT landmarks (8, on length; build time reported);
* ``td_query``: time-dependent earliest arrival with closing times from a spreading synthetic
  fire (travel times from mixed road speeds), median over random pairs, vs the 100 ms target,
  with the ALT landmark bound (8 landmarks; their build time is reported) and
  ``td_query_straight_line`` with only the straight-line / top-speed bound;
* peers on the same arcs and lengths (igraph, rustworkx, ``scipy.sparse.csgraph``; each
  skipped with a note when not installed): ``build_<peer>`` (their graph construction vs the
  CSR build, never inside a query time), ``p2p_<peer>`` (the static pairs above, A* straight
  line, vs ``Graph.distances(s, t)`` / ``digraph_dijkstra_shortest_path_lengths(goal=t)``, which
  stop at the target; scipy cannot stop early and is timed one-to-all only), ``one_to_all_<peer>``
  (:func:`geofire.routing.search.one_to_all` vs each peer's one-to-all, the pairs' sources) and
  ``td_vs_one_to_all`` (the time-dependent query above vs the fastest peer's static one-to-all;
  target: within 2x). Every peer cost must equal geofire's within 1e-6 relative, else the
  benchmark fails;
* ``unreachable_fire``: a goal encircled by fire: proved by the bounded backward search from the
  goal (explores only the sealed disc), vs ``networkx.astar_path`` proving no path on the
  static graph with those edges removed;
* ``unreachable_in_time``: the ring closes 10 min after departure (too soon for a far start):
  one forward search settles what is reachable in time, once, and stops;
* ``unreachable_component``: a goal on a separate island: O(1) by component labels, vs networkx.
* ``fire_front_distance``: a route's closest approach to the fire front (10 000 route points,
  a 2000 x 2000 arrival raster of 30 m cells; ``--quick``: 2 000 points, 700 x 700) by the
  min-pyramid index (its build included, once per raster) vs the windowed search it replaced;
  the distances must be identical.

The graph: a jittered grid (like a rural road mesh), 15 % of its streets removed at random,
every 40th row/column a highway (25 m/s), a few tracks (5 m/s), the rest local roads
(11 m/s); every street two-way; lengths >= the straight-line distance.
"""

from __future__ import annotations

import argparse
import math
import statistics
import sys
import time
from functools import partial
from pathlib import Path
from typing import Any

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))


def road_like_graph(side: int, seed: int = 0):
    """Arrays (u, v, length, speed, x, y) of a road-like two-way graph with side*side nodes."""
    rng = np.random.default_rng(seed)
    n = side * side
    spacing = 100.0
    r, c = np.divmod(np.arange(n), side)
    x = c * spacing + rng.uniform(-25, 25, n)
    y = r * spacing + rng.uniform(-25, 25, n)
    right = np.arange(n)[(c < side - 1)]
    down = np.arange(n)[(r < side - 1)]
    a = np.concatenate([right, down])
    b = np.concatenate([right + 1, down + side])
    keep = rng.random(a.size) > 0.15
    a, b = a[keep], b[keep]
    chord = np.hypot(x[a] - x[b], y[a] - y[b])
    length = chord * rng.uniform(1.0, 1.3, a.size)  # winding roads
    ra, ca = np.divmod(a, side)
    rb, cb = np.divmod(b, side)
    highway = ((ra == rb) & (ra % 40 == 0)) | ((ca == cb) & (ca % 40 == 0))
    speed = np.where(highway, 25.0, np.where(rng.random(a.size) < 0.1, 5.0, 11.0))
    u = np.concatenate([a, b])
    v = np.concatenate([b, a])
    return u, v, np.concatenate([length, length]), np.concatenate([speed, speed]), x, y


def _median_time(fn, reps):
    ts = []
    out = None
    for _ in range(reps):
        t0 = time.perf_counter()
        out = fn()
        ts.append(time.perf_counter() - t0)
    return statistics.median(ts), out


# ---- peers on the same graph ---------------------------------------------------------------
#: Relative tolerance within which a peer's cost must equal geofire's.
COST_RTOL = 1e-6


def _have(module: str) -> bool:
    import importlib.util

    return importlib.util.find_spec(module) is not None


def build_peers(u: np.ndarray, v: np.ndarray, length: np.ndarray, n: int) -> dict[str, tuple[Any, float]]:
    """Each installed peer's graph of the same arcs and lengths, with its build time (seconds).

    Keys ``igraph`` (directed ``igraph.Graph``, lengths in the edge attribute ``"length"``),
    ``rustworkx`` (``PyDiGraph`` whose edge payload is the length) and ``scipy`` (a CSR matrix;
    csgraph reads an absent entry as no arc, so a zero-length arc would be lost: checked)."""
    out: dict[str, tuple[Any, float]] = {}
    if _have("igraph"):
        import igraph as ig

        t0 = time.perf_counter()
        g = ig.Graph(n=n, edges=np.column_stack([u, v]), directed=True)
        g.es["length"] = length.tolist()
        out["igraph"] = (g, time.perf_counter() - t0)
    if _have("rustworkx"):
        import rustworkx as rx

        t0 = time.perf_counter()
        r = rx.PyDiGraph(multigraph=True)
        r.add_nodes_from(range(n))
        r.add_edges_from(list(zip(u.tolist(), v.tolist(), length.tolist(), strict=True)))
        out["rustworkx"] = (r, time.perf_counter() - t0)
    import scipy.sparse as sp

    if (length <= 0).any():
        raise ValueError("scipy.sparse.csgraph drops zero-length arcs; the benchmark graph must not have any")
    t0 = time.perf_counter()
    # parallel arcs: csgraph sums duplicates, so keep the shortest of each (u, v) first
    order = np.lexsort((length, v, u))
    first = np.ones(order.size, dtype=bool)
    first[1:] = (u[order][1:] != u[order][:-1]) | (v[order][1:] != v[order][:-1])
    keep = order[first]
    A = sp.csr_matrix((length[keep], (u[keep], v[keep])), shape=(n, n))
    out["scipy"] = (A, time.perf_counter() - t0)
    return out


def peer_p2p(peer: str, graph: Any, s: int, t: int) -> float:
    """Shortest length from ``s`` to ``t`` by the peer's early-stopping query (``inf``: none)."""
    if peer == "igraph":
        return float(graph.distances(s, t, weights="length", algorithm="dijkstra")[0][0])
    if peer == "rustworkx":
        import rustworkx as rx

        d = rx.digraph_dijkstra_shortest_path_lengths(graph, s, float, goal=t)
        return 0.0 if s == t else float(d[t]) if t in d else math.inf
    raise ValueError(f"{peer} has no point-to-point query that stops at the target")


def peer_one_to_all(peer: str, graph: Any, s: int) -> Any:
    """The peer's one-to-all query from ``s``, in its own result type (what is timed)."""
    if peer == "igraph":
        return graph.distances(s, weights="length", algorithm="dijkstra")
    if peer == "rustworkx":
        import rustworkx as rx

        return rx.digraph_dijkstra_shortest_path_lengths(graph, s, float)
    if peer == "scipy":
        from scipy.sparse.csgraph import dijkstra

        return dijkstra(graph, directed=True, indices=s)
    raise ValueError(f"unknown peer {peer!r}")


def peer_costs(peer: str, result: Any, s: int, n: int) -> np.ndarray:
    """(n,) costs from a :func:`peer_one_to_all` result (``inf`` = unreachable)."""
    if peer == "igraph":
        return np.asarray(result[0], dtype=np.float64)
    if peer == "rustworkx":
        d = np.full(n, np.inf)
        items = result.items()
        if items:
            idx, val = zip(*items, strict=True)
            d[list(idx)] = val
        d[s] = 0.0  # rustworkx leaves the source out
        return d
    return np.asarray(result, dtype=np.float64)


def same_costs(a: np.ndarray | float, b: np.ndarray | float) -> bool:
    """Equal within :data:`COST_RTOL` relative, ``inf`` (unreachable) only where both are."""
    a, b = np.asarray(a, dtype=np.float64), np.asarray(b, dtype=np.float64)
    fa, fb = np.isfinite(a), np.isfinite(b)
    if not np.array_equal(fa, fb):
        return False
    return bool(np.all(np.abs(a[fa] - b[fa]) <= COST_RTOL * np.maximum(1.0, np.abs(a[fa]))))


def _check(ok: bool, what: str) -> None:
    # a cost mismatch is a failure of the benchmark, not a footnote
    if not ok:
        raise AssertionError(f"{what}: costs differ from geofire's beyond {COST_RTOL} relative")


def peer_queries(csr, peers: dict[str, tuple[Any, float]], pairs: list[tuple[int, int]], *,
                 landmarks=None, reps: int = 3) -> dict[str, dict[str, float]]:
    """Median query seconds per library: ``{"p2p": {...}, "p2p_alt": {...}, "one_to_all": {...}}``
    over ``pairs`` (one-to-all from their sources; ``p2p_alt``: geofire with 8 ALT landmarks on
    length, built here unless given); every cost checked against geofire's, each query timed as
    the median of ``reps`` runs."""
    from geofire.routing.landmarks import build_landmarks
    from geofire.routing.search import one_to_all, shortest_path

    n = csr.n_nodes
    p2p: dict[str, list[float]] = {"geofire": []}
    alt: dict[str, list[float]] = {"geofire": []}
    ota: dict[str, list[float]] = {"geofire": []}
    lm = build_landmarks(csr, csr.length_m, 8) if landmarks is None else landmarks
    for s, t in pairs:
        tg, res = _median_time(lambda s=s, t=t: shortest_path(csr, s, t), reps)
        ta, res_a = _median_time(lambda s=s, t=t: shortest_path(csr, s, t, landmarks=lm), reps)
        _check(same_costs(res.time, res_a.time), "geofire ALT vs A*")
        p2p["geofire"].append(tg)
        alt["geofire"].append(ta)
        to, (cost, _) = _median_time(lambda s=s: one_to_all(csr, s), reps)
        _check(same_costs(cost[t], res.time), "geofire one_to_all vs shortest_path")
        ota["geofire"].append(to)
        for peer, (graph, _) in peers.items():
            if peer != "scipy":
                tp, d = _median_time(lambda peer=peer, graph=graph, s=s, t=t: peer_p2p(peer, graph, s, t), reps)
                _check(same_costs(d, res.time), f"{peer} point-to-point")
                p2p.setdefault(peer, []).append(tp)
            tp, r = _median_time(lambda peer=peer, graph=graph, s=s: peer_one_to_all(peer, graph, s), reps)
            _check(same_costs(peer_costs(peer, r, s, n), cost), f"{peer} one-to-all")
            ota.setdefault(peer, []).append(tp)
    med = statistics.median
    return {"p2p": {k: med(v) for k, v in p2p.items()}, "p2p_alt": {k: med(v) for k, v in alt.items()},
            "one_to_all": {k: med(v) for k, v in ota.items()}}


def _peer_rows(csr, build_s: float, peers: dict[str, tuple[Any, float]], q: dict[str, dict[str, float]],
               td_s: float, n_pairs: int) -> list[dict]:
    size = f"{csr.n_nodes} nodes, {csr.n_slots} arcs"
    rows: list[dict] = []
    for peer, (_, b) in peers.items():
        rows.append({"name": f"build_{peer}", "size": size, "geofire_s": build_s, "baseline": f"{peer} graph build",
                     "baseline_s": b, "ratio": b / build_s})
    g, ga = q["p2p"]["geofire"], q["p2p_alt"]["geofire"]
    for peer, tp in q["p2p"].items():
        if peer != "geofire":
            rows.append({"name": f"p2p_{peer}", "size": f"{csr.n_nodes} nodes, {n_pairs} pairs", "geofire_s": g,
                         "baseline": f"{peer} Dijkstra to target", "baseline_s": tp, "ratio": tp / g,
                         "identical_cost": True, "alt_s": round(ga, 5), "alt_ratio": round(tp / ga, 1)})
    go = q["one_to_all"]["geofire"]
    for peer, tp in q["one_to_all"].items():
        if peer != "geofire":
            rows.append({"name": f"one_to_all_{peer}", "size": f"{csr.n_nodes} nodes, {n_pairs} sources",
                         "geofire_s": go, "baseline": f"{peer} one-to-all", "baseline_s": tp, "ratio": tp / go,
                         "identical_cost": True})
    best = min((p for p in q["one_to_all"] if p != "geofire"), key=q["one_to_all"].__getitem__, default=None)
    if best is not None:
        tb = q["one_to_all"][best]
        rows.append({"name": "td_vs_one_to_all", "size": f"{csr.n_nodes} nodes", "geofire_s": td_s,
                     "baseline": f"{best} static one-to-all", "baseline_s": tb, "ratio": tb / td_s,
                     "target": "ratio >= 0.5 (within 2x)", "met": tb / td_s >= 0.5})
    return rows


def _fire_closes(csr, x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """Closing time per slot of a fire spreading at 0.5 m/s from the centre, 20 min after departure."""
    cx, cy = x.mean(), y.mean()
    mx = 0.5 * (x[csr.tails] + x[csr.heads])
    my = 0.5 * (y[csr.tails] + y[csr.heads])
    return 1200.0 + np.hypot(mx - cx, my - cy) / 0.5


def _random_pairs(csr, k: int, seed: int = 1) -> list[tuple[int, int]]:
    """``k`` random (source, target) pairs in the largest component."""
    rng = np.random.default_rng(seed)
    cand = np.flatnonzero(csr.component == np.bincount(csr.component).argmax())
    pairs = [rng.choice(cand, 2, replace=False) for _ in range(k)]
    return [(int(a), int(b)) for a, b in pairs]


def scaling(sides: list[int], n_pairs: int, figure: Path) -> list[dict]:
    """Median query times of geofire and each peer per graph size; writes the log-log figure."""
    from geofire.routing.csr import CSRGraph
    from geofire.routing.landmarks import build_landmarks
    from geofire.routing.search import earliest_arrival

    rows: list[dict] = []
    for side in sides:
        u, v, length, speed, x, y = road_like_graph(side)
        csr = CSRGraph.from_arrays(u, v, length, x, y)
        pairs = _random_pairs(csr, n_pairs)
        q = peer_queries(csr, build_peers(u, v, length, csr.n_nodes), pairs)
        tt = (length / speed)[csr.edge_index]
        closes = _fire_closes(csr, x, y)
        lm = build_landmarks(csr, tt, 8)
        td = [_median_time(partial(earliest_arrival, csr, tt, s, [t], closes=closes, margin=300.0, landmarks=lm),
                           3)[0] for s, t in pairs]
        rows.append({"nodes": csr.n_nodes, "td:geofire": statistics.median(td),
                     **{f"{kind}:{lib}": sec for kind, d in q.items() for lib, sec in d.items()}})
        print(rows[-1], flush=True)
    _scaling_figure(rows, figure)
    return rows


def fitted_exponent(nodes: np.ndarray, seconds: np.ndarray) -> float:
    """Slope of log(seconds) against log(nodes), least squares."""
    return float(np.polyfit(np.log(nodes), np.log(seconds), 1)[0])


def _scaling_figure(rows: list[dict], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    nodes = np.array([r["nodes"] for r in rows], dtype=float)
    colours = {"geofire": "tab:red", "igraph": "tab:blue", "rustworkx": "tab:green", "scipy": "tab:purple"}
    panels = [("point-to-point (static, by length)", [("p2p", "A*"), ("p2p_alt", "ALT")]),
              ("one-to-all (static) and time-dependent query", [("one_to_all", "one-to-all"), ("td", "TD query")])]
    fig, axes = plt.subplots(1, 2, figsize=(11, 4.6), sharey=True)
    for ax, (title, kinds) in zip(axes, panels, strict=True):
        for kind, label in kinds:
            for lib, colour in colours.items():
                key = f"{kind}:{lib}"
                if key not in rows[0]:
                    continue
                sec = np.array([r[key] for r in rows])
                name = f"geofire {label}" if lib == "geofire" else lib
                style = "-" if kind in ("p2p", "one_to_all") else "--"
                ax.loglog(nodes, sec * 1e3, style, marker="o", color=colour,
                          label=f"{name} (n^{fitted_exponent(nodes, sec):.2f})")
        ax.set_title(title)
        ax.set_xlabel("graph nodes")
        ax.grid(True, which="both", alpha=0.3)
        ax.legend(fontsize=8)
    axes[0].set_ylabel("median query time (ms)")
    fig.suptitle("Routing queries on a road-like graph (median over random pairs; fitted exponent in the legend)",
                 fontsize=10)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=120)
    plt.close(fig)


def _warm_up() -> None:
    """Compile the kernels on a tiny graph (compile time is not query time)."""
    from geofire.routing.csr import CSRGraph
    from geofire.routing.landmarks import build_landmarks
    from geofire.routing.search import earliest_arrival, one_to_all, shortest_path

    tiny = CSRGraph.from_arrays(np.array([0, 1]), np.array([1, 0]), np.ones(2), np.zeros(2), np.zeros(2))
    lm = build_landmarks(tiny, tiny.length_m, 1)
    shortest_path(tiny, 0, 1)
    shortest_path(tiny, 0, 1, landmarks=lm)
    earliest_arrival(tiny, tiny.length_m, 0, [1], closes=np.full(2, 9.0), landmarks=lm)
    one_to_all(tiny, 0)


def cases(quick: bool) -> list[dict]:
    import networkx as nx

    from geofire.routing.csr import CSRGraph
    from geofire.routing.search import earliest_arrival, shortest_path

    side = 316 if quick else 1000
    n_pairs = 3 if quick else 8
    u, v, length, speed, x, y = road_like_graph(side)
    n = side * side
    out: list[dict] = []

    _warm_up()

    t0 = time.perf_counter()
    csr = CSRGraph.from_arrays(u, v, length, x, y)
    build = time.perf_counter() - t0
    t0 = time.perf_counter()
    G = nx.Graph()
    half = u.size // 2
    G.add_weighted_edges_from(zip(u[:half].tolist(), v[:half].tolist(), length[:half].tolist(), strict=True),
                              weight="length")
    nx_build = time.perf_counter() - t0
    out.append({"name": "csr_build", "size": f"{n} nodes, {u.size} arcs", "geofire_s": build,
                "baseline": "networkx.Graph build", "baseline_s": nx_build, "ratio": nx_build / build})

    cand = np.flatnonzero(csr.component == np.bincount(csr.component).argmax())
    pairs = _random_pairs(csr, n_pairs)

    def h(a, b):
        return math.hypot(x[a] - x[b], y[a] - y[b]) * csr.chord_ratio

    g_times, nx_times, same = [], [], True
    for s, t in pairs:
        tg, res = _median_time(lambda s=s, t=t: shortest_path(csr, s, t), 3)
        t0 = time.perf_counter()
        path = nx.astar_path(G, s, t, heuristic=h, weight="length")
        tn = time.perf_counter() - t0
        cost = sum(G.edges[a, b]["length"] for a, b in zip(path[:-1], path[1:], strict=True))
        same &= abs(cost - res.time) <= 1e-6 * max(1.0, cost)
        g_times.append(tg)
        nx_times.append(tn)
    gm, nm = statistics.median(g_times), statistics.median(nx_times)
    out.append({"name": "static_p2p", "size": f"{n} nodes, {len(pairs)} pairs", "geofire_s": gm,
                "baseline": "networkx.astar_path", "baseline_s": nm, "ratio": nm / gm, "identical_cost": same})
    # the same queries with ALT landmarks on the length metric (built once per graph and metric)
    from geofire.routing.landmarks import build_landmarks

    t0 = time.perf_counter()
    lm_len = build_landmarks(csr, csr.length_m, 8)
    lm_len_build = time.perf_counter() - t0
    a_times, same_alt = [], True
    for s, t in pairs:
        ta, ra = _median_time(lambda s=s, t=t: shortest_path(csr, s, t, landmarks=lm_len), 3)
        rp = shortest_path(csr, s, t)
        same_alt &= abs(ra.time - rp.time) <= 1e-9 * max(1.0, rp.time)
        a_times.append(ta)
    am = statistics.median(a_times)
    out.append({"name": "static_p2p_alt", "size": f"{n} nodes, {len(pairs)} pairs", "geofire_s": am,
                "baseline": "networkx.astar_path", "baseline_s": nm, "ratio": nm / am,
                "identical_cost": same and same_alt, "landmark_build_s": round(lm_len_build, 2)})

    # time-dependent: a fire spreading at 0.5 m/s from the centre, starting 20 min after departure
    tt = length / speed
    tt_slots = tt[csr.edge_index]
    cx, cy = x.mean(), y.mean()
    mx = 0.5 * (x[csr.tails] + x[csr.heads])
    my = 0.5 * (y[csr.tails] + y[csr.heads])
    closes = _fire_closes(csr, x, y)

    t0 = time.perf_counter()
    lm = build_landmarks(csr, tt_slots, 8)
    lm_build = time.perf_counter() - t0
    td_times, td_euclid = [], []
    found = 0
    agree = True
    for s, t in pairs * 2:
        tq, res = _median_time(lambda s=s, t=t: earliest_arrival(csr, tt_slots, s, [t], closes=closes, margin=300.0,
                                                                 landmarks=lm), 3)
        te, res_e = _median_time(lambda s=s, t=t: earliest_arrival(csr, tt_slots, s, [t], closes=closes,
                                                                   margin=300.0), 1)
        agree &= (res.time == res_e.time) or abs(res.time - res_e.time) <= 1e-6 * max(1.0, res.time)
        td_times.append(tq)
        td_euclid.append(te)
        found += res.reachable
    tdm = statistics.median(td_times)
    tde = statistics.median(td_euclid)
    out.append({"name": "td_query", "size": f"{n} nodes, {len(td_times)} queries ({found} reachable)",
                "geofire_s": tdm, "baseline": "target 100 ms", "baseline_s": 0.1, "ratio": 0.1 / tdm,
                "heuristic": "ALT 8 landmarks + straight line", "landmark_build_s": round(lm_build, 2),
                "same_as_straight_line_only": agree})
    out.append({"name": "td_query_straight_line", "size": f"{n} nodes, {len(td_euclid)} queries",
                "geofire_s": tde, "baseline": "target 100 ms", "baseline_s": 0.1, "ratio": 0.1 / tde})

    # the strongest peers on the same arcs and lengths (their builds timed apart from queries)
    peers = build_peers(u, v, length, n)
    q = peer_queries(csr, peers, pairs, landmarks=lm_len)
    out += _peer_rows(csr, build, peers, q, tdm, len(pairs))

    # unreachable: goal at the centre, fire burnt around it before departure
    centre = int(np.argmin(np.hypot(x - cx, y - cy)))
    ring = np.hypot(mx - cx, my - cy) < 800.0
    cl2 = np.where(ring, -1.0, np.inf)
    start = pairs[0][0]
    tu, res = _median_time(lambda: earliest_arrival(csr, tt_slots, start, [centre], closes=cl2), 3)
    H = G.copy()
    H.remove_edges_from([(int(a), int(b)) for a, b in zip(csr.tails[ring], csr.heads[ring], strict=True)])
    t0 = time.perf_counter()
    try:
        nx.astar_path(H, start, centre, heuristic=h, weight="length")
        nx_ok = True
    except nx.NetworkXNoPath:
        nx_ok = False
    tnu = time.perf_counter() - t0
    out.append({"name": "unreachable_fire", "size": f"{n} nodes, forward settled {res.settled}",
                "geofire_s": tu, "baseline": "networkx.astar_path (NoPath)", "baseline_s": tnu,
                "ratio": tnu / tu, "detected": (not res.reachable) and (not nx_ok)})

    # unreachable in time: the same ring closes only 10 min after departure, too early for a
    # start far away; no static argument proves it, the one forward search settles what the
    # traveller can reach (once) and stops
    cl3 = np.where(ring, 600.0, np.inf)
    far = int(cand[np.argmax(np.hypot(x[cand] - cx, y[cand] - cy))])
    tl, res3 = _median_time(lambda: earliest_arrival(csr, tt_slots, far, [centre], closes=cl3, landmarks=lm), 1)
    out.append({"name": "unreachable_in_time", "size": f"{n} nodes, forward settled {res3.settled}",
                "geofire_s": tl, "baseline": "networkx.astar_path (NoPath)", "baseline_s": tnu,
                "ratio": tnu / tl, "detected": not res3.reachable})

    # unreachable: a separate island
    u2 = np.concatenate([u, [n, n + 1]])
    v2 = np.concatenate([v, [n + 1, n]])
    l2 = np.concatenate([length, [50.0, 50.0]])
    x2 = np.concatenate([x, [x.max() + 5000, x.max() + 5050]])
    y2 = np.concatenate([y, [0.0, 0.0]])
    csr2 = CSRGraph.from_arrays(u2, v2, l2, x2, y2)
    ti, res2 = _median_time(lambda: shortest_path(csr2, start, n), 5)
    G.add_edge(n, n + 1, length=50.0)
    t0 = time.perf_counter()
    try:
        nx.astar_path(G, start, n, heuristic=lambda a, b: 0.0, weight="length")
    except nx.NetworkXNoPath:
        pass
    tni = time.perf_counter() - t0
    out.append({"name": "unreachable_component", "size": f"{n} nodes", "geofire_s": ti,
                "baseline": "networkx.astar_path (NoPath)", "baseline_s": tni, "ratio": tni / max(ti, 1e-9),
                "detected": not res2.reachable})
    out.append(_fire_front_case(quick))
    return out


def spreading_fire(side: int, cell: float = 30.0, seed: int = 0):
    """(arrival minutes float32, GeoGrid) of a wind-driven fire from one ignition, 12 h forecast."""
    from pyproj import CRS

    from geofire.grid import GeoGrid

    rng = np.random.default_rng(seed)
    x0, y0 = 500000.0, 4000000.0
    grid = GeoGrid.from_bounds((x0, y0, x0 + side * cell, y0 + side * cell), cell, CRS.from_epsg(32633))
    X, Y = grid.cell_centres()
    dx, dy = X - (x0 + 0.6 * side * cell), Y - (y0 + 0.55 * side * cell)
    speed = 0.4 + 1.2 * np.exp(np.cos(np.arctan2(dy, dx) - 0.7) - 1.0)  # m/s, fastest downwind
    arrival = (np.hypot(dx, dy) / speed / 60.0 * rng.uniform(0.9, 1.1, dx.shape)).astype("float32")
    arrival[arrival > 720.0] = np.nan
    return arrival, grid


def _fire_front_case(quick: bool) -> dict:
    """A route driven at 10 m/s from the south-west corner northwards past the fire."""
    from geofire.routing.fire_arrival import FireFrontIndex, _fire_front_distance_window, fire_front_distance

    side, n_pts = (700, 2000) if quick else (2000, 10_000)
    arrival, grid = spreading_fire(side)
    minx, miny, maxx, _ = grid.bounds
    extent = maxx - minx
    s = np.linspace(0.0, 1.0, n_pts)
    px = minx + extent * (0.05 + 0.5 * s) + 300.0 * np.sin(20.0 * s)
    py = miny + extent * (0.05 + 0.9 * s)
    t = np.concatenate([[0.0], np.cumsum(np.hypot(np.diff(px), np.diff(py)))]) / 10.0
    # compile both kernels first (compile time is not query time)
    small = type(grid)(8, 8, grid.transform, grid.crs)
    fire_front_distance(arrival[:8, :8].copy(), small, px[:2], py[:2], t[:2])
    _fire_front_distance_window(arrival[:8, :8], small, px[:2], py[:2], t[:2])
    t0 = time.perf_counter()
    index = FireFrontIndex(arrival, grid)
    build = time.perf_counter() - t0
    t0 = time.perf_counter()
    got = fire_front_distance(arrival, grid, px, py, t, index=index)
    query = time.perf_counter() - t0
    t0 = time.perf_counter()
    ref = _fire_front_distance_window(arrival, grid, px, py, t)
    old = time.perf_counter() - t0
    return {"name": "fire_front_distance", "size": f"{side}x{side} raster, {n_pts} points",
            "geofire_s": build + query, "baseline": "windowed search (previous)", "baseline_s": old,
            "ratio": old / (build + query), "index_build_s": round(build, 4), "query_s": round(query, 4),
            "identical": bool(np.array_equal(got, ref))}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--scaling", action="store_true",
                    help="query time vs graph size for geofire and the peers; writes the figure and stops")
    ap.add_argument("--figure", type=Path,
                    default=Path(__file__).resolve().parents[1] / "docs" / "img" / "benchmarks" / "routing.png")
    args = ap.parse_args()
    if args.scaling:
        _warm_up()
        scaling([100, 173, 316, 548] + ([] if args.quick else [1000]), 8, args.figure)
        print(f"wrote {args.figure}")
        return
    rows = cases(args.quick)
    print(f"{'case':24s} {'size':42s} {'geofire':>10s} {'baseline':>30s} {'base s':>10s} {'ratio':>9s}")
    for r in rows:
        extra = {k: v for k, v in r.items()
                 if k not in ("name", "size", "geofire_s", "baseline", "baseline_s", "ratio")}
        print(f"{r['name']:24s} {r['size']:42s} {r['geofire_s']:10.4f} {r['baseline']:>30s} "
              f"{r['baseline_s']:10.4f} {r['ratio']:9.1f}x {extra if extra else ''}")


if __name__ == "__main__":
    main()
