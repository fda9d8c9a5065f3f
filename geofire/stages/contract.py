"""The contract between the workflow runner and the stages.

A stage owns one section of the workflow YAML. Its module in ``geofire/stages/`` defines

* ``Config`` -- a :class:`geofire.config.Section`: its part of the YAML;
* ``STAGE`` -- a :class:`Stage`: the section name, ``Config`` and its :class:`Step` list.

A step is a function ``(ctx: StepContext[Config]) -> dict[str, Path]``: it reads its own
section (``ctx.config``), the workflow-wide settings (``ctx.settings``) and the files earlier
steps produced (``ctx.inputs[product]``), writes its files inside ``ctx.run_dir`` (atomically)
and returns them by product name (:mod:`geofire.products`). A step declares what it
``needs`` and what it ``produces``, so a workflow's wiring is checked before anything runs
(:func:`geofire.workflow.wiring.check_wiring`). Steps talk only through files, so the runner
can cache them and a Dask executor can run them elsewhere.

The step functions live in a second module per stage (``<stage>_steps.py``), named here by
import path so that reading a workflow never imports numpy, GDAL or torch.
"""

from __future__ import annotations

import fnmatch
import importlib
import logging
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from datetime import datetime
from pathlib import Path
from typing import TYPE_CHECKING, Any, Generic, TypeVar

if TYPE_CHECKING:
    from geofire.aoi import AOI
    from geofire.grid import GeoGrid
    from geofire.processing_grid import ProcessingGrid

__all__ = ["Notice", "RunSettings", "Stage", "Step", "StepContext", "StepFunction", "matches"]

log = logging.getLogger(__name__)

C = TypeVar("C")

#: A step function: context in, files out by product name.
StepFunction = Callable[["StepContext[Any]"], dict[str, Path]]


@dataclass(frozen=True)
class RunSettings:
    """The workflow-wide settings every step may read (the YAML's top-level fields).

    Attributes
    ----------
    name
        Workflow name: names the run folder and ``NAME.gpkg``.
    reference_time
        Clock origin, timezone-aware UTC: rasters of time store minutes since it.
    resolution_m
        Processing grid resolution, metres.
    margin_m
        Extra margin around the AOI bounds, metres.
    synthetic
        The inputs are synthetic: every output says so.
    grid_window
        The run's grid as (col_off, row_off, width, height) pixels on the AOI grid (the AOI
        bounds plus ``margin_m`` at ``resolution_m``) when it is clipped to the satellite scene;
        None: the whole AOI grid. Decided once per run by
        :func:`geofire.processing_grid.workflow_grid`.
    """

    name: str
    reference_time: datetime
    resolution_m: float = 10.0
    margin_m: float = 0.0
    synthetic: bool = False
    grid_window: tuple[int, int, int, int] | None = None

    @classmethod
    def of(cls, workflow: Any, *, grid_window: tuple[int, int, int, int] | None = None) -> RunSettings:
        """The settings of a :class:`geofire.workflow.schema.Workflow` (or any object with
        its top-level fields).

        Parameters
        ----------
        workflow
            The workflow.
        grid_window
            The window of the run's grid on the AOI grid
            (:attr:`geofire.processing_grid.ProcessingGrid.window`); None: the AOI grid.

        Returns
        -------
        RunSettings
        """
        return cls(name=workflow.name, reference_time=workflow.reference_time,
                   resolution_m=workflow.resolution_m, margin_m=workflow.margin_m,
                   synthetic=workflow.synthetic, grid_window=grid_window)


@dataclass(frozen=True)
class Notice:
    """A partial result a step reports (see :meth:`StepContext.warn`).

    Attributes
    ----------
    kind
        ``trapped`` for people without a safe route; other short words otherwise.
    message
        What happened, in words.
    """

    kind: str
    message: str


@dataclass
class StepContext(Generic[C]):
    """What a step gets to do its work.

    Attributes
    ----------
    config
        The step's own workflow section (None for a step without a section).
    settings
        The workflow-wide settings.
    aoi
        The area of interest in the processing CRS.
    run_dir
        The run folder every output goes into.
    inputs
        Files of earlier steps by product name (the runner records which ones a step reads).
    progress
        Called with one-line status messages.
    notices
        Partial results the step reported with :meth:`warn`.
    """

    config: C
    settings: RunSettings
    aoi: AOI
    run_dir: Path
    inputs: Mapping[str, Path] = field(default_factory=dict)
    progress: Callable[[str], None] = field(default=lambda msg: None)
    notices: list[Notice] = field(default_factory=list)

    @property
    def name(self) -> str:
        """The workflow name."""
        return self.settings.name

    @property
    def reference_time(self) -> datetime:
        """The workflow's clock origin (UTC)."""
        return self.settings.reference_time

    @property
    def synthetic(self) -> bool:
        """Whether the workflow's inputs are synthetic."""
        return self.settings.synthetic

    def warn(self, message: str, *, kind: str = "partial") -> None:
        """Say that a result is partial (a trapped group, a skipped product, a far snap).

        Notices are recorded in the manifest and said on the terminal after the run, also when
        the step is later reused from the cache.

        Parameters
        ----------
        message
            One self-contained sentence or paragraph for the person reading the run.
        kind
            ``trapped`` (people without a safe route: ``geofire run --fail-on-trapped`` exits 3),
            or any other short word (``partial``, ``snap``, ``no_fire``, ...).
        """
        notice = Notice(kind, message)
        if notice not in self.notices:  # the same fact found twice (e.g. once per travel mode) is said once
            log.info("%s", message)  # the CLI says every notice once, after the run
            self.notices.append(notice)

    def processing_grid(self) -> ProcessingGrid:
        """The run's grid and how it relates to the AOI grid (clipped to the satellite scene or not).

        Returns
        -------
        geofire.processing_grid.ProcessingGrid
            Rebuilt from :attr:`RunSettings.grid_window`; reads no file.
        """
        from geofire.processing_grid import window_of

        s = self.settings
        return window_of(self.aoi, s.resolution_m, s.margin_m, s.grid_window)

    def grid(self) -> GeoGrid:
        """The processing grid: the AOI bounds plus ``margin_m`` at ``resolution_m``, clipped to
        the satellite scene when the workflow reads one that does not cover it all (the same
        grid in every step of a run; see :mod:`geofire.processing_grid`)."""
        return self.processing_grid().grid

    def path(self, relative: str) -> Path:
        """Absolute path inside the run folder (parents created)."""
        p = self.run_dir / relative
        p.parent.mkdir(parents=True, exist_ok=True)
        return p


