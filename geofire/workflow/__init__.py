"""Workflows: the YAML schema, the wiring check, the cached runner, watch and scale-out."""

from geofire.workflow.loader import check_workflow, load_workflow
from geofire.workflow.runner import make_context, run_workflow
from geofire.workflow.wiring import check_wiring

__all__ = ["check_workflow", "check_wiring", "load_workflow", "make_context", "run_workflow"]
