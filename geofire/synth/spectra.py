"""Typical surface (bottom-of-atmosphere) reflectance spectra for the synthetic demo scene.

Values are representative numbers per Sentinel-2 band, *approximated* from published
typical spectra, not copied from one sample:

- green vegetation (chlorophyll absorption in B04, the red edge B05-B07, the NIR plateau
  B08/B8A, water absorption in B11/B12): USGS Spectral Library v7 (Kokaly et al. 2017,
  doi:10.5066/F7RR1WDJ) and the ECOSTRESS library (Meerdink et al. 2019,
  doi:10.1016/j.rse.2019.05.015); typical summer forest NDVI 0.75-0.9. August 2022 was a
  record drought in Chongqing, so grass/crops are dry (NDVI ~0.5) and the forest slightly
  stressed.
- bare soil (the purple-red soils of the Sichuan basin, dry): reflectance rising with
  wavelength, B11 > B08 (USGS v7 soils).
- water (a small, slightly turbid reservoir): low everywhere, NIR/SWIR near zero, NDVI < 0
  (Pahlevan et al. 2017, doi:10.1016/j.rse.2017.08.033, typical inland water).
- built-up (concrete/tile roofs mixed with gardens) and asphalt: flat, moderately bright
  spectra (USGS v7 man-made materials).
- fresh burn scar (char and ash): low NIR, relatively high SWIR, so NBR = (B8A-B12)/(B8A+B12)
  is negative (Key & Benson 2006, FIREMON LA-1; Roteta et al. 2019,
  doi:10.1016/j.rse.2018.12.011).
- active flaming front: thermal emission dominates SWIR; B12 saturates (DN 65535) and B11/B8A
  are elevated, meeting the S2 active-fire tests ``B12/B11 >= 1.4``, ``B12/B8A >= 1.4``,
  ``B12 >= 0.15`` (Murphy et al. 2016, doi:10.1016/j.rse.2016.02.027, adapted to S2 by
  Hu, Ban & Nascetti 2021, doi:10.1016/j.jag.2021.102347).
- smoke: a fine-particle aerosol layer, bright in the blue, with optical depth falling with
  wavelength as lambda^-alpha, Angstrom exponent alpha ~1.8 for biomass-burning smoke
  (Eck et al. 1999, doi:10.1029/1999JD900923), so SWIR sees through it.

The ``generic_*`` rows are a second, named variant for the small test scenes of
:mod:`geofire.testing.sentinel2`: typical values of the ESA Sentinel-2 User Handbook, not tuned
to the case-study site (Hu et al. 2021 Fig. 3 for the flaming front): green vegetation, a
charred burn scar, a flaming front, bluish smoke that is transparent in the SWIR, and a bright
cloud. The detector tests are calibrated on them. ``generic_fire`` B12 is 6.4535, the
reflectance of a saturated DN (65535) under the 05.10 offset, ``(65535 - 1000) / 10000``:
any value ``>= 6.0`` in these rows means "saturated".
"""

from __future__ import annotations

import numpy as np

#: Sentinel-2 band names in product order.
BANDS: tuple[str, ...] = ("B01", "B02", "B03", "B04", "B05", "B06", "B07", "B08", "B8A",
                          "B09", "B10", "B11", "B12")
#: Central wavelengths in nm (S2A, ESA Sentinel-2 MSI technical guide).
WAVELENGTH_NM: dict[str, float] = {
    "B01": 442.7, "B02": 492.4, "B03": 559.8, "B04": 664.6, "B05": 704.1, "B06": 740.5,
    "B07": 782.8, "B08": 832.8, "B8A": 864.7, "B09": 945.1, "B10": 1373.5, "B11": 1613.7,
    "B12": 2202.4,
}
#: Native resolution in metres.
RESOLUTION_M: dict[str, int] = {
    "B01": 60, "B02": 10, "B03": 10, "B04": 10, "B05": 20, "B06": 20, "B07": 20, "B08": 10,
    "B8A": 20, "B09": 60, "B10": 60, "B11": 20, "B12": 20,
}

#: Land-cover classes of the synthetic truth map (uint8 codes).
COVER_CLASSES: dict[str, int] = {
    "forest": 1, "grass": 2, "bare": 3, "water": 4, "village": 5, "road": 6,
}

