"""One traffic simulation of an evacuation against the fire, run by Eclipse SUMO (libsumo).

The road network, the vehicles and the fire's closing times are plain data
(:class:`SimNetwork`, :class:`Trip`, :class:`TrafficParams`); :func:`simulate` writes them as
SUMO plain XML, builds the network with ``netconvert``, and steps the simulation in-process
with ``libsumo``:

* every vehicle drives to the nearest *open* shelter by current travel time. The routes come
  from this module, not from SUMO's rerouting device: one backward shortest-path search from the
  open shelters per re-planning period gives every road's best next road for all vehicles at
  once (:mod:`geofire.evacuation.replan`; SUMO's device searched once per vehicle and re-plan,
  three quarters of the simulation's time with 10 000 vehicles). A vehicle gets its route when
  it leaves, a new one every ``reroute_period_s`` when the path from its road has changed, and
  at once after a road or a shelter closes; SUMO drives it (car following, lane changes,
  junctions);
* a road **closes** at its fire arrival minus the safety margin: a SUMO rerouter closes it to
  cars (``closingReroute``), so no vehicle enters it any more; the routes are re-planned round
  it one step before (a vehicle with no way round waits at the closed road);
* a vehicle still **on** a road when the fire reaches it, or still waiting at home / at the
  entry of its first road when the fire reaches that road, is counted **caught** and taken out
  of the simulation; so is a vehicle whose own road has closed before it leaves (it departs
  inside the safety margin of the fire);
* a shelter with a capacity closes its entry once that many vehicles have arrived;
* a vehicle whose departure comes when no open road leads from its home to any open shelter
  (the fire has closed every way out) is **held** at home, never handed to SUMO: it stays
  ``travelling`` until the fire reaches its road, then it is caught there. The way out is
  searched on SUMO's own connections (a turn the network does not build is no way), when a
  vehicle becomes due and again, for those still waiting to enter the network, after every
  closure.

Every vehicle ends ``safe`` (entered a shelter), ``caught`` or ``travelling`` (still on the road
or not yet able to enter it at the end of the simulated window): nothing is lost
(:attr:`SimResult.counts`).

SUMO: Lopez et al. (2018), "Microscopic Traffic Simulation using SUMO", IEEE ITSC 2018,
doi:10.1109/ITSC.2018.8569938. Car following: Krauss (1998), DLR report 98-08. The lane
capacity this gives is ``1 / (tau + (length + min_gap) / v)`` vehicles per second
(:func:`lane_capacity_vps`).
"""

from __future__ import annotations

import logging
import math
import os
import subprocess
import tempfile
import time
import xml.etree.ElementTree as ET
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any
from xml.sax.saxutils import quoteattr

import numpy as np

from geofire.errors import GeofireError, InputDataError

__all__ = ["SimLink", "SimNetwork", "Trip", "SinkSpec", "TrafficParams", "SimResult", "LoadRow",
           "SimulationError", "simulate", "lane_capacity_vps", "closing_times_stepped", "SINK_PREFIX"]

log = logging.getLogger(__name__)

#: Edge-id prefix of the connector from a shelter's node into its sink (one per shelter).
SINK_PREFIX = "shelter:"
_VCLASS = "passenger"
_VTYPE = "car"
#: Length (m) and speed (m/s) of the connector from a shelter's node into its sink: faster than
#: any road, so nobody brakes into it and a shelter's entry is never the bottleneck (at 10 m/s it
#: was: a lane at 10 m/s carries 0.43 vehicles/s, one at 20 m/s 0.51)
_SINK_LENGTH_M, _SINK_SPEED_MPS = 100.0, 40.0
#: End of a closure (they are for good), s.
_FOREVER_S = 1.0e9


class SimulationError(GeofireError, RuntimeError):
    """The traffic simulator failed (its process ended without a result)."""


@dataclass(frozen=True)
class SimLink:
    """One directed road of the simulator's network.

    Attributes
    ----------
    id
        Edge id (unique, no spaces).
    u, v
        From / to node ids.
    length_m
        Length, m.
    speed_mps
        Free-flow speed, m/s.
    lanes
        Lanes in this direction.
    shape
        Vertices (x, y) in the map CRS from ``u`` to ``v``, or empty for a straight line.
    close_s
        When the road closes to new vehicles (fire arrival - safety margin), s since the
        reference time; ``inf`` = never.
    burn_s
        When the fire reaches it (vehicles on it then are caught), s; ``inf`` = never.
    """

    id: str
    u: str
    v: str
    length_m: float
    speed_mps: float
    lanes: int = 1
    shape: tuple[tuple[float, float], ...] = ()
    close_s: float = math.inf
    burn_s: float = math.inf


@dataclass(frozen=True)
class SinkSpec:
    """A shelter as a destination of the simulation.

    Attributes
    ----------
    id
        Shelter id.
    node
        The network node the shelter is reached at.
    capacity_vehicles
        Vehicles it takes (None: no limit).
    """

    id: str
    node: str
    capacity_vehicles: int | None = None


