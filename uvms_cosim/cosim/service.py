"""Run one scenario: load and check it against its FMUs, then run it.

The command line and the sweeps both go through :func:`prepare` and :func:`execute`.
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path

from .master import AlgebraicLoopError, RunResult, exchange_order, run
from .progress import Progress
from .scenario import (
    Scenario,
    ScenarioError,
    System,
    load_models,
    load_scenario,
    resolve,
    with_experiment,
)

DEFAULT_FMU_DIR = Path("build/fmus")
"""Where the built-in FMUs are looked for, and built when missing or stale."""


@dataclass
class Prepared:
    """A scenario checked and ready to run."""

    system: System
    algorithm: str
    in_process: bool


def ready_fmus(names: Iterable[str], fmu_dir: Path, rebuild: bool = True) -> None:
    """Make the built-in FMUs ``names`` ready in ``fmu_dir``: built if missing, rebuilt if stale.

    The default folder is created with its parents when missing; another one must
    exist. ``rebuild=False`` refuses stale FMUs instead.

    Raises
    ------
    FmuDirError
        For an unusable ``fmu_dir``, or a stale FMU with ``rebuild=False``.
    """
    # Imported here: the build machinery (pythonfmu's builder, the readme and reference
    # generators) is needed only where FMUs are built, not by sweep workers or in process.
    from ..fmi.stale import check_fmu_dir, ensure_fmus

    check_fmu_dir(fmu_dir, must_exist=Path(fmu_dir) != DEFAULT_FMU_DIR)
    ensure_fmus(names, fmu_dir, rebuild=rebuild)


def builtin_names(scenario: Scenario) -> list[str]:
    """The built-in FMU names a scenario's components use, sorted."""
    return sorted({s.builtin for s in scenario.components.values() if s.builtin is not None})


def prepare(scenario_file: str | Path, overrides: Sequence[str] = (), in_process: bool = False,
            algorithm: str | None = None, fmu_dir: Path = DEFAULT_FMU_DIR,
            build: bool = True, stop: float | None = None,
            step: float | None = None, strict: bool = False,
            rebuild: bool = True) -> Prepared:
    """Load and check a scenario against its FMUs (or the declarations, in process).

    ``build`` builds missing built-in FMUs into ``fmu_dir`` and rebuilds stale ones
    (``rebuild=False``: a stale FMU is an error), see :func:`ready_fmus`; ``stop`` and
    ``step`` replace the scenario's (``--stop``, ``--step``); ``strict`` refuses
    unconnected inputs (see :func:`~uvms_cosim.cosim.scenario.resolve`).

    Raises
    ------
    ScenarioError
        For any problem with the scenario, its FMUs or the overrides.
    FmuDirError
        For an unusable ``fmu_dir``, or a stale FMU with ``rebuild=False``.
    """
    scenario = with_experiment(load_scenario(scenario_file), stop, step)
    if in_process:
        from .in_process import builtin_models, check

        models = builtin_models(scenario)
    else:
        if build:
            ready_fmus(builtin_names(scenario), fmu_dir, rebuild)
        models = load_models(scenario, fmu_dir)
    system = resolve(scenario, models, overrides, strict)
    try:
        exchange_order(system.models, system.connections)
    except AlgebraicLoopError as exc:
        raise ScenarioError(scenario.file, "connections", str(exc)) from None
    chosen = algorithm or scenario.experiment.algorithm
    if in_process:
        check(system, chosen)
    return Prepared(system, chosen, in_process)


def execute(prepared: Prepared, progress: bool = True, redraw: bool | None = None
            ) -> RunResult:
    """Run a prepared scenario through the master or in process.

    ``progress`` draws a progress line on stderr (``redraw`` as in :class:`Progress`).
    """
    system = prepared.system
    exp = system.experiment
    bar = Progress(system.scenario.name, exp.start, exp.step, redraw=redraw) if progress \
        else None
    try:
        if prepared.in_process:
            from .in_process import run_in_process

            return run_in_process(system, bar, prepared.algorithm)
        return run(system, bar, prepared.algorithm)
    finally:
        if bar is not None:
            bar.close()
