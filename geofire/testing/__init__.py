"""Synthetic fixtures for testing code that uses geofire (like ``shapely.testing``).

Everything here is built in code, deterministic for a given seed, and synthetic: label it so
wherever it appears.

* :mod:`geofire.testing.run_folder` -- :func:`make_fixture_run`, a complete run folder (every
  stage's files) for testing the export step and anything else that reads a run folder;
* :mod:`geofire.testing.sentinel2` -- :func:`synthetic_scene`, a small Sentinel-2 reflectance
  scene with known fire, smoke, burn scar and cloud pixels, :func:`to_native` and
  :func:`scl_native` to bring it to the bands' native resolutions for
  :func:`geofire.synth.safe.write_safe`; its spectra are the ``generic_*`` rows of
  :mod:`geofire.synth.spectra`.

Importing it loads numpy and geofire's band tables only; the writers' heavier dependencies
load when called.
"""

from geofire.testing.run_folder import FIXTURE_CRS, REFERENCE_TIME, FixtureRun, make_fixture_run
from geofire.testing.sentinel2 import (
    SPECTRA,
    SyntheticScene,
    scl_native,
    synthetic_scene,
    to_native,
)

__all__ = [
    "FIXTURE_CRS",
    "REFERENCE_TIME",
    "FixtureRun",
    "make_fixture_run",
    "SPECTRA",
    "SyntheticScene",
    "scl_native",
    "synthetic_scene",
    "to_native",
]