@dataclass(frozen=True)
class SimNetwork:
    """Nodes (id -> (x, y) in metres) and directed links of the simulator."""

    nodes: dict[str, tuple[float, float]]
    links: tuple[SimLink, ...]


@dataclass(frozen=True)
class Trip:
    """One vehicle's evacuation trip.

    Attributes
    ----------
    id
        Vehicle id (unique).
    zone
        The zone it belongs to.
    origin
        The link it enters the network on (id of a :class:`SimLink`).
    depart_s
        Departure time, s since the reference time.
    persons
        People in the vehicle.
    """

    id: str
    zone: str
    origin: str
    depart_s: float
    persons: float = 1.0


@dataclass(frozen=True)
class TrafficParams:
    """The driver and simulation parameters (``docs/evacuation.md`` gives their sources).

    Attributes
    ----------
    headway_s
        Desired time headway ``tau`` of the Krauss car-following model, s. With 1.6 s a lane
        at 100 km/h carries about 1900 veh/h, the base capacity of HCM 2016 (ch. 12).
    vehicle_length_m, min_gap_m
        Vehicle length and standstill gap, m (SUMO defaults): jam spacing 7.5 m.
    sigma
        Krauss driver imperfection (0 = deterministic driving, SUMO's default is 0.5).
    reroute_period_s
        How often the vehicles re-plan their way to the nearest open shelter on the current
        travel times, s (at once, whatever the period, after a road or a shelter closes). All
        vehicles re-plan on the same shortest-path tree (:mod:`geofire.evacuation.replan`): one
        search per period, not one per vehicle.
    end_s
        End of the simulated window, s since the reference time.
    load_interval_s
        Time step of the road-load statistics (``road_load`` layer), s.
    seed
        SUMO's random seed.
    route_noise
        Each vehicle scales the travel time of each road it may turn into by its own fixed
        random factor in ``[1, route_noise]`` (SUMO's ``--weights.random-factor`` draws one per
        road and search): drivers spread over routes of nearly the same time instead of all
        taking one (1 = every vehicle takes the shortest path).
    speed_sample_s, speed_window_s
        The travel times the vehicles re-plan on: each road's mean speed (of the vehicles on it;
        free-flow when empty) sampled every ``speed_sample_s`` and averaged over the last
        ``speed_window_s``, s.
    closure_step_s
        Roads close at their closing time rounded down to a multiple of this, s (at most this
        early, never late): the roads closing in one step share one SUMO rerouter, which keeps
        the simulator's memory linear in the network (:func:`closing_times_stepped`).
    step_s
        Simulation time step, s (0.5 s: with 1 s the discrete headways lose about 8 % of the
        lane capacity at 72 km/h).
    """

    headway_s: float = 1.6
    vehicle_length_m: float = 5.0
    min_gap_m: float = 2.5
    sigma: float = 0.0
    reroute_period_s: float = 60.0
    end_s: float = 6 * 3600.0
    load_interval_s: float = 300.0
    seed: int = 0
    step_s: float = 0.5
    route_noise: float = 1.2
    closure_step_s: float = 60.0
    speed_sample_s: float = 10.0
    speed_window_s: float = 180.0


def lane_capacity_vps(speed_mps: float, p: TrafficParams) -> float:
    """Capacity of one lane under the Krauss model at free-flow speed, vehicles per second.

    Parameters
    ----------
    speed_mps
        Free-flow speed, m/s.
    p
        The traffic parameters (headway, vehicle length, gap).

    Returns
    -------
    float
        ``1 / (tau + (length + min_gap) / v)``: one vehicle per headway plus the time its own
        length and gap take to pass.
    """
    return 1.0 / (p.headway_s + (p.vehicle_length_m + p.min_gap_m) / max(speed_mps, 0.1))


@dataclass(frozen=True)
class LoadRow:
    """Traffic on one road over one interval (SUMO edge data).

    Attributes
    ----------
    link
        Link id.
    t0_s, t1_s
        The interval, s since the reference time.
    vehicles
        Mean number of vehicles on it.
    speed_mps
        Mean speed of the vehicles on it, m/s.
    queue
        Mean number of halting vehicles (speed < 0.1 m/s).
    entered
        Vehicles that entered it in the interval.
    """

    link: str
    t0_s: float
    t1_s: float
    vehicles: float
    speed_mps: float
    queue: float
    entered: int


