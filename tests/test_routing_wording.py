"""Routing results in words: places in lon/lat, times with their date in UTC and local time,
a latest departure in the past called too late, and trigger points that say why there is no
safe departure."""

from __future__ import annotations

import math
from datetime import UTC, datetime

import networkx as nx
import numpy as np
import pytest
from shapely.geometry import LineString

from geofire.routing.csr import CSRGraph
from geofire.routing.evacuation import Place, RoutePlanner, TravelModel
from geofire.routing.output import routing_layers
from geofire.routing.wording import Clock, clock_for, lonlat_text, timezone_at

REF = datetime(2019, 9, 12, 0, 0, tzinfo=UTC)


def test_time_zone_lookup_offline():
    assert str(timezone_at(152.7, -29.9)) == "Australia/Sydney"
    assert str(timezone_at(24.94, 60.17)) == "Europe/Helsinki"
    assert str(timezone_at(-30.0, 0.0)) == "Etc/GMT+2"  # open Atlantic: the nautical zone (UTC-2)


def test_when_has_the_date_in_utc_and_local_time():
    c = Clock(REF, timezone_at(152.7, -29.9))
    # 22:44 UTC on 12 Sep is 08:44 AEST on 13 Sep (UTC+10, no daylight saving in September)
    assert c.when(22 * 3600 + 44 * 60) == "2019-09-12 22:44 UTC (08:44 AEST on 13 Sep)"
    assert c.when(3600) == "2019-09-12 01:00 UTC (11:00 AEST)"
    assert Clock(REF).when(60) == "2019-09-12 00:01 UTC"
    assert c.when(math.inf) == "never"


def test_leave_by_in_words():
    c = Clock(REF)
    assert c.leave_by(1800) == "leave by 2019-09-12 00:30 UTC"
    assert c.leave_by(-3600).startswith("already too late: the last safe departure was 2019-09-11 23:00 UTC")
    assert c.leave_by(-math.inf) == "no safe departure at any time"
    assert c.leave_by(math.inf) == "not threatened by the forecast fire"


def test_places_in_lon_lat():
    assert lonlat_text(152.61234, -29.80121) == "152.6123 E, 29.8012 S"
    assert lonlat_text(-120.5, 40.25) == "120.5000 W, 40.2500 N"
    c = clock_for(REF, "EPSG:32756", 500000.0, 6700000.0)  # UTM 56S, central meridian 153 E
    assert c.where(500000.0, 6700000.0).startswith("153.0000 E, ")
    assert str(c.local) == "Australia/Sydney"


def _line_graph() -> nx.MultiDiGraph:
    """A (0 m) - B (1000 m) - C (2000 m) two-way road, and an island D - E far away."""
    G = nx.MultiDiGraph(crs="EPSG:32756")
    pts = {"A": (500000.0, 6700000.0), "B": (501000.0, 6700000.0), "C": (502000.0, 6700000.0),
           "D": (510000.0, 6700000.0), "E": (511000.0, 6700000.0)}
    for k, (x, y) in pts.items():
        G.add_node(k, x=x, y=y)
    for u, v in (("A", "B"), ("B", "C"), ("D", "E")):
        for a, b in ((u, v), (v, u)):
            G.add_edge(a, b, length=1000.0, geometry=LineString([pts[a], pts[b]]))
    return G


def test_trigger_points_tell_fire_from_road_network():
    csr = CSRGraph.from_networkx(_line_graph())
    tm = TravelModel.for_mode("drive", {"unknown": 10.0}, use_edge_speed=False)
    planner = RoutePlanner(csr, tm, closes_s=np.where(csr.heads == list(csr.node_ids).index("A"), -1e9, np.inf))
    planner.clock = Clock(REF, None, "EPSG:32756")
    shelters = [Place("town", 502000.0, 6700000.0, "Town")]
    lat, nxt, idx, _ = planner.latest_departures(shelters)
    connected = planner.connected_to(shelters)
    by_id = dict(zip(csr.node_ids, connected, strict=True))
    assert by_id == {"A": True, "B": True, "C": True, "D": False, "E": False}
    layers = routing_layers(planner, [], shelters, REF, trigger=(lat, nxt, idx))
    tp = layers["trigger_points"].set_index("node")
    assert tp.loc["D", "status"] == tp.loc["E", "status"] == "not connected to a shelter"
    assert tp.loc["D", "advice"] == "no road leads from here to a shelter"
    assert tp.loc["B", "status"] == "not threatened"


@pytest.mark.parametrize("margin", [0.0])
def test_no_safe_route_message_says_where_in_lon_lat(margin):
    csr = CSRGraph.from_networkx(_line_graph())
    tm = TravelModel.for_mode("drive", {"unknown": 10.0}, use_edge_speed=False)
    b = list(csr.node_ids).index("B")
    closes = np.where((csr.heads == b) | (csr.tails == b), 0.0, np.inf)  # B's roads already burnt
    planner = RoutePlanner(csr, tm, closes_s=closes, safety_margin_s=margin)
    planner.clock = Clock(REF, timezone_at(153.0, -29.8), "EPSG:32756")
    res = planner.route(Place("a", 500000.0, 6700000.0, "Farm"), [Place("town", 502000.0, 6700000.0)])
    assert res.status == "no_safe_route"
    assert "departing at 2019-09-12 00:00 UTC (10:00 AEST)" in res.message
    assert " E, " in res.message and "x=" not in res.message
