"""The road graph from a real OSM extract holds every road of the file once: its total length
against an oracle computed from the same file without geofire's builder (pyogrio's read of
GDAL's ``lines`` layer, geodesic lengths on the WGS 84 ellipsoid with pyproj), and against
pyrosm's network on the same highway classes when pyrosm is installed.

A way dropped by the builder, a two-way road counted twice or a segment lost in the
deduplication moves the total by far more than the 1 % allowed; the UTM scale error over
Andorra (< 0.03 %) does not.
"""

from __future__ import annotations

from pathlib import Path

import pytest
from conftest import SHARED_DATA

from geofire.roads.vector import DEFAULT_HIGHWAY_TYPES, graph_from_vectors, total_length_km

ANDORRA = SHARED_DATA / "roads" / "osm" / "andorra.osm.pbf"

pytestmark = pytest.mark.skipif(not ANDORRA.exists(), reason="shared OSM extracts not available")


@pytest.fixture(scope="module")
def andorra_graph():
    return graph_from_vectors(ANDORRA)


def _geodesic_km(path: Path, classes: frozenset[str]) -> float:
    """Sum of the geodesic lengths of the file's lines of the given highway classes."""
    import pyogrio
    from pyproj import Geod

    df = pyogrio.read_dataframe(path, layer="lines", columns=["highway"])
    df = df[df["highway"].isin(classes)]
    geod = Geod(ellps="WGS84")
    return sum(geod.geometry_length(g) for g in df.geometry.values) / 1000.0


def _undirected_km_by_class(G) -> dict[str, float]:
    """km per highway class, each stretch once (an edge and its ``reversed`` twin are one)."""
    out: dict[str, float] = {}
    for *_, d in G.edges(data=True):
        if not d.get("reversed", False):
            hw = d["highway"][0] if isinstance(d["highway"], list) else d["highway"]
            out[hw] = out.get(hw, 0.0) + d["length"] / 1000.0
    return out


def test_total_length_matches_geodesic_oracle(andorra_graph):
    oracle = _geodesic_km(ANDORRA, DEFAULT_HIGHWAY_TYPES)
    km = total_length_km(andorra_graph)
    assert oracle > 500  # the oracle read the roads (Andorra: ~850 km of them)
    assert km == pytest.approx(oracle, rel=0.01)
    # every two-way stretch has exactly two edges, a one-way stretch one: the directed sum is
    # twice the network minus the one-way part
    directed = sum(d["length"] for *_, d in andorra_graph.edges(data=True)) / 1000.0
    oneway = sum(d["length"] for *_, d in andorra_graph.edges(data=True) if d["oneway"]) / 1000.0
    assert directed == pytest.approx(2 * km - oneway, rel=1e-9)


def test_drive_classes_match_oracle(andorra_graph):
    """A subset of classes (the ones cars use) matches too: no class is lost or merged away."""
    drive = frozenset({"primary", "secondary", "tertiary", "residential", "unclassified"})
    by_class = _undirected_km_by_class(andorra_graph)
    assert sum(by_class.get(c, 0.0) for c in drive) == pytest.approx(_geodesic_km(ANDORRA, drive), rel=0.01)


def test_total_length_matches_pyrosm_on_common_classes(andorra_graph):
    """pyrosm's "all" network keeps every highway value but a short exclusion list; compared on
    the classes both hold."""
    pyrosm = pytest.importorskip("pyrosm")
    edges = pyrosm.OSM(str(ANDORRA)).get_network(network_type="all")
    theirs = (edges.groupby("highway")["length"].sum() / 1000.0).to_dict()
    ours = _undirected_km_by_class(andorra_graph)
    common = set(ours) & set(theirs)
    assert {"primary", "secondary", "residential", "track", "path"} <= common
    assert sum(ours[c] for c in common) == pytest.approx(sum(theirs[c] for c in common), rel=0.01)
