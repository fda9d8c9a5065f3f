"""The seed paper's cellular-automaton fire model (Liu & Sziranyi, section III.B).

The paper describes the model in one paragraph; this module implements it literally and
documents every choice the text leaves open (see ``docs/fire-spread.md``):

Paper: *"a spread probability variable [defines] the probability of fire spreading to
neighboring cells, wind direction and wind speed variables [...], number steps [...], the
fire x and fire y variables define the location of the fire source, and the fire radius
variable defines the initial radius of the fire. [...] The new location of the fire source is
calculated based on the wind direction and wind speed. The wind direction is randomly updated
using a rotation matrix to generate a binary mask of neighboring cells around the fire source.
Using the propagation mask, the fire is propagated to neighboring cells with a certain
probability to increase the radius of the fire [...] The speed of fire propagation is
depending on the flammability of the surface material."*

Interpretations (I1..I8, all configurable where a number is involved):

I1. State. A grid of cells (``[row, col]``, north-up, square cells), a boolean ``burnt``
    raster, a floating fire-source position ``source_rc`` (row, col of the source in pixel
    units, pixel centres at integer coordinates), a wind vector and a fire radius in cells.
    At step 0 every flammable cell whose centre lies within ``initial_radius_cells`` of the
    source is burning (``arrival_step == 0``); a radius below 0.5 still lights the source cell.
I2. Order inside a step (the paper's order): (a) rotate the wind, (b) move the source,
    (c) build the propagation mask, (d) ignite, (e) grow the radius.
I3. Wind rotation: the unit vector pointing where the wind blows *towards* is multiplied by
    the rotation matrix ``[[cos a, -sin a], [sin a, cos a]]`` with ``a ~ N(0,
    rotation_std_deg)`` drawn from the model's own generator. The rotation accumulates (a
    random walk of the direction), as in "the wind direction is randomly updated".
I4. Source drift: the source moves downwind by ``wind_speed_mps * drift_factor *
    step_duration_s / cell_size_m`` cells per step. The paper gives no speed scale; the
    default ``drift_factor = 0.1`` is the "10 % wind-speed rule of thumb" of Cruz &
    Alexander (2019, Fire Safety Journal 104: forward spread ~ 10 % of the 10-m open wind
    speed). With ``wind_speed_mps = 0`` the source stays put.
I5. Propagation mask: a cell is a *candidate* when it is not yet burnt, is flammable, lies
    within the current fire radius of the (moved) source (Euclidean distance between cell
    centres), and touches a cell that was burning before this step (8-neighbourhood, so fire
    cannot jump over a non-flammable barrier such as a river or a road).
I6. Ignition: each candidate ignites independently with probability ``spread_probability``
    times its flammability (``flammability`` raster in [0, 1], default 1 on flammable cells:
    "the speed of fire propagation depends on the flammability of the surface material").
    Random numbers come from ``numpy.random.default_rng(seed)`` and are drawn only for the
    candidate cells in raster order, so the same seed gives identical rasters.
I7. Radius growth: the fire radius grows by ``radius_growth_cells`` (default 1 cell) per
    step ("to increase the radius of the fire"). With ``spread_probability = 1`` and no wind
    the burnt area after step k is therefore exactly the digital disc of radius
    ``initial_radius_cells + k`` (one ring per step).
I8. Time: a step lasts ``step_duration_s``; :func:`simulate_ca` converts arrival steps to
    minutes since the start (``arrival_step * step_duration_s / 60``).

Cells never burn again (no burn-out / re-ignition is modelled; the paper draws a growing red
disc, which is the same thing).
"""

from __future__ import annotations

import logging
import math
from collections.abc import Callable
from typing import Any

import numpy as np

from geofire.errors import ConfigError

__all__ = ["CellularAutomaton", "simulate_ca"]

log = logging.getLogger(__name__)

# 8-neighbourhood offsets (I5).
_NEIGHBOURS = ((-1, -1), (-1, 0), (-1, 1), (0, -1), (0, 1), (1, -1), (1, 0), (1, 1))


def _towards_vector_rc(wind_from_deg: float) -> np.ndarray:
    """Unit vector (d_row, d_col) pointing where the wind blows to, on a north-up grid
    (row grows southwards, col eastwards; angles clockwise from north)."""
    to = math.radians((wind_from_deg + 180.0) % 360.0)
    # map: east = sin, north = cos; row = -north, col = east
    return np.array([-math.cos(to), math.sin(to)], dtype="float64")


