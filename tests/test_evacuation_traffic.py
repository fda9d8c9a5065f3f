"""The traffic simulation (SUMO) against the analytic answers: one bottleneck, two parallel
roads, a road closed by the fire mid-evacuation; and conservation of vehicles."""

from __future__ import annotations

import math

import pytest

from geofire.evacuation.simulate import SimLink, SimNetwork, SinkSpec, TrafficParams, Trip, lane_capacity_vps, simulate

P = TrafficParams(end_s=3 * 3600)
V = 20.0  # m/s


def _chain(n_lanes_mid: int = 1, **mid) -> SimNetwork:
    return SimNetwork({"o": (0, 0), "a": (1000, 0), "b": (2000, 0), "d": (3000, 0)}, (
        SimLink("in", "o", "a", 1000, V, 2), SimLink("mid", "a", "b", 1000, V, n_lanes_mid, **mid),
        SimLink("out", "b", "d", 1000, V, 2)))


def _trips(n: int, origin: str = "in", depart: float = 0.0) -> list[Trip]:
    return [Trip(f"v{i}", "z", origin, depart) for i in range(n)]


def _conserved(res, trips) -> None:
    c = res.counts
    assert c["safe"] + c["caught"] + c["travelling"] == len(trips)
    assert set(res.status) == {t.id for t in trips}


def test_single_bottleneck_clears_in_n_over_capacity_plus_free_flow():
    n = 300
    trips = _trips(n)
    res = simulate(_chain(), trips, [SinkSpec("S", "d")], P)
    _conserved(res, trips)
    assert res.counts["safe"] == n
    expected = n / lane_capacity_vps(V, P) + 3000 / V
    assert max(res.safe_s.values()) == pytest.approx(expected, rel=0.02)


def test_two_parallel_roads_split_the_load():
    n = 400
    net = SimNetwork({"o": (0, 0), "a": (1000, 0), "b1": (2000, 300), "b2": (2000, -300), "d": (3000, 0)}, (
        SimLink("in", "o", "a", 1000, V, 3),
        SimLink("n1", "a", "b1", 1000, V, 1), SimLink("n2", "a", "b2", 1000, V, 1),
        SimLink("m1", "b1", "d", 1000, V, 1), SimLink("m2", "b2", "d", 1000, V, 1)))
    trips = _trips(n)
    res = simulate(net, trips, [SinkSpec("S", "d")], P)
    _conserved(res, trips)
    assert res.counts["safe"] == n
    entered = {r.link: 0 for r in res.road_load}
    for r in res.road_load:
        entered[r.link] += r.entered
    share = entered["n1"] / (entered["n1"] + entered["n2"])
    assert 0.35 < share < 0.65
    one_road = n / lane_capacity_vps(V, P) + 3000 / V
    both = n / (2 * lane_capacity_vps(V, P)) + 3000 / V
    clear = max(res.safe_s.values())
    assert clear < 0.8 * one_road
    assert clear == pytest.approx(both, rel=0.15)


def test_vehicles_reroute_around_a_road_the_fire_closes():
    """The short way closes at t = 120 s: the vehicles that have not entered it take the long
    way; none is caught (the fire reaches it only after the last one has left it)."""
    net = SimNetwork({"o": (0, 0), "a": (1000, 0), "b": (2000, 0), "c": (1500, 1500), "d": (3000, 0)}, (
        SimLink("in", "o", "a", 1000, V, 2), SimLink("short", "a", "b", 1000, V, 1, close_s=120.0, burn_s=900.0),
        SimLink("up", "a", "c", 1600, V, 1), SimLink("down", "c", "b", 1600, V, 1),
        SimLink("out", "b", "d", 1000, V, 2)))
    trips = _trips(200)
    res = simulate(net, trips, [SinkSpec("S", "d")], TrafficParams(end_s=3600, reroute_period_s=30))
    _conserved(res, trips)
    assert res.counts == {"safe": 200, "caught": 0, "travelling": 0}
    entered = {}
    for r in res.road_load:
        entered[r.link] = entered.get(r.link, 0) + r.entered
    assert entered.get("up", 0) > 50, entered
    assert entered.get("short", 0) < 200


def test_vehicles_on_a_burning_road_are_caught_and_counted():
    """The only road out closes at t = 200 s and burns at 230 s (50 s to drive it): the vehicles on it then are
    caught, the ones behind cannot pass; every vehicle is safe, caught or travelling."""
    net = _chain(close_s=200.0, burn_s=230.0)
    trips = _trips(600)
    # the closing time as it is (not stepped to the minute): the 30 s between closing and burning matter
    res = simulate(net, trips, [SinkSpec("S", "d")], TrafficParams(end_s=1800, closure_step_s=0))
    _conserved(res, trips)
    c = res.counts
    assert c["caught"] > 0 and c["safe"] > 0
    assert all(t >= 230.0 and e == "mid" for t, e in res.caught.values())
    # nobody got through after the road closed except those already on it
    assert max(res.safe_s.values()) < 230.0 + 1000 / V + 5
    assert res.closed_links == 1


def test_shelter_capacity_sends_the_rest_to_the_other_shelter():
    """The near shelter takes 20 vehicles; then its entry closes and the others (those already
    at its door turn back) drive on to the far one."""
    net = SimNetwork({"o": (0, 0), "a": (1000, 0), "s1": (2000, 0), "s2": (1000, 3000)}, (
        SimLink("in", "o", "a", 1000, V, 2), SimLink("near", "a", "s1", 1000, V, 1),
        SimLink("far", "a", "s2", 3000, V, 1), SimLink("back", "s1", "a", 1000, V, 1)))
    trips = [Trip(f"v{i}", "z", "in", float(i * 4)) for i in range(60)]
    res = simulate(net, trips, [SinkSpec("one", "s1", capacity_vehicles=20), SinkSpec("two", "s2")],
                   TrafficParams(end_s=3600, reroute_period_s=10))
    _conserved(res, trips)
    per = {}
    for v in res.shelter.values():
        per[v] = per.get(v, 0) + 1
    assert res.counts["safe"] == 60
    assert per["one"] <= 23 and per["two"] >= 37, per
    assert math.isfinite(res.shelter_full_s["one"])


