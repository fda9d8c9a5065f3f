"""The paper's weighted grid A* (section III.B): cases 1-4 with hand-checked costs, the
inadmissibility of the paper's heuristic, and the dynamic (replanning) mode."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from geofire.errors import ConfigError
from geofire.routing.grid_astar import FIRE, GOOD, OBSTACLE, POOR, dynamic_escape, grid_astar

G, W, B, R = GOOD, POOR, OBSTACLE, FIRE


@pytest.mark.parametrize("heuristic", ["paper", "admissible", "zero"])
def test_case1_all_green_costs_1_and_1_4(heuristic):
    grid = np.full((5, 5), G, dtype=np.uint8)
    assert grid_astar(grid, (2, 2), (2, 3), heuristic=heuristic).f == pytest.approx(1.0)
    assert grid_astar(grid, (2, 2), (1, 1), heuristic=heuristic).f == pytest.approx(1.4)
    assert grid_astar(grid, (2, 2), (0, 0), heuristic=heuristic).f == pytest.approx(2.8)
    assert grid_astar(grid, (2, 2), (0, 1), heuristic=heuristic).f == pytest.approx(2.4)
    assert grid_astar(grid, (4, 0), (0, 4), heuristic=heuristic).f == pytest.approx(4 * 1.4)


@pytest.mark.parametrize("heuristic", ["paper", "admissible", "zero"])
def test_case2_all_white_costs_100_and_140(heuristic):
    grid = np.full((5, 5), W, dtype=np.uint8)
    assert grid_astar(grid, (2, 2), (2, 3), heuristic=heuristic).f == pytest.approx(100.0)
    assert grid_astar(grid, (2, 2), (1, 1), heuristic=heuristic).f == pytest.approx(140.0)
    assert grid_astar(grid, (2, 2), (0, 1), heuristic=heuristic).f == pytest.approx(240.0)


CASE3 = np.array([
    [G, G, G, G, G],
    [G, W, W, W, G],
    [B, B, B, B, B],
], dtype=np.uint8)


@pytest.mark.parametrize("heuristic", ["paper", "admissible", "zero"])
def test_case3_prefers_good_roads(heuristic):
    p = grid_astar(CASE3, (1, 0), (1, 4), heuristic=heuristic)
    # (1,0) -diag-> (0,1) 1.4, -> (0,2) 1, -> (0,3) 1, -diag-> (1,4) 1.4 = 4.8,
    # against 100+100+100+1 = 301 straight along the white road
    assert p.f == pytest.approx(4.8)
    assert p.cells == [(1, 0), (0, 1), (0, 2), (0, 3), (1, 4)]


@pytest.mark.parametrize("heuristic", ["paper", "admissible", "zero"])
def test_case4_fire_is_forbidden(heuristic):
    grid = CASE3.copy()
    grid[0, 2] = R
    p = grid_astar(grid, (1, 0), (1, 4), heuristic=heuristic)
    # the green road is cut by fire and no diagonal may pass the burning corner:
    # the white road is the only way, 100 + 100 + 100 + 1 = 301
    assert p.f == pytest.approx(301.0)
    assert all(grid[c] != R for c in p.cells)
    assert p.cells == [(1, 0), (1, 1), (1, 2), (1, 3), (1, 4)]
    grid[1, 2] = R  # both roads burn: no path
    q = grid_astar(grid, (1, 0), (1, 4), heuristic=heuristic)
    assert not q.found and math.isinf(q.f)


def _shortcut_grid(n=60):
    """A white shortcut (0,1) between start (0,0) and goal (0,2), and an all-green U detour
    down to row n: detour cost (n-1) + 1.4 + 1.4 + (n-1) = 2n + 0.8; shortcut 100 + 1 = 101."""
    grid = np.full((n + 1, 3), B, dtype=np.uint8)
    grid[:, 0] = G
    grid[:, 2] = G
    grid[n, :] = G
    grid[0, 1] = W
    return grid


def test_paper_heuristic_is_inadmissible_admissible_one_is_optimal():
    grid = _shortcut_grid(60)
    paper = grid_astar(grid, (0, 0), (0, 2), heuristic="paper")
    adm = grid_astar(grid, (0, 0), (0, 2), heuristic="admissible")
    dij = grid_astar(grid, (0, 0), (0, 2), heuristic="zero")
    assert dij.f == pytest.approx(101.0)
    assert adm.f == pytest.approx(101.0)
    assert paper.f == pytest.approx(2 * 60 + 0.8)  # the detour: h on the white cell is 100x too big
    # the sqrt(2) octile weights overestimate the paper's 1.4 diagonal on a pure diagonal
    from geofire.routing.grid_astar import h_value

    diag = np.full((6, 6), G, dtype=np.uint8)
    assert grid_astar(diag, (0, 0), (5, 5), heuristic="zero").f == pytest.approx(7.0)
    assert h_value(diag, (0, 0), (5, 5), heuristic="octile_sqrt2") == pytest.approx(5 * math.sqrt(2))  # > 7
    assert h_value(diag, (0, 0), (5, 5), heuristic="admissible") == pytest.approx(7.0)
    # the paper's weights on the white shortcut cell: 100 for a true remaining cost of 1
    assert h_value(grid, (0, 1), (0, 2), heuristic="paper") == pytest.approx(100.0)


def test_admissible_equals_dijkstra_on_random_grids():
    rng = np.random.default_rng(0)
    worse = 0
    for _ in range(60):
        grid = rng.choice([B, G, W], size=(25, 25), p=[0.3, 0.4, 0.3]).astype(np.uint8)
        cells = np.argwhere(grid != B)
        a, b = (tuple(int(v) for v in cells[i]) for i in rng.choice(len(cells), 2, replace=False))
        d = grid_astar(grid, a, b, heuristic="zero")
        adm = grid_astar(grid, a, b, heuristic="admissible")
        pap = grid_astar(grid, a, b, heuristic="paper")
        assert adm.f == pytest.approx(d.f) or (math.isinf(adm.f) and math.isinf(d.f))
        assert adm.expanded <= d.expanded
        if d.found:
            assert pap.f >= d.f - 1e-9
            worse += pap.f > d.f + 1e-9
            # the path is 8-connected and its cost adds up
            from geofire.routing.grid_astar import step_cost

            assert (sum(step_cost(grid, p, q) for p, q in zip(pap.cells, pap.cells[1:], strict=False))
                    == pytest.approx(pap.f))
    assert worse > 0  # on random mixed grids the paper's variant is sometimes suboptimal


def test_bad_grid_inputs():
    with pytest.raises(ConfigError, match="not on a road"):
        grid_astar(CASE3, (2, 0), (1, 4))
    g = CASE3.copy()
    g[1, 4] = R
    with pytest.raises(ConfigError, match="on fire"):
        grid_astar(g, (1, 0), (1, 4))
    with pytest.raises(ConfigError, match="outside"):
        grid_astar(CASE3, (1, 0), (9, 9))
    with pytest.raises(ConfigError, match="heuristic"):
        grid_astar(CASE3, (1, 0), (1, 4), heuristic="nope")


class ScriptedFire:
    """Stand-in for the fire CA: burns given cells at given steps."""

    def __init__(self, shape, schedule):
        self.burnt = np.zeros(shape, dtype=bool)
        self.schedule = schedule
        self.t = 0

    def step(self):
        self.t += 1
        for cell in self.schedule.get(self.t, []):
            self.burnt[cell] = True


def test_dynamic_replans_when_fire_cuts_the_plan():
    fire = ScriptedFire(CASE3.shape, {1: [(0, 2)]})
    res = dynamic_escape(CASE3, (1, 0), (1, 4), fire, heuristic="paper")
    assert res.status == "reached"
    # first plan 4.8 via the green road; after the first move to (0,1) (1.4) the fire cuts
    # (0,2): replan along the white road (0,1)->(1,1)->(1,2)->(1,3)->(1,4) = 100+100+100+1
    assert res.plan_f[0] == pytest.approx(4.8)
    assert res.plan_f[1] == pytest.approx(1.4 + 301.0)
    assert res.f == pytest.approx(302.4)
    assert res.cells == [(1, 0), (0, 1), (1, 1), (1, 2), (1, 3), (1, 4)]
    # without fire: the static optimum
    calm = dynamic_escape(CASE3, (1, 0), (1, 4), ScriptedFire(CASE3.shape, {}))
    assert calm.f == pytest.approx(4.8) and calm.status == "reached"


def test_dynamic_trapped_and_caught():
    res = dynamic_escape(CASE3, (1, 0), (1, 4), ScriptedFire(CASE3.shape, {1: [(0, 2), (1, 2)]}))
    assert res.status == "trapped" and res.cells == [(1, 0), (0, 1)]
    res = dynamic_escape(CASE3, (1, 0), (1, 4), ScriptedFire(CASE3.shape, {1: [(0, 1)]}))
    assert res.status == "caught"


def test_dynamic_with_the_fire_spread_ca():
    from geofire.spread.ca import CellularAutomaton

    # a 40x40 green grid with a white band; fire starts near the straight line
    grid = np.full((40, 40), G, dtype=np.uint8)
    grid[:, 18:22] = W
    seen = []

    def on_step(k, now, pos):
        seen.append((now.copy(), pos))

    ca = CellularAutomaton(np.ones(grid.shape, bool), spread_probability=0.8, wind_from_deg=270.0,
                           wind_speed_mps=0.0, fire_rc=(20, 10), initial_radius_cells=3,
                           rotation_std_deg=10.0, seed=1, cell_size_m=10.0)
    res = dynamic_escape(grid, (20, 1), (20, 38), ca, heuristic="admissible", on_step=on_step)
    assert res.status in ("reached", "caught", "trapped")
    # the walker never stood on a red cell at the time it was there
    for now, pos in seen[:-1]:
        assert now[pos] != R
    assert res.replans == len(res.plan_f) >= 1
    assert res.f >= grid_astar(grid, (20, 1), (20, 38), heuristic="zero").f - 1e-9 or res.status != "reached"


def test_classified_grid_from_real_ems_roads():
    """The paper-figure grid: real EMSR408 AOI05 roads, good classes green, cart tracks white."""
    import importlib.util

    path = Path(__file__).resolve().parents[1] / "benchmarks" / "paper_figures.py"
    spec = importlib.util.spec_from_file_location("paper_figures", path)
    assert spec is not None and spec.loader is not None
    paper_figures = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(paper_figures)
    _largest_component, classified_grid = paper_figures._largest_component, paper_figures.classified_grid

    cl, grid = classified_grid((152.5845, -30.1595), half_size_m=3000.0, res_m=25.0)
    assert 240 <= cl.shape[0] <= 241 and cl.shape[0] == cl.shape[1] and grid.crs.to_epsg() == 32756  # snapped bounds
    counts = np.bincount(cl.ravel(), minlength=4)
    assert counts[G] > 50 and counts[W] > 50 and counts[R] == 0
    main = _largest_component(cl)
    assert main.sum() <= (cl > 0).sum() and main.any()
    # a path exists between two cells of the largest component, and admissible = Dijkstra
    cells = np.argwhere(main)
    a, b = tuple(int(v) for v in cells[0]), tuple(int(v) for v in cells[-1])
    sub = np.where(main, cl, B).astype(np.uint8)
    assert grid_astar(sub, a, b, heuristic="admissible").f == pytest.approx(grid_astar(sub, a, b, heuristic="zero").f)
