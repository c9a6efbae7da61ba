"""The vehicle as a co-simulation component: its state, stepped with the arm's load held.

The arm on the vehicle is seen only through its mount interface (``moving_base.py``):
the apparent inertia Lambda and the bias b at frame 0, with the arm's wrench on the
vehicle -(Lambda A0 + b). Mapped to the body origin with the mount's X, the vehicle
folds X^T Lambda X into its mass matrix and subtracts X^T b from its right-hand side
(as ``coupled.py`` does), so its acceleration at an instant is that of the coupled
system, with no iteration and no delay. Over a communication step Lambda and b are
extrapolated from the last two communication points; that is the only
approximation of the split (``docs/model.md``).

State x = (p, q, nu): 13 floats (``vehicle.py``).
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from .divergence import DivergenceError
from .moving_base import Mount
from .parameters import MountParameters, VehicleParameters
from .spatial import FloatArray, rotation_to_quaternion, rpy_to_rotation, unpack_symmetric
from .vehicle import VehicleModel

STATE_NAMES = (*(f"position[{k}]" for k in (1, 2, 3)),
               *(f"quaternion[{k}]" for k in (1, 2, 3, 4)),
               *(f"nu[{k}]" for k in range(1, 7)))
"""Names of the entries of the vehicle state x."""


class VehiclePlant:
    """The vehicle with the arm's mount interface as an input.

    Parameters
    ----------
    params : the vehicle's parameters.
    mount : where the arm's frame 0 sits on the vehicle.
    position0 : start position of the body origin in the world, m.
    rpy0 : start attitude (roll, pitch, yaw), rad.
    max_step : largest internal RK4 step, s.
    """

    def __init__(self, params: VehicleParameters | None = None,
                 mount: MountParameters | None = None,
                 position0: Sequence[float] = (0.0, 0.0, 0.0),
                 rpy0: Sequence[float] = (0.0, 0.0, 0.0), max_step: float = 1e-3) -> None:
        if not max_step > 0.0:
            raise ValueError(f"vehicle.max_step must be > 0, got {max_step}")
        self.model = VehicleModel(params)
        self.mount = Mount(mount)
        self.max_step = float(max_step)
        self._x0 = np.concatenate([np.asarray(position0, dtype=float),
                                   rotation_to_quaternion(rpy_to_rotation(rpy0)), np.zeros(6)])
        self.time = 0.0
        self.x = self._x0.copy()
        self._previous: tuple[float, FloatArray] | None = None

    def reset(self, time: float = 0.0) -> None:
        """Return to the start pose, at rest, at ``time`` (s)."""
        self.time = float(time)
        self.x = self._x0.copy()
        self._previous = None

    def load(self, inertia: Sequence[float], bias: Sequence[float]
             ) -> tuple[FloatArray, FloatArray]:
        """The arm's (X^T Lambda X, X^T b) at the body origin from its packed mount
        interface (21 upper-triangle values of Lambda, and b, both in frame 0)."""
        tx = self.mount.transform
        return tx.T @ unpack_symmetric(inertia) @ tx, tx.T @ np.asarray(bias, dtype=float)

    def acceleration(self, tau: Sequence[float], inertia: Sequence[float],
                     bias: Sequence[float]) -> FloatArray:
        """nu_dot now, for the thrust wrench tau (body axes, about the body origin) and
        the arm's mount interface, (6,)."""
        return self.model.acceleration(self.x, tau, *self.load(inertia, bias))

    def step(self, t: float, h: float, tau: Sequence[float], inertia: Sequence[float],
             bias: Sequence[float]) -> None:
        """Advance from t to t + h (s) with tau held and the arm's interface extrapolated.

        The interface is extrapolated linearly from its values at the last two
        communication points (held over the first step), which makes the exchange of
        the split second order in the step (``docs/model.md``).

        Raises
        ------
        DivergenceError
            If the state stops being finite; the vehicle then keeps its state at t.
        """
        if not h > 0.0:
            raise ValueError(f"step size must be > 0, got {h}")
        now = np.concatenate([np.asarray(inertia, dtype=float), np.asarray(bias, dtype=float)])
        slope = np.zeros(27)
        if self._previous is not None and self._previous[0] < t:
            slope = (now - self._previous[1]) / (t - self._previous[0])
        tau = np.asarray(tau, dtype=float)
        model = self.model
        kinematics, acceleration = model.kinematics, model.acceleration
        # The load is linear in the interface: its value and its rate at the body origin.
        inertia0, bias0 = self.load(now[:21], now[21:])
        inertia1, bias1 = self.load(slope[:21], slope[21:])

        def f(x: FloatArray, s: float) -> FloatArray:
            return np.concatenate([kinematics(x), acceleration(x, tau, inertia0 + s * inertia1,
                                                               bias0 + s * bias1)])

        n = max(1, math.ceil(h / self.max_step - 1e-9))
        hs = h / n
        x = self.x
        for j in range(n):
            s = j * hs
            k1 = f(x, s)
            k2 = f(x + 0.5 * hs * k1, s + 0.5 * hs)
            k3 = f(x + 0.5 * hs * k2, s + 0.5 * hs)
            k4 = f(x + hs * k3, s + hs)
            x = x + (hs / 6.0) * (k1 + 2.0 * (k2 + k3) + k4)
            x[3:7] /= np.linalg.norm(x[3:7])
        if not np.all(np.isfinite(x)):
            bad = STATE_NAMES[int(np.argmin(np.isfinite(x)))]
            raise DivergenceError(f"the vehicle's state is not finite after the step ({bad}): "
                                  "the coupled system diverged")
        self.x = x
        self.time = t + h
        self._previous = (float(t), now)

    @property
    def position(self) -> FloatArray:
        return self.x[0:3]

    @property
    def quaternion(self) -> FloatArray:
        return self.x[3:7]

    @property
    def nu(self) -> FloatArray:
        return self.x[7:13]

    def get_state(self) -> tuple[float, ...]:
        """(time, *x, has_previous, t_previous, *previous interface): everything that
        determines the future of the vehicle, 43 floats."""
        prev = self._previous
        tail = (0.0, 0.0, *[0.0] * 27) if prev is None else (1.0, prev[0], *prev[1])
        return (self.time, *(float(v) for v in self.x), *(float(v) for v in tail))

    def set_state(self, state: Sequence[float]) -> None:
        """Restore a state from :meth:`get_state`."""
        if len(state) != 43:
            raise ValueError(f"vehicle state must have 43 values, got {len(state)}")
        self.time = float(state[0])
        self.x = np.array(state[1:14], dtype=float)
        self._previous = ((float(state[15]), np.array(state[16:43], dtype=float))
                          if state[14] else None)
