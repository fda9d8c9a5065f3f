"""Check a workflow's wiring before anything runs: every product a step needs is declared by
an earlier enabled step.

The runner calls :func:`check_wiring` before it creates a run folder, and ``geofire validate``
reports its problems beside the schema's, so a workflow whose routing has no fire forecast
is refused with the step and the product named, not half-way through a run.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

from geofire.stages import ALL_STEPS, stage_of
from geofire.stages.contract import Step, matches

__all__ = ["WiringProblem", "check_wiring", "enabled_steps", "producers_of"]


@dataclass(frozen=True)
class WiringProblem:
    """A step that needs a product no earlier enabled step of the workflow produces.

    Attributes
    ----------
    step
        The step's name.
    product
        The missing product.
    message
        What is wrong and what to do, in one paragraph.
    """

    step: str
    product: str
    message: str

    def __str__(self) -> str:
        return self.message


def enabled_steps(workflow: Any, steps: Sequence[Step] | None = None) -> list[Step]:
    """The steps ``workflow`` asks for, in data-flow order.

    Parameters
    ----------
    workflow
        A validated :class:`geofire.workflow.schema.Workflow`.
    steps
        The known steps (default: every stage's).

    Returns
    -------
    list of geofire.stages.contract.Step
    """
    return [s for s in (ALL_STEPS if steps is None else steps) if s.is_enabled(workflow)]


def producers_of(product: str, workflow: Any, steps: Sequence[Step] | None = None) -> list[Step]:
    """The known steps that can write ``product`` (whether or not ``workflow`` enables them).

    Parameters
    ----------
    product
        A product name (:mod:`geofire.products`).
    workflow
        The workflow whose section configs decide config-dependent products.
    steps
        The known steps (default: every stage's).

    Returns
    -------
    list of geofire.stages.contract.Step
    """
    out = []
    for s in ALL_STEPS if steps is None else steps:
        configured = s.section is None or s.config_of(workflow) is not None
        writes = s.may_write(product, workflow) if configured else _may_write_by_default(s, product)
        if writes:
            out.append(s)
    return out


def _may_write_by_default(step: Step, product: str) -> bool:
    """Whether a step of a section the workflow lacks would write ``product`` with that
    section's default settings (what adding the section would give)."""
    if product in step.produces_when or matches(product, step.may_produce):
        return True
    if not callable(step.produces):
        return product in step.produces
    try:
        model: Any = stage_of(step.section or "").config
        defaults = model.model_construct()  # its defaults, unvalidated
        return product in step.produces(defaults)
    except (KeyError, AttributeError):  # no stage, or the declaration needs a required field
        return False


def check_wiring(workflow: Any, steps: Sequence[Step] | None = None) -> list[WiringProblem]:
    """Every need of every enabled step that no earlier enabled step produces.

    Parameters
    ----------
    workflow
        A validated :class:`geofire.workflow.schema.Workflow`.
    steps
        The known steps, in run order (default: every stage's).

    Returns
    -------
    list of WiringProblem
        Empty when the workflow can run.
    """
    known = list(ALL_STEPS if steps is None else steps)
    enabled = enabled_steps(workflow, known)
    names = [s.name for s in enabled]
    earlier: list[Step] = []
    problems: list[WiringProblem] = []
    for step in enabled:
        for need in step.needs_for(workflow):
            # a product an earlier step writes only for some data (a pattern) passes here; the
            # runner checks it again once that step has run
            if not any(s.may_write(need, workflow) for s in earlier):
                problems.append(WiringProblem(step.name, need, _explain(step, need, workflow, known, names)))
        earlier.append(step)
    return problems


def _explain(step: Step, need: str, workflow: Any, known: list[Step], names: list[str]) -> str:
    where = f"step {step.name!r}" + (f" (section {step.section!r})" if step.section else "")
    makers = [s for s in producers_of(need, workflow, known) if s is not step]
    conditional = [s for s in known if need in s.produces_when]
    if conditional:
        how = "; or ".join(f"step {s.name!r} makes it with {s.produces_when[need]}" if s.name in names
                           else f"add the {s.section!r} section with {s.produces_when[need]}"
                           for s in conditional)
    elif not makers:
        how = "no step of geofire produces it; check the section's settings"
    else:
        options = []
        for s in makers:
            if s.name in names:
                options.append(f"step {s.name!r} runs but does not produce {need!r} with these settings")
            elif s.section:
                options.append(f"add the {s.section!r} section (its step {s.name!r} makes it)")
        how = "; or ".join(options) if options else "enable a step that makes it"
    return (f"{where} needs {need!r}, which no earlier step of this workflow produces: {how} "
            f"(steps here: {', '.join(names) or 'none'})")
