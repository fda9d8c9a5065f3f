"""The road graph built strip by strip equals the whole-image graph, seams and all."""

from __future__ import annotations

import logging
from pathlib import Path

import cv2
import numpy as np
import pytest
import rasterio
from rasterio.transform import from_origin

from geofire.errors import ConfigError
from geofire.grid import GeoGrid
from geofire.roads import windowed
from geofire.roads.skeleton import mask_file_to_graph, mask_to_graph, skeletonize_mask, trace_skeleton
from geofire.roads.windowed import StripParams, array_reader, trace_mask

DATA = Path(__file__).parent / "data" / "roads" / "vegas"


def _strips(rows: int, halo: int = 16, check: int = 4) -> StripParams:
    """Strips of ``rows`` core rows, whatever the width."""
    return StripParams(strip_px=1, min_rows=rows, halo=halo, check_rows=check)


def _assert_same_trace(a, b) -> None:
    (na, ea), (nb, eb) = a, b
    np.testing.assert_array_equal(na, nb)
    assert len(ea) == len(eb)
    for (u1, v1, p1), (u2, v2, p2) in zip(ea, eb, strict=True):
        assert (u1, v1) == (u2, v2)
        np.testing.assert_array_equal(p1, p2)


def _check(mask: np.ndarray, rows: int, min_blob_px: int = 20, **kw) -> tuple:
    """Strip-wise trace == whole-image trace; returns the whole-image one."""
    ref = trace_skeleton(skeletonize_mask(mask, min_blob_px=min_blob_px))
    got = trace_mask(*array_reader(mask), min_blob_px, _strips(rows, **kw))
    _assert_same_trace(ref, got)
    return ref


def _graph_sig(G) -> tuple:
    nodes = [(n, d["x"], d["y"], d["street_count"]) for n, d in G.nodes(data=True)]
    edges = [(u, v, k, d["length"], d["geometry"].wkb) for u, v, k, d in G.edges(keys=True, data=True)]
    return nodes, edges


def _grid(h: int, w: int) -> GeoGrid:
    return GeoGrid.from_bounds((500000.0, 4000000.0, 500000.0 + w, 4000000.0 + h), 1.0, "EPSG:32631")


# ---- real masks ----------------------------------------------------------------------------


@pytest.fixture(scope="module")
def vegas():
    from geofire.roads.train import GeoTiffLines

    img, truth, grid = GeoTiffLines(DATA / "RGB-PanSharpen_AOI_2_Vegas_img0.tif",
                                    DATA / "AOI_2_Vegas_img0.geojson").load()
    return img, truth, grid


def test_vegas_truth_mask_traced_in_40_row_strips_is_the_whole_image_trace(vegas):
    _, truth, _ = vegas
    nodes, edges = _check(truth, rows=40)
    assert len(nodes) > 50 and len(edges) > 50  # 33 strips, a real network across their seams


def test_vegas_classical_mask_with_parking_lots_is_the_whole_image_trace(vegas):
    from geofire.roads.classical import classical_road_mask

    img, _, _ = vegas
    m = classical_road_mask(img[:, :520, :520], res_m=0.3, nir_index=None)
    assert m.mean() > 0.2  # wide asphalt: blobs wider than the halo cross the seams
    nodes, edges = _check(m, rows=40, halo=16)
    assert len(edges) > 30


def test_vegas_graph_georeferenced_strip_by_strip_equals_one_window(vegas):
    from geofire.roads.skeleton import GraphParams

    _, truth, _ = vegas
    h, w = truth.shape
    grid = GeoGrid(w, h, from_origin(600000.0, 4000000.0, 0.3, 0.3), "EPSG:32611")
    one = mask_to_graph(truth, grid, GraphParams(), strips=StripParams(strip_px=1 << 24))
    many = mask_to_graph(truth, grid, GraphParams(), strips=_strips(50))
    assert _graph_sig(one) == _graph_sig(many)
    assert one.number_of_edges() > 50


# ---- synthetic cases across seams -----------------------------------------------------------


def test_road_along_a_seam_and_a_junction_on_one():
    m = np.zeros((96, 160), np.uint8)
    cv2.line(m, (5, 32), (155, 32), 1, 7)     # rows 29..35 around the seam at row 32
    cv2.line(m, (80, 5), (80, 90), 1, 7)      # crosses it: the junction sits on the seam
    cv2.line(m, (5, 64), (155, 64), 1, 1)     # one pixel wide, exactly on the seam at row 64
    for rows in (32, 16, 4, 1):
        nodes, edges = _check(m, rows=rows, min_blob_px=0)
    assert len(edges) >= 4
    G1 = mask_to_graph(m, _grid(*m.shape), strips=StripParams())
    G2 = mask_to_graph(m, _grid(*m.shape), strips=_strips(16))
    assert _graph_sig(G1) == _graph_sig(G2)
    hubs = sorted(d["y"] for n, d in G2.nodes(data=True) if d["street_count"] == 4)
    assert len(hubs) == 2 and abs(hubs[1] - (4000000.0 + 96 - 32.5)) < 2.0  # the crossing on the seam at row 32


def test_loop_across_many_strips_keeps_its_node_and_length():
    m = np.zeros((140, 140), np.uint8)
    cv2.circle(m, (70, 70), 50, 1, 5)
    nodes, edges = _check(m, rows=6)
    (u, v, px), = edges  # one closed loop without a junction: one node, one self-loop
    assert u == v == 0 and len(nodes) == 1
    assert len(px) > 250
    # its node is the loop's first pixel in raster order, as on the whole image
    assert tuple(nodes[0]) == tuple(np.argwhere(skeletonize_mask(m))[0].astype(float))


