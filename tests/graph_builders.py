"""Tiny road graphs for tests: osmnx-style MultiDiGraphs from shapely lines (nodes at line ends)."""

from __future__ import annotations

from typing import Any

import networkx as nx
from shapely.geometry import LineString


def graph_from_lines(lines: list[LineString], *, crs: str = "EPSG:32631", two_way: bool = False,
                     **edge_attrs: Any) -> nx.MultiDiGraph:
    """One edge per line (``geometry``, ``length`` + ``edge_attrs``); with ``two_way`` also the
    reverse edge, and ``reversed`` False/True on the pair."""
    G = nx.MultiDiGraph(crs=crs)
    key: dict[tuple[float, ...], int] = {}
    for ln in lines:
        c = list(ln.coords)
        for p in (c[0], c[-1]):
            if p not in key:
                key[p] = len(key)
                G.add_node(key[p], x=p[0], y=p[1])
        u, v = key[c[0]], key[c[-1]]
        d = {"length": ln.length, **edge_attrs}
        if two_way:
            G.add_edge(u, v, geometry=ln, reversed=False, **d)
            G.add_edge(v, u, geometry=LineString(c[::-1]), reversed=True, **d)
        else:
            G.add_edge(u, v, geometry=ln, **d)
    return G


def write_osm_xml(path: Any, nodes: dict[int, tuple[float, float]],
                  ways: dict[int, tuple[list[int], dict[str, str]]], *, lon0: float = 1.5,
                  lat0: float = 42.5) -> Any:
    """A tiny OSM XML file: ``nodes`` {id: (dlon, dlat) from (lon0, lat0)}, ``ways`` {id: (node
    ids, tags)}; returns ``path``."""
    lines = ['<?xml version="1.0" encoding="UTF-8"?>', '<osm version="0.6" generator="test">']
    for nid, (dx, dy) in nodes.items():
        lines.append(f'<node id="{nid}" version="1" lat="{lat0 + dy}" lon="{lon0 + dx}"/>')
    for wid, (nds, tags) in ways.items():
        lines.append(f'<way id="{wid}" version="1">')
        lines += [f'<nd ref="{n}"/>' for n in nds]
        lines += [f'<tag k="{k}" v="{v}"/>' for k, v in tags.items()]
        lines.append("</way>")
    lines.append("</osm>")
    path.write_text("\n".join(lines))
    return path
