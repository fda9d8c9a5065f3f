"""Names of the products the workflow steps hand to each other, in one place.

A step returns its files by these logical names, declares the ones it needs, reads and
produces (:class:`geofire.stages.contract.Step`), and the runner records them in the manifest.
Products whose names depend on the data (one raster per spectral index, one quicklook per
view) are declared with a shell-style pattern (:data:`ACTIVE_FIRE_ALGORITHM` and friends).

The names below are part of the manifest format: renaming one changes every run folder's
``manifest.json`` and invalidates the cache, so add names, do not rename them.
"""

from __future__ import annotations

from typing import Final

# ---- satellite step: the band stack on the AOI grid
S2_STACK: Final = "s2_stack"
S2_MASKS: Final = "s2_masks"
S2_STACK_PRE: Final = "s2_stack_pre"
S2_MASKS_PRE: Final = "s2_masks_pre"
PRE_FIRE_DATE: Final = "pre_fire_date"
#: With a mosaic of several tiles as ``satellite.scene``: the tile each pixel came from.
SCENE_TILE: Final = "scene_tile"

# ---- fire_products step
FIRE_VECTORS: Final = "fire_vectors"
FIRE_SUMMARY: Final = "fire_summary"
ACTIVE_FIRE: Final = "active_fire"
ACTIVE_FIRE_AGREEMENT: Final = "active_fire_agreement"
#: One mask per active-fire algorithm that ran (``active_fire_hu2021``, ...).
ACTIVE_FIRE_ALGORITHM: Final = "active_fire_*"
BURNED_AREA: Final = "burned_area"
SMOKE: Final = "smoke"
NDVI: Final = "ndvi"
NBR: Final = "nbr"
NBR2: Final = "nbr2"
BAIS2: Final = "bais2"
DNBR: Final = "dnbr"
RDNBR: Final = "rdnbr"
RBR: Final = "rbr"
DNBR2: Final = "dnbr2"
BURN_SEVERITY: Final = "burn_severity"
#: The fire_products step's PNG views (``quicklook_true_colour``, ...).
FIRE_QUICKLOOK: Final = "quicklook_*"

# ---- roads steps
ROAD_PROBABILITY: Final = "road_probability"
ROAD_MASK: Final = "road_mask"
UAV_NDVI: Final = "uav_ndvi"
ROAD_GRAPH: Final = "road_graph"
ROAD_GRAPH_SUMMARY: Final = "road_graph_summary"
ROAD_GRAPH_QUICKLOOK: Final = "road_graph_quicklook"

# ---- fire_spread step
FIRE_ARRIVAL: Final = "fire_arrival"
FIRE_ARRIVAL_P10: Final = "fire_arrival_p10"
FIRE_ARRIVAL_P50: Final = "fire_arrival_p50"
FIRE_ARRIVAL_P90: Final = "fire_arrival_p90"
#: Ensemble burn probability ``H`` hours after the reference time (``burn_probability_3h``).
BURN_PROBABILITY: Final = "burn_probability_*"
FIRE_SPREAD_VECTORS: Final = "fire_spread_vectors"
FIRE_SPREAD_SUMMARY: Final = "fire_spread_summary"

#: The arrival-time rasters routing can close roads by.
ARRIVAL_RASTERS: Final = (FIRE_ARRIVAL, FIRE_ARRIVAL_P10, FIRE_ARRIVAL_P50, FIRE_ARRIVAL_P90)

# ---- routing step
ROUTES_GEOJSON: Final = "routes_geojson"
ROUTING_VECTORS: Final = "routing_vectors"
ROUTING_SUMMARY: Final = "routing_summary"
ROUTING_QUICKLOOK: Final = "routing_quicklook"

# ---- evacuation step
EVACUATION_SUMMARY: Final = "evacuation_summary"
EVACUATION_VECTORS: Final = "evacuation_vectors"
EVACUATION_QUICKLOOK: Final = "evacuation_quicklook"

# ---- export step
GPKG: Final = "gpkg"
FIRE_GEOJSON: Final = "fire_geojson"
QGIS_PROJECT: Final = "qgis_project"
EXPORT_VALIDATION: Final = "export_validation"
#: The export step's maps (``quicklook_overview``, ``quicklook_routes``, ...).
MAP_QUICKLOOK: Final = "quicklook_*"
MAP_ANIMATION: Final = "animation_*"
MAP_PDF: Final = "map_pdf"  # map.pdf: the QGIS project's A3 map sheet, printed by QGIS
MAP_PNG: Final = "map_png"  # map.png: the same sheet as a picture
WEB_MAP: Final = "web_map"  # map.html (+ web/): the offline web map
#: SLD styles exported by QGIS: ``sld_<layer>`` (``styles/<layer>.sld``) per vector layer,
#: ``sld_raster_<name>`` (``rasters/<name>.sld``) per styled raster.
STYLE_SLD: Final = "sld_*"


def burn_probability(hours: float) -> str:
    """The product name of the ensemble burn probability ``hours`` after the reference time.

    Parameters
    ----------
    hours
        Hours after the workflow's reference time.

    Returns
    -------
    str
        E.g. ``burn_probability_3h``, ``burn_probability_1.5h``.
    """
    return f"burn_probability_{hours:g}h"
