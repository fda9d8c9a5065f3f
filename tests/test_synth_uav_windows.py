"""Road-training windows of the demo generator (geofire.synth.uav_windows): never on the demo
footprint, reproducible, with the roads they claim to have."""

from __future__ import annotations

import numpy as np
import pytest
from shapely.geometry import LineString, box

from geofire.synth import uav_windows as W
from geofire.synth import world as S

DEMO_BOX = box(S.UAV_U0, S.UAV_V0, S.UAV_U0 + S.UAV_SIZE, S.UAV_V0 + S.UAV_SIZE)


def test_sampled_windows_avoid_the_demo_footprint_and_are_reproducible():
    ws = W.sample_windows(60, [1, 2, 3], 512.0, seed=3, near=W.landmarks())
    assert ws == W.sample_windows(60, [1, 2, 3], 512.0, seed=3, near=W.landmarks())
    assert ws != W.sample_windows(60, [1, 2, 3], 512.0, seed=4, near=W.landmarks())
    for _seed, u0, v0 in ws:
        win = box(u0, v0, u0 + 512.0, v0 + 512.0)
        assert not win.intersects(DEMO_BOX)
        assert 0 <= u0 and u0 + 512.0 <= S.SCENE_W and 0 <= v0 and v0 + 512.0 <= S.SCENE_H
    assert {s for s, *_ in ws} == {1, 2, 3}
    # half the windows are centred near a landmark outside the demo footprint (Village B, school)
    village_b = W.landmarks()[1]
    assert any(box(u0, v0, u0 + 512, v0 + 512).contains(S.point(village_b)) for _, u0, v0 in ws)


def test_window_on_the_demo_footprint_is_refused():
    with pytest.raises(ValueError, match="demo UAV footprint"):
        W.uav_window(1, S.UAV_U0 + 100, S.UAV_V0 + 100, 100.0)
    # touching it from outside is refused too (closed boxes intersect): keep a gap
    with pytest.raises(ValueError):
        W.uav_window(1, S.UAV_U0 - 100.0, S.UAV_V0, 100.0)


def test_random_roads_cross_the_window():
    rng = np.random.default_rng(5)
    ways = W.random_ways(rng, 1000.0, 1000.0, 400.0)
    win = box(1000, 1000, 1400, 1400)
    kinds = [w.highway for w in ways]
    assert 3 <= kinds.count("track") <= 4 and 1 <= kinds.count("unclassified") <= 2
    for w in ways:
        ln = LineString(w.coords)
        assert ln.intersects(win) and ln.length > 400.0
        assert w.width_m == 3.0 if w.highway == "track" else 5.0 <= w.width_m <= 7.0


def test_window_image_and_mask():
    """A small village window: 4 bands at 0.5 m, deterministic, with extra streets in the mask."""
    cu, cv = W.landmarks()[1]  # Village B
    args = (2, cu - 60.0, cv - 60.0, 120.0)
    img, m = W.uav_window(*args)
    assert img.shape == (4, 240, 240) and img.dtype == np.uint8 and m.shape == (240, 240)
    img2, m2 = W.uav_window(*args)
    assert np.array_equal(img, img2) and np.array_equal(m, m2)
    _, m_plain = W.uav_window(*args, streets=False)
    assert m.sum() > m_plain.sum()  # the village got extra streets
    rgb, _ = W.uav_window(*args, bands=(0, 1, 2))
    assert rgb.shape == (3, 240, 240) and np.array_equal(rgb, img[:3])
    assert 0.02 < m.mean() < 0.6


def test_window_village_of_its_own():
    """``village=True`` puts a village (cover 5, with streets) in a window that has none."""
    from geofire.synth.uav import RES

    args = (3, 600.0, 600.0, 120.0)  # forest / fields, far from every village
    img0, m0 = W.uav_window(*args)
    img1, m1 = W.uav_window(*args, village=True)
    assert m1.sum() > m0.sum() and img1.shape == img0.shape == (4, int(120 / RES), int(120 / RES))
    assert not np.array_equal(img0, img1)


def test_roads_stay_visible_through_the_burn_scar():
    """Asphalt does not burn: a paved road across the scar keeps its asphalt colour, while the
    ground beside it is painted burned."""
    from geofire.synth import uav as U

    cu, cv = (float(c) for c in S._SCAR_CENTRE)
    world = S.World(1)
    world.roads = [S.Way("test road", "unclassified", "asphalt", "good", 6.0, [(cu - 80, cv), (cu + 80, cv)])]
    r = U.render(world, 120.0, 60.0, footprint=(cu - 40.0, cv - 40.0, 80.0))
    road = r.road_mask > 0
    assert road.mean() > 0.05
    red = r.image[0].astype(float) / 255.0
    assert abs(np.median(red[road]) - 0.11) < 0.02          # asphalt R 0.110
    assert abs(np.median(red[~road]) - 0.05) < 0.02         # burned R 0.050


def test_window_truth_graph_matches_its_mask():
    """The centrelines of a window and its road mask agree: mask -> graph scores APLS > 0.9
    against the centreline graph, on the window's own grid."""
    from geofire.roads.apls import apls
    from geofire.roads.skeleton import mask_to_graph

    r = W.render_window(5000, 0.0, 0.0, 300.0, village=True)
    grid, truth = W.window_truth(r)
    assert grid.shape == r.road_mask.shape and r.footprint == (0.0, 0.0, 300.0)
    assert truth.number_of_edges() > 10
    assert apls(truth, mask_to_graph(r.road_mask, grid)).apls > 0.9
