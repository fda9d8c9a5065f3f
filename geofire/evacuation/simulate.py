"""One traffic simulation of an evacuation against the fire, run by Eclipse SUMO (libsumo).

The road network, the vehicles and the fire's closing times are plain data
(:class:`SimNetwork`, :class:`Trip`, :class:`TrafficParams`); :func:`simulate` writes them as
SUMO plain XML, builds the network with ``netconvert``, and steps the simulation in-process
with ``libsumo``:

* every vehicle drives to the nearest *open* shelter by current travel time: the shelters are
  the sink edges of one SUMO traffic assignment zone (TAZ), and the rerouting device
  re-plans every ``reroute_period_s`` against the measured travel times;
* a road **closes** at its fire arrival minus the safety margin: a SUMO rerouter closes it to
  cars (``closingReroute``), so no vehicle enters it any more; vehicles entering it or a road
  into it are re-routed at once and the routers go around it (or a vehicle waits at the closed
  road when no way round exists);
* a vehicle still **on** a road when the fire reaches it, or still waiting at home / at the
  entry of its first road when the fire reaches that road, is counted **caught** and taken out
  of the simulation; so is a vehicle whose own road has closed before it leaves (it departs
  inside the safety margin of the fire);
* a shelter with a capacity closes its entry once that many vehicles have arrived;
* a vehicle whose departure comes when no open road leads from its home to any open shelter
  (the fire has closed every way out) is **held** at home, never handed to SUMO (SUMO 1.28
  crashes inserting a vehicle bound for its shelter zone when no route exists): it stays
  ``travelling`` until the fire reaches its road, then it is caught there. The check (a
  breadth-first search from the open shelters back along the open roads, redone after a
  closure) runs when a vehicle becomes due and again, for those still waiting, after every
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
_TAZ = "shelters"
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
        How often each vehicle re-plans its way to the nearest open shelter on the current
        travel times, s. A vehicle bound for a road the fire has closed re-routes when it
        reaches a road leading into it, whatever the period. Re-planning is most of the
        simulation's cost (SUMO's Dijkstra router takes about three quarters of it): every 5 min
        instead of every minute halves the time of 10 000 vehicles on a 10 000-node network, but
        drivers then spread more slowly over parallel roads as queues grow
        (``docs/evacuation.md``).
    end_s
        End of the simulated window, s since the reference time.
    load_interval_s
        Time step of the road-load statistics (``road_load`` layer), s.
    seed
        SUMO's random seed.
    route_noise
        Each route search scales every edge's travel time by a random factor in
        ``[1, route_noise]`` (SUMO ``--weights.random-factor``): drivers spread over routes of
        nearly the same time instead of all taking one (1 = no noise).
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


def _write_plain(d: Path, net: SimNetwork, sinks: Sequence[SinkSpec]) -> None:
    """Nodes, edges (with the shelter connectors) and the TAZ as SUMO plain XML."""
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
                    f'to={quoteattr(SINK_PREFIX + s.id + ":end")} numLanes="3" speed="10" length="100"/>\n')
        f.write("</edges>\n")
    with open(d / "taz.add.xml", "w") as f:
        sinks_xml = " ".join(SINK_PREFIX + s.id for s in sinks)
        f.write(f'<additional>\n  <taz id="{_TAZ}">\n')
        for s in sinks:
            f.write(f'    <tazSink id={quoteattr(SINK_PREFIX + s.id)} weight="1"/>\n')
        f.write(f"  </taz>\n</additional>\n<!-- {sinks_xml} -->\n")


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
    on (``closingReroute``), one rerouter per closing time. Vehicles entering a closed road or
    one that leads into it are re-routed at once; the rerouting devices avoid it from then on.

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


def _write_demand(d: Path, trips: Sequence[Trip], p: TrafficParams) -> None:
    with open(d / "trips.rou.xml", "w") as f:
        f.write("<routes>\n")
        f.write(f'  <vType id="car" vClass="{_VCLASS}" tau="{p.headway_s}" length="{p.vehicle_length_m}" '
                f'minGap="{p.min_gap_m}" sigma="{p.sigma}" speedFactor="1" speedDev="0"/>\n')
        for t in sorted(trips, key=lambda t: (t.depart_s, t.id)):
            f.write(f'  <trip id={quoteattr(t.id)} type="car" depart="{max(t.depart_s, 0.0):.1f}" '
                    f'from={quoteattr(t.origin)} toTaz="{_TAZ}" departLane="best" departSpeed="max"/>\n')
        f.write("</routes>\n")
    with open(d / "edgedata.add.xml", "w") as f:
        f.write(f'<additional>\n  <edgeData id="load" period="{p.load_interval_s:g}" file="edgedata.xml" '
                'excludeEmpty="true" withInternal="false"/>\n</additional>\n')


class _Run:
    """The stepping loop: closures, caught vehicles, shelter capacities."""

    def __init__(self, traci: Any, net: SimNetwork, trips: Sequence[Trip], sinks: Sequence[SinkSpec],
                 connections: Sequence[tuple[str, str]], step_s: float = 1.0) -> None:
        self.t = traci
        self.step_s = step_s
        close_of = {ln.id: ln.close_s for ln in net.links}
        # the vehicles SUMO loads (simulate leaves out those whose road closed before they leave)
        self.due = sorted((t.depart_s, t.id) for t in trips if close_of[t.origin] > t.depart_s)
        self.di = 0
        self.held: set[str] = set()
        # the way out: roads from which SUMO's own connections (a turn the network does not build
        # is no way) lead over open roads to an open shelter; recomputed after a closure when a
        # vehicle needs it (closures are for good)
        edges = [ln.id for ln in net.links] + [SINK_PREFIX + s.id for s in sinks]
        self.edge_index = {e: i for i, e in enumerate(edges)}
        pairs = [(self.edge_index[a], self.edge_index[b]) for a, b in connections
                 if a in self.edge_index and b in self.edge_index]
        self.conn_from = np.array([a for a, _ in pairs], dtype=np.int64)
        self.conn_to = np.array([b for _, b in pairs], dtype=np.int64)
        self.open = np.ones(len(edges), dtype=bool)
        self.sink_edges = [self.edge_index[SINK_PREFIX + s.id] for s in sinks]
        self.reach: np.ndarray | None = None
        self.res = SimResult()
        self.close = sorted((ln.close_s, ln.id) for ln in net.links if math.isfinite(ln.close_s))
        self.burn = sorted((ln.burn_s, ln.id) for ln in net.links if math.isfinite(ln.burn_s))
        self.burn_of = {ln.id: ln.burn_s for ln in net.links}
        self.origin = {t.id: t.origin for t in trips}
        self.ci = self.bi = 0
        self.sinks = {SINK_PREFIX + s.id: s for s in sinks}
        self.arrived_at: dict[str, int] = {s.id: 0 for s in sinks}
        self.departed: set[str] = set()  # left home: on the road, safe or caught there
        self.res.status = {t.id: "travelling" for t in trips}
        for t in trips:  # their own road is closed by the fire before they leave (never loaded)
            if close_of[t.origin] <= t.depart_s:
                self.res.status[t.id] = "caught"
                self.res.caught[t.id] = (t.depart_s, t.origin)

    def _close_lanes(self, edge: str, lanes: int) -> None:
        for i in range(lanes):
            self.t.lane.setDisallowed(f"{edge}_{i}", [_VCLASS])

    def _way_out(self, edge: str) -> bool:
        """``edge`` is open and SUMO's connections lead from it over open roads to an open shelter."""
        if self.reach is None:
            from scipy.sparse import csr_matrix
            from scipy.sparse.csgraph import breadth_first_order

            n = self.open.size + 1  # the edges and a root joined to every open shelter's entry
            use = self.open[self.conn_from] & self.open[self.conn_to]
            src = np.array([e for e in self.sink_edges if self.open[e]], dtype=np.int64)
            # connections reversed: from the root back along the ways into the shelters
            rows = np.concatenate([self.conn_to[use], np.full(src.size, n - 1)])
            cols = np.concatenate([self.conn_from[use], src])
            g = csr_matrix((np.ones(rows.size, dtype=np.int8), (rows, cols)), shape=(n, n))
            self.reach = np.zeros(n, dtype=bool)
            self.reach[breadth_first_order(g, n - 1, directed=True, return_predecessors=False)] = True
        i = self.edge_index[edge]
        return bool(self.open[i] and self.reach[i])

    def _closed(self, edge: str) -> None:
        """``edge`` (a road or a shelter's entry) has closed: the way out is to be recomputed."""
        self.open[self.edge_index[edge]] = False
        self.reach = None

    def hold_cut_off(self, now: float, closed: bool) -> None:
        """Take vehicles due before the next step off SUMO's list when no way out is open.

        Parameters
        ----------
        now
            Current simulation time, s.
        closed
            Roads or shelters closed since the last call: re-check the vehicles still waiting
            to enter the network.
        """
        check: list[str] = []
        while self.di < len(self.due) and self.due[self.di][0] <= now + self.step_s:
            check.append(self.due[self.di][1])
            self.di += 1
        if closed:  # due, not yet on the road (the insertion queue)
            check += self.t.simulation.getPendingVehicles()
        for v in check:
            if v in self.held or self.res.status.get(v) != "travelling":
                continue
            if not self._way_out(self.origin[v]):
                self.held.add(v)
                self.res.held += 1
                try:
                    self.t.vehicle.remove(v)
                except Exception:  # noqa: BLE001 - not loaded (after the window) or gone
                    log.debug("vehicle %s not in the simulation", v)

    def step(self, now: float) -> None:
        t = self.t
        closed = False
        while self.ci < len(self.close) and self.close[self.ci][0] <= now:
            # SUMO closes the road itself (closures.add.xml); here the way out is updated
            self._closed(self.close[self.ci][1])
            self.res.closed_links += 1
            self.ci += 1
            closed = True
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
        for v in t.simulation.getArrivedIDList():
            if self.res.status.get(v) == "travelling":  # passed its shelter's entry within one step
                self.res.status[v] = "safe"
                self.res.safe_s[v] = now
        for sink_edge, s in self.sinks.items():
            for v in t.edge.getLastStepVehicleIDs(sink_edge):
                if self.res.status.get(v) == "travelling":
                    self.res.status[v] = "safe"
                    self.res.safe_s[v] = now
                    self.res.shelter[v] = s.id
                    self.arrived_at[s.id] += 1
                    if s.capacity_vehicles is not None and self.arrived_at[s.id] >= s.capacity_vehicles \
                            and s.id not in self.res.shelter_full_s:
                        self.res.shelter_full_s[s.id] = now
                        self._close_lanes(sink_edge, 3)
                        self._closed(sink_edge)
                        closed = True
        self.hold_cut_off(now, closed)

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
    """The edge-to-edge connections of a SUMO network file (the turns a vehicle can make)."""
    pairs: list[tuple[str, str]] = []
    for _, el in ET.iterparse(path, events=("end",)):
        if el.tag == "connection":
            a, b = el.get("from", ""), el.get("to", "")
            if not a.startswith(":") and not b.startswith(":"):
                pairs.append((a, b))
        el.clear()
    return pairs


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
        close = {ln.id: ln.close_s for ln in net.links}
        # vehicles leaving after the window stay "travelling" (not yet out); those whose own road
        # closes before they leave are caught at home (the stepping loop counts them)
        _write_demand(d, [t for t in trips if close[t.origin] > t.depart_s and t.depart_s < params.end_s], params)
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

    cmd = ["sumo", "-n", str(d / "net.net.xml"), "-r", str(d / "trips.rou.xml"),
           "-a", f"{d / 'taz.add.xml'},{d / 'edgedata.add.xml'},{d / 'closures.add.xml'}",
           "--device.rerouting.probability", "1", "--device.rerouting.period", f"{p.reroute_period_s:g}",
           "--device.rerouting.with-taz", "true", "--device.rerouting.pre-period", "0",
           "--time-to-teleport", "-1", "--no-step-log", "true", "--no-warnings", "true",
           "--seed", str(int(p.seed)), "--step-length", f"{p.step_s:g}", "--end", f"{p.end_s:g}",
           "--ignore-route-errors", "true", "--collision.action", "none",
           "--weights.random-factor", f"{max(p.route_noise, 1.0):g}",
           # the routers' travel times: the mean speed of each road over the last 3 minutes,
           # sampled every 10 s (SUMO's default, every road every second, took a fifth more CPU
           # time for 1 000 vehicles on 2 500 nodes, with the same outcome)
           "--device.rerouting.adaptation-interval", "10", "--device.rerouting.adaptation-steps", "18"]
    traci.start(cmd)
    run = _Run(traci, net, trips, sinks, _read_connections(d / "net.net.xml"), p.step_s)
    try:
        now = traci.simulation.getTime()
        run.hold_cut_off(now, False)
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
