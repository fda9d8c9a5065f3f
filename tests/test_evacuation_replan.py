"""The shared shortest-path tree the evacuees re-plan on: its times against a brute-force
oracle, its routes (shortest without noise, always ending at a shelter, shared out between
equal roads with it), closed roads, and the speed estimate."""

from __future__ import annotations

import numpy as np
import pytest

from geofire.evacuation.replan import MIN_SPEED_MPS, EdgeSpeeds, ShelterTree


def _random_network(seed: int, n: int = 60, degree: int = 3):
    """Roads 0..n-1 with random turns between them; the last three are shelter entries."""
    rng = np.random.default_rng(seed)
    a = np.repeat(np.arange(n), degree)
    b = rng.integers(0, n, a.size)
    keep = a != b
    entries = np.arange(n - 3, n)
    keep &= ~np.isin(a, entries)  # a shelter's entry leads nowhere
    travel = rng.uniform(5.0, 100.0, n)
    return a[keep], b[keep], n, entries, travel


def _oracle(conn_from, conn_to, n, entries, travel, open_):
    """Bellman-Ford: time from the start of each road to the end of a shelter entry."""
    dist = np.full(n, np.inf)
    dist[entries] = np.where(open_[entries], travel[entries], np.inf)
    for _ in range(n):
        new = dist.copy()
        for e, f in zip(conn_from, conn_to, strict=True):
            if open_[e] and open_[f] and travel[e] + dist[f] < new[e]:
                new[e] = travel[e] + dist[f]
        if np.array_equal(new, dist):
            break
        dist = new
    return dist


@pytest.mark.parametrize("seed", range(4))
def test_times_to_the_nearest_shelter_match_bellman_ford(seed):
    a, b, n, entries, travel = _random_network(seed)
    rng = np.random.default_rng(100 + seed)
    open_ = rng.random(n) > 0.15
    tree = ShelterTree(a, b, n, entries)
    tree.update(travel, open_)
    np.testing.assert_allclose(tree.dist, _oracle(a, b, n, entries, travel, open_))


@pytest.mark.parametrize("seed", range(4))
def test_without_noise_a_route_is_a_shortest_path_and_with_it_always_ends_at_a_shelter(seed):
    a, b, n, entries, travel = _random_network(seed)
    open_ = np.ones(n, bool)
    tree = ShelterTree(a, b, n, entries)
    tree.update(travel, open_)
    start = np.flatnonzero(tree.reachable() & ~tree.is_entry)
    assert start.size > 10
    turns = set(zip(a.tolist(), b.tolist(), strict=True))
    for noise in (1.0, 1.5):
        routes = tree.routes(np.arange(start.size), start, noise)
        for s, r in zip(start, routes, strict=True):
            assert r[0] == s and tree.is_entry[r[-1]]
            assert all((int(x), int(y)) in turns for x, y in zip(r[:-1], r[1:], strict=True))
            assert np.all(np.diff(tree.dist[r]) < 0)  # always nearer: no loop
            cost = travel[r].sum()
            if noise == 1.0:
                assert cost == pytest.approx(tree.dist[s])
            else:  # at most the noise's share longer than the shortest
                assert tree.dist[s] - 1e-9 <= cost <= noise * tree.dist[s] + 1e-9


def _parallel():
    """in (0) -> n1 (1) | n2 (2) -> m1 (3) | m2 (4) -> shelter entry (5)."""
    a = np.array([0, 0, 1, 2, 3, 4])
    b = np.array([1, 2, 3, 4, 5, 5])
    return a, b, 6, np.array([5])


def test_equal_roads_are_shared_out_between_the_vehicles_and_the_same_vehicle_keeps_its_choice():
    a, b, n, entries = _parallel()
    tree = ShelterTree(a, b, n, entries)
    tree.update(np.array([50.0, 50, 50, 50, 50, 2.5]), np.ones(n, bool))
    keys = np.arange(2000)
    first = np.array([r[1] for r in tree.routes(keys, np.zeros(keys.size, int), 1.2)])
    share = np.mean(first == 1)
    assert 0.45 < share < 0.55
    again = np.array([r[1] for r in tree.routes(keys, np.zeros(keys.size, int), 1.2)])
    np.testing.assert_array_equal(first, again)
    # a slower n2 draws fewer; no noise: everyone on the faster road
    tree.update(np.array([50.0, 50, 55, 50, 50, 2.5]), np.ones(n, bool))
    slower = np.array([r[1] for r in tree.routes(keys, np.zeros(keys.size, int), 1.2)])
    assert 0.05 < np.mean(slower == 2) < share
    none = np.array([r[1] for r in tree.routes(keys, np.zeros(keys.size, int), 1.0)])
    assert np.all(none == 1)


def test_a_vehicle_on_a_closed_road_drives_on_and_one_with_no_way_keeps_its_road():
    a, b, n, entries = _parallel()
    tree = ShelterTree(a, b, n, entries)
    open_ = np.ones(n, bool)
    open_[[1, 4]] = False  # n1 and m2 closed: a vehicle on n1 still reaches the shelter by m1
    tree.update(np.full(n, 10.0), open_)
    assert not tree.reachable()[1] and tree.onward()[1]
    assert tree.routes(np.array([0]), np.array([1]), 1.2)[0].tolist() == [1, 3, 5]
    # from "in" the open n2 leads only into the closed m2: no way in, none on from n2
    assert not tree.reachable()[0] and not tree.onward()[2]
    assert tree.routes(np.array([0]), np.array([0]), 1.2)[0].tolist() == [0]
    assert tree.routes(np.array([0]), np.array([2]), 1.2)[0].tolist() == [2]
    # a full shelter (entry closed): nothing is reachable
    open_[:] = True
    open_[5] = False
    tree.update(np.full(n, 10.0), open_)
    assert not tree.reachable().any()


def test_speeds_are_the_mean_of_the_last_samples_and_free_flow_on_an_empty_road():
    s = EdgeSpeeds(np.array([20.0, 10.0, 15.0]), samples=3)
    np.testing.assert_allclose(s.speed(), [20, 10, 15])
    s.sample(np.array([0, 0, 1]), np.array([5.0, 7.0, 0.0]))  # road 0: mean 6; road 1 standing
    np.testing.assert_allclose(s.speed(), [(20 + 20 + 6) / 3, (10 + 10 + 0) / 3, 15])
    s.sample(np.array([1]), np.array([0.0]))
    s.sample(np.array([1]), np.array([0.0]))
    s.sample(np.array([1]), np.array([0.0]))  # the window is three samples: road 0 is empty again
    np.testing.assert_allclose(s.speed(), [20, MIN_SPEED_MPS, 15])
