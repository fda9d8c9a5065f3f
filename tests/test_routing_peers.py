"""geofire's shortest paths against scipy.sparse.csgraph (an oracle), and the routing benchmark's
comparison helpers against igraph and rustworkx where they are installed."""

from __future__ import annotations

import importlib.util
from pathlib import Path

import numpy as np
import pytest
import scipy.sparse as sp
from scipy.sparse.csgraph import dijkstra

from geofire.errors import InputDataError
from geofire.routing.csr import CSRGraph
from geofire.routing.landmarks import build_landmarks
from geofire.routing.search import earliest_arrival, one_to_all, shortest_path

BENCH = Path(__file__).resolve().parents[1] / "benchmarks" / "bench_routing.py"


def _random_graph(n: int = 400, m: int = 1600, seed: int = 3):
    """A directed graph with one-way arcs, parallel arcs, self-loops and unreachable nodes;
    lengths from 1x to 3x the chord (so the A* bound matters) with a few very long detours."""
    rng = np.random.default_rng(seed)
    x, y = rng.uniform(0, 5000, n), rng.uniform(0, 5000, n)
    u = rng.integers(0, n - 20, m)  # the last 20 nodes have no out-arcs
    # mostly short hops to nearby nodes (road-like), some random long ones
    near = np.argsort(np.hypot(x[:, None] - x[None, :], y[:, None] - y[None, :]), axis=1)[:, 1:6]
    v = np.where(rng.random(m) < 0.8, near[u, rng.integers(0, 5, m)], rng.integers(0, n, m))
    v[:5] = u[:5]  # self-loops
    chord = np.hypot(x[u] - x[v], y[u] - y[v])
    length = np.maximum(chord * rng.uniform(1.0, 3.0, m), 0.5)
    return u, v, length, x, y


def _scipy_matrix(u, v, w, n):
    # csgraph sums parallel entries: keep the cheapest arc of each (u, v)
    best: dict[tuple[int, int], float] = {}
    for a, b, c in zip(u.tolist(), v.tolist(), w.tolist(), strict=True):
        best[(a, b)] = min(c, best.get((a, b), np.inf))
    keys = list(best)
    return sp.csr_matrix(([best[k] for k in keys], ([k[0] for k in keys], [k[1] for k in keys])), shape=(n, n))


@pytest.fixture(scope="module")
def graph():
    u, v, length, x, y = _random_graph()
    return CSRGraph.from_arrays(u, v, length, x, y), u, v, length


def test_one_to_all_and_point_to_point_equal_scipy(graph):
    csr, u, v, length = graph
    n = csr.n_nodes
    ref = dijkstra(_scipy_matrix(u, v, length, n), directed=True, indices=np.arange(0, n, 7))
    lm = build_landmarks(csr, csr.length_m, 4)
    rng = np.random.default_rng(0)
    unreachable = 0
    for row, s in zip(ref, range(0, n, 7), strict=True):
        cost, pred = one_to_all(csr, s)
        assert np.array_equal(np.isinf(cost), np.isinf(row))
        np.testing.assert_allclose(cost[np.isfinite(row)], row[np.isfinite(row)], rtol=1e-12)
        # the predecessor slots form a tree of cheapest paths
        reached = np.flatnonzero(pred >= 0)
        slot = pred[reached]
        assert np.array_equal(csr.heads[slot], reached)
        np.testing.assert_allclose(cost[reached], cost[csr.tails[slot]] + csr.length_m[slot], rtol=1e-12)
        assert pred[s] == -1 and np.all(pred[np.isinf(cost)] == -1)
        for t in rng.choice(n, 4, replace=False):
            for res in (shortest_path(csr, s, int(t)), shortest_path(csr, s, int(t), landmarks=lm),
                        shortest_path(csr, s, int(t), heuristic=False)):
                if np.isinf(row[t]):
                    assert not res.reachable
                    unreachable += 1
                else:
                    assert res.time == pytest.approx(row[t], rel=1e-12)
                    assert sum(csr.length_m[res.slots]) == pytest.approx(row[t], rel=1e-12)
    assert unreachable > 0  # the graph does have unreachable targets


def test_one_to_all_with_closed_arcs_equals_scipy_without_them(graph):
    """An arc closed before it can be left is the same as no arc: scipy on the graph without it."""
    csr, *_ = graph
    n = csr.n_nodes
    rng = np.random.default_rng(1)
    tt = csr.length_m / rng.uniform(5.0, 25.0, csr.n_slots)
    closes = np.where(rng.random(csr.n_slots) < 0.2, -1.0, np.inf)
    keep = np.isinf(closes)
    A = _scipy_matrix(csr.tails[keep], csr.heads[keep], tt[keep], n)
    for s in (0, 11, 250):
        got, _ = one_to_all(csr, s, weight=tt, closes=closes, margin=30.0, depart_s=100.0)
        want = dijkstra(A, directed=True, indices=s) + 100.0
        assert np.array_equal(np.isinf(got), np.isinf(want))
        np.testing.assert_allclose(got[np.isfinite(want)], want[np.isfinite(want)], rtol=1e-12)
        # and it is what the time-dependent point-to-point query gives
        for t in (5, 99, 333):
            res = earliest_arrival(csr, tt, s, [t], closes=closes, margin=30.0, depart_s=100.0)
            assert res.time == pytest.approx(got[t], rel=1e-12) or (np.isinf(got[t]) and not res.reachable)