@dataclass
class SimResult:
    """What happened to every vehicle, and the traffic on the roads.

    Attributes
    ----------
    status
        Vehicle id -> ``safe``, ``caught`` or ``travelling``.
    safe_s
        Vehicle id -> time it entered its shelter, s.
    shelter
        Vehicle id -> shelter id (safe vehicles).
    caught
        Vehicle id -> (time, link id) where the fire reached it.
    road_load
        Per road and interval (only roads with traffic).
    shelter_full_s
        Shelter id -> time it filled up (its entry closed).
    closed_links
        Links closed by the fire during the window.
    held
        Vehicles held at home because no open road led to any open shelter when they were due
        to leave (counted ``travelling`` or, once their road burned, ``caught``).
    wall_s
        Wall time of the simulation (network build included), s.
    """

    status: dict[str, str] = field(default_factory=dict)
    safe_s: dict[str, float] = field(default_factory=dict)
    shelter: dict[str, str] = field(default_factory=dict)
    caught: dict[str, tuple[float, str]] = field(default_factory=dict)
    road_load: list[LoadRow] = field(default_factory=list)
    shelter_full_s: dict[str, float] = field(default_factory=dict)
    closed_links: int = 0
    held: int = 0
    wall_s: float = 0.0

    @property
    def counts(self) -> dict[str, int]:
        """Vehicles per status (``safe + caught + travelling`` = every vehicle)."""
        out = {"safe": 0, "caught": 0, "travelling": 0}
        for s in self.status.values():
            out[s] += 1
        return out


#: what importing the ``sumo`` package rewrites in the process environment
_PROJ_VARS = ("PROJ_LIB", "PROJ_DATA")


def _sumo_home() -> Path:
    # importing sumo points PROJ_LIB / PROJ_DATA at SUMO's own proj.db for the whole process;
    # GDAL, pyproj and the QGIS that prints the map sheet (a child process) would then read a
    # database of another PROJ version and lose every CRS: put them back
    saved = {k: os.environ.get(k) for k in _PROJ_VARS}
    try:
        import sumo
    except ImportError as exc:  # pragma: no cover - a broken install
        raise InputDataError("evacuation needs Eclipse SUMO: pip install eclipse-sumo libsumo") from exc
    finally:
        for k, v in saved.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v
    return Path(sumo.SUMO_HOME)


def _shape(link: SimLink) -> str:
    return " ".join(f"{x:.2f},{y:.2f}" for x, y in link.shape)


def _entry_lanes(net: SimNetwork, sink: SinkSpec) -> int:
    """Lanes of a shelter's entry: as many as the roads into its node bring (at least 3)."""
    return max(3, sum(max(1, int(ln.lanes)) for ln in net.links if ln.v == sink.node))


def _write_plain(d: Path, net: SimNetwork, sinks: Sequence[SinkSpec]) -> None:
    """Nodes and edges (with the shelter connectors) as SUMO plain XML."""
    with open(d / "net.nod.xml", "w") as f:
        f.write("<nodes>\n")
        at_shelter = {s.node for s in sinks}
        for nid, (x, y) in net.nodes.items():
            # a shelter's node is no merge: the roads into it deliver their flow into the shelter
            kind = "unregulated" if nid in at_shelter else "priority"
            f.write(f'  <node id={quoteattr(nid)} x="{x:.2f}" y="{y:.2f}" type="{kind}"/>\n')
        for s in sinks:
            x, y = net.nodes[s.node]
            f.write(f'  <node id={quoteattr(SINK_PREFIX + s.id + ":end")} x="{x + 5:.2f}" y="{y + 5:.2f}"/>\n')
        f.write("</nodes>\n")
    with open(d / "net.edg.xml", "w") as f:
        f.write("<edges>\n")
        for ln in net.links:
            shape = f' shape="{_shape(ln)}"' if len(ln.shape) >= 2 else ""
            f.write(f'  <edge id={quoteattr(ln.id)} from={quoteattr(ln.u)} to={quoteattr(ln.v)} '
                    f'numLanes="{max(1, int(ln.lanes))}" speed="{ln.speed_mps:.3f}" '
                    f'length="{max(ln.length_m, 0.1):.2f}"{shape}/>\n')
        for s in sinks:
            f.write(f'  <edge id={quoteattr(SINK_PREFIX + s.id)} from={quoteattr(s.node)} '
                    f'to={quoteattr(SINK_PREFIX + s.id + ":end")} numLanes="{_entry_lanes(net, s)}" '
                    f'speed="{_SINK_SPEED_MPS:g}" length="{_SINK_LENGTH_M:g}"/>\n')
        f.write("</edges>\n")


#: Built networks of this process by the digest of their plain XML: the plans of one run share
#: one road network, built once.
_BUILT: dict[str, Path] = {}


def _netconvert(d: Path) -> None:
    """``net.net.xml`` from the plain XML in ``d`` (built once per network and process)."""
    import atexit
    import hashlib
    import shutil

    digest = hashlib.sha256()
    for name in ("net.nod.xml", "net.edg.xml"):
        digest.update((d / name).read_bytes())
    key = digest.hexdigest()
    built = _BUILT.get(key)
    if built is not None and built.exists():
        shutil.copyfile(built, d / "net.net.xml")
        return
    _build_net(d)
    keep = Path(tempfile.mkdtemp(prefix="geofire-sumo-net-"))
    atexit.register(shutil.rmtree, keep, True)
    _BUILT[key] = keep / "net.net.xml"
    shutil.copyfile(d / "net.net.xml", _BUILT[key])


