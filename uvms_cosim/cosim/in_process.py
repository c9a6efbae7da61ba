"""Run a scenario without FMI: the same components as plain Python objects.

``uvms-cosim run --in-process`` takes this path. It maps the scenario onto
:func:`uvms_cosim.model.closed_loop.simulate`, the reference implementation of the
Gauss-Seidel exchange, so it supports the standard wiring only: one UvmsArm, one
JointTrajectory and one NNController or PDController, with every controller input
fed from the plant or the reference and u_e fed back to the plant. Its results must
equal the FMU path's to round-off; the test suite checks 1e-9.
"""

from __future__ import annotations

import time as _time
from collections.abc import Callable

import numpy as np

from ..fmi.components import build
from ..model.closed_loop import simulate
from .master import InitializationError, LogMessage, RunResult
from .scenario import ModelInfo, Scenario, ScenarioError, System, builtin_model_info

CONTROLLERS = ("NNController", "PDController")
_ROLE_OF = {"UvmsArm": "plant", "JointTrajectory": "trajectory"}
# Controller input -> (role of the feeding component, its output).
_FEEDS = {"q": ("plant", "q"), "dq": ("plant", "dq"), "i": ("plant", "i"),
          "q_d": ("trajectory", "q_d"), "dq_d": ("trajectory", "dq_d"),
          "ddq_d": ("trajectory", "ddq_d")}


def builtin_models(scenario: Scenario) -> dict[str, ModelInfo]:
    """Model infos of the scenario's components from the declarations (no FMU files).

    Raises
    ------
    ScenarioError
        If a component is not a built-in FMU.
    """
    models = {}
    for inst, spec in scenario.components.items():
        if spec.builtin is None:
            raise ScenarioError(scenario.file, f"components.{inst}.fmu",
                                f"'{spec.fmu}' is not a built-in FMU; --in-process runs "
                                "built-in components only")
        models[inst] = builtin_model_info(spec.builtin)
    return models


def _instances(system: System) -> dict[str, str]:
    """role ("plant", "trajectory", "controller") -> instance name."""
    file = system.scenario.file
    found: dict[str, list[str]] = {"plant": [], "trajectory": [], "controller": []}
    for inst, model in system.models.items():
        role = "controller" if model.model_name in CONTROLLERS else _ROLE_OF.get(
            model.model_name)
        if role is None:
            raise ScenarioError(file, f"components.{inst}", f"{model.model_name} has no "
                                "in-process counterpart")
        found[role].append(inst)
    for role, insts in found.items():
        if len(insts) != 1:
            raise ScenarioError(file, "components", "--in-process needs exactly one UvmsArm, "
                                "one JointTrajectory and one NNController or PDController; "
                                f"found {len(insts)} {role} components")
    return {role: insts[0] for role, insts in found.items()}


def _check_wiring(system: System, roles: dict[str, str]) -> None:
    file = system.scenario.file
    ctrl, plant = roles["controller"], roles["plant"]
    expected = set()
    ctrl_model = system.models[ctrl]
    for var in ctrl_model.names("input"):
        base, _, index = var.partition("[")
        src_role, src_base = _FEEDS[base]
        expected.add((roles[src_role], f"{src_base}[{index}", ctrl, var))
    plant_model = system.models[plant]
    if system.values[plant].get("moving_base", False):
        raise ScenarioError(file, f"components.{plant}.parameters.moving_base",
                            "--in-process runs the paper's fixed base only")
    for var in plant_model.names("input"):
        if var not in plant_model.enabled_by:  # the moving base's inputs
            expected.add((ctrl, var, plant, var))
    actual = {(c.src, c.src_var, c.dst, c.dst_var) for c in system.connections}
    for missing in sorted(expected - actual):
        raise ScenarioError(file, "connections", "--in-process needs the standard wiring; "
                            f"missing {missing[0]}.{missing[1]} -> {missing[2]}.{missing[3]}")
    for extra in sorted(actual - expected):
        raise ScenarioError(file, "connections", "--in-process needs the standard wiring; "
                            f"unexpected {extra[0]}.{extra[1]} -> {extra[2]}.{extra[3]}")


def _fixed_base_signal(signals, role: str, var: str) -> np.ndarray:
    """A recorded output of the closed loop; on the fixed base the plant's mount
    outputs are zero and its world end effector is ``ee`` (as the FMU gives them)."""
    if role == "plant" and var.startswith("mount_"):
        return np.zeros(len(signals["plant.q[1]"]))
    if role == "plant" and var.startswith("ee_world["):
        return signals[f"plant.ee[{var[len('ee_world['):]}"]
    return signals[f"{role}.{var}"]


def check(system: System, algorithm: str | None = None) -> dict[str, str]:
    """Check that ``system`` can run in process; returns role -> instance.

    Raises
    ------
    ScenarioError
        For a non-standard set of components or wiring, or the Jacobi algorithm.
    """
    if (algorithm or system.experiment.algorithm) != "gauss-seidel":
        raise ScenarioError(system.scenario.file, "experiment.algorithm",
                            "--in-process runs the gauss-seidel exchange only")
    roles = _instances(system)
    _check_wiring(system, roles)
    return roles


def run_in_process(system: System, progress: Callable[[int, int], None] | None = None,
                   algorithm: str | None = None) -> RunResult:
    """Run ``system`` through ``closed_loop.simulate`` and record as the master does.

    Raises
    ------
    ScenarioError
        If the scenario is not the standard closed loop (see :func:`check`).
    InitializationError
        If a component rejects its parameters (the message is the component's), or
        its outputs at the start are not finite.

    A component that diverges ends the run as the master ends a run whose FMU
    fails: the rows so far, and ``partial`` naming the instance, time and cause.
    """
    roles = check(system, algorithm)
    objects = {}
    for role, inst in roles.items():
        model = system.models[inst]
        params = {n: v for n, v in system.values[inst].items()
                  if model.variables[n].causality == "parameter"}
        try:
            objects[role] = build(model.model_name, params)
        except (ValueError, KeyError) as exc:
            raise InitializationError(f"{inst} ({model.model_name}): invalid parameter "
                                      f"value: {exc}") from None
    exp = system.experiment
    wall0 = _time.perf_counter()
    result = simulate(objects["plant"], objects["trajectory"], objects["controller"],
                      exp.start, exp.stop, exp.step, progress=progress)
    wall = _time.perf_counter() - wall0
    instance_of = {v: k for k, v in roles.items()}
    data = np.empty((len(result.time), len(system.record)))
    for j, (inst, var) in enumerate(system.record):
        data[:, j] = _fixed_base_signal(result.signals, instance_of[inst], var)
    failure = result.failure
    if failure is None:
        return RunResult(result.time, system.columns(), data, exp.steps, wall, None, [])
    # Reported as the FMU path reports the same failure: the instance, the call that
    # failed (doStep, or the outputs an FMU computes when they are read), the time.
    inst = roles[failure.component]
    call = "doStep" if failure.call == "step" else "computing the outputs"
    message = f"{call} at t = {failure.time:.6g} s: {failure.message}"
    reason = f"{inst} ({system.models[inst].model_name}): {message}"
    if failure.call == "output" and failure.steps == 0:
        # The master exchanges the start values during initialization.
        raise InitializationError(reason)
    partial = {"time": failure.time, "instance": inst, "reason": reason}
    log = [LogMessage(inst, "Error", "logStatusError", message)]
    return RunResult(result.time, system.columns(), data, failure.steps, wall, partial, log)