def test_long_road_through_every_strip_is_one_edge():
    m = np.zeros((200, 40), np.uint8)
    cv2.line(m, (20, 3), (20, 196), 1, 5)
    nodes, edges = _check(m, rows=8)
    assert len(nodes) == 2 and len(edges) == 1
    assert len(edges[0][2]) > 180  # one pixel chain over 25 seams


def test_pieces_are_joined_at_the_seams():
    """Without the seam stitching a road through N strips would be N edges."""
    m = np.zeros((120, 30), np.uint8)
    cv2.line(m, (15, 2), (15, 117), 1, 3)
    read, shape = array_reader(m)
    skel, strips = windowed.skeleton_to_file(read, shape, 20, _strips(10))
    try:
        acc = windowed._Pieces([], [], [], [], [], [], [])
        above = None
        for r0, r1 in strips:
            above = windowed._trace_strip(skel.read(r0 - 2, r1 + 2), r0, shape[1], acc, above)
    finally:
        skel.close()
    assert sum(len(s) for s in acc.start) == len(strips)  # one piece per strip ...
    _, chains, loops = windowed._chains(acc)
    assert len(chains) == 1 and len(chains[0]) == len(strips) and not loops  # ... joined into one chain


def test_hole_and_blob_larger_than_the_halo_and_specks_on_seams():
    m = np.zeros((160, 160), np.uint8)
    m[20:140, 20:140] = 1          # a blob far wider than the 8-row halo, over many seams
    m[60:100, 60:100] = 0          # a hole bigger than min_blob_px: kept
    m[30:33, 30:33] = 0            # a 9-pixel hole across a seam: filled
    m[150:154, 5:9] = 1            # a 16-pixel speck across a seam: removed
    m[5:8, 150:153] = 1            # and a 9-pixel one
    cv2.line(m, (0, 80), (19, 80), 1, 3)
    nodes, edges = _check(m, rows=8, halo=8, check=2)
    assert len(edges) >= 2


def test_a_seam_the_halo_cannot_cover_gets_a_wider_halo(caplog):
    m = np.zeros((200, 200), np.uint8)
    m[40:160, 30:170] = 1  # thinning runs ~60 rows in from its edges
    with caplog.at_level(logging.INFO, logger="geofire.roads.windowed"):
        _check(m, rows=50, halo=4, check=2)
    assert "wider halo" in caplog.text  # depth 60: a 128-row halo, the whole block in one window


def test_random_masks_in_random_strips():
    rng = np.random.default_rng(7)
    for i in range(40):
        h, w = (int(x) for x in rng.integers(8, 90, 2))
        m = (rng.random((h, w)) < rng.uniform(0.3, 0.7)).astype(np.uint8)
        if i % 2:
            m = cv2.morphologyEx(m, cv2.MORPH_OPEN, np.ones((2, 2), np.uint8))
        _check(m, rows=int(rng.integers(1, 9)), min_blob_px=int(rng.integers(0, 8)), halo=24)


def test_valid_mask_and_no_data_are_not_road():
    m = np.zeros((60, 60), np.uint8)
    cv2.line(m, (5, 30), (55, 30), 1, 5)
    m[:, 40:] = np.where(m[:, 40:] > 0, 255, 0)  # no data where the road continues
    valid = np.ones(m.shape, bool)
    valid[:, :10] = False
    G = mask_to_graph(m, _grid(60, 60), strips=_strips(4))
    (u, v, _k, d), = [(u, v, k, d) for u, v, k, d in G.edges(keys=True, data=True) if not d["reversed"]]
    assert 25 < d["length"] < 40
    Gv = mask_to_graph(m, _grid(60, 60), valid=valid, strips=_strips(4))
    assert max(d["length"] for *_, d in Gv.edges(data=True)) < d["length"]


def test_bad_strip_parameters_are_config_errors():
    with pytest.raises(ConfigError, match="halo"):
        StripParams(halo=0)
    with pytest.raises(ConfigError, match="check_rows"):
        StripParams(halo=8, check_rows=8)


# ---- from a file, a strip at a time --------------------------------------------------------


def _write(path: Path, m: np.ndarray, crs: str, transform) -> None:
    with rasterio.open(path, "w", driver="GTiff", width=m.shape[1], height=m.shape[0], count=1, dtype="uint8",
                       nodata=255, crs=crs, transform=transform, tiled=True, blockxsize=64, blockysize=64) as ds:
        ds.write(m, 1)


def test_mask_file_graph_equals_the_whole_image_step(tmp_path):
    from geofire.roads.pipeline import mask_on_metric_grid

    rng = np.random.default_rng(3)
    m = np.zeros((300, 260), np.uint8)
    for _ in range(12):
        a, b = rng.integers(0, 260, 2), rng.integers(0, 300, 2)
        cv2.line(m, (int(a[0]), int(b[0])), (int(a[1]), int(b[1])), 1, int(rng.integers(3, 9)))
    for crs, tr in (("EPSG:32631", from_origin(500000, 5000000, 0.5, 0.5)),
                    ("EPSG:4326", from_origin(2.0, 45.0, 5e-6, 5e-6))):  # warped onto UTM on the fly
        p = tmp_path / f"mask_{crs[5:]}.tif"
        _write(p, m, crs, tr)
        whole, grid = mask_on_metric_grid(p, "EPSG:32631")  # the way the step read it before: whole
        G_ref = mask_to_graph(whole, grid, strips=StripParams())
        G, g2 = mask_file_to_graph(p, "EPSG:32631", strips=_strips(16))
        assert g2.shape == grid.shape and g2.transform == grid.transform
        assert _graph_sig(G) == _graph_sig(G_ref)
        assert G.number_of_edges() > 20