def _no_files(config: Any) -> list[Path]:
    return []


def matches(name: str, patterns: tuple[str, ...] | list[str]) -> bool:
    """Whether a product name is one of ``patterns`` (exact names or shell-style patterns)."""
    return any(name == p or fnmatch.fnmatchcase(name, p) for p in patterns)


@dataclass(frozen=True)
class Step(Generic[C]):
    """One cacheable unit of work.

    Attributes
    ----------
    name
        Step name (``geofire run --from NAME``).
    run
        The step function, or its import path ``"package.module:function"`` (imported on
        first use).
    section
        The workflow section whose value the step gets as ``ctx.config`` and whose config
        the callables below receive (None: the step reads no section).
    sections
        Workflow fields whose values enter the cache key besides the top-level fields every
        step depends on (default: ``section``).
    needs
        Products of earlier steps the step cannot run without: names, or a function of the
        section config returning them. :func:`geofire.workflow.wiring.check_wiring` refuses a
        workflow in which no earlier enabled step declares one of them.
    optional
        Products it reads when an earlier step made them.
    produces
        Products it always writes (names, or a function of the section config).
    may_produce
        Names or shell-style patterns of products it writes depending on the data.
    produces_when
        Products it writes only with certain settings -> those settings, in words (for the
        message when a workflow needs one without them).
    input_files
        The external files it reads (for fingerprints), from the section config.
    enabled
        Whether the workflow asks for this step, from the section config (default: the
        section is present).
    satellite_dependent
        The step depends on satellite input (``geofire watch`` reruns only these).
    description
        One line for progress displays.
    """

    name: str
    run: StepFunction | str
    section: str | None = None
    sections: tuple[str, ...] | None = None
    needs: tuple[str, ...] | Callable[[C], tuple[str, ...]] = ()
    optional: tuple[str, ...] = ()
    produces: tuple[str, ...] | Callable[[C], tuple[str, ...]] = ()
    may_produce: tuple[str, ...] = ()
    produces_when: Mapping[str, str] = field(default_factory=dict)
    input_files: Callable[[C], list[Path]] = _no_files
    enabled: Callable[[C], bool] | None = None
    satellite_dependent: bool = False
    description: str = ""

    @property
    def func(self) -> StepFunction:
        """The step function (imported from :attr:`run` when that is an import path)."""
        if not isinstance(self.run, str):
            return self.run
        module, _, attr = self.run.partition(":")
        fn: StepFunction = getattr(importlib.import_module(module), attr)
        return fn

    def config_of(self, workflow: Any) -> Any:
        """The step's section of ``workflow`` (None when it has no section)."""
        return getattr(workflow, self.section, None) if self.section else None

    def is_enabled(self, workflow: Any) -> bool:
        """Whether ``workflow`` asks for this step."""
        cfg = self.config_of(workflow)
        if self.enabled is not None:
            return bool(self.enabled(cfg))
        return self.section is None or cfg is not None

    def cache_sections(self) -> tuple[str, ...]:
        """Workflow fields whose values enter the step's cache key."""
        if self.sections is not None:
            return self.sections
        return (self.section,) if self.section else ()

    def needs_for(self, workflow: Any) -> tuple[str, ...]:
        """The products this step needs in ``workflow``."""
        return self.needs(self.config_of(workflow)) if callable(self.needs) else self.needs

    def produces_for(self, workflow: Any) -> tuple[str, ...]:
        """The products this step always writes in ``workflow``."""
        return self.produces(self.config_of(workflow)) if callable(self.produces) else self.produces

    def files_for(self, workflow: Any) -> list[Path]:
        """The external files this step reads in ``workflow``."""
        cfg = self.config_of(workflow)
        return list(self.input_files(cfg)) if (cfg is not None or self.section is None) else []

    def may_write(self, product: str, workflow: Any) -> bool:
        """Whether ``product`` is one this step declares (always or depending on the data)."""
        return product in self.produces_for(workflow) or matches(product, self.may_produce)



#: Called by the runner after a whole run succeeded: ``hook(run_dir, settings, config, aoi)``.
SuccessHook = Callable[[Path, RunSettings, Any, "AOI"], None]


@dataclass(frozen=True)
class Stage:
    """One section of the workflow YAML and the steps it enables.

    Attributes
    ----------
    section
        The YAML key (``satellite``, ``roads``, ``fire_spread``, ``routing``, ``outputs``).
    config
        The section's model.
    steps
        Its steps, in data-flow order.
    on_success
        Hooks the runner calls once the whole run has succeeded (e.g. the STAC catalog).
    """

    section: str
    config: type
    steps: tuple[Step[Any], ...]
    on_success: tuple[SuccessHook, ...] = ()
