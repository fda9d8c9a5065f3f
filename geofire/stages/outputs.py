"""Workflow stage 'outputs': the ``outputs`` YAML section (`Config`) and the step ``export``.

The step runs last. It gathers whatever the earlier steps wrote (``work/fire.gpkg``,
``work/road_graph.gpkg``, ``work/fire_spread.gpkg``, ``work/routing.gpkg``, ``rasters/*.tif``,
``routes.geojson``; any may be missing) and writes ``NAME.gpkg`` (styled layers),
``fire.geojson`` (RFC 7946), ``NAME.qgz`` (QGIS project with an A3 print layout; ``map.pdf`` and
``map.png`` printed from it where PyQGIS is installed), ``map.html`` (offline web map, assets in
``web/``), ``quicklooks/map_*.png`` and
``quicklooks/map_fire_routes.gif``, ``validation.json`` (GeoJSON and COG checks), and sidecar
``rasters/*.qml`` styles; where PyQGIS is installed QGIS also exports every style as SLD
(``styles/<layer>.sld``, ``rasters/<name>.sld``). The STAC catalog (``catalog.json`` +
``item.json`` in the run folder, ``outputs/NAME/catalog.json`` for the AOI) is written by a
success hook once the whole run has succeeded, so it always names the right run and never a
failed one. The step functions are in :mod:`geofire.stages.outputs_steps`; the work is done by
:mod:`geofire.export`.
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

from pydantic import Field

from geofire import products as P
from geofire.config import Bool, Int, Section
from geofire.stages.contract import RunSettings, Stage, Step

if TYPE_CHECKING:
    from geofire.aoi import AOI

__all__ = ["Config", "STAGE"]

#: Everything the step may read (all optional: it exports what exists). Rasters are also found
#: by scanning ``rasters/``; the names here only make their changes rerun the step.
_READS = (
    P.FIRE_VECTORS, P.FIRE_SUMMARY, P.ROAD_GRAPH, P.FIRE_SPREAD_VECTORS, P.ROUTES_GEOJSON, P.ROUTING_VECTORS,
    P.S2_STACK, *P.ARRIVAL_RASTERS, P.ACTIVE_FIRE, P.BURNED_AREA, P.BURN_SEVERITY, P.SMOKE, P.NDVI, P.NBR,
    P.ROAD_PROBABILITY, P.ROAD_MASK, P.UAV_NDVI, *(P.burn_probability(h) for h in (1, 2, 3, 6)),
    P.FIRE_SPREAD_SUMMARY, P.ROUTING_SUMMARY, P.EVACUATION_VECTORS, P.EVACUATION_SUMMARY,
)


class Config(Section):
    """The ``outputs`` section of a workflow: which GIS outputs the export step writes."""

    gpkg: Bool = Field(True, description="Write NAME.gpkg: every vector layer, each with its default QGIS style")
    geojson: Bool = Field(True, description="Write fire.geojson (RFC 7946: lon/lat, CCW rings, <= 7 decimals, bbox)")
    qgis_project: Bool = Field(
        True, description="Write NAME.qgz: a QGIS project with every layer, styled, relative paths")
    quicklooks: Bool = Field(True, description="Draw the paper's figures as PNG maps in quicklooks/map_*.png")
    animation: Bool = Field(True, description="Draw quicklooks/map_fire_routes.gif (fire and travellers over time)")
    animation_frames: Int = Field(12, ge=2, le=120, description="Frames of the GIF, evenly spaced in time")
    frame_ms: Int = Field(500, ge=20, le=10_000, description="Milliseconds per GIF frame")
    dpi: Int = Field(120, ge=50, le=400, description="Resolution of the PNG quicklooks, dots per inch")
    geojson_precision: Int = Field(7, ge=1, le=7, description="Decimals of lon/lat in GeoJSON (7 = about 1 cm)")
    stac: Bool = Field(True, description="Write the STAC catalog (run item + outputs/NAME/catalog.json)")
    place: str = Field("", max_length=200, description="The place named in the map sheet's title (default: the "
                       "workflow name)")
    print_map: Bool = Field(True, description="Print the QGIS project's A3 map sheet to map.pdf and map.png with "
                            "QGIS where PyQGIS is installed (the sheet is in NAME.qgz either way)")
    web_map: Bool = Field(True, description="Write map.html (+ web/): an offline web map (Leaflet, bundled) with "
                          "the fire isochrones on a time slider, routes, people, shelters and the satellite backdrop")
    sld: Bool = Field(True, description="Export every layer's style as SLD with QGIS where PyQGIS is installed: "
                      "styles/<layer>.sld and the GeoPackage's styleSLD column, rasters/<name>.sld beside each .qml "
                      "(for GeoServer, MapServer and other GIS)")
    fix_cogs: Bool = Field(
        False, description="Rewrite a raster that is not a valid COG as one, in place (changes an earlier step's "
        "output, so that step reruns next time; default: report it in validation.json)")
    strict: Bool = Field(False, description="Fail the step when an output check fails (default: record it in "
                         "validation.json and log a warning)")


_STEPS = "geofire.stages.outputs_steps"


def _write_stac(run_dir: Path, settings: RunSettings, cfg: Config, aoi: AOI) -> None:
    """Success hook: the run's STAC item/catalog and the AOI catalog beside the run folders."""
    if cfg.stac:
        from geofire.stages.outputs_steps import write_stac

        write_stac(run_dir, settings, aoi)


STAGE = Stage("outputs", Config, (
    Step(
        name="export",
        run=f"{_STEPS}:run_export",
        section="outputs",
        sections=("outputs", "name", "synthetic"),
        optional=_READS,
        produces=(P.EXPORT_VALIDATION,),
        may_produce=(P.GPKG, P.FIRE_GEOJSON, P.QGIS_PROJECT, P.MAP_QUICKLOOK, P.MAP_ANIMATION, P.MAP_PDF, P.MAP_PNG,
                     P.WEB_MAP, P.STYLE_SLD),
        description="styled GeoPackage, RFC 7946 GeoJSON, COG checks, QGIS project, quicklooks",
    ),
), on_success=(_write_stac,))
