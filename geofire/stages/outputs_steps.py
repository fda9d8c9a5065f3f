"""Step functions of the ``outputs`` stage: thin wiring to :mod:`geofire.export`."""

from __future__ import annotations

import logging
from pathlib import Path

from geofire.aoi import AOI
from geofire.export.run import ExportOptions, export_run, parse_time, read_json
from geofire.export.stac import catalog_run_folder
from geofire.stages.contract import RunSettings, StepContext
from geofire.stages.outputs import Config

__all__ = ["run_export", "write_stac"]

log = logging.getLogger(__name__)


def run_export(ctx: StepContext[Config]) -> dict[str, Path]:
    """Step ``export``: every GIS output of the run folder."""
    opts = ExportOptions(**{**ctx.config.model_dump(), "stac": False})
    return export_run(ctx.run_dir, ctx.name, reference_time=ctx.reference_time, synthetic=ctx.synthetic,
                      crs=ctx.aoi.crs, inputs=ctx.inputs, options=opts, progress=ctx.progress,
                      aoi_lonlat=ctx.aoi.lonlat())


def write_stac(run_dir: Path, settings: RunSettings, aoi: AOI) -> None:
    """The run's STAC item/catalog and the AOI catalog ``run_dir/../catalog.json``.

    Called once the whole run has succeeded; a failure is logged, never raised (the run
    succeeded and must say so).

    Parameters
    ----------
    run_dir
        The run folder.
    settings
        The workflow-wide settings (name, reference time, synthetic).
    aoi
        The area of interest (its lon/lat outline is the item's geometry).
    """
    try:
        observed = parse_time(read_json(run_dir / "work/fire_summary.json").get("observed_at"))
        catalog_run_folder(run_dir, settings.name, geometry=aoi.lonlat(), synthetic=settings.synthetic,
                           reference_time=settings.reference_time, observed_at=observed)
    except Exception as exc:  # the run succeeded; a catalog failure must not hide that
        log.error("STAC catalog for %s not written: %s", run_dir, exc)
