"""Workflow stage 'fire_spread': when the fire reaches each place.

Step ``fire_spread`` (section ``fire_spread``, model :class:`geofire.spread.config.FireSpreadConfig`)
is one call into :func:`geofire.spread.forecast.forecast`: ignition from the satellite
stage's detected fire, FIRMS hotspots, points or polygons; fuel, moisture, slope and wind;
the physical model or the paper's cellular automaton; calibration; ensemble. It writes:

* ``fire_arrival`` -> ``rasters/fire_arrival.tif`` (float32 minutes since reference_time, NaN never)
* with an ensemble: ``fire_arrival_p10/_p50/_p90`` and ``burn_probability_<H>h``
* ``fire_spread_vectors`` -> ``work/fire_spread.gpkg`` (layer ``fire_isochrones``, ISO UTC ``valid_at``)
* ``fire_spread_summary`` -> ``work/fire_spread.json``; PNG frames + GIF in ``quicklooks/``.

See docs/fire-spread.md.
"""

from __future__ import annotations

from pathlib import Path

from geofire import products as P
from geofire.spread.config import FireSpreadConfig as Config
from geofire.stages.contract import Stage, Step

__all__ = ["Config", "STAGE"]


def _input_files(c: Config) -> list[Path]:
    files = [c.dem, c.fuel.raster, c.fuel.landcover, c.ignition.polygons,
             c.ignition.firms.path if c.ignition.firms else None,
             c.calibration.perimeter if c.calibration else None]
    return [Path(f) for f in files if f is not None]


def _outputs(c: Config) -> tuple[str, ...]:
    out: tuple[str, ...] = (P.FIRE_ARRIVAL, P.FIRE_SPREAD_VECTORS, P.FIRE_SPREAD_SUMMARY)
    if c.model == "rothermel" and c.ensemble.members > 0:
        out += (P.FIRE_ARRIVAL_P10, P.FIRE_ARRIVAL_P50, P.FIRE_ARRIVAL_P90)
    return out


STAGE = Stage("fire_spread", Config, (
    Step("fire_spread", "geofire.stages.fire_spread_steps:run_fire_spread", section="fire_spread",
         optional=(P.FIRE_VECTORS, P.FIRE_SUMMARY, P.ACTIVE_FIRE, P.BURNED_AREA, P.NDVI, P.S2_STACK, P.ROAD_MASK),
         input_files=_input_files, produces=_outputs, may_produce=(P.BURN_PROBABILITY,),
         produces_when=dict.fromkeys((P.FIRE_ARRIVAL_P10, P.FIRE_ARRIVAL_P50, P.FIRE_ARRIVAL_P90),
                                     "fire_spread.model: rothermel and fire_spread.ensemble.members > 0"),
         satellite_dependent=True,
         description="Fire arrival times (Rothermel + elliptical MTT or the paper's CA), ensembles, isochrones"),
))