class CellularAutomaton:
    """The paper's stochastic fire CA, advanced one step at a time.

    Parameters
    ----------
    flammable
        2-D boolean raster: True where fuel can burn (water, bare ground and, if wanted,
        roads are False). Use :func:`geofire.spread.fuels.flammable_from_ndvi` to build it.
    spread_probability
        Probability that a candidate neighbour cell catches fire in one step (0..1].
    wind_from_deg
        Direction the wind blows *from*, degrees clockwise from north.
    wind_speed_mps
        Wind speed in m/s; drives the drift of the fire source (interpretation I4).
    fire_rc
        Fire source as (row, col) in pixel units (pixel centres at integer values). Map
        coordinates: convert with ``GeoGrid.map_to_pixel`` (or use :func:`simulate_ca`).
    initial_radius_cells
        Initial fire radius in cells (I1).
    rotation_std_deg
        Standard deviation of the random wind rotation per step, degrees (I3).
    seed
        Seed of the model's random generator (an int or a ``numpy.random.SeedSequence``).
    cell_size_m, step_duration_s, drift_factor
        Convert the wind speed into a source drift in cells per step (I4).
    radius_growth_cells
        Growth of the fire radius per step, cells (I7).
    flammability
        Optional float raster in [0, 1] multiplying ``spread_probability`` (I6).

    Attributes
    ----------
    burnt : numpy.ndarray[bool]
        Cells that have caught fire so far (including the initial disc).
    arrival_step : numpy.ndarray[int32]
        Step at which each cell caught fire (0 = initial fire), -1 = not (yet) burnt.
    step_count : int
        Steps done so far.
    source_rc : numpy.ndarray
        Current fire-source position (row, col), float.
    radius_cells : float
        Current fire radius in cells.
    wind_towards_deg : float
        Current direction the wind blows towards (after the random rotations).
    """

    def __init__(
        self,
        flammable: np.ndarray,
        *,
        spread_probability: float,
        wind_from_deg: float,
        wind_speed_mps: float,
        fire_rc: tuple[float, float],
        initial_radius_cells: float,
        rotation_std_deg: float,
        seed: int | np.random.SeedSequence,
        cell_size_m: float = 10.0,
        step_duration_s: float = 60.0,
        drift_factor: float = 0.1,
        radius_growth_cells: float = 1.0,
        flammability: np.ndarray | None = None,
    ) -> None:
        fl = np.asarray(flammable)
        if fl.ndim != 2 or fl.size == 0:
            raise ConfigError(f"flammable must be a non-empty 2-D raster, got shape {fl.shape}")
        if not 0.0 <= spread_probability <= 1.0:
            raise ConfigError(f"spread_probability must be in [0, 1], got {spread_probability}")
        for name, val in (("wind_speed_mps", wind_speed_mps), ("initial_radius_cells", initial_radius_cells),
                          ("rotation_std_deg", rotation_std_deg), ("drift_factor", drift_factor),
                          ("radius_growth_cells", radius_growth_cells)):
            if not (math.isfinite(val) and val >= 0):
                raise ConfigError(f"{name} must be a finite number >= 0, got {val}")
        for name, val in (("cell_size_m", cell_size_m), ("step_duration_s", step_duration_s)):
            if not (math.isfinite(val) and val > 0):
                raise ConfigError(f"{name} must be > 0, got {val}")
        if not math.isfinite(wind_from_deg):
            raise ConfigError(f"wind_from_deg must be finite, got {wind_from_deg}")
        r0, c0 = float(fire_rc[0]), float(fire_rc[1])
        h, w = fl.shape
        if not (-0.5 <= r0 < h - 0.5 and -0.5 <= c0 < w - 0.5):
            raise ConfigError(
                f"fire source (row {r0:.1f}, col {c0:.1f}) lies outside the {h}x{w} grid; "
                "give a fire position inside the area of interest")
        self.flammable = fl.astype(bool, copy=True)
        if flammability is not None:
            fb = np.asarray(flammability, dtype="float64")
            if fb.shape != fl.shape:
                raise ConfigError(f"flammability shape {fb.shape} differs from flammable shape {fl.shape}")
            if np.any(~np.isfinite(fb[self.flammable])) or fb.min() < 0 or fb.max() > 1:
                raise ConfigError("flammability must be finite and within [0, 1] on flammable cells")
            self._prob = np.where(self.flammable, fb * spread_probability, 0.0)
        else:
            self._prob = np.where(self.flammable, float(spread_probability), 0.0)
        self.spread_probability = float(spread_probability)
        self.wind_speed_mps = float(wind_speed_mps)
        self.rotation_std_deg = float(rotation_std_deg)
        self.drift_cells_per_step = wind_speed_mps * drift_factor * step_duration_s / cell_size_m
        self.radius_growth_cells = float(radius_growth_cells)
        self.step_duration_s = float(step_duration_s)
        self.rng = np.random.default_rng(seed)
        self._drift_per_mps = drift_factor * step_duration_s / cell_size_m
        self._wind = _towards_vector_rc(wind_from_deg)
        self.source_rc = np.array([r0, c0], dtype="float64")
        self.radius_cells = float(initial_radius_cells)
        self.step_count = 0
        self.burnt: np.ndarray = np.zeros(fl.shape, dtype=bool)
        self.arrival_step: np.ndarray = np.full(fl.shape, -1, dtype="int32")
        init = self._disc(self.source_rc, max(self.radius_cells, 0.5)) & self.flammable
        if not init.any():
            ri, ci = int(round(r0)), int(round(c0))
            log.warning("the fire source cell (%d, %d) and its initial disc are not flammable: nothing burns", ri, ci)
        self.burnt |= init
        self.arrival_step[init] = 0

    # ---- geometry -----------------------------------------------------------------------
    def _disc(self, centre: np.ndarray, radius: float) -> np.ndarray:
        h, w = int(self.burnt.shape[0]), int(self.burnt.shape[1])
        out = np.zeros((h, w), dtype=bool)
        r0, r1 = max(0, int(math.floor(centre[0] - radius))), min(h, int(math.ceil(centre[0] + radius)) + 1)
        c0, c1 = max(0, int(math.floor(centre[1] - radius))), min(w, int(math.ceil(centre[1] + radius)) + 1)
        if r0 >= r1 or c0 >= c1:
            return out
        rr, cc = np.ogrid[r0:r1, c0:c1]
        out[r0:r1, c0:c1] = (rr - centre[0]) ** 2 + (cc - centre[1]) ** 2 <= radius * radius + 1e-9
        return out

    @property
    def wind_towards_deg(self) -> float:
        d_row, d_col = float(self._wind[0]), float(self._wind[1])
        return math.degrees(math.atan2(d_col, -d_row)) % 360.0

    @property
    def wind_from_deg(self) -> float:
        return (self.wind_towards_deg + 180.0) % 360.0

    # ---- dynamics -----------------------------------------------------------------------
    def set_wind(self, wind_from_deg: float, wind_speed_mps: float) -> None:
        """A new wind period: the wind direction and the source drift restart from these
        values (the random rotation then continues from the new direction).

        Parameters
        ----------
        wind_from_deg
            Direction the wind blows *from*, degrees clockwise from north.
        wind_speed_mps
            Wind speed, m/s, >= 0.

        Raises
        ------
        ConfigError
            If the direction is not finite or the speed is negative or not finite.
        """
        if not math.isfinite(wind_from_deg):
            raise ConfigError(f"wind_from_deg must be finite, got {wind_from_deg}")
        if not (math.isfinite(wind_speed_mps) and wind_speed_mps >= 0):
            raise ConfigError(f"wind_speed_mps must be a finite number >= 0, got {wind_speed_mps}")
        self._wind = _towards_vector_rc(wind_from_deg)
        self.wind_speed_mps = float(wind_speed_mps)
        self.drift_cells_per_step = wind_speed_mps * self._drift_per_mps

    def step(self) -> int:
        """Advance one step (I2).

        Returns
        -------
        int
            Number of cells ignited in this step.
        """
        # (a) random rotation of the wind vector by a rotation matrix (I3)
        if self.rotation_std_deg > 0:
            a = math.radians(self.rng.normal(0.0, self.rotation_std_deg))
            ca, sa = math.cos(a), math.sin(a)
            # rotate in map (east, north) axes: clockwise-positive angle a
            east, north = self._wind[1], -self._wind[0]
            e2, n2 = ca * east + sa * north, -sa * east + ca * north
            self._wind = np.array([-n2, e2])
        # (b) the source drifts downwind (I4)
        self.source_rc = self.source_rc + self._wind * self.drift_cells_per_step
        # (c) propagation mask (I5) within the radius reached at the end of this step
        reach = self.radius_cells + self.radius_growth_cells
        h, w = int(self.burnt.shape[0]), int(self.burnt.shape[1])
        r0 = max(0, int(math.floor(self.source_rc[0] - reach)))
        r1 = min(h, int(math.ceil(self.source_rc[0] + reach)) + 1)
        c0 = max(0, int(math.floor(self.source_rc[1] - reach)))
        c1 = min(w, int(math.ceil(self.source_rc[1] + reach)) + 1)
        new = 0
        if r0 < r1 and c0 < c1:
            # burning neighbours of the window (one-cell halo)
            hr0, hr1, hc0, hc1 = max(0, r0 - 1), min(h, r1 + 1), max(0, c0 - 1), min(w, c1 + 1)
            b = self.burnt[hr0:hr1, hc0:hc1]
            near = np.zeros_like(b)
            for dr, dc in _NEIGHBOURS:
                src = b[max(0, -dr): b.shape[0] - max(0, dr), max(0, -dc): b.shape[1] - max(0, dc)]
                near[max(0, dr): b.shape[0] - max(0, -dr), max(0, dc): b.shape[1] - max(0, -dc)] |= src
            near = near[r0 - hr0: r1 - hr0, c0 - hc0: c1 - hc0]
            rr, cc = np.ogrid[r0:r1, c0:c1]
            in_disc = (rr - self.source_rc[0]) ** 2 + (cc - self.source_rc[1]) ** 2 <= reach * reach + 1e-9
            prob = self._prob[r0:r1, c0:c1]
            cand = near & in_disc & ~self.burnt[r0:r1, c0:c1] & (prob > 0)
            idx = np.flatnonzero(cand)
            if idx.size:
                # (d) ignition with probability p * flammability (I6)
                u = self.rng.random(idx.size)
                lit = idx[u < prob.ravel()[idx]]
                if lit.size:
                    lr, lc = np.unravel_index(lit, cand.shape)
                    self.burnt[lr + r0, lc + c0] = True
                    self.arrival_step[lr + r0, lc + c0] = self.step_count + 1
                    new = int(lit.size)
        # (e) radius growth (I7)
        self.radius_cells = reach
        self.step_count += 1
        return new

    def run(self, n_steps: int, progress: Callable[[int, int], None] | None = None) -> np.ndarray:
        """Advance ``n_steps`` steps; returns ``arrival_step``."""
        if n_steps < 0:
            raise ConfigError(f"n_steps must be >= 0, got {n_steps}")
        for k in range(n_steps):
            self.step()
            if progress is not None:
                progress(k + 1, n_steps)
        return self.arrival_step

    def arrival_minutes(self) -> np.ndarray:
        """Arrival time in minutes since step 0 (I8).

        Returns
        -------
        numpy.ndarray
            float32 raster: ``arrival_step * step_duration_s / 60``; NaN = not burnt.
        """
        out = np.full(self.arrival_step.shape, np.nan, dtype="float32")
        m = self.arrival_step >= 0
        out[m] = self.arrival_step[m] * (self.step_duration_s / 60.0)
        return out


