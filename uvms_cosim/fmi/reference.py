"""Reference results of the FMUs in the FMI cross-check layout, from the in-process core.

``python -m uvms_cosim.fmi.reference`` writes, in each ``fmus/<Name>/``:

- ``<Name>_in.csv``: the inputs (FMUs with inputs), a piecewise-linear table that
  is sampled by linear interpolation at each communication point and held over
  the step;
- ``<Name>_ref.csv``: the outputs at every communication point;
- ``<Name>_ref.opt``: StartTime, StopTime, StepSize (the communication step), RelTol
  and OutputIntervalLength.

The results come from the core objects (``components.build``), stepped the way the
cross-check importers step an FMU (fmpy's ``simulate_fmu``, C hosts): the row at
StartTime is read after initialization with the inputs of StartTime; the row at
t_(k+1) is read after the inputs of t_k were set and the step from t_k was done. A
controller's output at t_(k+1) is therefore computed from its state at t_(k+1) and
the inputs of t_k, which it still holds.

Every communication point is recorded because UvmsArm's disturbance w changes every
``w_period`` (1 ms, the step): a coarser reference cannot follow it. The run has
``ROWS`` points: the most a reference may have before the cross-check tools warn,
and exactly the grid of ``ROWS`` points on which fmpy's ``validate_result`` builds
its tolerance band, so that every point of the band is a reference sample.
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from pathlib import Path

import numpy as np

from .components import build
from .declarations import COMPONENTS
from .folders import fmu_folders

START_TIME = 0.0
STEP_SIZE = 1e-3
ROWS = 1000
"""Rows of a reference result (StartTime included)."""
STOP_TIME = 0.999
"""StartTime + (ROWS - 1) StepSize."""
REL_TOL = 1e-9
"""Agreement of an importer's result with the reference (see :func:`deviation`):
float noise only, with room for another machine's libm."""
INPUT_TIMES = tuple(0.1 * k for k in range(11))


def _vec(name: str) -> list[str]:
    return [f"{name}[{k}]" for k in (1, 2, 3)]


def input_table(name: str) -> tuple[list[str], np.ndarray]:
    """(input names, rows of [time, inputs...]) of the reference input of FMU ``name``.

    UvmsArm gets armature voltages that move every joint (on the fixed base); the
    Vehicle a thrust and an arm's interface in every axis; the VehicleController a
    drifting pose; the joint controllers get the
    default reference trajectory with a decaying, oscillating tracking error and
    currents of the right size, so that every term of the control laws is exercised.
    """
    component = COMPONENTS[name]
    names = component.names("input")
    t = np.array(INPUT_TIMES)
    columns: dict[str, np.ndarray] = {}
    if name == "UvmsArm":
        for j, (mean, amp) in enumerate(((120.0, 60.0), (40.0, 30.0), (15.0, 10.0))):
            columns[f"u_e[{j + 1}]"] = mean + amp * np.sin(2.0 * math.pi * t + j)
        # The paper's fixed base ignores the vehicle's inputs: their start values.
        for v in component.variables:
            if v.causality == "input" and v.name.startswith("base_"):
                columns[v.name] = np.full(t.shape, float(v.start))
    elif name == "Vehicle":
        # Thrust in every axis, and the interface of an arm whose inertia and bias
        # change over the run (a constant rigid body plus a slow oscillation).
        for j, amp in enumerate((400.0, -300.0, 600.0, 150.0, -200.0, 100.0)):
            columns[f"tau[{j + 1}]"] = amp * np.sin(2.0 * math.pi * t + 0.5 * j)
        lam = np.diag([4.0, 4.0, 4.0, 3.0, 3.0, 0.5])
        lam[0, 4] = lam[4, 0] = 2.0
        lam[1, 3] = lam[3, 1] = -2.0
        packed = [lam[i, j] for i in range(6) for j in range(i, 6)]
        for k, value in enumerate(packed):
            columns[f"mount_inertia[{k + 1}]"] = value * (1.0 + 0.2 * np.sin(3.0 * t))
        for j, amp in enumerate((20.0, 10.0, -39.0, 5.0, -8.0, 3.0)):
            columns[f"mount_bias[{j + 1}]"] = amp * np.cos(4.0 * t + j)
        # The momentum interface of the same arm: its rigid body locked, its joints
        # carrying some momentum, and the water pushing it a little.
        for k, value in enumerate(packed):
            columns[f"mount_locked_inertia[{k + 1}]"] = np.full(t.shape, 1.5 * value)
        for j, amp in enumerate((2.0, -1.0, 0.5, 0.3, 0.4, -0.2)):
            columns[f"mount_momentum[{j + 1}]"] = amp * np.sin(2.0 * t + j)
            columns[f"arm_external_impulse[{j + 1}]"] = 1e-3 * amp * np.cos(3.0 * t + j)
    elif name == "VehicleController":
        # A vehicle drifting off its station and rolling, pitching and yawing.
        for j, amp in enumerate((0.3, -0.2, 0.5)):
            columns[f"position[{j + 1}]"] = amp * np.sin(1.5 * t + j)
        half = 0.5 * np.array([0.1, -0.05, 0.2])[None, :] * np.sin(2.0 * t)[:, None]
        quat = np.column_stack([np.cos(np.linalg.norm(half, axis=1)), np.sin(half)])
        for j in range(4):
            columns[f"quaternion[{j + 1}]"] = quat[:, j]
        for j, amp in enumerate((0.2, -0.1, 0.3, 0.05, -0.04, 0.1)):
            columns[f"nu[{j + 1}]"] = amp * np.cos(1.5 * t + j)
    else:
        trajectory = build("JointTrajectory")
        # (3 signals, 11 times, 3 joints)
        q_d, dq_d, ddq_d = np.array([trajectory.evaluate(float(x)) for x in t]).transpose(1, 0, 2)
        error = np.exp(-2.0 * t)[:, None] * np.array([0.05, -0.08, 0.03])
        signals = {
            "q_d": q_d, "dq_d": dq_d, "ddq_d": ddq_d,
            "q": q_d - error * np.cos(3.0 * t)[:, None],
            "dq": dq_d + 0.5 * error * np.sin(3.0 * t)[:, None],
            "i": np.array([20.0, 35.0, 12.0]) * (1.0 + 0.2 * np.sin(5.0 * t))[:, None],
        }
        for signal, values in signals.items():
            for j in range(3):
                columns[f"{signal}[{j + 1}]"] = values[:, j]
    rows = np.column_stack([t] + [columns[n] for n in names]) if names else np.empty((0, 1))
    return names, rows