def test_one_to_all_with_closing_times_equals_label_correcting_fixpoint(graph):
    """Finite closing times and a margin: the earliest safe arrival at every node equals the
    fixpoint of relaxing every arc over and over (Bellman-Ford, no heap, no early exit)."""
    csr, *_ = graph
    rng = np.random.default_rng(2)
    tt = csr.length_m / rng.uniform(5.0, 25.0, csr.n_slots)
    closes = rng.uniform(0.0, 4000.0, csr.n_slots)
    margin, depart, s = 60.0, 50.0, 3
    want = np.full(csr.n_nodes, np.inf)
    want[s] = depart
    for _ in range(csr.n_nodes):
        te = want[csr.tails] + tt
        ok = te + margin <= closes
        new = want.copy()
        np.minimum.at(new, csr.heads[ok], te[ok])
        if np.array_equal(new, want):
            break
        want = new
    got, pred = one_to_all(csr, s, weight=tt, closes=closes, margin=margin, depart_s=depart)
    assert np.isfinite(got).sum() > 20 and np.isinf(got).sum() > 20  # the fire both lets through and cuts off
    assert np.array_equal(np.isinf(got), np.isinf(want))
    np.testing.assert_allclose(got[np.isfinite(want)], want[np.isfinite(want)], rtol=1e-12)
    # every slot on the tree is left before it closes (minus the margin)
    slot = pred[pred >= 0]
    assert np.all(got[csr.heads[slot]] + margin <= closes[slot])


def test_one_to_all_rejects_bad_input(graph):
    csr, *_ = graph
    with pytest.raises(InputDataError, match="not a node"):
        one_to_all(csr, csr.n_nodes)
    with pytest.raises(InputDataError, match="slots"):
        one_to_all(csr, 0, weight=np.ones(3))
    with pytest.raises(InputDataError, match="negative"):
        one_to_all(csr, 0, weight=-csr.length_m)
    with pytest.raises(InputDataError, match="closes"):
        one_to_all(csr, 0, closes=np.ones(2))


@pytest.fixture(scope="module")
def bench():
    spec = importlib.util.spec_from_file_location("bench_routing", BENCH)
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


@pytest.mark.parametrize("peer", ["igraph", "rustworkx", "scipy"])
def test_benchmark_helpers_agree_with_geofire(bench, peer):
    if peer != "scipy":
        pytest.importorskip(peer)
    u, v, length, _, x, y = bench.road_like_graph(20, seed=2)
    csr = CSRGraph.from_arrays(u, v, length, x, y)
    n = csr.n_nodes
    graph, build_s = bench.build_peers(u, v, length, n)[peer]
    assert build_s >= 0.0
    for s, t in bench._random_pairs(csr, 6, seed=4):
        cost, _ = one_to_all(csr, s)
        got = bench.peer_costs(peer, bench.peer_one_to_all(peer, graph, s), s, n)
        assert bench.same_costs(got, cost)
        if peer != "scipy":
            assert bench.same_costs(bench.peer_p2p(peer, graph, s, t), shortest_path(csr, s, t).time)
    # and the check can fail: a perturbed cost or an unreachable node is a mismatch
    bad = cost.copy()
    bad[t] *= 1.0 + 1e-5
    assert not bench.same_costs(bad, cost)
    bad[t] = np.inf
    assert not bench.same_costs(bad, cost)
    with pytest.raises(AssertionError, match="costs differ"):
        bench._check(bench.same_costs(bad, cost), peer)


def test_benchmark_peer_queries_check_every_cost(bench):
    """The benchmark's query loop times every library and checks their costs against geofire's."""
    u, v, length, _, x, y = bench.road_like_graph(15, seed=5)
    csr = CSRGraph.from_arrays(u, v, length, x, y)
    peers = bench.build_peers(u, v, length, csr.n_nodes)
    q = bench.peer_queries(csr, peers, bench._random_pairs(csr, 3), reps=1)
    assert set(q["one_to_all"]) == {"geofire", *peers}
    assert set(q["p2p"]) == {"geofire", *(p for p in peers if p != "scipy")}
    rows = bench._peer_rows(csr, 0.01, peers, q, 0.001, 3)
    assert {r["name"] for r in rows} >= {"build_scipy", "one_to_all_scipy", "td_vs_one_to_all"}
    assert all(r["ratio"] == pytest.approx(r["baseline_s"] / r["geofire_s"]) for r in rows)