#   band:      B01    B02    B03    B04    B05    B06    B07    B08    B8A    B09    B10    B11    B12
_TABLE: dict[str, tuple[float, ...]] = {
    "forest":  (0.020, 0.025, 0.050, 0.030, 0.085, 0.215, 0.270, 0.300, 0.315, 0.310, 0.003, 0.160, 0.075),
    "grass":   (0.040, 0.050, 0.085, 0.085, 0.135, 0.200, 0.235, 0.265, 0.275, 0.270, 0.004, 0.290, 0.175),
    "bare":    (0.080, 0.100, 0.140, 0.185, 0.210, 0.230, 0.250, 0.265, 0.275, 0.275, 0.005, 0.340, 0.285),
    "water":   (0.050, 0.055, 0.062, 0.040, 0.035, 0.022, 0.018, 0.015, 0.012, 0.010, 0.001, 0.006, 0.004),
    "village": (0.090, 0.100, 0.120, 0.130, 0.150, 0.170, 0.180, 0.200, 0.210, 0.210, 0.005, 0.240, 0.200),
    "asphalt": (0.070, 0.080, 0.090, 0.100, 0.110, 0.120, 0.130, 0.140, 0.145, 0.150, 0.004, 0.170, 0.150),
    "track":   (0.065, 0.080, 0.115, 0.135, 0.170, 0.215, 0.240, 0.265, 0.275, 0.270, 0.005, 0.310, 0.225),
    "burned":  (0.040, 0.040, 0.045, 0.050, 0.060, 0.070, 0.080, 0.090, 0.100, 0.100, 0.003, 0.165, 0.185),
    "cloud":   (0.520, 0.540, 0.560, 0.570, 0.580, 0.590, 0.600, 0.610, 0.610, 0.500, 0.060, 0.420, 0.300),
    "smoke":   (0.300, 0.280, 0.260, 0.240, 0.230, 0.220, 0.210, 0.200, 0.200, 0.190, 0.003, 0.150, 0.100),
    # generic variant (see module doc)
    "generic_vegetation": (0.03, 0.035, 0.06, 0.04, 0.10, 0.25, 0.30, 0.33, 0.34, 0.12, 0.005, 0.18, 0.09),
    "generic_burned": (0.04, 0.045, 0.055, 0.07, 0.09, 0.10, 0.11, 0.12, 0.13, 0.05, 0.005, 0.20, 0.24),
    "generic_fire":   (0.05, 0.06, 0.07, 0.09, 0.12, 0.15, 0.17, 0.20, 0.25, 0.10, 0.005, 0.80, 6.4535),
    "generic_smoke":  (0.25, 0.22, 0.17, 0.13, 0.15, 0.25, 0.29, 0.31, 0.32, 0.12, 0.006, 0.17, 0.09),
    "generic_cloud":  (0.55, 0.60, 0.58, 0.57, 0.58, 0.60, 0.61, 0.62, 0.62, 0.25, 0.08, 0.45, 0.30),
}


def spectrum(name: str) -> np.ndarray:
    """Reflectance of ``name`` (see module doc) for the 13 bands, float32, order :data:`BANDS`."""
    return np.asarray(_TABLE[name], dtype="float32")


def reflectance(name: str) -> dict[str, float]:
    """The table row ``name`` by band, at full (float64) precision.

    Parameters
    ----------
    name : str
        A row of the table (see module doc), e.g. ``"forest"`` or ``"generic_burned"``.

    Returns
    -------
    dict of str to float
        Reflectance (unitless, 0..1; >= 6.0 marks a saturated band) per band name, in the
        order of :data:`BANDS`.
    """
    return dict(zip(BANDS, _TABLE[name], strict=True))


def smoke_weight(band: str, alpha: float = 1.8) -> float:
    """Relative smoke opacity in ``band`` versus B02: (lambda / lambda_B02) ** -alpha, the
    Angstrom law for aerosol optical depth (Eck et al. 1999)."""
    return float((WAVELENGTH_NM[band] / WAVELENGTH_NM["B02"]) ** (-alpha))


def ndvi(s: np.ndarray) -> float:
    """NDVI = (B08 - B04) / (B08 + B04) of a 13-band spectrum (Rouse et al. 1974)."""
    b4, b8 = float(s[3]), float(s[7])
    return (b8 - b4) / (b8 + b4)