def _load(u: dict[str, float]) -> tuple[list[float], ...]:
    """(tau, mount_inertia, mount_bias, mount_locked_inertia, mount_momentum,
    arm_external_impulse) of the Vehicle's inputs."""
    return tuple([u[f"{s}[{k}]"] for k in range(1, n + 1)]
                 for s, n in (("tau", 6), ("mount_inertia", 21), ("mount_bias", 6),
                              ("mount_locked_inertia", 21), ("mount_momentum", 6),
                              ("arm_external_impulse", 6)))


def inputs_at(rows: np.ndarray, t: float) -> list[float]:
    """The inputs at time t: linear interpolation of the table ``rows``."""
    return [float(np.interp(t, rows[:, 0], rows[:, j])) for j in range(1, rows.shape[1])]


def reference_result(name: str) -> tuple[list[str], np.ndarray]:
    """(output names, rows of [time, outputs...]) of FMU ``name`` from the core, read
    as the cross-check importers read an FMU (see the module docstring)."""
    component = COMPONENTS[name]
    in_names, table = input_table(name)
    out_names = component.names("output")
    core = build(name)
    n = ROWS - 1
    if name in ("UvmsArm", "Vehicle"):
        core.reset(START_TIME)

    def outputs(t: float, u: dict[str, float]) -> list[float]:
        if name == "UvmsArm":
            ee = core.end_effector()
            # Fixed base: no mount interface, and frame 0 is the world.
            return [*core.x, *ee, *core.external_torque(), *[0.0] * 33, *ee, *[0.0] * 33]
        if name == "Vehicle":
            tau, inertia, bias, *arm_momentum = _load(u)
            x = core.exchanged_state(*arm_momentum)
            acc = core.acceleration(tau, inertia, bias, state=x)
            return [*(float(v) for v in x), *(float(v) for v in acc)]
        if name == "VehicleController":
            return core.output()
        if name == "JointTrajectory":
            q_d, dq_d, ddq_d = core.evaluate(t)
            return [*q_d, *dq_d, *ddq_d, *core.end_effector(q_d)]
        args = [[u[x] for x in _vec(s)] if f"{s}[1]" in u else [0.0, 0.0, 0.0]
                for s in ("q", "dq", "i", "q_d", "dq_d", "ddq_d")]
        out = list(core.output(*args))
        if name == "NNController":
            # du and chi: outputs of the saturation-aware variant, zero for the paper's.
            zero = (0.0, 0.0, 0.0)
            out += [*core.xi, *core.eta, core.V1_value, core.W1_norm, core.W2_norm,
                    *getattr(core, "du", zero), *getattr(core, "chi", zero)]
        return out

    def inputs(t: float) -> dict[str, float]:
        return dict(zip(in_names, inputs_at(table, t))) if in_names else {}

    rows = [[START_TIME, *outputs(START_TIME, inputs(START_TIME))]]
    for k in range(n):
        t = START_TIME + k * STEP_SIZE
        u = inputs(t)
        if name == "UvmsArm":
            core.step(t, STEP_SIZE, [u[x] for x in _vec("u_e")])
        elif name == "Vehicle":
            core.step(t, STEP_SIZE, *_load(u))
        elif name == "VehicleController":
            core.step(STEP_SIZE, *([u[f"{s}[{k}]"] for k in range(1, n + 1)]
                                   for s, n in (("position", 3), ("quaternion", 4), ("nu", 6))))
        elif name != "JointTrajectory":
            outputs(t, u)  # sets the errors of t_k, which the step holds
            core.step(STEP_SIZE)
        t_next = START_TIME + (k + 1) * STEP_SIZE
        rows.append([t_next, *outputs(t_next, u)])
    return out_names, np.array(rows)


