"""The paper's cellular automaton (geofire.spread.ca)."""

from __future__ import annotations

import numpy as np
import pytest

from geofire.errors import ConfigError, GeofireError
from geofire.spread.ca import CellularAutomaton, simulate_ca


def _ca(**kw):
    args = dict(spread_probability=0.6, wind_from_deg=270.0, wind_speed_mps=5.0, fire_rc=(40.0, 40.0),
                initial_radius_cells=2.0, rotation_std_deg=15.0, seed=7)
    args.update(kw)
    fl = args.pop("flammable", np.ones((81, 81), bool))
    return CellularAutomaton(fl, **args)


def _disc(shape, centre, radius):
    rr, cc = np.ogrid[: shape[0], : shape[1]]
    return (rr - centre[0]) ** 2 + (cc - centre[1]) ** 2 <= radius * radius + 1e-9


def test_same_seed_identical_different_seed_differs():
    a, b, c = _ca(seed=3), _ca(seed=3), _ca(seed=4)
    for m in (a, b, c):
        m.run(25)
    np.testing.assert_array_equal(a.arrival_step, b.arrival_step)
    assert not np.array_equal(a.arrival_step, c.arrival_step)
    fa = simulate_ca(np.ones((60, 60), bool), n_steps=20, fire_rc=(30, 30), seed=11, wind_speed_mps=3)
    fb = simulate_ca(np.ones((60, 60), bool), n_steps=20, fire_rc=(30, 30), seed=11, wind_speed_mps=3)
    np.testing.assert_array_equal(fa, fb)


def test_one_ring_per_step_with_p1_no_wind():
    r0 = 2.0
    ca = _ca(spread_probability=1.0, wind_speed_mps=0.0, rotation_std_deg=0.0, initial_radius_cells=r0)
    shape = ca.burnt.shape
    np.testing.assert_array_equal(ca.burnt, _disc(shape, (40, 40), r0))
    for k in range(1, 30):
        new = ca.step()
        expected = _disc(shape, (40, 40), r0 + k)
        np.testing.assert_array_equal(ca.burnt, expected, err_msg=f"step {k}")
        ring = expected & ~_disc(shape, (40, 40), r0 + k - 1)
        assert new == ring.sum()
        assert np.all(ca.arrival_step[ring] == k)


def test_wind_moves_fire_downwind_and_arrival_minutes():
    # wind from the west: the fire should move east (increasing column)
    ca = _ca(spread_probability=0.9, wind_speed_mps=10.0, rotation_std_deg=0.0, drift_factor=0.1,
             cell_size_m=10.0, step_duration_s=10.0)
    ca.run(20)
    assert ca.source_rc[1] == pytest.approx(40 + 20 * 10 * 0.1 * 10 / 10)
    rows, cols = np.nonzero(ca.burnt)
    assert cols.mean() > 40 + 5
    assert abs(rows.mean() - 40) < 2
    assert ca.wind_towards_deg == pytest.approx(90.0)
    m = ca.arrival_minutes()
    assert m.dtype == np.float32
    assert np.isnan(m[~ca.burnt]).all()
    np.testing.assert_allclose(m[ca.burnt], ca.arrival_step[ca.burnt] * 10 / 60)


def test_set_wind_starts_a_new_wind_period():
    """Wind from the west for 10 steps, then from the north: the source drifts east, then south."""
    ca = _ca(wind_speed_mps=10.0, rotation_std_deg=0.0, drift_factor=0.1, cell_size_m=10.0, step_duration_s=10.0)
    ca.run(10)
    assert ca.source_rc == pytest.approx([40.0, 50.0])
    ca.set_wind(0.0, 5.0)
    assert ca.wind_towards_deg == pytest.approx(180.0) and ca.wind_speed_mps == 5.0
    ca.run(10)
    assert ca.source_rc == pytest.approx([45.0, 50.0])
    with pytest.raises(ConfigError):
        ca.set_wind(float("nan"), 1.0)
    with pytest.raises(ConfigError):
        ca.set_wind(90.0, -1.0)


def test_non_flammable_barrier_stops_fire():
    fl = np.ones((81, 81), bool)
    fl[:, 50] = False  # a river
    ca = _ca(flammable=fl, spread_probability=1.0, wind_speed_mps=0.0, rotation_std_deg=0.0)
    ca.run(60)
    assert not ca.burnt[:, 50:].any()
    assert ca.burnt[:, 49].any()


def test_rotation_changes_wind():
    ca = _ca(rotation_std_deg=30.0, seed=1)
    d0 = ca.wind_towards_deg
    ca.run(5)
    assert ca.wind_towards_deg != pytest.approx(d0)


def test_flammability_slows_spread():
    fast = _ca(spread_probability=0.8, wind_speed_mps=0, seed=2)
    slow = _ca(spread_probability=0.8, wind_speed_mps=0, seed=2, flammability=np.full((81, 81), 0.3))
    fast.run(15)
    slow.run(15)
    assert slow.burnt.sum() < 0.7 * fast.burnt.sum()


@pytest.mark.parametrize("kw", [dict(spread_probability=1.5), dict(fire_rc=(500.0, 3.0)),
                                dict(wind_speed_mps=-1.0), dict(flammable=np.ones(5, bool))])
def test_bad_inputs(kw):
    with pytest.raises(GeofireError):
        _ca(**kw)
    with pytest.raises(ConfigError):
        simulate_ca(np.ones((5, 5), bool), n_steps=2)
