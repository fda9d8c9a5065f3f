"""The run GeoPackage holds plain attribute values (geofire.export.gpkg): road names as text, missing
values as NULL, integer and boolean fields as such."""

from __future__ import annotations

import sqlite3

import networkx as nx
import pyogrio

from geofire.export.gpkg import collect_vectors, prepare_layers, write_styled_gpkg
from geofire.roads.graph_io import write_graph
from geofire.testing.run_folder import REFERENCE_TIME, make_fixture_run


def _graph() -> nx.MultiDiGraph:
    G = nx.MultiDiGraph(crs="EPSG:3067")
    for n in range(4):
        G.add_node(n, x=385000.0 + 10 * n, y=6672000.0, street_count=n if n != 2 else None)
    names: list[object] = ["Kalevankatu", "Lönnrotinkatu", float("nan"), ["Mannerheimintie", "Läntinen"]]
    for i, name in enumerate(names):
        attrs: dict[str, object] = {"length": 10.0 + i, "name": name, "osmid": [7, 8] if i == 3 else 100 + i}
        if i % 2:
            attrs.update(bridge=i == 1, maxspeed=30 + i)
        G.add_edge(i, (i + 1) % 4, key=0, **attrs)
    return G


def _table(path, layer: str) -> dict[str, tuple[str, list[object]]]:
    """``{column: (declared SQL type, values)}`` of a GeoPackage table, as SQLite holds it."""
    con = sqlite3.connect(path)
    try:
        decl = {r[1]: r[2] for r in con.execute(f'PRAGMA table_info("{layer}")')}
        return {c: (t, [r[0] for r in con.execute(f'SELECT "{c}" FROM "{layer}" ORDER BY fid')])
                for c, t in decl.items() if c not in ("fid", "geom")}
    finally:
        con.close()


def test_run_gpkg_values_are_plain(tmp_path):
    fx = make_fixture_run(tmp_path / "run", size=160)
    write_graph(_graph(), fx.run_dir / "work" / "road_graph.gpkg")
    layers = prepare_layers(collect_vectors(fx.run_dir), reference_time=REFERENCE_TIME)
    p = write_styled_gpkg(tmp_path / "fixture.gpkg", layers, {})
    edges = _table(p, "road_edges")
    assert edges["name"] == ("TEXT", ["Kalevankatu", "Lönnrotinkatu", None, '["Mannerheimintie", "L\\u00e4ntinen"]'])
    assert edges["osmid"][1] == ["100", "101", "102", "[7, 8]"]
    assert edges["maxspeed"] == ("INTEGER", [None, 31, None, 33])
    assert edges["bridge"] == ("BOOLEAN", [None, 1, None, 0])
    assert "_absent" not in edges and "_kinds" not in edges
    assert _table(p, "road_nodes")["street_count"] == ("INTEGER", [0, 1, None, 3])
    for layer in pyogrio.list_layers(p)[:, 0]:
        if layer == "layer_styles":
            continue
        for col, (_, values) in _table(p, layer).items():
            for v in values:
                assert v not in ("NaN", "nan", "None", "null"), (layer, col)
                assert not (isinstance(v, str) and v.startswith('"')), (layer, col, v)
