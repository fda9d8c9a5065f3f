"""The road graph as the traffic simulator's network: lanes, speeds, closing times, origins.

Lanes come from an edge's ``lanes`` tag where it has one (OSM counts both directions of a
two-way road: each direction gets half, at least one), else from its road class
(:data:`DEFAULT_LANES`). Speeds are the routing's drive speeds (the edge's own ``speed_mps``,
else the condition table: :class:`geofire.routing.evacuation.TravelModel`). A road closes at
its fire arrival (the earliest arrival sampled along it, as the routing closes it) minus the
safety margin and burns at its fire arrival.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from geofire.evacuation.simulate import SimLink, SimNetwork
from geofire.routing.csr import CSRGraph
from geofire.routing.evacuation import TravelModel
from geofire.routing.fire_arrival import slot_closing_times

__all__ = ["DEFAULT_LANES", "RoadNetwork", "build_network", "lanes_per_direction", "nearest_links"]

#: Lanes per direction by OSM road class where an edge has no ``lanes`` tag (OSM wiki,
#: "Key:lanes": the usual layout of each class; links and minor roads one lane).
DEFAULT_LANES: dict[str, int] = {"motorway": 2, "trunk": 2, "primary": 1, "secondary": 1, "tertiary": 1,
                                 "residential": 1, "unclassified": 1, "service": 1, "track": 1}


def lanes_per_direction(tag: Any, highway: Any, oneway: bool) -> int:
    """Lanes a vehicle has in one direction of a road.

    Parameters
    ----------
    tag
        The edge's ``lanes`` value (number or text such as ``"2"`` / ``"2;3"``), or None.
    highway
        Its road class (``highway``), or None.
    oneway
        The road is one-way (then every lane is in this direction).

    Returns
    -------
    int
        At least 1.
    """
    n: float | None = None
    if tag is not None and not (isinstance(tag, float) and math.isnan(tag)):
        try:
            n = max(float(x) for x in str(tag).replace(",", ";").split(";") if x.strip())
        except ValueError:
            n = None
    if n is None or n <= 0:
        cls = str(highway).removesuffix("_link") if highway is not None else ""
        return DEFAULT_LANES.get(cls, 1)
    return max(1, int(n if oneway else math.ceil(n / 2)))


@dataclass(frozen=True)
class RoadNetwork:
    """The simulator's network and how it maps back onto the road graph's drive view.

    Attributes
    ----------
    sim
        Nodes and links for :func:`geofire.evacuation.simulate.simulate`.
    csr
        The drive view of the road graph.
    slots
        CSR slot of each simulated link (same order as ``sim.links``).
    speed_mps, burn_s
        Per CSR slot: free-flow speed (m/s) and fire arrival (s, ``inf`` = never).
    """

    sim: SimNetwork
    csr: CSRGraph
    slots: np.ndarray
    speed_mps: np.ndarray
    burn_s: np.ndarray

    def link_id(self, slot: int) -> str:
        """The simulator's link id of CSR slot ``slot``."""
        return f"e{int(slot)}"

    def node_id(self, node: int) -> str:
        """The simulator's node id of CSR node ``node``."""
        return f"n{int(node)}"


def build_network(csr: CSRGraph, travel: TravelModel, *, arrival_min: np.ndarray | None = None, grid: Any = None,
                  safety_margin_s: float = 600.0, sample_spacing_m: float | None = None) -> RoadNetwork:
    """The simulator's network of a road graph's drive view, closed by the fire.

    Parameters
    ----------
    csr
        The drive view (:meth:`geofire.routing.csr.CSRGraph.from_networkx` with ``mode="drive"``).
    travel
        The drive speeds.
    arrival_min
        Fire arrival raster, minutes since the reference time (NaN = never), or None: no fire.
    grid
        Its grid.
    safety_margin_s
        A road closes this long before the fire reaches it, s.
    sample_spacing_m
        Sampling step along the roads for the arrival (default half a pixel).

    Returns
    -------
    RoadNetwork
        One link per pair of joined nodes and direction (the fastest of parallel edges; no
        loops).
    """
    m = csr.n_slots
    speed = travel.slot_speeds(csr)
    if arrival_min is not None and csr.geometry is not None:
        burn = slot_closing_times(arrival_min, grid, csr.geometry, spacing=sample_spacing_m)
    else:
        burn = np.full(m, np.inf)
    lanes_tag = csr.attrs.get("lanes")
    hw = csr.attrs.get("highway")
    oneway = csr.attrs.get("oneway")
    best: dict[tuple[int, int], int] = {}
    for s in range(m):
        u, v = int(csr.tails[s]), int(csr.heads[s])
        if u == v:
            continue
        k = best.get((u, v))
        if k is None or csr.length_m[s] / speed[s] < csr.length_m[k] / speed[k]:
            best[(u, v)] = s
    slots = np.array(sorted(best.values()), dtype=np.int64)
    used = np.unique(np.concatenate([csr.tails[slots], csr.heads[slots]])) if slots.size else np.array([], int)
    nodes = {f"n{int(i)}": (float(csr.x[i]), float(csr.y[i])) for i in used}
    links = []
    for s in slots:
        geom = csr.geometry[s] if csr.geometry is not None else None
        shape = tuple((float(x), float(y)) for x, y in geom.coords) if geom is not None else ()
        ow = bool(oneway[s]) if oneway is not None and oneway[s] is not None else False
        lanes = lanes_per_direction(lanes_tag[s] if lanes_tag is not None else None,
                                    hw[s] if hw is not None else None, ow)
        b = float(burn[s])
        links.append(SimLink(f"e{int(s)}", f"n{int(csr.tails[s])}", f"n{int(csr.heads[s])}", float(csr.length_m[s]),
                             float(speed[s]), lanes, shape if len(shape) >= 2 else (), b - safety_margin_s, b))
    return RoadNetwork(SimNetwork(nodes, tuple(links)), csr, slots, speed, burn)


def nearest_links(net: RoadNetwork, x: Sequence[float], y: Sequence[float]) -> tuple[np.ndarray, np.ndarray]:
    """The simulated link each point enters the network on (the nearest road), and how far it is.

    Parameters
    ----------
    net
        The network.
    x, y
        Points in the graph CRS, m.

    Returns
    -------
    slots : numpy.ndarray
        CSR slot of the nearest simulated link per point.
    distance_m : numpy.ndarray
        Distance to it, m.
    """
    import shapely
    from shapely import STRtree

    csr = net.csr
    t, h = csr.tails, csr.heads
    geoms = [csr.geometry[s] if csr.geometry is not None else
             shapely.LineString([(csr.x[t[s]], csr.y[t[s]]), (csr.x[h[s]], csr.y[h[s]])]) for s in net.slots]
    tree = STRtree(geoms)
    pts = shapely.points(np.asarray(x, float), np.asarray(y, float))
    idx, dist = tree.query_nearest(pts, return_distance=True, all_matches=False)
    order = np.argsort(idx[0])
    return net.slots[idx[1][order]], np.asarray(dist)[order]
