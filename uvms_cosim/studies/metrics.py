"""Tracking, effort and energy metrics of a run, from its recorded signals.

Signals are found by role (see ``scenario.ROLES``): ``q``, ``q_d`` (joint angle and
reference, rad), ``ee``, ``ee_d`` (end-effector position and reference, m), ``u``
(armature voltages, V) and ``i`` (armature currents, A). A metric whose signals a
scenario does not have is None.

Definitions (all over the recorded communication points t_0..t_n):

- ``rms_e``, ``max_e``: per joint, RMS and max of |e| with e = q_d - q (rad). RMS
  values are the root mean square of the n + 1 samples (uniform grid).
- ``rms_u``, ``peak_u``: per joint, RMS and max of |u_e| (V); ``rms_i``: RMS of the
  currents (A).
- ``rms_ee``, ``max_ee``: RMS and max of the end-effector error norm |ee_d - ee| (m).
- ``energy``: electrical energy delivered to the motors, the integral of u_e . i
  (J). The master holds u_e constant over each step, so each step contributes
  u_e(t_k) . (i(t_k) + i(t_k+1)) / 2 h: the held voltage times the trapezoidal
  mean current, exact for a current linear over the step.
- ``pulse_peak_e``: max |e| over all joints for pulse_start <= t < pulse_start + 1 s,
  that is 1.5 s <= t < 2.5 s with the paper's pulse (rad).
- ``pulse_recovery``: time from the end of the pulse until the error of every joint
  the pulse disturbed is back within 10 % of its excursion above its pre-pulse
  envelope (envelope + 0.1 (peak - envelope), the envelope being the max |e| over
  the 0.5 s before the pulse and the peak that of the ``pulse_peak_e`` window) and
  stays there for 0.1 s (s). A joint whose peak stays within 1.1 times its envelope
  was not disturbed and counts 0; the slowest joint counts; None if a joint has
  not recovered by the end of the run.
- ``vehicle_max_offset``: max over t of |p(t) - p(t_0)|, the vehicle's distance from
  its start position (m).
- ``vehicle_max_tilt``: max over t of the larger of |roll| and |pitch| of the
  vehicle's attitude (rad).
- ``rms_ee_world``: RMS of |ee_world - ee_d,world| (m), the end effector in the world
  against the reference carried by the vehicle's start pose (the nominal base pose):
  ee_d,world = p(t_0) + R(t_0) (mount position + R_mount ee_d); on the paper's fixed
  base frame 0 is the world and it equals ``rms_ee``.
- ``momentum_drift``: for a free-floating run (no fluid, no gravity, no thrust), max
  over t of |P(t) - P(t_0)| / max_t |P_arm(t)| for the rigid linear and for the
  angular momentum of vehicle and arm in the world (the larger of the two), with
  P_arm the momentum of the arm's links alone; None for any other run.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence

import numpy as np

PULSE = (1.5, 1.7)
"""Default end-effector pulse (start, stop), s; the plant's parameters override it."""

PULSE_WINDOW = 1.0
"""Length of the ``pulse_peak_e`` window from the pulse start, s."""

RECOVERY_FACTOR = 1.1
RECOVERY_FRACTION = 0.1
RECOVERY_HOLD = 0.1
PRE_PULSE = 0.5

UNITS = {
    "rms_e": "rad", "max_e": "rad", "rms_u": "V", "peak_u": "V", "rms_i": "A",
    "rms_ee": "m", "max_ee": "m", "energy": "J", "pulse_peak_e": "rad",
    "pulse_recovery": "s", "wall_time": "s", "steps": "", "realtime_factor": "",
    "vehicle_max_offset": "m", "vehicle_max_tilt": "rad", "rms_ee_world": "m",
    "momentum_drift": "",
}
"""Unit of each metric, for tables."""

ORDER = ("rms_e", "max_e", "rms_ee", "max_ee", "pulse_peak_e", "pulse_recovery", "rms_u",
         "peak_u", "rms_i", "energy", "vehicle_max_offset", "vehicle_max_tilt", "rms_ee_world",
         "momentum_drift", "steps", "wall_time", "realtime_factor")
"""Order of the metrics in tables."""


def role_matrix(signals: Mapping[str, np.ndarray], role: tuple[str, str] | None,
                ) -> np.ndarray | None:
    """(rows, n) array of a role's signal (``instance.base[k]`` or ``instance.base``)."""
    if role is None:
        return None
    inst, base = role
    name = f"{inst}.{base}"
    if name in signals:
        return np.asarray(signals[name], dtype=float)[:, None]
    cols = []
    while f"{name}[{len(cols) + 1}]" in signals:
        cols.append(np.asarray(signals[f"{name}[{len(cols) + 1}]"], dtype=float))
    return np.column_stack(cols) if cols else None