def _build_net(d: Path) -> None:
    exe = _sumo_home() / "bin" / "netconvert"
    cmd = [str(exe), "--node-files", str(d / "net.nod.xml"), "--edge-files", str(d / "net.edg.xml"),
           "--output-file", str(d / "net.net.xml"), "--no-internal-links", "true", "--no-turnarounds", "false",
           "--offset.disable-normalization", "true", "--geometry.remove", "false", "--junctions.join", "false",
           "--tls.guess", "false", "--no-warnings", "true", "--junctions.corner-detail", "0",
           # a driver can turn back anywhere on a road, not only at junctions (the way ahead may burn)
           "--no-turnarounds.geometry", "false",
           "--default.junctions.radius", "0", "--check-lane-foes.all", "false"]
    r = subprocess.run(cmd, capture_output=True, text=True)
    if r.returncode != 0:
        raise InputDataError(f"evacuation: SUMO netconvert could not build the road network: {r.stderr.strip()[-800:]}")


def closing_times_stepped(net: SimNetwork, step_s: float) -> SimNetwork:
    """``net`` with every road's closing time rounded down to a multiple of ``step_s``.

    Roads close at most ``step_s`` early, never late. All roads closing in one step share one
    SUMO rerouter (:func:`_write_closures`): SUMO keeps a table the size of the network for each
    rerouter, so one rerouter per road grows memory with the square of the network (4.8 GB for
    33 560 roads), one per step with the network and the simulated window only.

    Parameters
    ----------
    net
        The simulator network.
    step_s
        The closing-time step, s (0 or less: times unchanged).

    Returns
    -------
    SimNetwork
        The same nodes, the links with their stepped closing times.
    """
    if step_s <= 0:
        return net
    links = tuple(replace(ln, close_s=math.floor(ln.close_s / step_s) * step_s) if math.isfinite(ln.close_s)
                  else ln for ln in net.links)
    return replace(net, links=links)


def _write_closures(d: Path, net: SimNetwork) -> None:
    """``closures.add.xml``: SUMO rerouters closing the roads to cars from their closing times
    on (``closingReroute``), one rerouter per closing time: no vehicle enters a closed road. The
    stepping loop re-plans every route round a road one step before it closes; a vehicle whose
    route still leads over it when it enters a road into it (one with no other way) is re-routed
    by SUMO's own router, or waits.

    SUMO's own closures rather than lane permissions changed over TraCI: SUMO 1.28 crashes (a
    segmentation fault inside the step) one step after lanes are closed that way under heavy
    traffic; its rerouters close the same roads without it.
    """
    into: dict[str, list[str]] = {}
    for ln in net.links:
        into.setdefault(ln.v, []).append(ln.id)
    at: dict[float, list[SimLink]] = {}
    for ln in net.links:
        if ln.close_s < _FOREVER_S:  # never closes (or after any simulation ends): no rerouter
            at.setdefault(max(ln.close_s, 0.0), []).append(ln)
    with open(d / "closures.add.xml", "w") as f:
        f.write("<additional>\n")
        for k, (t, closing) in enumerate(sorted(at.items())):
            trigger = " ".join(dict.fromkeys(e for ln in closing for e in (ln.id, *into.get(ln.u, []))))
            f.write(f'  <rerouter id="close{k}" edges={quoteattr(trigger)}>'
                    f'<interval begin="{t:.2f}" end="{_FOREVER_S:.0f}">')
            f.writelines(f'<closingReroute id={quoteattr(ln.id)} disallow="{_VCLASS}"/>' for ln in closing)
            f.write("</interval></rerouter>\n")
        f.write("</additional>\n")


def _write_demand(d: Path, p: TrafficParams) -> None:
    """The vehicle type and the road-load statistics; the vehicles are added as they leave."""
    with open(d / "types.rou.xml", "w") as f:
        f.write(f'<routes>\n  <vType id="{_VTYPE}" vClass="{_VCLASS}" tau="{p.headway_s}" '
                f'length="{p.vehicle_length_m}" minGap="{p.min_gap_m}" sigma="{p.sigma}" speedFactor="1" '
                'speedDev="0"/>\n</routes>\n')
    with open(d / "edgedata.add.xml", "w") as f:
        f.write(f'<additional>\n  <edgeData id="load" period="{p.load_interval_s:g}" file="edgedata.xml" '
                'excludeEmpty="true" withInternal="false"/>\n</additional>\n')