def test_a_vehicle_due_when_the_fire_has_closed_every_way_out_is_held_at_home():
    """The only road out closes at 100 s; a vehicle due at 300 s has no route to any shelter (SUMO
    crashed inserting it): it stays home, and is caught when its own road burns at 900 s; one
    due at 0 s gets out."""
    net = SimNetwork({"o": (0, 0), "a": (1000, 0), "b": (2000, 0), "d": (3000, 0)}, (
        SimLink("in", "o", "a", 1000, V, 1, close_s=800.0, burn_s=900.0),
        SimLink("mid", "a", "b", 1000, V, 1, close_s=100.0, burn_s=700.0),
        SimLink("out", "b", "d", 1000, V, 1)))
    trips = [Trip("early", "z", "in", 0.0), Trip("late", "z", "in", 300.0)]
    res = simulate(net, trips, [SinkSpec("S", "d")], TrafficParams(end_s=1200, step_s=1.0))
    _conserved(res, trips)
    assert res.status == {"early": "safe", "late": "caught"}
    assert res.caught["late"] == (900.0, "in")
    assert res.held == 1


def _crash(args) -> None:
    import os
    import signal

    os.kill(os.getpid(), signal.SIGSEGV)


def test_a_crashing_simulation_is_an_error_not_the_end_of_the_run(tmp_path):
    from geofire.evacuation import simulate as S

    with pytest.raises(S.SimulationError, match="crashed"):
        S._run_isolated(tmp_path, _chain(), _trips(3), [SinkSpec("S", "d")], P, target=_crash)


def test_ids_with_spaces_and_commas_are_kept():
    """Shelter and vehicle ids are names from the input files ('Village B square'); SUMO takes
    no spaces there: they run under plain ids and come back under their own."""
    trips = [Trip(f"house {i}, 'a'#0", "z", "in", 0.0) for i in range(3)]
    res = simulate(_chain(), trips, [SinkSpec("Village B square", "d", capacity_vehicles=2),
                                     SinkSpec("far one", "o")], TrafficParams(end_s=600, step_s=1.0))
    _conserved(res, trips)
    assert set(res.shelter) == {t.id for t in trips} - {k for k, v in res.status.items() if v != "safe"}
    assert "Village B square" in set(res.shelter.values()) and "Village B square" in res.shelter_full_s


def test_a_driver_whose_road_ahead_is_closed_turns_back():
    """The road ahead (b -> c, towards the far shelter) closes before the vehicles leave; the
    only way out is to turn back at b, a bend of the road and no junction: SUMO builds no U-turn
    there unless asked, and a vehicle let onto the road then has no route at all (SUMO 1.28
    crashed on it). Every vehicle turns back and reaches the near shelter at a."""
    net = SimNetwork({"a": (0, 0), "b": (1000, 0), "c": (2000, 0)}, (
        SimLink("ab", "a", "b", 1000, V, 1), SimLink("ba", "b", "a", 1000, V, 1),
        SimLink("bc", "b", "c", 1000, V, 1, close_s=30.0, burn_s=5000.0),
        SimLink("cb", "c", "b", 1000, V, 1, close_s=30.0, burn_s=5000.0)))
    trips = _trips(20, origin="ab", depart=120.0)
    res = simulate(net, trips, [SinkSpec("A", "a"), SinkSpec("C", "c")], TrafficParams(end_s=3600))
    _conserved(res, trips)
    assert res.counts == {"safe": 20, "caught": 0, "travelling": 0}
    assert set(res.shelter.values()) == {"A"} and res.held == 0


def test_closing_times_are_stepped_down_never_later():
    """Roads closing in one minute share one SUMO rerouter: each closes at most a step early."""
    from geofire.evacuation.simulate import closing_times_stepped

    net = _chain(close_s=200.0, burn_s=230.0)
    stepped = {ln.id: ln.close_s for ln in closing_times_stepped(net, 60.0).links}
    assert stepped == {"in": math.inf, "mid": 180.0, "out": math.inf}
    assert closing_times_stepped(net, 0.0) is net
    for t in (0.0, 59.9, 60.0, 61.0, 3599.5):
        s = closing_times_stepped(_chain(close_s=t), 60.0).links[1].close_s
        assert t - 60.0 < s <= t and s % 60.0 == 0.0


def test_a_vehicle_still_driving_at_the_end_is_travelling_not_caught_at_home():
    """The vehicles left before the fire reached their road; at the end of the window they are
    still on a long road the fire never reaches: travelling, not caught where they started."""
    net = SimNetwork({"o": (0, 0), "a": (1000, 0), "b": (21000, 0), "d": (22000, 0)}, (
        SimLink("in", "o", "a", 1000, V, 1, close_s=250.0, burn_s=300.0),
        SimLink("mid", "a", "b", 20000, V, 1), SimLink("out", "b", "d", 1000, V, 1)))
    trips = _trips(5)
    res = simulate(net, trips, [SinkSpec("S", "d")], TrafficParams(end_s=600, closure_step_s=0))
    _conserved(res, trips)
    assert res.counts == {"safe": 0, "caught": 0, "travelling": 5}
    assert not res.caught
