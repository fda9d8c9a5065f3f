"""Step function of the ``fire_spread`` stage: one call into :func:`geofire.spread.forecast.forecast`."""

from __future__ import annotations

from pathlib import Path

from geofire.spread.forecast import forecast, forecast_grid
from geofire.stages.contract import StepContext
from geofire.stages.fire_spread import Config

__all__ = ["run_fire_spread"]


def run_fire_spread(ctx: StepContext[Config]) -> dict[str, Path]:
    """Step ``fire_spread``: the forecast on the satellite stack's grid (else the AOI grid)."""
    grid = forecast_grid(ctx.inputs, ctx.grid())
    return forecast(ctx.config, grid=grid, reference_time=ctx.reference_time, out_dir=ctx.run_dir,
                    inputs=ctx.inputs, synthetic=ctx.synthetic, progress=ctx.progress, name=ctx.name)