class _Run:
    """The stepping loop: departures, re-planning, closures, caught vehicles, shelter capacities.

    Every vehicle drives a route to the nearest open shelter entry that this loop gives it from
    one shared shortest-path tree (:class:`geofire.evacuation.replan.ShelterTree`) on the current
    travel times: when it leaves, every ``reroute_period_s`` after (when its route changed) and
    at once after a road or a shelter closes. A closure is applied one step before SUMO's
    rerouter closes the road, so no route still leads over it when it closes (the rerouter
    re-routes only vehicles whose route contains a closed road).
    """

    def __init__(self, traci: Any, net: SimNetwork, trips: Sequence[Trip], sinks: Sequence[SinkSpec],
                 connections: Sequence[tuple[str, str]], p: TrafficParams) -> None:
        from geofire.evacuation.replan import EdgeSpeeds, ShelterTree

        self.t = traci
        self.p = p
        self.step_s = p.step_s
        close_of = {ln.id: ln.close_s for ln in net.links}
        # vehicles whose own road is closed by the fire before they leave are caught at home
        # and never loaded; the others are added to SUMO when they are due
        self.due = sorted((t.depart_s, t.id) for t in trips if close_of[t.origin] > t.depart_s)
        self.depart_s = {t.id: t.depart_s for t in trips}
        self.di = 0
        self.held: set[str] = set()
        # the roads (and shelter entries) of SUMO's network and its connections (a turn the
        # network does not build is no way)
        edges = [ln.id for ln in net.links] + [SINK_PREFIX + s.id for s in sinks]
        self.edge_index = {e: i for i, e in enumerate(edges)}
        self.edge_names = np.array(edges, dtype=object)
        pairs = [(self.edge_index[a], self.edge_index[b]) for a, b in connections
                 if a in self.edge_index and b in self.edge_index]
        conn_from = np.array([a for a, _ in pairs], dtype=np.int64)
        conn_to = np.array([b for _, b in pairs], dtype=np.int64)
        self.open = np.ones(len(edges), dtype=bool)
        sink_edges = np.array([self.edge_index[SINK_PREFIX + s.id] for s in sinks], dtype=np.int64)
        self.length_m = np.array([max(ln.length_m, 0.1) for ln in net.links] + [_SINK_LENGTH_M] * len(sinks))
        free = np.array([ln.speed_mps for ln in net.links] + [_SINK_SPEED_MPS] * len(sinks))
        self.tree = ShelterTree(conn_from, conn_to, len(edges), sink_edges)
        self.speeds = EdgeSpeeds(free, max(1, round(p.speed_window_s / p.speed_sample_s)))
        self.reach: np.ndarray | None = None  # recomputed after a closure
        self._asked: tuple[float, list[tuple[str, int, float]]] | None = None  # the last _on_road
        self.next_replan = 0.0
        self.next_sample = p.speed_sample_s
        # each vehicle's own random factors per road (its route choice among near-equal ones)
        self.key = {t.id: i + (int(p.seed) << 32) for i, t in enumerate(trips)}
        self.route_of: dict[str, np.ndarray] = {}  # the route each vehicle was last given
        self.res = SimResult()
        self.close = sorted((ln.close_s, ln.id) for ln in net.links if math.isfinite(ln.close_s))
        self.burn = sorted((ln.burn_s, ln.id) for ln in net.links if math.isfinite(ln.burn_s))
        self.burn_of = {ln.id: ln.burn_s for ln in net.links}
        self.origin = {t.id: t.origin for t in trips}
        self.ci = self.bi = 0
        self.sinks = {SINK_PREFIX + s.id: s for s in sinks}
        self.entry_lanes = {SINK_PREFIX + s.id: _entry_lanes(net, s) for s in sinks}
        self.arrived_at: dict[str, int] = {s.id: 0 for s in sinks}
        self.departed: set[str] = set()  # left home: on the road, safe or caught there
        self.res.status = {t.id: "travelling" for t in trips}
        for t in trips:
            if close_of[t.origin] <= t.depart_s:
                self.res.status[t.id] = "caught"
                self.res.caught[t.id] = (t.depart_s, t.origin)

    def _close_lanes(self, edge: str, lanes: int) -> None:
        for i in range(lanes):
            self.t.lane.setDisallowed(f"{edge}_{i}", [_VCLASS])

    def _replan(self) -> None:
        """A new tree on the current travel times and open roads; a new route for every vehicle
        whose route from its road has changed (on the road, or waiting to enter its first road)."""
        t = self.t
        self.tree.update(self.length_m / self.speeds.speed(), self.open)
        self.reach = self.tree.reachable()
        vehicles: list[str] = []
        roads: list[int] = []
        for v, i, _ in self._on_road():
            if self.res.status.get(v) == "travelling":
                vehicles.append(v)
                roads.append(i)
        for v in t.simulation.getPendingVehicles():
            if v in self.route_of and self.res.status.get(v) == "travelling":
                vehicles.append(v)
                roads.append(self.edge_index[self.origin[v]])
        road = np.array(roads, dtype=np.int64)
        go = np.flatnonzero(self.tree.onward()[road] & ~self.tree.is_entry[road]) if road.size else road
        if not go.size:
            return
        keys = np.array([self.key[vehicles[k]] for k in go], dtype=np.int64)
        for k, route in zip(go, self.tree.routes(keys, road[go], self.p.route_noise), strict=True):
            v = vehicles[k]
            old = self.route_of.get(v)
            if old is not None:
                at = np.flatnonzero(old == route[0])
                if at.size and np.array_equal(old[at[0]:], route):
                    continue
            try:
                t.vehicle.setRoute(v, self.edge_names[route].tolist())
            except Exception:  # noqa: BLE001 - left the network within this step
                log.debug("vehicle %s not re-routed", v)
                continue
            self.route_of[v] = route

    def _on_road(self) -> list[tuple[str, int, float]]:
        """Every vehicle on a road now: its id, road index and speed (m/s).

        Asked when needed (every few seconds; once a step however often it is needed in it), not
        subscribed: libsumo evaluates a subscription after every step, for every vehicle."""
        t = self.t
        now = t.simulation.getTime()
        if self._asked is not None and self._asked[0] == now:  # sampled and re-planned in one step
            return self._asked[1]
        out = []
        for v in t.vehicle.getIDList():
            i = self.edge_index.get(t.vehicle.getRoadID(v))
            if i is not None:
                out.append((v, i, t.vehicle.getSpeed(v)))
        self._asked = (now, out)
        return out

    def _sample_speeds(self) -> None:
        roads: list[int] = []
        speeds: list[float] = []
        for _, i, speed in self._on_road():
            roads.append(i)
            speeds.append(speed)
        self.speeds.sample(np.array(roads, dtype=np.int64), np.array(speeds, dtype=np.float64))

    def _way_out(self, edge: str) -> bool:
        """``edge`` is open and SUMO's connections lead from it over open roads to an open shelter."""
        if self.reach is None:
            self._replan()
        assert self.reach is not None
        i = self.edge_index[edge]
        return bool(self.open[i] and self.reach[i])

    def _closed(self, edge: str) -> None:
        """``edge`` (a road or a shelter's entry) has closed: the tree is to be recomputed."""
        self.open[self.edge_index[edge]] = False
        self.reach = None

    def _depart(self, vehicles: list[str], now: float) -> None:
        """Hand ``vehicles`` to SUMO, each on its route from its first road (their way out was
        checked)."""
        t = self.t
        keys = np.array([self.key[v] for v in vehicles], dtype=np.int64)
        roads = np.array([self.edge_index[self.origin[v]] for v in vehicles], dtype=np.int64)
        for v, route in zip(vehicles, self.tree.routes(keys, roads, self.p.route_noise), strict=True):
            t.route.add(f"r{v}", self.edge_names[route].tolist())
            t.vehicle.add(v, f"r{v}", typeID=_VTYPE, depart=f"{max(self.depart_s[v], now):.3f}",
                          departLane="best", departSpeed="max")
            self.route_of[v] = route

    def hold_cut_off(self, now: float, closed: bool) -> None:
        """Hand the vehicles due before the next step to SUMO, or hold them at home when no way
        out is open; after a closure, take those waiting to enter the network off it if theirs
        has gone.

        Parameters
        ----------
        now
            Current simulation time, s.
        closed
            Roads or shelters closed since the last call: re-check the vehicles still waiting
            to enter the network.
        """
        check: list[str] = []
        if closed:  # due, not yet on the road (the insertion queue)
            check += self.t.simulation.getPendingVehicles()
        for v in check:
            if v in self.held or self.res.status.get(v) != "travelling":
                continue
            if not self._way_out(self.origin[v]):
                self._hold(v)
                try:
                    self.t.vehicle.remove(v)
                except Exception:  # noqa: BLE001 - gone meanwhile
                    log.debug("vehicle %s not in the simulation", v)
        leaving: list[str] = []
        while self.di < len(self.due) and self.due[self.di][0] <= now + self.step_s:
            v = self.due[self.di][1]
            self.di += 1
            if self.res.status.get(v) != "travelling":
                continue
            if self._way_out(self.origin[v]):
                leaving.append(v)
            else:
                self._hold(v)
        if leaving:
            self._depart(leaving, now)

    def _hold(self, v: str) -> None:
        self.held.add(v)
        self.res.held += 1

    def step(self, now: float) -> None:
        """Account for the step that ended at ``now``; prepare the next one."""
        t = self.t
        newly: list[str] = []
        while self.bi < len(self.burn) and self.burn[self.bi][0] <= now:
            newly.append(self.burn[self.bi][1])
            self.bi += 1
        for e in newly:
            for v in t.edge.getLastStepVehicleIDs(e):
                self._catch(v, now, e)
        if newly:  # a vehicle waiting for its first road is caught when that road burns
            self._catch_waiting(now)
            self._catch_held(now)
        self.departed.update(t.simulation.getDepartedIDList())
        closed = self._arrivals(now)
        # roads SUMO's rerouters close in the coming step: closed here first, so that the
        # re-planning below leads nobody over them
        while self.ci < len(self.close) and self.close[self.ci][0] <= now + self.step_s:
            self._closed(self.close[self.ci][1])
            self.res.closed_links += 1
            self.ci += 1
            closed = True
        if now + 1e-9 >= self.next_sample:
            self._sample_speeds()
            self.next_sample += self.p.speed_sample_s
        if closed or now + 1e-9 >= self.next_replan:
            self._replan()
            self.next_replan = now + self.p.reroute_period_s
        self.hold_cut_off(now, closed)

    def _arrivals(self, now: float) -> bool:
        """Vehicles at a shelter are safe; a shelter that fills up closes (returns whether one did)."""
        t = self.t
        for v in t.simulation.getArrivedIDList():
            if self.res.status.get(v) == "travelling":  # passed its shelter's entry within one step
                self.res.status[v] = "safe"
                self.res.safe_s[v] = now
        closed = False
        for sink_edge, s in self.sinks.items():
            for v in t.edge.getLastStepVehicleIDs(sink_edge):
                if self.res.status.get(v) != "travelling":
                    continue
                self.res.status[v] = "safe"
                self.res.safe_s[v] = now
                self.res.shelter[v] = s.id
                self.arrived_at[s.id] += 1
                if s.capacity_vehicles is not None and self.arrived_at[s.id] >= s.capacity_vehicles \
                        and s.id not in self.res.shelter_full_s:
                    self.res.shelter_full_s[s.id] = now
                    self._close_lanes(sink_edge, self.entry_lanes[sink_edge])
                    self._closed(sink_edge)
                    closed = True
        return closed

    def _catch(self, v: str, now: float, edge: str) -> None:
        if self.res.status.get(v) != "travelling":
            return
        self.res.status[v] = "caught"
        self.res.caught[v] = (now, edge)
        try:
            self.t.vehicle.remove(v)
        except Exception:  # noqa: BLE001 - already gone
            log.debug("vehicle %s already left", v)

    def _catch_waiting(self, now: float) -> None:
        """Vehicles not yet on the road whose first road is burning are caught where they wait."""
        t = self.t
        for v in (*t.simulation.getLoadedIDList(), *t.simulation.getPendingVehicles()):
            e = self.origin.get(v)
            if e is not None and self.burn_of.get(e, math.inf) <= now:
                self._catch(v, now, e)

    def _catch_held(self, now: float) -> None:
        """Held vehicles whose road burns are caught at home."""
        for v in [v for v in self.held if self.res.status.get(v) == "travelling"]:
            e = self.origin[v]
            if self.burn_of.get(e, math.inf) <= now:
                self.res.status[v] = "caught"
                self.res.caught[v] = (now, e)

    def idle(self, end_s: float) -> bool:
        """No vehicle on the road or waiting to enter it, and none due before ``end_s``."""
        if self.t.simulation.getMinExpectedNumber() > 0:
            return False
        return self.di >= len(self.due) or self.due[self.di][0] >= end_s

    def finish(self, end_s: float) -> None:
        """Vehicles that never left whose home burns by ``end_s``: caught at home.

        They are those held at home (no way out) and those due to leave after the window's end;
        a vehicle still on the road at the end stays ``travelling`` wherever it started.
        The loop may stop before ``end_s`` once no vehicle is on the road or due: nothing else
        can happen to them then but their road burning.
        """
        for v, e in self.origin.items():
            if self.res.status[v] == "travelling" and v not in self.departed and \
                    self.burn_of.get(e, math.inf) <= end_s:
                self.res.status[v] = "caught"
                self.res.caught[v] = (self.burn_of[e], e)


