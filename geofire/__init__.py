"""geofire: wildfire detection, fire spread and escape routes in map coordinates.

After Liu & Sziranyi, "Active Wildfires Detection and Dynamic Escape Routes Planning for
Humans through Information Fusion between Drones and Satellites".

The public API is importable from here; each name is loaded on first use (PEP 562), so
``import geofire`` stays fast and pulls in neither GDAL nor torch. docs/api.md shows a worked
example per stage.
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

from geofire.errors import ConfigError, GeofireError, InputDataError

__version__ = "0.1.0"

#: public name -> module it lives in
_API: dict[str, str] = {
    # workflows
    "run_workflow": "geofire.workflow.runner",
    "load_workflow": "geofire.workflow.loader",
    "check_workflow": "geofire.workflow.loader",
    "check_wiring": "geofire.workflow.wiring",
    "make_context": "geofire.workflow.runner",
    "Workflow": "geofire.workflow.schema",
    # geo core
    "load_aoi": "geofire.aoi",
    "AOI": "geofire.aoi",
    "GeoGrid": "geofire.grid",
    "open_raster": "geofire.grid",
    "read_to_grid": "geofire.grid",
    "write_raster": "geofire.grid",
    "read_vectors": "geofire.vectors",
    # satellite
    "open_source": "geofire.sentinel2.readers",
    "ingest": "geofire.sentinel2.ingest",
    "compute_fire_products": "geofire.fire.products",
    "FireParams": "geofire.fire.products",
    # roads
    "segment_ortho": "geofire.roads.pipeline",
    "build_road_graph": "geofire.roads.pipeline",
    "graph_from_vectors": "geofire.roads.vector",
    "read_graph": "geofire.roads.graph_io",
    "write_graph": "geofire.roads.graph_io",
    # fire spread
    "FireSpreadConfig": "geofire.spread.config",
    "forecast": "geofire.spread.forecast",
    "spread_arrival": "geofire.spread.model",
    "SpreadInputs": "geofire.spread.model",
    "WindSeries": "geofire.spread.model",
    "run_ensemble": "geofire.spread.ensemble",
    "CellularAutomaton": "geofire.spread.ca",
    # routing
    "RoutePlanner": "geofire.routing.evacuation",
    "TravelModel": "geofire.routing.evacuation",
    "Place": "geofire.routing.evacuation",
    "CSRGraph": "geofire.routing.csr",
    "grid_astar": "geofire.routing.grid_astar",
    # outputs
    "export_run": "geofire.export.run",
}

__all__ = ["__version__", "GeofireError", "ConfigError", "InputDataError", *_API]


def __getattr__(name: str) -> Any:
    module = _API.get(name)
    if module is None:
        raise AttributeError(f"module 'geofire' has no attribute {name!r}")
    value = getattr(importlib.import_module(module), name)
    globals()[name] = value  # later lookups skip this function
    return value


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(_API))


if TYPE_CHECKING:  # for type checkers and IDEs: the same names, imported eagerly
    from geofire.aoi import AOI, load_aoi
    from geofire.export.run import export_run
    from geofire.fire.products import FireParams, compute_fire_products
    from geofire.grid import GeoGrid, open_raster, read_to_grid, write_raster
    from geofire.roads.graph_io import read_graph, write_graph
    from geofire.roads.pipeline import build_road_graph, segment_ortho
    from geofire.roads.vector import graph_from_vectors
    from geofire.routing.csr import CSRGraph
    from geofire.routing.evacuation import Place, RoutePlanner, TravelModel
    from geofire.routing.grid_astar import grid_astar
    from geofire.sentinel2.ingest import ingest
    from geofire.sentinel2.readers import open_source
    from geofire.spread.ca import CellularAutomaton
    from geofire.spread.config import FireSpreadConfig
    from geofire.spread.ensemble import run_ensemble
    from geofire.spread.forecast import forecast
    from geofire.spread.model import SpreadInputs, WindSeries, spread_arrival
    from geofire.vectors import read_vectors
    from geofire.workflow.loader import check_workflow, load_workflow
    from geofire.workflow.runner import make_context, run_workflow
    from geofire.workflow.schema import Workflow
    from geofire.workflow.wiring import check_wiring
