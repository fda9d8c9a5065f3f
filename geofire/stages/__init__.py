"""The stages of a workflow, in data-flow order: one section of the YAML each.

Each stage module (``satellite``, ``roads``, ``fire_spread``, ``routing``, ``evacuation``, ``outputs``) holds
its section's model and the declarations of its steps (what each needs and produces); the
step functions are in the matching ``<stage>_steps`` module, which the runner imports only
when a step runs. See :mod:`geofire.stages.contract` for the contract.
"""

from __future__ import annotations

from geofire.stages import evacuation, fire_spread, outputs, roads, routing, satellite
from geofire.stages.contract import Stage, Step

__all__ = ["STAGES", "ALL_STEPS", "stage_of"]

#: Every stage, in the order its steps run.
STAGES: tuple[Stage, ...] = (satellite.STAGE, roads.STAGE, fire_spread.STAGE, routing.STAGE, evacuation.STAGE,
                              outputs.STAGE)

#: Every known step, in data-flow order.
ALL_STEPS: tuple[Step, ...] = tuple(s for stage in STAGES for s in stage.steps)


def stage_of(section: str) -> Stage:
    """The stage that owns a workflow section.

    Parameters
    ----------
    section
        A YAML key such as ``fire_spread``.

    Returns
    -------
    geofire.stages.contract.Stage

    Raises
    ------
    KeyError
        No stage owns that section.
    """
    for stage in STAGES:
        if stage.section == section:
            return stage
    raise KeyError(section)