def _read_connections(path: Path) -> list[tuple[str, str]]:
    """The edge-to-edge connections of a SUMO network file (the turns a vehicle can make).

    A pattern over the file rather than an XML parse (a sixth of the time on a 10 000-node
    network): netconvert writes every connection as ``<connection from=".." to=".." ...``;
    junction-internal ones (ids starting with ``:``) are left out."""
    import re
    from xml.sax.saxutils import unescape

    found = re.finditer(rb'<connection from="([^":][^"]*)" to="([^":][^"]*)"', path.read_bytes())
    return [(unescape(m.group(1).decode()), unescape(m.group(2).decode())) for m in found]


def _read_edgedata(path: Path, links: set[str]) -> list[LoadRow]:
    rows: list[LoadRow] = []
    if not path.exists():
        return rows
    for _, el in ET.iterparse(path, events=("end",)):
        if el.tag != "interval":
            continue
        t0, t1 = float(el.get("begin", 0)), float(el.get("end", 0))
        dur = max(t1 - t0, 1e-9)
        for e in el.iter("edge"):
            eid = e.get("id", "")
            if eid not in links:
                continue
            sampled = float(e.get("sampledSeconds", 0))
            if sampled <= 0:
                continue
            rows.append(LoadRow(eid, t0, t1, sampled / dur, float(e.get("speed", 0) or 0),
                                float(e.get("waitingTime", 0)) / dur, int(float(e.get("entered", 0)))))
        el.clear()
    return rows


