"""metrics.json of one run: the metrics of its signals and the facts of the run."""

from __future__ import annotations

from collections.abc import Sequence

from ..cosim.master import RunResult
from ..cosim.scenario import System
from ..cosim.service import Prepared
from .metrics import PULSE, compute_metrics
from .momentum import momentum_drift, mount_pose


def pulse_of(system: System) -> tuple[float, float]:
    """(start, stop) of the end-effector pulse from the plant's parameters, s."""
    inst = system.roles.get("q", (None, ""))[0]
    if inst is None:
        return PULSE
    model = system.models[inst]
    out = []
    for name, default in zip(("pulse_start", "pulse_stop"), PULSE):
        v = model.variables.get(name)
        value = system.values[inst].get(name, v.start if v is not None else None)
        out.append(float(value) if isinstance(value, int | float) else default)
    return out[0], out[1]


def controller_of(system: System) -> str | None:
    """Model name of the instance whose output is the voltage role ``u``, if any."""
    inst = system.roles.get("u", (None, ""))[0]
    return system.models[inst].model_name if inst is not None else None


def run_metrics(prepared: Prepared, result: RunResult, overrides: Sequence[str]) -> dict:
    """metrics.json of one run."""
    system = prepared.system
    signals = result.signals()
    metrics = compute_metrics(result.time, signals, system.roles, pulse_of(system),
                              mount_pose(system))
    metrics["momentum_drift"] = momentum_drift(system, signals)
    simulated = float(result.time[-1] - result.time[0]) if len(result.time) else 0.0
    metrics.update(
        scenario=system.scenario.name,
        scenario_file=str(system.scenario.file),
        description=system.scenario.description,
        controller=controller_of(system),
        overrides=list(overrides),
        mode="in-process" if prepared.in_process else "fmi",
        algorithm=prepared.algorithm,
        start=system.experiment.start, stop=system.experiment.stop,
        step=system.experiment.step,
        steps=result.steps,
        wall_time=result.wall_time,
        realtime_factor=simulated / result.wall_time if result.wall_time > 0 else None,
        partial=result.partial,
        stopped_early=result.stopped_early,
        unconnected={"inputs": {inst: list(names)
                                for inst, names in system.unconnected.items()},
                     "instances": list(system.isolated)},
    )
    return metrics
