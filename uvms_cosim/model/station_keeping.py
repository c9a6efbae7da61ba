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
    return np.array(_attitude_error(*(float(c) for c in quaternion),
                                    *(float(c) for c in desired)))


def _attitude_error(w1: float, x1: float, y1: float, z1: float,
                    w2: float, x2: float, y2: float, z2: float) -> tuple[float, float, float]:
    # q_e = conj(q) * q_d
    w = w1 * w2 + x1 * x2 + y1 * y2 + z1 * z2
    vx = w1 * x2 - x1 * w2 - y1 * z2 + z1 * y2
    vy = w1 * y2 - y1 * w2 - z1 * x2 + x1 * z2
    vz = w1 * z2 - z1 * w2 - x1 * y2 + y1 * x2
    if w < 0.0:
        w, vx, vy, vz = -w, -vx, -vy, -vz
    s = math.sqrt(vx * vx + vy * vy + vz * vz)
    if s == 0.0:
        return 0.0, 0.0, 0.0
    k = 2.0 * math.atan2(s, w) / s
    return k * vx, k * vy, k * vz


class StationKeepingController:
    """The PID of the module docstring; its output is the thrust of the last sample."""

    def __init__(self, params: StationKeepingParameters | None = None) -> None:
        p = params if params is not None else StationKeepingParameters()
        self.params = p
        self._p_d = tuple(float(v) for v in p.position_d)
        self._q_d = tuple(float(v) for v in rotation_to_quaternion(rpy_to_rotation(p.rpy_d)))
        self._gains = tuple(zip(*(tuple(float(v) for v in g)
                                  for g in (p.kp, p.ki, p.kd, p.tau_max))))
        self.integral = [0.0] * 6
        self.tau = [0.0] * 6

    def reset(self) -> None:
        """No thrust and no integral, as at the start."""
        self.integral = [0.0] * 6
        self.tau = [0.0] * 6

    def error(self, position: Sequence[float], quaternion: Sequence[float]) -> FloatArray:
        """(e_p, e_a) of the module docstring, (6,)."""
        return np.array(self._error(position, quaternion))

    def _error(self, position: Sequence[float], quaternion: Sequence[float]) -> tuple:
        w, x, y, z = (float(c) for c in quaternion)
        norm = math.sqrt(w * w + x * x + y * y + z * z)
        w, x, y, z = w / norm, x / norm, y / norm, z / norm
        # R^T (p_d - p) without building R.
        dx, dy, dz = (d - float(c) for d, c in zip(self._p_d, position))
        return ((1.0 - 2.0 * (y * y + z * z)) * dx + 2.0 * (x * y + w * z) * dy
                + 2.0 * (x * z - w * y) * dz,
                2.0 * (x * y - w * z) * dx + (1.0 - 2.0 * (x * x + z * z)) * dy
                + 2.0 * (y * z + w * x) * dz,
                2.0 * (x * z + w * y) * dx + 2.0 * (y * z - w * x) * dy
                + (1.0 - 2.0 * (x * x + y * y)) * dz,
                *_attitude_error(w, x, y, z, *self._q_d))

    def output(self) -> list[float]:
        """The thrust wrench applied now (computed at the last sample), (6,)."""
        return list(self.tau)

    def step(self, h: float, position: Sequence[float], quaternion: Sequence[float],
             nu: Sequence[float]) -> None:
        """Sample the measurement, integrate the error over h (s) and compute the
        thrust applied from the next sample on."""
        integral, tau = [], []
        for e, i, v, (kp, ki, kd, limit) in zip(self._error(position, quaternion),
                                                self.integral, nu, self._gains):
            raw = kp * e + ki * i - kd * float(v)
            # Conditional integration: not while the axis saturates towards its error.
            saturated = limit > 0.0 and abs(raw) > limit and (raw > 0.0) == (e > 0.0) \
                and e != 0.0
            integral.append(i if saturated else i + e * h)
            tau.append(min(max(raw, -limit), limit) if limit > 0.0 else raw)
        self.integral, self.tau = integral, tau

    def get_state(self) -> list[float]:
        """(integral (6), tau (6))."""
        return [*self.integral, *self.tau]

    def set_state(self, state: Sequence[float]) -> None:
        if len(state) != 12:
            raise ValueError(f"station-keeping state must have 12 values, got {len(state)}")
        self.integral = [float(v) for v in state[:6]]
        self.tau = [float(v) for v in state[6:]]