def simulate(net: SimNetwork, trips: Sequence[Trip], sinks: Sequence[SinkSpec], params: TrafficParams, *,
             workdir: Path | None = None, progress: Callable[[str], None] | None = None) -> SimResult:
    """Simulate the evacuation of ``trips`` to ``sinks`` on ``net`` with the fire's closures.

    Parameters
    ----------
    net
        Nodes and directed links with closing and burning times.
    trips
        One per vehicle (origin link, departure time).
    sinks
        The shelters, each at a node of ``net``.
    params
        Driver and simulation parameters.
    workdir
        Folder for SUMO's files (default: a temporary one, removed afterwards).
    progress
        Called with one-line status messages.

    Returns
    -------
    SimResult
        Every vehicle's status, shelter and time; the traffic per road and interval.

    Raises
    ------
    geofire.errors.InputDataError
        No shelter, a trip starting on an unknown link, or SUMO failing to build the network.
    SimulationError
        SUMO crashed (the simulation runs in a process of its own: the caller's goes on).
    """
    if not sinks:
        raise InputDataError("evacuation: no shelter to simulate towards")
    ids = {ln.id for ln in net.links}
    bad = sorted({t.origin for t in trips} - ids)
    if bad:
        raise InputDataError(f"evacuation: trips start on unknown roads: {', '.join(bad[:5])}")
    t0 = time.perf_counter()
    net = closing_times_stepped(net, params.closure_step_s)
    # SUMO ids take no spaces, commas, quotes...: vehicles and shelters run under plain ids
    vid = {f"v{i}": t.id for i, t in enumerate(trips)}
    sid = {f"s{i}": s.id for i, s in enumerate(sinks)}
    trips = [replace(t, id=f"v{i}") for i, t in enumerate(trips)]
    sinks = [replace(s, id=f"s{i}") for i, s in enumerate(sinks)]
    with tempfile.TemporaryDirectory(prefix="geofire-sumo-") as tmp:
        d = Path(workdir) if workdir is not None else Path(tmp)
        d.mkdir(parents=True, exist_ok=True)
        _write_plain(d, net, sinks)
        _netconvert(d)
        _write_closures(d, net)
        _write_demand(d, params)
        res = _run_isolated(d, net, trips, sinks, params)
        res.road_load = _read_edgedata(d / "edgedata.xml", ids)
    res.status = {vid[k]: v for k, v in res.status.items()}
    res.safe_s = {vid[k]: v for k, v in res.safe_s.items()}
    res.shelter = {vid[k]: sid[v] for k, v in res.shelter.items()}
    res.caught = {vid[k]: v for k, v in res.caught.items()}
    res.shelter_full_s = {sid[k]: v for k, v in res.shelter_full_s.items()}
    res.wall_s = time.perf_counter() - t0
    return res


