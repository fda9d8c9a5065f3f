"""Names of the GeoPackage layers geofire writes, in one place.

They are part of the output format that QGIS projects, styles and users' scripts rely on
(docs/outputs.md): add names, do not rename them.
"""

from __future__ import annotations

from typing import Final

ACTIVE_FIRE: Final = "active_fire"
BURNED_AREA: Final = "burned_area"
BURN_SEVERITY: Final = "burn_severity"
SMOKE: Final = "smoke"
FIRE_SOURCE: Final = "fire_source"
FIRE_CLUSTERS: Final = "fire_clusters"
PLUME: Final = "plume"
FIRE_ISOCHRONES: Final = "fire_isochrones"
ROAD_EDGES: Final = "road_edges"
ROAD_NODES: Final = "road_nodes"
ROUTES: Final = "routes"
SHELTERS: Final = "shelters"
EVACUEES: Final = "evacuees"
TRIGGER_POINTS: Final = "trigger_points"
EVACUATION_ZONES: Final = "evacuation_zones"
ROAD_LOAD: Final = "road_load"
