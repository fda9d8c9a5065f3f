"""Every vehicle's way to the nearest open shelter, from one shortest-path tree shared by all.

Every vehicle of an evacuation drives to the nearest open shelter by current travel time.
SUMO's rerouting device answers that with one Dijkstra search per vehicle and re-plan; with
10 000 vehicles that search was about three quarters of the simulation's time. Yet the costs are
the same for every vehicle: a single backward search from the shelters over the network's
connections (the turns SUMO built) gives every road's travel time to the nearest open shelter
(:class:`ShelterTree`).

Drivers do not all take one route: SUMO scales each road's time by a random factor in
``[1, noise]`` per search (``--weights.random-factor``), so they spread over routes of nearly
the same time, none more than ``noise`` times the fastest. Here each vehicle has its own fixed
factor in ``[1, noise]`` per road and walks down the tree: from each road it turns into the road
``f`` with the least ``factor(vehicle, f) * time_to_shelter(f)``, among the roads that bring it
nearer (a lower time to the shelter than its road has: the walk cannot loop and ends at a
shelter entry) and keep its whole route within ``noise`` times the fastest from where it
re-planned (:meth:`ShelterTree.routes`). Two roads of equal time are shared out between the
vehicles, and a vehicle keeps its choice from one re-plan to the next while the times stay. With
no noise the walk is the tree's own shortest path.

:class:`EdgeSpeeds` gives the travel times: the mean speed of the vehicles on each road, sampled
every few seconds and averaged over the last samples, an empty road at its free-flow speed:
the same estimate as SUMO's rerouting device (``--device.rerouting.adaptation-interval`` /
``-steps``).
"""

from __future__ import annotations

import numpy as np
from numba import njit

__all__ = ["EdgeSpeeds", "ShelterTree", "MIN_SPEED_MPS"]

#: Slowest speed a road's travel time is computed with, m/s: a standing queue is slow, not closed.
MIN_SPEED_MPS = 0.1


class EdgeSpeeds:
    """Moving mean of each road's speed, from the vehicles on it.

    Parameters
    ----------
    free_mps
        Free-flow speed of every road, m/s (an empty road's speed).
    samples
        Samples the mean is taken over (the last ones).
    """

    def __init__(self, free_mps: np.ndarray, samples: int) -> None:
        self.free = np.asarray(free_mps, dtype=np.float64)
        self._buf = np.tile(self.free, (max(int(samples), 1), 1))
        self._i = 0

    def sample(self, edge: np.ndarray, speed_mps: np.ndarray) -> None:
        """Add one sample: the road index and speed of every vehicle on the network now."""
        n = self.free.size
        now = self.free.copy()
        if edge.size:
            count = np.bincount(edge, minlength=n)
            total = np.bincount(edge, weights=speed_mps, minlength=n)
            busy = count > 0
            now[busy] = total[busy] / count[busy]
        self._buf[self._i % self._buf.shape[0]] = now
        self._i += 1

    def speed(self) -> np.ndarray:
        """Mean speed of every road over the last samples, m/s (at least :data:`MIN_SPEED_MPS`)."""
        return np.maximum(self._buf.mean(axis=0), MIN_SPEED_MPS)


@njit(cache=True, inline="always")
def _unit(a: int, b: int) -> float:
    """A fixed pseudo-random number in [0, 1) per pair (a, b): splitmix64 of the pair."""
    z = np.uint64(a) * np.uint64(0x9E3779B97F4A7C15) + np.uint64(b) * np.uint64(0xD1B54A32D192ED03)
    z = (z ^ (z >> np.uint64(30))) * np.uint64(0xBF58476D1CE4E5B9)
    z = (z ^ (z >> np.uint64(27))) * np.uint64(0x94D049BB133111EB)
    z = z ^ (z >> np.uint64(31))
    return float(z >> np.uint64(11)) * (1.0 / 9007199254740992.0)


@njit(cache=True, inline="always")
def _turn(c: int, key: int, budget: float, succ: np.ndarray, dist: np.ndarray, travel: np.ndarray,
          spread: float) -> int:
    """The road a vehicle (``key``) on road ``c`` turns into, or -1.

    Among the roads nearer the shelter than ``c`` (any reachable one when ``c`` itself is closed)
    from which the shelter is still within ``budget`` (s, the time left to the vehicle's
    detour bound, ``c`` included), the one with the least time to the shelter scaled by the
    vehicle's own factor for it."""
    best, best_cost = -1, np.inf
    for j in range(succ.shape[1]):
        f = succ[c, j]
        if f < 0:
            break
        if not dist[f] < dist[c] or travel[c] + dist[f] > budget:
            continue
        cost = dist[f] * (1.0 + spread * _unit(key, f))
        if cost < best_cost:
            best, best_cost = f, cost
    return best


@njit(cache=True)
def _start_budget(c: int, succ: np.ndarray, dist: np.ndarray, travel: np.ndarray, spread: float) -> float:
    """The detour bound from road ``c``: ``1 + spread`` times its shortest time to a shelter
    (from a closed road: its own time plus the shortest from where it leads)."""
    best = dist[c]
    if not np.isfinite(best):
        for j in range(succ.shape[1]):
            f = succ[c, j]
            if f < 0:
                break
            best = min(best, travel[c] + dist[f])
    # a hair over, so that the shortest path itself is never cut off by rounding
    return best * (1.0 + spread) * (1.0 + 1e-9) + 1e-9