def deviation(rows: np.ndarray, reference: np.ndarray) -> np.ndarray:
    """How far a result is from a reference, per output column.

    For each column after time: max_k |y(t_k) - y_ref(t_k)| / max_k |y_ref(t_k)|
    (0 for a reference column of zeros that the result matches, inf if it does not).
    ``rows`` and ``reference`` hold the same times, one row per communication point.
    """
    rows, reference = np.asarray(rows, dtype=float), np.asarray(reference, dtype=float)
    if rows.shape != reference.shape:
        raise ValueError(f"result has shape {rows.shape}, reference {reference.shape}")
    worst = np.max(np.abs(rows[:, 1:] - reference[:, 1:]), axis=0)
    scale = np.max(np.abs(reference[:, 1:]), axis=0)
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.where(worst == 0.0, 0.0, worst / scale)


def cross_check_files(name: str) -> list[str]:
    """The files besides ``<name>.fmu`` that the cross-check layout holds for FMU ``name``."""
    inputs = [f"{name}_in.csv"] if COMPONENTS[name].names("input") else []
    return [f"{name}_ref.csv", f"{name}_ref.opt", *inputs, "ReadMe.txt"]


def write_csv(path: Path, names: list[str], rows: np.ndarray) -> None:
    """A cross-check CSV: quoted header ``"time","<name>",...``, then values with 17
    significant digits."""
    lines = [",".join(f'"{n}"' for n in ["time", *names])]
    lines += [",".join(repr(float(v)) for v in row) for row in rows]
    Path(path).write_text("\n".join(lines) + "\n", encoding="utf-8")


def read_csv(path: Path) -> tuple[list[str], np.ndarray]:
    """(names after time, rows) of a CSV written by :func:`write_csv`."""
    lines = Path(path).read_text(encoding="utf-8").splitlines()
    names = [n.strip('"') for n in lines[0].split(",")]
    if names[0] != "time":
        raise ValueError(f"{path}: first column must be 'time', got '{names[0]}'")
    rows = np.array([[float(x) for x in line.split(",")] for line in lines[1:]])
    return names[1:], rows


def write_references(root: Path | None = None, names: Iterable[str] | None = None
                     ) -> list[Path]:
    """Write the reference files of ``names`` (default: every FMU) under ``root``.

    Parameters
    ----------
    root : folder holding the FMU folders; default the repository's ``fmus``.
    names : model names; None writes all.

    Returns
    -------
    The paths written.
    """
    written = []
    for name, folder in fmu_folders(root, names):
        in_names, table = input_table(name)
        if in_names:
            write_csv(folder / f"{name}_in.csv", in_names, table)
            written.append(folder / f"{name}_in.csv")
        out_names, rows = reference_result(name)
        write_csv(folder / f"{name}_ref.csv", out_names, rows)
        opt = folder / f"{name}_ref.opt"
        opt.write_text(f"StartTime, {START_TIME!r}\nStopTime, {STOP_TIME!r}\n"
                       f"StepSize, {STEP_SIZE!r}\nRelTol, {REL_TOL!r}\n"
                       f"OutputIntervalLength, {STEP_SIZE!r}\n", encoding="utf-8")
        written += [folder / f"{name}_ref.csv", opt]
    return written


if __name__ == "__main__":
    for path in write_references():
        print(path)
