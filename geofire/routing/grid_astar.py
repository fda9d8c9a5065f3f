"""The seed paper's weighted A* on a classified road grid (Liu & Sziranyi, section III.B).

Cell classes (the paper's colours, Figures 3-5):

* ``GOOD`` (green): road in good condition; ``POOR`` (white): road in poor condition;
* ``OBSTACLE`` (black): not a road, never entered;
* ``FIRE`` (red): a road cell the fire has reached, forbidden ("the algorithm is not allowed to
  visit red pixels", case 4).

Moves are 8-connected. The step cost g of a move is set by the class of the cell moved *into*
("the eight surrounding pixels are assigned a value of 1 or 1.4", case 1; "values 100 times
higher ... 100 and 140", case 2): 1 / 1.4 (orthogonal / diagonal) on green and 100 / 140 on
white. The heuristic is the diagonal distance, eq. (2),

    h_D(n) = d1 * max(dx, dy) + (d2 - d1) * min(dx, dy),

with the paper's class weights taken from the class of the current cell n: (d1, d2) = (1, 1.4)
on green and (100, 140) on white (``heuristic="paper"``). On a white cell next to a green road
this overestimates the remaining cost up to 100x, so the paper's A* is *not admissible*: it
may return a costlier path than the optimum (in exchange it expands fewer cells: it strongly
pushes the search off poor roads). ``heuristic="admissible"`` uses (d1, d2) = (1, 1.4) on every
cell: the cheapest possible step costs, so h never exceeds the true remaining cost and A*
returns the optimal path. (The octile weights (1, sqrt 2) are admissible only when a diagonal
green step costs sqrt 2; with the paper's 1.4 they overestimate a pure diagonal by 1 %, so
``admissible`` uses ``d2 = min(sqrt 2, diagonal green cost)``.) ``heuristic="zero"`` is
Dijkstra, the reference optimum.

Open questions the paper leaves (choices, documented in docs/routing.md):

* a diagonal move never squeezes between two cells of which one is fire (passing a flame's
  corner); corners of black cells may be cut (1-pixel-wide diagonal roads stay passable);
* closed cells are not reopened (the usual textbook A*; with an inconsistent heuristic this is
  what makes the paper's variant suboptimal);
* dynamic mode (:func:`dynamic_escape`): each step the walker moves one cell along the current
  plan, then the fire cellular automaton advances ``fire_steps_per_move`` steps, burning road
  cells turn red, and the planner replans from the walker's cell.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numba import njit

from geofire.errors import ConfigError
from geofire.heap import heap_pop, heap_push

__all__ = ["OBSTACLE", "GOOD", "POOR", "FIRE", "GridPath", "DynamicResult", "grid_astar",
           "dynamic_escape", "classify", "step_cost", "h_value", "HEURISTICS"]

log = logging.getLogger(__name__)

OBSTACLE, GOOD, POOR, FIRE = 0, 1, 2, 3

#: g step costs (orthogonal, diagonal) for entering a cell of each class (paper, cases 1-2).
G_COSTS = {GOOD: (1.0, 1.4), POOR: (100.0, 140.0)}

#: heuristic weights (d1, d2) by the class of the current cell.
HEURISTICS = {
    "paper": {GOOD: (1.0, 1.4), POOR: (100.0, 140.0)},
    "admissible": {GOOD: (1.0, 1.4), POOR: (1.0, 1.4)},
    "octile_sqrt2": {GOOD: (1.0, math.sqrt(2)), POOR: (1.0, math.sqrt(2))},
    "zero": {GOOD: (0.0, 0.0), POOR: (0.0, 0.0)},
}

_DR = np.array([-1, -1, -1, 0, 0, 1, 1, 1], dtype=np.int64)
_DC = np.array([-1, 0, 1, -1, 1, -1, 0, 1], dtype=np.int64)


@dataclass
class GridPath:
    """A planned path: cells ``[(row, col), ...]`` from start to goal, its cost ``g`` (= the final
    f value, since h(goal) = 0), and how many cells the search expanded."""

    cells: list[tuple[int, int]]
    f: float
    expanded: int

    @property
    def found(self) -> bool:
        return bool(self.cells)


def step_cost(classes: np.ndarray, a: tuple[int, int], b: tuple[int, int]) -> float:
    """g cost of one move from ``a`` to the 8-neighbour ``b`` (class of ``b``)."""
    c = int(classes[b])
    if c not in G_COSTS:
        raise ValueError(f"cell {b} is not a road cell (class {c})")
    diag = a[0] != b[0] and a[1] != b[1]
    return G_COSTS[c][1 if diag else 0]


@njit(cache=True)
def _astar(classes, sr, sc, gr, gc, gcost_o, gcost_d, hd1, hd2):
    H, W = classes.shape
    n = H * W
    g = np.full(n, np.inf)
    parent = np.full(n, -1, dtype=np.int64)
    closed = np.zeros(n, dtype=np.bool_)
    cap = 1024
    hk = np.empty(cap, dtype=np.float64)
    hv = np.empty(cap, dtype=np.int64)
    size = 0
    s = sr * W + sc
    goal = gr * W + gc
    g[s] = 0.0
    cls = classes[sr, sc]
    dx = abs(sc - gc)
    dy = abs(sr - gr)
    h = hd1[cls] * max(dx, dy) + (hd2[cls] - hd1[cls]) * min(dx, dy)
    hk, hv, size = heap_push(hk, hv, size, h, s)
    expanded = 0
    while size > 0:
        _, u, size = heap_pop(hk, hv, size)
        if closed[u]:
            continue
        closed[u] = True
        expanded += 1
        if u == goal:
            break
        ur = u // W
        uc = u - ur * W
        for k in range(8):
            vr = ur + _DR[k]
            vc = uc + _DC[k]
            if vr < 0 or vr >= H or vc < 0 or vc >= W:
                continue
            cv = classes[vr, vc]
            if cv != 1 and cv != 2:
                continue
            diag = _DR[k] != 0 and _DC[k] != 0
            if diag:
                # never squeeze past a burning corner
                if classes[ur, vc] == 3 or classes[vr, uc] == 3:
                    continue
                step = gcost_d[cv]
            else:
                step = gcost_o[cv]
            v = vr * W + vc
            if closed[v]:
                continue
            ng = g[u] + step
            if ng < g[v]:
                g[v] = ng
                parent[v] = u
                dx = abs(vc - gc)
                dy = abs(vr - gr)
                h = hd1[cv] * max(dx, dy) + (hd2[cv] - hd1[cv]) * min(dx, dy)
                hk, hv, size = heap_push(hk, hv, size, ng + h, v)
    return g[goal], parent, expanded


def _weights(heuristic: str) -> tuple[np.ndarray, ...]:
    if heuristic not in HEURISTICS:
        raise ConfigError(f"unknown heuristic {heuristic!r}; use one of {', '.join(HEURISTICS)}")
    go = np.zeros(4)
    gd = np.zeros(4)
    h1 = np.zeros(4)
    h2 = np.zeros(4)
    for c, (o, d) in G_COSTS.items():
        go[c], gd[c] = o, d
    for c, (a, b) in HEURISTICS[heuristic].items():
        h1[c], h2[c] = a, b
    if heuristic == "admissible":
        h2[:] = np.where(h1 > 0, min(math.sqrt(2), G_COSTS[GOOD][1]), 0.0)
    return go, gd, h1, h2


def grid_astar(classes: np.ndarray, start: tuple[int, int], goal: tuple[int, int], *,
               heuristic: str = "paper") -> GridPath:
    """Weighted A* from ``start`` to ``goal`` on a classified grid (the paper's section III.B).

    Parameters
    ----------
    classes
        2-D grid of cell classes: 0 ``OBSTACLE`` (black), 1 ``GOOD`` (green), 2 ``POOR``
        (white), 3 ``FIRE`` (red).
    start, goal
        ``(row, col)`` cells; both must be road cells (green or white).
    heuristic
        ``paper`` (the paper's class-weighted diagonal distance, not admissible),
        ``admissible`` (cheapest step costs on every cell: optimal paths) or ``zero``
        (Dijkstra).

    Returns
    -------
    GridPath
        The cells from start to goal, the path cost and the cells expanded; empty cells and
        ``f = inf`` when the goal cannot be reached.

    Raises
    ------
    geofire.errors.ConfigError
        An unknown heuristic or class, or a start/goal off the grid or off the roads.
    """
    cl = np.ascontiguousarray(classes, dtype=np.uint8)
    if cl.ndim != 2:
        raise ConfigError(f"the classified grid must be 2-D, got shape {cl.shape}")
    if cl.max(initial=0) > FIRE:
        raise ConfigError(f"unknown cell classes {sorted(set(np.unique(cl)) - {0, 1, 2, 3})}; "
                          "use 0 black, 1 green, 2 white, 3 red")
    H, W = cl.shape
    for name, (r, c) in (("start", start), ("goal", goal)):
        if not (0 <= r < H and 0 <= c < W):
            raise ConfigError(f"{name} cell {(r, c)} is outside the {H}x{W} grid")
        if cl[r, c] not in (GOOD, POOR):
            what = {OBSTACLE: "not on a road (black)", FIRE: "on fire (red)"}[int(cl[r, c])]
            raise ConfigError(f"{name} cell {(r, c)} is {what}; choose a green or white road cell")
    go, gd, h1, h2 = _weights(heuristic)
    cost, parent, expanded = _astar(cl, int(start[0]), int(start[1]), int(goal[0]), int(goal[1]), go, gd, h1, h2)
    if not math.isfinite(cost):
        return GridPath([], math.inf, int(expanded))
    cells = []
    v = int(goal[0]) * W + int(goal[1])
    while v != -1:
        cells.append((v // W, v % W))
        v = int(parent[v])
    cells.reverse()
    return GridPath(cells, float(cost), int(expanded))


def h_value(classes: np.ndarray, cell: tuple[int, int], goal: tuple[int, int], *, heuristic: str = "paper") -> float:
    """The heuristic h_D(n) of eq. (2) at ``cell`` (weights by its class)."""
    _, _, h1, h2 = _weights(heuristic)
    c = int(classes[cell])
    dx, dy = abs(cell[1] - goal[1]), abs(cell[0] - goal[0])
    return float(h1[c] * max(dx, dy) + (h2[c] - h1[c]) * min(dx, dy))


def classify(road: np.ndarray, good: np.ndarray | None = None, fire: np.ndarray | None = None) -> np.ndarray:
    """Classified grid from a road mask, a good-condition mask (else all roads are good) and a
    fire mask (fire on road cells turns them red; fire elsewhere stays an obstacle)."""
    road = np.asarray(road, dtype=bool)
    out = np.zeros(road.shape, dtype=np.uint8)
    out[road] = POOR
    if good is None:
        out[road] = GOOD
    else:
        out[road & np.asarray(good, dtype=bool)] = GOOD
    if fire is not None:
        out[road & np.asarray(fire, dtype=bool)] = FIRE
    return out


@dataclass
class DynamicResult:
    """Outcome of :func:`dynamic_escape`.

    ``status``: ``reached`` | ``caught`` (the fire reached the walker's cell) | ``trapped`` (no
    path left) | ``max_steps``. ``cells``: the walked cells; ``f``: the walked cost (the final f
    value when reached); ``replans``: number of A* calls; ``plan_f``: f of each plan
    (walked cost so far + planned remainder); ``burnt``: fire mask at the end."""

    status: str
    cells: list[tuple[int, int]]
    f: float
    replans: int
    plan_f: list[float] = field(default_factory=list)
    burnt: np.ndarray | None = None
    expanded: int = 0


def dynamic_escape(classes: np.ndarray, start: tuple[int, int], goal: tuple[int, int], fire: Any, *,
                   heuristic: str = "paper", fire_steps_per_move: int = 1, max_steps: int = 100_000,
                   on_step: Callable[[int, np.ndarray, tuple[int, int]], None] | None = None) -> DynamicResult:
    """Walk from ``start`` to ``goal`` while the fire spreads, replanning every step.

    ``fire`` is a cellular automaton with ``.step()`` and a boolean ``.burnt`` raster of the
    grid's shape (e.g. :class:`geofire.spread.ca.CellularAutomaton`). Burning road cells are red
    (forbidden) for the planner; the walker moves one cell per step along the newest plan."""
    base = np.ascontiguousarray(classes, dtype=np.uint8)
    if fire_steps_per_move < 0:
        raise ConfigError("fire_steps_per_move must be >= 0")
    pos = (int(start[0]), int(start[1]))
    walked = [pos]
    cost = 0.0
    plan_f: list[float] = []
    expanded = 0
    status = "max_steps"
    for k in range(max_steps):
        burnt = np.asarray(fire.burnt, dtype=bool)
        if burnt.shape != base.shape:
            raise ConfigError(f"fire raster shape {burnt.shape} differs from the grid {base.shape}")
        now = base.copy()
        now[burnt & ((base == GOOD) | (base == POOR))] = FIRE
        if on_step is not None:
            on_step(k, now, pos)
        if now[pos] == FIRE:
            status = "caught"
            break
        if pos == (int(goal[0]), int(goal[1])):
            status = "reached"
            break
        if now[goal] == FIRE:
            status = "trapped"
            break
        plan = grid_astar(now, pos, goal, heuristic=heuristic)
        expanded += plan.expanded
        if not plan.found:
            status = "trapped"
            break
        plan_f.append(cost + plan.f)
        nxt = plan.cells[1]
        cost += step_cost(now, pos, nxt)
        pos = nxt
        walked.append(pos)
        if pos == (int(goal[0]), int(goal[1])):
            status = "reached"  # arrived before the fire's next step
            break
        for _ in range(fire_steps_per_move):
            fire.step()
    return DynamicResult(status, walked, cost, len(plan_f), plan_f, np.asarray(fire.burnt, dtype=bool).copy(), expanded)
