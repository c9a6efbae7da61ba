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
from collections.abc import Callable, Sequence
from functools import partial

import numpy as np

from .divergence import DivergenceError, all_finite, first_non_finite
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
        self._previous: tuple[float, list[float]] | None = None
        # ((state, tau, interface), nu_dot, mass matrix with the load, the load's bias)
        # of the last acceleration asked for.
        self._now: tuple | None = None

    def reset(self, time: float = 0.0) -> None:
        """Return to the start pose, at rest, at ``time`` (s)."""
        self.time = float(time)
        self.x = self._x0.copy()
        self._previous = None
        self._now = None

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
        x = [float(v) for v in self.x]
        key = [*x, *(float(v) for v in tau), *(float(v) for v in inertia),
               *(float(v) for v in bias)]
        if self._now is None or self._now[0] != key:
            load, load_bias = self.load(key[19:40], key[40:])
            mass, load_bias = self.model.mass + load, load_bias.tolist()
            nu_dot = self._rates(x, key[13:19], partial(np.linalg.solve, mass), load_bias)[1]
            self._now = (key, nu_dot, mass, load_bias)
        return np.array(self._now[1])

    def _rates(self, x: list[float], tau: list[float], solve: Callable,
               load_bias: list[float]) -> tuple[list[float], list[float]]:
        """(eta_dot, nu_dot) for the state x with the load: ``solve`` maps a right-hand
        side to nu_dot (the mass matrix with the arm's inertia), and its bias."""
        eta_dot, rhs = self.model.terms(x, tau)
        return eta_dot, solve(np.array([r - b for r, b in zip(rhs, load_bias)])).tolist()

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
        tau = [float(v) for v in tau]
        now = [*(float(v) for v in inertia), *(float(v) for v in bias)]
        model = self.model
        terms, rates = model.terms, self._rates
        # The load is linear in the interface: its value and its rate at the body origin
        # (the value as the output's acceleration had it, when it was asked for now).
        x = [float(v) for v in self.x]
        cached = self._now is not None and self._now[0] == [*x, *tau, *now]
        if cached:
            _, nu_dot0, mass0, bias0 = self._now
        else:
            inertia0, bias0 = self.load(now[:21], now[21:])
            mass0, bias0 = model.mass + inertia0, bias0.tolist()
        previous = self._previous
        moving = previous is not None and previous[0] < t
        if moving:
            t0, then = previous
            slope = [(a - b) / (t - t0) for a, b in zip(now, then)]
            inertia1, bias1 = self.load(slope[:21], slope[21:])
            bias1 = bias1.tolist()
        else:  # the interface held (the first step): one matrix for every stage
            held = (np.linalg.inv(mass0).dot, bias0)

        def load_at(s: float, inverse: bool = False) -> tuple[Callable, list[float]]:
            # (solve, bias) of the stage at s; two stages share the middle's matrix,
            # whose inverse then costs less than two solves.
            if not moving:
                return held
            mass = mass0 + s * inertia1
            solve = np.linalg.inv(mass).dot if inverse else partial(np.linalg.solve, mass)
            return solve, [a + s * b for a, b in zip(bias0, bias1)]

        def f(x: list[float], load: tuple[Callable, list[float]]) -> list[float]:
            eta_dot, nu_dot = rates(x, tau, *load)
            return eta_dot + nu_dot

        n = max(1, math.ceil(h / self.max_step - 1e-9))
        hs = h / n
        hh, h6 = 0.5 * hs, hs / 6.0
        for j in range(n):
            s = j * hs
            if j == 0 and cached:
                k1 = terms(x, None)[0] + nu_dot0  # the output's nu_dot at t
            else:
                k1 = f(x, load_at(s))
            mid = load_at(s + hh, inverse=True)
            k2 = f([a + hh * b for a, b in zip(x, k1)], mid)
            k3 = f([a + hh * b for a, b in zip(x, k2)], mid)
            k4 = f([a + hs * b for a, b in zip(x, k3)], load_at(s + hs))
            x = [a + h6 * (b + 2.0 * (c + d) + e) for a, b, c, d, e in zip(x, k1, k2, k3, k4)]
            qw, qx, qy, qz = x[3:7]
            norm = math.sqrt(qw * qw + qx * qx + qy * qy + qz * qz)
            x[3:7] = qw / norm, qx / norm, qy / norm, qz / norm
        if not all_finite(x):
            raise DivergenceError(f"the vehicle's state is not finite after the step "
                                  f"({first_non_finite(STATE_NAMES, x)}): the coupled system "
                                  "diverged")
        self.x = np.array(x)
        self.time = t + h
        self._previous = (float(t), now)
        self._now = None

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
        self._previous = ((float(state[15]), [float(v) for v in state[16:43]])
                          if state[14] else None)
        self._now = None
