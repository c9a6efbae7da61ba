"""Station keeping of the vehicle: a sampled PID on the pose error in body axes.

At each sample t_k the controller measures the pose and body velocity and computes

    e_p = R(q)^T (p_d - p)                 position error in body axes
    e_a = 2 atan2(|v_e|, w_e) v_e / |v_e|  rotation vector of q_e = q^-1 q_d (w_e >= 0)
    tau = sat(kp e + ki integral(e) - kd nu),  |tau_j| <= tau_max_j

and applies tau from t_k + h on, one sample later (a computation delay of one
sample, as a real controller has). So its output never depends on its inputs at the
same instant, and the vehicle's acceleration can be computed from the thrust before
the controller reads the vehicle: no algebraic loop through the controller. The
integral stops on an axis while that axis saturates in the direction of its error
(conditional integration against windup).
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from .parameters import StationKeepingParameters
from .spatial import FloatArray, rotation_to_quaternion, rpy_to_rotation


def attitude_error(quaternion: Sequence[float], desired: Sequence[float]) -> FloatArray:
    """The rotation vector (body axes) that turns attitude ``quaternion`` into
    ``desired``, with the angle in [0, pi], (3,), rad."""
    w1, x1, y1, z1 = (float(c) for c in quaternion)
    w2, x2, y2, z2 = (float(c) for c in desired)
    # q_e = conj(q) * q_d
    w = w1 * w2 + x1 * x2 + y1 * y2 + z1 * z2
    v = np.array([w1 * x2 - x1 * w2 - y1 * z2 + z1 * y2,
                  w1 * y2 - y1 * w2 - z1 * x2 + x1 * z2,
                  w1 * z2 - z1 * w2 - x1 * y2 + y1 * x2])
    if w < 0.0:
        w, v = -w, -v
    s = float(np.linalg.norm(v))
    if s == 0.0:
        return np.zeros(3)
    return (2.0 * math.atan2(s, w) / s) * v


class StationKeepingController:
    """The PID of the module docstring; its output is the thrust of the last sample."""

    def __init__(self, params: StationKeepingParameters | None = None) -> None:
        p = params if params is not None else StationKeepingParameters()
        self.params = p
        self._p_d = np.array(p.position_d, dtype=float)
        self._q_d = rotation_to_quaternion(rpy_to_rotation(p.rpy_d))
        self._kp, self._ki, self._kd = (np.array(g, dtype=float) for g in (p.kp, p.ki, p.kd))
        self._limit = np.array(p.tau_max, dtype=float)
        self.integral = np.zeros(6)
        self.tau = np.zeros(6)

    def reset(self) -> None:
        """No thrust and no integral, as at the start."""
        self.integral = np.zeros(6)
        self.tau = np.zeros(6)

    def error(self, position: Sequence[float], quaternion: Sequence[float]) -> FloatArray:
        """(e_p, e_a) of the module docstring, (6,)."""
        q = np.asarray(quaternion, dtype=float)
        q = q / np.linalg.norm(q)
        w, x, y, z = q
        # R^T (p_d - p) without building R.
        d = self._p_d - np.asarray(position, dtype=float)
        rot_t = np.array([
            [1.0 - 2.0 * (y * y + z * z), 2.0 * (x * y + w * z), 2.0 * (x * z - w * y)],
            [2.0 * (x * y - w * z), 1.0 - 2.0 * (x * x + z * z), 2.0 * (y * z + w * x)],
            [2.0 * (x * z + w * y), 2.0 * (y * z - w * x), 1.0 - 2.0 * (x * x + y * y)],
        ])
        return np.concatenate([rot_t @ d, attitude_error(q, self._q_d)])

    def output(self) -> list[float]:
        """The thrust wrench applied now (computed at the last sample), (6,)."""
        return [float(v) for v in self.tau]

    def step(self, h: float, position: Sequence[float], quaternion: Sequence[float],
             nu: Sequence[float]) -> None:
        """Sample the measurement, integrate the error over h (s) and compute the
        thrust applied from the next sample on."""
        e = self.error(position, quaternion)
        raw = self._kp * e + self._ki * self.integral - self._kd * np.asarray(nu, dtype=float)
        limited = self._limit > 0.0
        saturated = limited & (np.abs(raw) > self._limit) & (np.sign(raw) == np.sign(e))
        self.integral = self.integral + np.where(saturated, 0.0, e * h)
        self.tau = np.where(limited, np.clip(raw, -self._limit, self._limit), raw)

    def get_state(self) -> list[float]:
        """(integral (6), tau (6))."""
        return [*(float(v) for v in self.integral), *(float(v) for v in self.tau)]

    def set_state(self, state: Sequence[float]) -> None:
        if len(state) != 12:
            raise ValueError(f"station-keeping state must have 12 values, got {len(state)}")
        self.integral = np.array(state[:6], dtype=float)
        self.tau = np.array(state[6:], dtype=float)
