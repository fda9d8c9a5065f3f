"""Evacuation plans: when each zone is told to leave, and how each plan turns out.

* **simultaneous**: every zone is warned at once;
* **trigger**: a zone is warned when the forecast fire crosses its trigger buffer;
* **staged** (the heuristic of this module): zones are warned in order of urgency, metered to
  the network's measured throughput, so that the zones the fire reaches first use the roads
  first and later zones do not queue in front of them (the staged-evacuation idea of Chen and
  Zhan 2008, J. Operational Research Society 59: 25-33, with the ordering of the latest safe
  departure);
* **free_flow**: every vehicle alone on empty roads at its departure (what per-person routing
  assumes): no queues, no fire on the way; a lower bound of the clearance time.

Staged heuristic, step by step:

1. the *deadline* ``D_z`` of a zone is the earliest time at which one of its vehicles could
   still leave and reach a shelter at free-flow speed before its first road closes:
   ``min(close(origin road) - free-flow time to a shelter)``, ``inf`` where the fire never
   reaches the zone's roads;
2. the *throughput* ``C`` is the busiest 10-minute arrival rate at the shelters in the
   simultaneous run (vehicles/s): what the network delivers when it is saturated;
3. zones are sorted by ``D_z`` (then by size, larger first); zone ``k`` is warned when the
   vehicles of the earlier zones have had time to pass, ``t0 + sum(V_j, j<k) / C``, but no
   later than ``D_k - V_k / C - 2 x mean delay`` (it must itself get out in time) and not before
   ``t0``;
4. the staged plan is simulated; when it catches more people than the simultaneous plan, a
   version with the gaps halved is tried; the plan with the fewest people caught, then the
   earliest clearance, is recommended.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass

import numpy as np

from geofire.evacuation.departure import Curve, departure_delays
from geofire.evacuation.simulate import SimNetwork, SimResult, SimulationError, SinkSpec, Trip

__all__ = ["Vehicle", "PlanOutcome", "trips_for", "free_flow", "free_flow_times", "throughput_vps",
           "staged_warnings", "zone_deadlines", "better", "run_plans"]


@dataclass(frozen=True)
class Vehicle:
    """One evacuating vehicle before it has a departure time.

    Attributes
    ----------
    id
        Vehicle id.
    zone
        Its zone.
    origin
        The link it enters the network on.
    persons
        People in it.
    """

    id: str
    zone: str
    origin: str
    persons: float


@dataclass
class PlanOutcome:
    """One plan and what happened.

    Attributes
    ----------
    name
        ``simultaneous``, ``trigger``, ``staged`` or ``free_flow``.
    warn_s
        Zone id -> warning time, s since the reference time.
    trips
        The vehicles with their departures.
    result
        The simulation (statuses, times, road load).
    """

    name: str
    warn_s: dict[str, float]
    trips: list[Trip]
    result: SimResult

    def persons(self, status: str) -> float:
        """People in vehicles of ``status`` (``safe``, ``caught``, ``travelling``)."""
        return float(sum(t.persons for t in self.trips if self.result.status.get(t.id) == status))

    @property
    def clearance_s(self) -> float:
        """When the last vehicle that got out entered its shelter, s (``inf`` while some are
        still travelling; NaN when none got out)."""
        if any(s == "travelling" for s in self.result.status.values()):
            return math.inf
        return max(self.result.safe_s.values(), default=math.nan)


def trips_for(vehicles: Sequence[Vehicle], warn_s: Mapping[str, float], curve: Curve,
              mean_delay_s: float) -> list[Trip]:
    """Departures of every vehicle: its zone's warning plus the departure curve's delays.

    Parameters
    ----------
    vehicles
        The vehicles.
    warn_s
        Zone id -> warning time, s.
    curve, mean_delay_s
        The departure-time curve (:mod:`geofire.evacuation.departure`).

    Returns
    -------
    list of Trip
    """
    by_zone: dict[str, list[Vehicle]] = {}
    for v in vehicles:
        by_zone.setdefault(v.zone, []).append(v)
    out: list[Trip] = []
    for z, vs in by_zone.items():
        delays = departure_delays(curve, len(vs), mean_delay_s)
        out.extend(Trip(v.id, z, v.origin, float(warn_s[z] + d), v.persons) for v, d in zip(vs, delays, strict=True))
    return out


def free_flow_times(net: SimNetwork, sinks: Sequence[SinkSpec]) -> dict[str, float]:
    """Free-flow travel time from the end of every link to the nearest shelter, s.

    Parameters
    ----------
    net
        The network.
    sinks
        The shelters.

    Returns
    -------
    dict
        Link id -> time from its downstream node to the nearest shelter plus its own travel
        time (``inf`` where no shelter is reachable).
    """
    from scipy.sparse import csr_matrix
    from scipy.sparse.csgraph import dijkstra

    ids = {n: i for i, n in enumerate(net.nodes)}
    n = len(ids)
    u = np.array([ids[ln.u] for ln in net.links], dtype=np.int64)
    v = np.array([ids[ln.v] for ln in net.links], dtype=np.int64)
    w = np.array([ln.length_m / ln.speed_mps for ln in net.links]) + 1e-6
    # reversed graph: distances from the shelters against the driving direction
    g = csr_matrix((w, (v, u)), shape=(n, n))
    src = sorted({ids[s.node] for s in sinks if s.node in ids})
    if not src:
        return {ln.id: math.inf for ln in net.links}
    d = dijkstra(g, directed=True, indices=src, min_only=True)
    return {ln.id: float(d[ids[ln.v]] + w[i]) for i, ln in enumerate(net.links)}


def free_flow(trips: Sequence[Trip], to_shelter_s: Mapping[str, float]) -> SimResult:
    """The free-flow plan: every vehicle alone on empty roads, no fire on the way.

    Parameters
    ----------
    trips
        The vehicles with their departures.
    to_shelter_s
        Link id -> free-flow time to the nearest shelter (:func:`free_flow_times`).

    Returns
    -------
    SimResult
        ``safe`` at ``depart + time``; ``travelling`` where no shelter is reachable.
    """
    res = SimResult()
    for t in trips:
        tt = to_shelter_s.get(t.origin, math.inf)
        res.status[t.id] = "safe" if math.isfinite(tt) else "travelling"
        if math.isfinite(tt):
            res.safe_s[t.id] = t.depart_s + tt
    return res


def zone_deadlines(vehicles: Sequence[Vehicle], close_s: Mapping[str, float],
                   to_shelter_s: Mapping[str, float]) -> dict[str, float]:
    """The latest departure of each zone before its first road closes (step 1), s.

    Parameters
    ----------
    vehicles
        The vehicles.
    close_s
        Link id -> closing time (fire arrival - margin), s.
    to_shelter_s
        Link id -> free-flow time to the nearest shelter, s.

    Returns
    -------
    dict
        Zone id -> deadline (``inf``: the fire never reaches its roads).
    """
    out: dict[str, float] = {}
    for v in vehicles:
        d = close_s.get(v.origin, math.inf) - to_shelter_s.get(v.origin, 0.0)
        out[v.zone] = min(out.get(v.zone, math.inf), d)
    return out


def throughput_vps(result: SimResult, window_s: float = 600.0) -> float:
    """The busiest arrival rate at the shelters over ``window_s`` (step 2), vehicles/s.

    Parameters
    ----------
    result
        A simulation.
    window_s
        Window length, s.

    Returns
    -------
    float
        0 when nobody arrived.
    """
    t = np.sort(np.array(list(result.safe_s.values()), float))
    if t.size == 0:
        return 0.0
    j = np.searchsorted(t, t + window_s, side="right")
    return float((j - np.arange(t.size)).max() / window_s)


def staged_warnings(vehicles: Sequence[Vehicle], deadlines: Mapping[str, float], throughput: float, t0: float,
                    mean_delay_s: float, gap_factor: float = 1.0) -> dict[str, float]:
    """Warning times of the staged plan (step 3).

    Parameters
    ----------
    vehicles
        The vehicles (their zones and counts).
    deadlines
        Zone id -> deadline, s (:func:`zone_deadlines`).
    throughput
        Network throughput, vehicles/s (:func:`throughput_vps`).
    t0
        Earliest warning, s.
    mean_delay_s
        Mean departure delay after the warning, s.
    gap_factor
        Scales the gaps between zones (step 4 halves them).

    Returns
    -------
    dict
        Zone id -> warning time, s.
    """
    count: dict[str, int] = {}
    for v in vehicles:
        count[v.zone] = count.get(v.zone, 0) + 1
    order = sorted(count, key=lambda z: (deadlines.get(z, math.inf), -count[z], z))
    out: dict[str, float] = {}
    before = 0
    for z in order:
        paced = t0 + gap_factor * before / throughput if throughput > 0 else t0
        latest = deadlines.get(z, math.inf) - count[z] / max(throughput, 1e-9) - 2.0 * mean_delay_s
        out[z] = max(t0, min(paced, latest))
        before += count[z]
    return out


def better(a: PlanOutcome, b: PlanOutcome) -> bool:
    """``a`` is better than ``b``: fewer people caught, then fewer still travelling, then an
    earlier clearance.

    Parameters
    ----------
    a, b
        Two simulated plans.

    Returns
    -------
    bool
    """
    def key(p: PlanOutcome) -> tuple[float, float, float]:
        c = p.clearance_s
        return (round(p.persons("caught"), 6), round(p.persons("travelling"), 6), c if math.isfinite(c) else 1e18)

    return key(a) < key(b)


def run_plans(vehicles: Sequence[Vehicle], sim: Callable[[list[Trip]], SimResult], *, t0: float, curve: Curve,
              mean_delay_s: float, close_s: Mapping[str, float], to_shelter_s: Mapping[str, float],
              trigger_s: Mapping[str, float] | None = None,
              progress: Callable[[str], None] | None = None) -> tuple[list[PlanOutcome], str, dict[str, str]]:
    """Simulate the plans and pick the recommended one.

    Parameters
    ----------
    vehicles
        The vehicles.
    sim
        Runs the traffic simulation of a list of trips.
    t0
        Warning time of the simultaneous plan (earliest warning of all), s.
    curve, mean_delay_s
        The departure-time curve.
    close_s, to_shelter_s
        Per link: closing time and free-flow time to a shelter, s.
    trigger_s
        Zone id -> trigger-based warning, s, or None (no trigger plan).
    progress
        Called with one-line messages.

    Returns
    -------
    plans : list of PlanOutcome
        ``simultaneous``, ``trigger`` (with ``trigger_s``), ``staged``, ``free_flow``.
    recommended : str
        The name of the best simulated plan (:func:`better`).
    failed : dict
        Plan name -> why its simulation failed (``trigger`` or ``staged``; those plans are left
        out of ``plans``).

    Raises
    ------
    geofire.evacuation.simulate.SimulationError
        The simultaneous plan (the reference of the others) could not be simulated.
    """
    say = progress or (lambda _m: None)
    zones = sorted({v.zone for v in vehicles})
    plans: list[PlanOutcome] = []

    def run(name: str, warn: dict[str, float]) -> PlanOutcome:
        trips = trips_for(vehicles, warn, curve, mean_delay_s)
        say(f"simulating the {name} plan ({len(trips)} vehicles)")
        p = PlanOutcome(name, warn, trips, sim(trips))
        c = p.result.counts
        say(f"  {name}: {c['safe']} safe, {c['caught']} caught, {c['travelling']} still travelling "
            f"({p.result.wall_s:.1f} s)")
        return p

    failed: dict[str, str] = {}

    def attempt(name: str, warn: dict[str, float]) -> PlanOutcome | None:
        try:
            return run(name, warn)
        except SimulationError as exc:
            say(f"  {name}: the simulation failed: {exc}")
            failed[name] = str(exc)
            return None

    simultaneous = run("simultaneous", dict.fromkeys(zones, t0))
    plans.append(simultaneous)
    if trigger_s is not None:
        trig = attempt("trigger", {z: float(trigger_s[z]) for z in zones})
        if trig is not None:
            plans.append(trig)
    deadlines = zone_deadlines(vehicles, close_s, to_shelter_s)
    cap = throughput_vps(simultaneous.result)
    staged = attempt("staged", staged_warnings(vehicles, deadlines, cap, t0, mean_delay_s))
    if staged is not None and better(simultaneous, staged):
        tighter = attempt("staged", staged_warnings(vehicles, deadlines, cap, t0, mean_delay_s, gap_factor=0.5))
        failed.pop("staged", None)
        staged = tighter if tighter is not None and better(tighter, staged) else staged
    if staged is not None:
        plans.append(staged)
    simulated = list(plans)
    ff_trips = trips_for(vehicles, dict.fromkeys(zones, t0), curve, mean_delay_s)
    plans.append(PlanOutcome("free_flow", dict.fromkeys(zones, t0), ff_trips, free_flow(ff_trips, to_shelter_s)))
    best = simulated[0]
    for p in simulated[1:]:
        if better(p, best):
            best = p
    return plans, best.name, failed