@njit(cache=True)
def _walk(succ: np.ndarray, dist: np.ndarray, travel: np.ndarray, is_entry: np.ndarray, keys: np.ndarray,
          starts: np.ndarray, spread: float) -> tuple[np.ndarray, np.ndarray]:
    """Every vehicle's roads down the tree, flat, with the offset of each vehicle's first road."""
    n = starts.size
    offsets = np.zeros(n + 1, dtype=np.int64)
    for fill in range(2):  # the lengths first, then the roads
        flat = np.empty(offsets[n] if fill else 0, dtype=np.int64)
        for i in range(n):
            c, m = starts[i], 0
            budget = _start_budget(c, succ, dist, travel, spread)
            while True:
                if fill:
                    flat[offsets[i] + m] = c
                m += 1
                if is_entry[c]:
                    break
                f = _turn(c, keys[i], budget, succ, dist, travel, spread)
                if f < 0:
                    break
                budget -= travel[c]
                c = f
            if not fill:
                offsets[i + 1] = offsets[i] + m
    return flat, offsets


class ShelterTree:
    """Each road's travel time to the nearest open shelter entry, and the routes down it.

    Parameters
    ----------
    conn_from, conn_to
        The connections (a vehicle on road ``conn_from[i]`` can turn into ``conn_to[i]``), as
        road indices.
    n_roads
        Number of roads (shelter entries included).
    entries
        Indices of the shelters' entry roads: a route ends on one.
    """

    def __init__(self, conn_from: np.ndarray, conn_to: np.ndarray, n_roads: int, entries: np.ndarray) -> None:
        n = int(n_roads)
        self.n = n
        self.is_entry = np.zeros(n, dtype=bool)
        self.is_entry[np.asarray(entries, dtype=np.int64)] = True
        entries = np.flatnonzero(self.is_entry)
        # SUMO lists a connection per lane pair: one arc per pair of roads
        pairs = np.unique(np.stack([np.asarray(conn_from, np.int64), np.asarray(conn_to, np.int64)]), axis=1)
        # backwards: an arc from the road turned into to the road turned from, weighed with the
        # latter's travel time; a root (index n) reaches every shelter entry
        tails = np.concatenate([pairs[1], np.full(entries.size, n)])
        heads = np.concatenate([pairs[0], entries])
        order = np.argsort(tails, kind="stable")
        self._tails, self._heads = tails[order], heads[order]
        self._indptr = np.concatenate([[0], np.cumsum(np.bincount(self._tails, minlength=n + 1))])
        # forwards: the roads each road turns into, padded with -1
        degree = np.bincount(pairs[0], minlength=n)
        self.succ = np.full((n, max(int(degree.max(initial=0)), 1)), -1, dtype=np.int64)
        rank = np.arange(pairs.shape[1]) - np.concatenate([[0], np.cumsum(degree)])[pairs[0]]
        self.succ[pairs[0], rank] = pairs[1]
        self.dist = np.full(n, np.inf)
        self.travel_s = np.zeros(n)

    def update(self, travel_s: np.ndarray, open_: np.ndarray) -> None:
        """Recompute every road's time to the nearest open shelter, over the open roads only.

        Parameters
        ----------
        travel_s
            Travel time of every road, s.
        open_
            Whether each road (and shelter entry) is open.
        """
        from scipy.sparse import csr_matrix
        from scipy.sparse.csgraph import dijkstra

        n = self.n
        self.travel_s = np.asarray(travel_s, np.float64)
        w = np.where(open_, self.travel_s, np.inf)[self._heads]
        w[~np.append(open_, True)[self._tails]] = np.inf
        g = csr_matrix((w, self._heads, self._indptr), shape=(n + 1, n + 1))
        self.dist = dijkstra(g, directed=True, indices=n)[:n]

    def reachable(self) -> np.ndarray:
        """Whether an open shelter can be reached from each road (entering it now)."""
        return np.isfinite(self.dist)

    def onward(self) -> np.ndarray:
        """Whether a vehicle already on each road can still reach an open shelter: from a closed
        road it drives on into a reachable one."""
        nxt = np.where(self.succ >= 0, self.dist[np.maximum(self.succ, 0)], np.inf)
        return np.isfinite(self.dist) | np.isfinite(nxt.min(axis=1)) | self.is_entry

    def routes(self, key: np.ndarray, road: np.ndarray, noise: float) -> list[np.ndarray]:
        """Each vehicle's roads from ``road`` to a shelter entry, both included.

        Parameters
        ----------
        key
            A number per vehicle that fixes its random factors (the same key, the same route).
        road
            The road each vehicle is on (or enters the network on).
        noise
            Upper bound of each vehicle's random factor on each road's time to the shelter, and
            of its route's time over the fastest (1: the shortest path).

        Returns
        -------
        list of numpy.ndarray
            Road indices per vehicle; only the start road where no shelter can be reached. From a
            closed road the walk goes on into a reachable road.
        """
        spread = max(float(noise), 1.0) - 1.0
        flat, offsets = _walk(self.succ, self.dist, self.travel_s, self.is_entry, np.asarray(key, np.int64),
                              np.asarray(road, np.int64), spread)
        return [flat[offsets[i]:offsets[i + 1]] for i in range(offsets.size - 1)]