def _run_child(args: tuple[Any, ...]) -> SimResult:
    d, net, trips, sinks, p = args
    try:
        return _run(d, net, trips, sinks, p, None)
    except Exception as exc:  # noqa: BLE001 - libsumo's errors do not pickle back to the parent
        raise SimulationError(f"evacuation: SUMO stopped with an error: {type(exc).__name__}: {exc}") from None


def _run_isolated(d: Path, net: SimNetwork, trips: Sequence[Trip], sinks: Sequence[SinkSpec],
                  p: TrafficParams, target: Callable[[tuple[Any, ...]], SimResult] = _run_child) -> SimResult:
    """:func:`_run` in a fresh process: libsumo keeps one simulation per process, and a second
    start in the same process is not reliable; a crash of SUMO ends that process only and is
    raised here as :class:`SimulationError`."""
    import multiprocessing as mp
    from concurrent.futures import ProcessPoolExecutor
    from concurrent.futures.process import BrokenProcessPool

    with ProcessPoolExecutor(1, mp_context=mp.get_context("spawn")) as pool:
        try:
            return pool.submit(target, (d, net, list(trips), list(sinks), p)).result()
        except BrokenProcessPool as exc:
            raise SimulationError(
                f"evacuation: the SUMO simulation of {len(trips)} vehicles crashed (its process ended "
                f"without a result: {exc})") from exc


def _run(d: Path, net: SimNetwork, trips: Sequence[Trip], sinks: Sequence[SinkSpec], p: TrafficParams,
         progress: Callable[[str], None] | None) -> SimResult:
    import libsumo as traci

    # no rerouting device: the routes come from the loop's shared tree (_Run), SUMO drives them
    cmd = ["sumo", "-n", str(d / "net.net.xml"), "-r", str(d / "types.rou.xml"),
           "-a", f"{d / 'edgedata.add.xml'},{d / 'closures.add.xml'}",
           "--time-to-teleport", "-1", "--no-step-log", "true", "--no-warnings", "true",
           "--seed", str(int(p.seed)), "--step-length", f"{p.step_s:g}", "--end", f"{p.end_s:g}",
           "--ignore-route-errors", "true", "--collision.action", "none"]
    traci.start(cmd)
    run = _Run(traci, net, trips, sinks, _read_connections(d / "net.net.xml"), p)
    try:
        now = traci.simulation.getTime()
        run.step(now)  # the first routes, the first departures
        last_report = now
        while now < p.end_s:
            traci.simulation.step()
            now = traci.simulation.getTime()
            run.step(now)
            if run.idle(p.end_s):
                break  # the rest is settled by finish()
            if progress is not None and now - last_report >= 1800:
                c = run.res.counts
                progress(f"  t = {now / 60:.0f} min: {c['safe']} safe, {c['caught']} caught, "
                         f"{c['travelling']} still to go")
                last_report = now
        run.finish(p.end_s)
    finally:
        traci.close()
    return run.res