def simulate_ca(
    flammable: np.ndarray,
    *,
    n_steps: int,
    step_duration_s: float = 60.0,
    grid: Any = None,
    fire_xy: tuple[float, float] | None = None,
    fire_rc: tuple[float, float] | None = None,
    spread_probability: float = 0.6,
    wind_from_deg: float = 0.0,
    wind_speed_mps: float = 0.0,
    initial_radius_cells: float = 1.0,
    rotation_std_deg: float = 10.0,
    seed: int | np.random.SeedSequence = 0,
    drift_factor: float = 0.1,
    radius_growth_cells: float = 1.0,
    flammability: np.ndarray | None = None,
    cell_size_m: float | None = None,
) -> np.ndarray:
    """Run the paper's CA for ``n_steps`` and return an arrival-time raster.

    The fire source is ``fire_xy`` (map coordinates on ``grid``, a :class:`GeoGrid`) or
    ``fire_rc`` (row, col). The cell size comes from ``grid`` unless given.

    Returns
    -------
    numpy.ndarray
        float32 minutes since the start (step 0 = 0 min), NaN = not burnt within ``n_steps``.
    """
    if fire_xy is not None:
        if grid is None:
            raise ConfigError("fire_xy (map coordinates) needs the grid; or give fire_rc (row, col)")
        r, c = grid.map_to_pixel(fire_xy[0], fire_xy[1])
        fire_rc = (float(r), float(c))
    if fire_rc is None:
        raise ConfigError("give the fire source: fire_xy (map coordinates) or fire_rc (row, col)")
    if cell_size_m is None:
        cell_size_m = float(grid.cell_size) if grid is not None else 10.0
    ca = CellularAutomaton(
        flammable, spread_probability=spread_probability, wind_from_deg=wind_from_deg,
        wind_speed_mps=wind_speed_mps, fire_rc=fire_rc, initial_radius_cells=initial_radius_cells,
        rotation_std_deg=rotation_std_deg, seed=seed, cell_size_m=cell_size_m,
        step_duration_s=step_duration_s, drift_factor=drift_factor,
        radius_growth_cells=radius_growth_cells, flammability=flammability)
    ca.run(int(n_steps))
    return ca.arrival_minutes()
