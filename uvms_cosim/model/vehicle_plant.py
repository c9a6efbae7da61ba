"""The vehicle as a co-simulation component: its state, stepped with the arm's load held.

The arm on the vehicle is seen only through its mount interface (``moving_base.py``):
the apparent inertia Lambda and the bias b at frame 0, with the arm's wrench on the
vehicle -(Lambda A0 + b). Mapped to the body origin with the mount's X, the vehicle
folds X^T Lambda X into its mass matrix and subtracts X^T b from its right-hand side
(as ``coupled.py`` does), so its acceleration at an instant is that of the coupled
system, with no iteration and no delay. Over a communication step Lambda and b are
extrapolated from the last two communication points; that is the only
approximation of the split (``docs/model.md``).

With the arm's momentum interface connected as well (its locked rigid inertia and
relative momentum at frame 0, and the impulse of the water and weight on it over
the last step), the vehicle also carries the total rigid momentum T of vehicle and
arm in the world. T changes only by the external impulses of the two, and at each
communication point nu is the velocity at which vehicle and arm together have T
(``docs/model.md``, "Momentum exchange"): the exchange then moves momentum between
them without creating any.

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
from .spatial import (
    FloatArray,
    cross,
    quaternion_to_rotation,
    rotation_floats,
    rotation_to_quaternion,
    rpy_to_rotation,
    unpack_symmetric,
)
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
        # ((state, tau, interface), nu_dot, mass matrix with the load, the load's bias,
        # eta_dot, the right-hand side without the load) of the last acceleration asked for.
        self._now: tuple | None = None
        # The momentum exchange: T at the last communication point, the vehicle's own
        # external impulse since, and (key, T now, x with the balanced nu).
        self._total: FloatArray | None = None
        self._own_impulse = [0.0] * 6
        self._exchanged: tuple | None = None

    def reset(self, time: float = 0.0) -> None:
        """Return to the start pose, at rest, at ``time`` (s)."""
        self.time = float(time)
        self.x = self._x0.copy()
        self._previous = None
        self._now = None
        self._total = None
        self._own_impulse = [0.0] * 6
        self._exchanged = None

    def load(self, inertia: Sequence[float], bias: Sequence[float]
             ) -> tuple[FloatArray, FloatArray]:
        """The arm's (X^T Lambda X, X^T b) at the body origin from its packed mount
        interface (21 upper-triangle values of Lambda, and b, both in frame 0)."""
        tx = self.mount.transform
        return tx.T @ unpack_symmetric(inertia) @ tx, tx.T @ np.asarray(bias, dtype=float)

    def acceleration(self, tau: Sequence[float], inertia: Sequence[float],
                     bias: Sequence[float], state: FloatArray | None = None) -> FloatArray:
        """nu_dot now, for the thrust wrench tau (body axes, about the body origin) and
        the arm's mount interface, (6,); ``state`` in place of x (:meth:`exchanged_state`)."""
        x = [float(v) for v in (self.x if state is None else state)]
        key = [*x, *(float(v) for v in tau), *(float(v) for v in inertia),
               *(float(v) for v in bias)]
        if self._now is None or self._now[0] != key:
            load, load_bias = self.load(key[19:40], key[40:])
            mass, load_bias = self.model.mass + load, load_bias.tolist()
            eta_dot, nu_dot, rhs = self._rates(x, key[13:19], partial(np.linalg.solve, mass),
                                               load_bias)
            self._now = (key, nu_dot, mass, load_bias, eta_dot, rhs)
        return np.array(self._now[1])

    def _rates(self, x: list[float], tau: list[float], solve: Callable,
               load_bias: list[float]) -> tuple[list[float], list[float], list[float]]:
        """(eta_dot, nu_dot, the right-hand side without the load) for the state x with
        the load: ``solve`` maps a right-hand side to nu_dot (the mass matrix with the
        arm's inertia), and its bias."""
        eta_dot, rhs = self.model.terms(x, tau)
        return eta_dot, solve(np.array([r - b for r, b in zip(rhs, load_bias)])).tolist(), rhs

    # ------------------------------------------------------------------ momentum exchange
    def exchanged_state(self, locked: Sequence[float], momentum: Sequence[float],
                        arm_impulse: Sequence[float]) -> FloatArray:
        """x now, with nu from the momentum balance for the arm's momentum interface
        (21 packed values of its locked rigid inertia and its relative momentum at
        frame 0, and the external impulse on it over the last step, world); x itself
        while the interface is not connected (a zero locked inertia), (13,)."""
        if not any(locked):
            return self.x
        return self._exchange(locked, momentum, arm_impulse)[1]

    def _exchange(self, locked, momentum, arm_impulse) -> tuple[FloatArray, FloatArray]:
        """(T, x with the balanced nu) now; kept until the state or the inputs change,
        since the outputs and the next step both need it."""
        key = (*self.x, *locked, *momentum, *arm_impulse)
        if self._exchanged is None or self._exchanged[0] != key:
            total = self._total_momentum(locked, momentum, arm_impulse)
            x = self.x.copy()
            x[7:13] = self._balanced_nu(total, locked, momentum)
            self._exchanged = (key, total, x)
        return self._exchanged[1], self._exchanged[2]

    def _total_momentum(self, locked, momentum, arm_impulse) -> FloatArray:
        """T now: carried over from the last communication point plus the two external
        impulses of the step; at the first point, that of x and the arm's state."""
        if self._total is not None:
            return self._total + np.array(self._own_impulse) + np.asarray(arm_impulse,
                                                                           dtype=float)
        tx = self.mount.transform
        nu = self.x[7:13]
        body = (self.model.rigid_mass @ nu
                + tx.T @ (unpack_symmetric(locked) @ (tx @ nu) + np.asarray(momentum, dtype=float)))
        return self._to_world(self.x, body)

    def _balanced_nu(self, total: FloatArray, locked, momentum) -> FloatArray:
        # In body axes about the body origin, T = (M_RB + X^T A X) nu + X^T c.
        tx = self.mount.transform
        mass = self.model.rigid_mass + tx.T @ unpack_symmetric(locked) @ tx
        relative = (tx.T @ np.asarray(momentum, dtype=float)).tolist()
        rhs = [t - c for t, c in zip(self._body_floats(self.x.tolist(), total.tolist()),
                                     relative)]
        return np.linalg.solve(mass, rhs)

    @staticmethod
    def _to_world(x: FloatArray, body: FloatArray) -> FloatArray:
        """A body-axes momentum or wrench about the body origin as world components
        about the world origin."""
        rot = quaternion_to_rotation(x[3:7])
        lin = rot @ body[:3]
        return np.concatenate([lin, rot @ body[3:] + cross(x[:3], lin)])

    @staticmethod
    def _body_floats(x: list[float], world: list[float]) -> list[float]:
        """A world momentum about the world origin (6 floats) in body axes about the body
        origin for the state x: (R^T f, R^T (m - p x f)), the inverse of :meth:`_to_world`."""
        px, py, pz, w, qx, qy, qz = x[:7]
        fx, fy, fz, mx, my, mz = world
        r00, r01, r02, r10, r11, r12, r20, r21, r22 = rotation_floats(w, qx, qy, qz)
        nx, ny, nz = mx - (py * fz - pz * fy), my - (pz * fx - px * fz), mz - (px * fy - py * fx)
        return [r00 * fx + r10 * fy + r20 * fz, r01 * fx + r11 * fy + r21 * fz,
                r02 * fx + r12 * fy + r22 * fz, r00 * nx + r10 * ny + r20 * nz,
                r01 * nx + r11 * ny + r21 * nz, r02 * nx + r12 * ny + r22 * nz]

    @staticmethod
    def _world_floats(x: list[float], f: list[float]) -> list[float]:
        """:meth:`_to_world` on floats, for the RK4 stages."""
        px, py, pz, w, qx, qy, qz = x[:7]
        fx, fy, fz, mx, my, mz = f
        r00, r01, r02, r10, r11, r12, r20, r21, r22 = rotation_floats(w, qx, qy, qz)
        lx = r00 * fx + r01 * fy + r02 * fz
        ly = r10 * fx + r11 * fy + r12 * fz
        lz = r20 * fx + r21 * fy + r22 * fz
        return [lx, ly, lz, r00 * mx + r01 * my + r02 * mz + py * lz - pz * ly,
                r10 * mx + r11 * my + r12 * mz + pz * lx - px * lz,
                r20 * mx + r21 * my + r22 * mz + px * ly - py * lx]

    def step(self, t: float, h: float, tau: Sequence[float], inertia: Sequence[float],
             bias: Sequence[float], locked: Sequence[float] | None = None,
             momentum: Sequence[float] | None = None,
             arm_impulse: Sequence[float] | None = None) -> None:
        """Advance from t to t + h (s) with tau held and the arm's interface extrapolated.

        The interface is extrapolated linearly from its values at the last two
        communication points (held over the first step), which makes the exchange of
        the split second order in the step (``docs/model.md``). With the arm's
        momentum interface (see :meth:`exchanged_state`), nu first takes its balanced
        value, and the step adds up the vehicle's own external impulse.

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
        rates = self._rates
        total, start = None, self.x
        if locked is not None and any(locked):
            total, start = self._exchange(locked, momentum, arm_impulse)
        # Without thrust, water or weight the vehicle's own impulse is zero: not summed.
        with_impulse = total is not None and model.has_external_forces(tau)
        # The load is linear in the interface: its value and its rate at the body origin
        # (the value as the output's acceleration had it, when it was asked for now).
        x = [float(v) for v in start]
        cached = self._now is not None and self._now[0] == [*x, *tau, *now]
        if cached:
            _, nu_dot0, mass0, bias0, eta_dot0, rhs0 = self._now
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

        stages: list[list[float]] = []  # the external wrench (world) of each stage

        def external(x: list[float], rhs: list[float], nu_dot: list[float]) -> None:
            stages.append(self._world_floats(x, model.external_from_terms(x, rhs, nu_dot)))

        def f(x: list[float], load: tuple[Callable, list[float]]) -> list[float]:
            eta_dot, nu_dot, rhs = rates(x, tau, *load)
            if with_impulse:
                external(x, rhs, nu_dot)
            return eta_dot + nu_dot

        n = max(1, math.ceil(h / self.max_step - 1e-9))
        hs = h / n
        hh, h6 = 0.5 * hs, hs / 6.0
        own = [0.0] * 6
        for j in range(n):
            s = j * hs
            stages.clear()
            if j == 0 and cached:  # the output's terms and nu_dot at t
                k1 = eta_dot0 + nu_dot0
                if with_impulse:
                    external(x, rhs0, nu_dot0)
            else:
                k1 = f(x, load_at(s))
            mid = load_at(s + hh, inverse=True)
            k2 = f([a + hh * b for a, b in zip(x, k1)], mid)
            k3 = f([a + hh * b for a, b in zip(x, k2)], mid)
            k4 = f([a + hs * b for a, b in zip(x, k3)], load_at(s + hs))
            if with_impulse:  # the same quadrature as the state's
                own = [o + h6 * (a + 2.0 * (b + c) + d) for o, a, b, c, d in zip(own, *stages)]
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
        self._total = total
        self._own_impulse = own
        self._exchanged = None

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
        """(time, *x, has_previous, t_previous, *previous interface, has_total, *T,
        *own impulse): everything that determines the future of the vehicle, 56 floats."""
        prev = self._previous
        tail = (0.0, 0.0, *[0.0] * 27) if prev is None else (1.0, prev[0], *prev[1])
        total = (0.0, *[0.0] * 6) if self._total is None else (1.0, *self._total)
        return (self.time, *(float(v) for v in self.x), *(float(v) for v in tail),
                *(float(v) for v in total), *(float(v) for v in self._own_impulse))

    def set_state(self, state: Sequence[float]) -> None:
        """Restore a state from :meth:`get_state`."""
        if len(state) != 56:
            raise ValueError(f"vehicle state must have 56 values, got {len(state)}")
        self.time = float(state[0])
        self.x = np.array(state[1:14], dtype=float)
        self._previous = ((float(state[15]), [float(v) for v in state[16:43]])
                          if state[14] else None)
        self._now = None
        self._total = np.array(state[44:50], dtype=float) if state[43] else None
        self._own_impulse = [float(v) for v in state[50:56]]
        self._exchanged = None