def _rms(x: np.ndarray) -> np.ndarray:
    return np.sqrt(np.mean(x * x, axis=0))


def _floats(x: np.ndarray) -> list[float]:
    return [float(v) for v in x]


def energy(time: np.ndarray, u: np.ndarray, i: np.ndarray) -> float:
    """Electrical energy, J: sum over steps of u(t_k) . (i(t_k) + i(t_k+1)) / 2 dt.

    Parameters
    ----------
    time : (rows,) s. u : (rows, n) V, held over each step. i : (rows, n) A.
    """
    if len(time) < 2:
        return 0.0
    dt = np.diff(time)
    power = np.sum(u[:-1] * 0.5 * (i[:-1] + i[1:]), axis=1)
    return float(np.sum(power * dt))


def pulse_recovery(time: np.ndarray, err: np.ndarray, pulse: tuple[float, float]
                   ) -> float | None:
    """Recovery time of one joint after the pulse, s (see the module docstring).

    Parameters
    ----------
    time : (rows,) s. err : (rows,) |e| of one joint, rad.
    pulse : (start, stop) of the pulse, s.

    Returns
    -------
    float or None
        0 when the pulse did not lift the error above 1.1 times its pre-pulse
        envelope; None when the run ends before the error has recovered.
    """
    start, stop = pulse
    before = (time >= start - PRE_PULSE - 1e-12) & (time < start - 1e-12)
    during = (time >= start - 1e-12) & (time < start + PULSE_WINDOW - 1e-12)
    if not np.any(before) or not np.any(during) or time[-1] < stop:
        return None
    envelope = float(np.max(err[before]))
    peak = float(np.max(err[during]))
    if peak <= RECOVERY_FACTOR * envelope:
        return 0.0
    band = envelope + RECOVERY_FRACTION * (peak - envelope)
    after = np.flatnonzero(time >= stop - 1e-12)
    inside = err[after] <= band
    k = 0
    while k < len(after):
        if not inside[k]:
            k += 1
            continue
        j = k
        while j + 1 < len(after) and inside[j + 1]:
            j += 1
        t0 = time[after[k]]
        # Recovered once it stays in the band for RECOVERY_HOLD (or to the run's end).
        if time[after[j]] - t0 >= RECOVERY_HOLD - 1e-12 or j == len(after) - 1:
            return max(0.0, float(t0 - stop))
        k = j + 1
    return None


def tilt(quaternion: np.ndarray) -> np.ndarray:
    """max(|roll|, |pitch|) of each row of unit quaternions (w, x, y, z), (rows,) rad."""
    w, x, y, z = (quaternion[:, k] for k in range(4))
    roll = np.arctan2(2.0 * (w * x + y * z), 1.0 - 2.0 * (x * x + y * y))
    pitch = np.arcsin(np.clip(2.0 * (w * y - z * x), -1.0, 1.0))
    return np.maximum(np.abs(roll), np.abs(pitch))


def _rotation(quaternion: np.ndarray) -> np.ndarray:
    w, x, y, z = (float(c) for c in quaternion / np.linalg.norm(quaternion))
    return np.array([
        [1.0 - 2.0 * (y * y + z * z), 2.0 * (x * y - w * z), 2.0 * (x * z + w * y)],
        [2.0 * (x * y + w * z), 1.0 - 2.0 * (x * x + z * z), 2.0 * (y * z - w * x)],
        [2.0 * (x * z - w * y), 2.0 * (y * z + w * x), 1.0 - 2.0 * (x * x + y * y)]])


def compute_metrics(time: np.ndarray, signals: Mapping[str, np.ndarray],
                    roles: Mapping[str, tuple[str, str]],
                    pulse: tuple[float, float] = PULSE,
                    mount: tuple[np.ndarray, np.ndarray] | None = None) -> dict:
    """The metrics of one run.

    Parameters
    ----------
    time : (rows,) communication points, s.
    signals : "instance.variable" -> (rows,) recorded values.
    roles : role -> (instance, base name), from ``System.roles``.
    pulse : (start, stop) of the end-effector pulse, s.
    mount : (rotation, position) of frame 0 in the vehicle's body frame; None for the
        paper's fixed base.

    Returns
    -------
    dict
        The keys of ``docs/interface.md`` and ``peak_u``, ``pulse_recovery``; a
        metric without its signals is None. Lists hold one value per joint.
    """
    time = np.asarray(time, dtype=float)
    q = role_matrix(signals, roles.get("q"))
    q_d = role_matrix(signals, roles.get("q_d"))
    ee = role_matrix(signals, roles.get("ee"))
    ee_d = role_matrix(signals, roles.get("ee_d"))
    u = role_matrix(signals, roles.get("u"))
    i = role_matrix(signals, roles.get("i"))
    ee_world = role_matrix(signals, roles.get("ee_world"))
    position = role_matrix(signals, roles.get("vehicle_position"))
    quaternion = role_matrix(signals, roles.get("vehicle_quaternion"))
    out: dict = dict.fromkeys(("rms_e", "max_e", "rms_u", "peak_u", "rms_i", "rms_ee",
                               "max_ee", "energy", "pulse_peak_e", "pulse_recovery",
                               "vehicle_max_offset", "vehicle_max_tilt", "rms_ee_world"))
    if len(time) == 0:
        return out
    if position is not None:
        out["vehicle_max_offset"] = float(np.max(np.linalg.norm(position - position[0], axis=1)))
    if quaternion is not None:
        out["vehicle_max_tilt"] = float(np.max(tilt(quaternion)))
    if ee_world is not None and ee_d is not None:
        if mount is None:
            reference = ee_d
        elif position is not None and quaternion is not None:
            rot, origin = mount
            r0 = _rotation(quaternion[0])
            reference = position[0] + (origin + ee_d @ rot.T) @ r0.T
        else:
            reference = None
        if reference is not None:
            out["rms_ee_world"] = float(_rms(np.linalg.norm(reference - ee_world, axis=1)))
    if q is not None and q_d is not None:
        e = q_d - q
        out["rms_e"] = _floats(_rms(e))
        out["max_e"] = _floats(np.max(np.abs(e), axis=0))
        window = (time >= pulse[0] - 1e-12) & (time < pulse[0] + PULSE_WINDOW - 1e-12)
        if np.any(window) and time[-1] >= pulse[0] + PULSE_WINDOW - 1e-9:
            out["pulse_peak_e"] = float(np.max(np.abs(e[window])))
        # Per joint, against each joint's own envelope: the pulse acts on some joints
        # only, and a large steady error on another joint must not hide it.
        per_joint = [pulse_recovery(time, np.abs(e[:, k]), pulse) for k in range(e.shape[1])]
        out["pulse_recovery"] = None if None in per_joint else max(per_joint)
    if u is not None:
        out["rms_u"] = _floats(_rms(u))
        out["peak_u"] = _floats(np.max(np.abs(u), axis=0))
    if i is not None:
        out["rms_i"] = _floats(_rms(i))
    if ee is not None and ee_d is not None:
        norm = np.linalg.norm(ee_d - ee, axis=1)
        out["rms_ee"] = float(_rms(norm))
        out["max_ee"] = float(np.max(norm))
    if u is not None and i is not None:
        out["energy"] = energy(time, u, i)
    return out


# --------------------------------------------------------------------------- tables
def _format(value) -> str:
    if value is None:
        return "-"
    if isinstance(value, list):
        return ", ".join(_format(v) for v in value)
    if isinstance(value, bool):
        return str(value).lower()
    if isinstance(value, int):
        return str(value)
    if isinstance(value, float):
        if math.isnan(value):
            return "nan"
        return f"{value:.4g}"
    return str(value)


PARTIAL_CELL = "PARTIAL"
"""What a table shows for every metric of a run that failed midway: its numbers
cover only the part before the failure and would read as a result."""


VEHICLE_KEYS = ("vehicle_max_offset", "vehicle_max_tilt", "rms_ee_world", "momentum_drift")
"""The metrics of a run with a vehicle; None in every other run."""


def metrics_table(runs: Sequence[tuple[str, Mapping]]) -> str:
    """A markdown table of the metrics of one or more runs, side by side.

    Parameters
    ----------
    runs : (label, metrics) pairs; lists are shown as comma-separated per-joint values.
        A run with ``partial`` set shows :data:`PARTIAL_CELL` in every row, and a
        line below the table says where and why it stopped.
    """
    header = "| metric | unit | " + " | ".join(label for label, _ in runs) + " |"
    rule = "|---|---|" + "---|" * len(runs)
    lines = [header, rule]
    # The vehicle's rows only when a run has a vehicle (a fixed-base run has none).
    keys = [k for k in ORDER if any(k in m for _, m in runs)
            and (k not in VEHICLE_KEYS or any(m.get(k) is not None for _, m in runs))]
    for key in keys:
        cells = [PARTIAL_CELL if m.get("partial") else _format(m.get(key)) for _, m in runs]
        lines.append(f"| {key} | {UNITS.get(key, '')} | " + " | ".join(cells) + " |")
    partial = [(label, m["partial"]) for label, m in runs if m.get("partial")]
    for label, p in partial:
        lines.append("")
        lines.append(f"{label}: PARTIAL, stopped at t = {p['time']:.6g} s: {p['reason']}")
    return "\n".join(lines)
