"""The plant on a moving base: the arm and its motors at the vehicle's mount.

State (q, dq, I), nine floats as in ``plant.py``, plus the base's attitude and twist
(quaternion, nu of the vehicle) that the plant carries over a communication step.
The joint torques are the motors' Km I minus the joint friction b dq, and

    ddq = forward dynamics of ``MovingBaseArm`` for the base twist X nu and the
          base acceleration X nu_dot,   L dI/dt + R I + K dq = u_e

with the vehicle's nu_dot extrapolated over the step from the last two
communication points and its attitude and twist integrated from the values at the
step's start (``docs/model.md``, "Co-simulation split").

What the vehicle needs of the arm, the mount interface Lambda and b at frame 0 (the
base's wrench on the arm is Lambda A0 + b), is computed from the plant's own state,
including its copy of the base's attitude and twist at the end of the last step, so
that it does not depend on the inputs at the same instant: the master can hand it
to the vehicle before it reads the vehicle. Before the first step the copy is the
inputs' values.

For the momentum exchange the plant also gives the vehicle its momentum interface:
its locked rigid inertia and relative momentum at frame 0 (from its state), and the
impulse of the water and its weight on it over the last step, in the world, added
up with the step's own RK4 weights (``docs/model.md``, "Momentum exchange").

The random joint-1 torque and the end-effector pulse of the fixed base are not part
of this mode: the vehicle's motion takes the place of the torque.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from .arm import ArmModel
from .divergence import DivergenceError
from .moving_base import Mount, MountDynamics, MovingBaseArm
from .parameters import MountParameters, PlantParameters
from .plant import STATE_NAMES
from .spatial import (
    FloatArray,
    cross,
    pack_symmetric,
    quaternion_rate,
    quaternion_to_rotation,
)


class MovingBasePlant:
    """The arm, its motors and its mount on a vehicle, advanced by fixed-step RK4.

    Parameters
    ----------
    params : arm, motors, initial state and the internal step (the disturbance part is
        not used).
    mount : pose of frame 0 in the vehicle's body frame.
    current : the ocean current in the world frame, m/s (the vehicle's).
    """

    def __init__(self, params: PlantParameters | None = None,
                 mount: MountParameters | None = None,
                 current: Sequence[float] = (0.0, 0.0, 0.0)) -> None:
        p = params if params is not None else PlantParameters()
        self.params = p
        self.arm = MovingBaseArm(p.arm)
        self._joint_inertia = ArmModel(p.arm)
        self.mount = Mount(mount)
        self.current = np.asarray(current, dtype=float)
        if self.current.shape != (3,) or not np.all(np.isfinite(self.current)):
            raise ValueError(f"plant.current must be 3 finite values, got {tuple(current)}")
        mp = p.motor
        self._km, self._b = np.array(mp.Km), np.array(p.arm.b)
        self._r, self._k, self._l = np.array(mp.R), np.array(mp.K), np.array(mp.L)
        self.time = 0.0
        self.x: list[float] = []
        self.base: FloatArray | None = None
        self._cache: tuple | None = None
        self._previous: tuple[float, FloatArray] | None = None
        self._ee: tuple[list[float], FloatArray] | None = None
        self._impulse = np.zeros(6)
        self.reset()

    def reset(self, time: float = 0.0) -> None:
        """Initial state q0, dq0, i0 at ``time`` (s); the base copy is forgotten."""
        p = self.params
        self.time = float(time)
        self.x = [*p.q0, *p.dq0, *p.i0]
        self.base = None
        self._cache = None
        self._previous = None
        self._impulse = np.zeros(6)

    # ------------------------------------------------------------------ dynamics
    def joint_torques(self, x: Sequence[float]) -> FloatArray:
        """Km I - b dq, (3,), N m."""
        return self._km * np.asarray(x[6:9]) - self._b * np.asarray(x[3:6])

    def _dynamics(self, x: Sequence[float], base: FloatArray) -> MountDynamics:
        motion = self.mount.base_motion(base[:4], base[4:], self.arm.params.gravity,
                                        self.current)
        return self.arm.mount_dynamics(x[0:3], x[3:6], self.joint_torques(x), motion)

    def derivative(self, z: FloatArray, u: FloatArray, nu_dot: FloatArray) -> FloatArray:
        """d/dt of z = (q, dq, I, quaternion, nu), (19,), for the vehicle's nu_dot."""
        x, base = z[:9], z[9:]
        motion = self.mount.base_motion(base[:4], base[4:], self.arm.params.gravity,
                                        self.current)
        q = x[0:3]
        b1, b2, b3 = self.arm.bias_torques(q, x[3:6], motion, self.mount.transform @ nu_dot)
        t1, t2, t3 = self.joint_torques(x)
        r1, r2, r3 = t1 - b1, t2 - b2, t3 - b3
        # H(q) is the fixed base's (the base's motion enters the bias only): its closed
        # form, block diagonal, solved by hand.
        (m11, _, _), (_, m22, m23), (_, _, m33) = self._joint_inertia.mass_matrix(q)
        det = m22 * m33 - m23 * m23
        ddq = np.array([r1 / m11, (m33 * r2 - m23 * r3) / det, (m22 * r3 - m23 * r2) / det])
        di = (u - self._r * x[6:9] - self._k * x[3:6]) / self._l
        return np.concatenate([x[3:6], ddq, di, quaternion_rate(base[:4], base[7:]), nu_dot])

    def step(self, t: float, h: float, u_e: Sequence[float], quaternion: Sequence[float],
             nu: Sequence[float], nu_dot: Sequence[float],
             position: Sequence[float] = (0.0, 0.0, 0.0)) -> None:
        """Advance from t to t + h (s): voltages u_e (V) held, the vehicle's attitude and
        twist starting from the given values, its nu_dot extrapolated linearly from
        the last two communication points (held over the first step). ``position``
        (the vehicle's, m) places the external impulse in the world.

        Raises
        ------
        DivergenceError
            If the state stops being finite; the plant then keeps its state at t.
        """
        if not h > 0.0:
            raise ValueError(f"step size must be > 0, got {h}")
        u = np.asarray(u_e, dtype=float)
        acc = np.asarray(nu_dot, dtype=float)
        slope = np.zeros(6)
        if self._previous is not None and self._previous[0] < t:
            slope = (acc - self._previous[1]) / (t - self._previous[0])
        z = np.concatenate([self.x, _unit(quaternion), np.asarray(nu, dtype=float)])
        n = max(1, math.ceil(h / self.params.max_step - 1e-9))
        hs = h / n
        f = self.derivative
        # The external impulse needs the base's position too: integrated alongside,
        # with the same stages, only while water or weight act on the arm.
        p = np.asarray(position, dtype=float) if self._has_external_forces() else None
        impulse = np.zeros(6)
        try:
            for j in range(n):
                s = j * hs
                a1, a2, a4 = acc + slope * s, acc + slope * (s + 0.5 * hs), acc + slope * (s + hs)
                z2 = z + 0.5 * hs * (k1 := f(z, u, a1))
                z3 = z + 0.5 * hs * (k2 := f(z2, u, a2))
                z4 = z + hs * (k3 := f(z3, u, a2))
                k4 = f(z4, u, a4)
                if p is not None:
                    e1, v1 = self._external(z, k1, a1, p)
                    e2, v2 = self._external(z2, k2, a2, p + 0.5 * hs * v1)
                    e3, v3 = self._external(z3, k3, a2, p + 0.5 * hs * v2)
                    e4, v4 = self._external(z4, k4, a4, p + hs * v3)
                    impulse += (hs / 6.0) * (e1 + 2.0 * (e2 + e3) + e4)
                    p = p + (hs / 6.0) * (v1 + 2.0 * (v2 + v3) + v4)
                z = z + (hs / 6.0) * (k1 + 2.0 * (k2 + k3) + k4)
                z[9:13] /= np.linalg.norm(z[9:13])
        except (ValueError, OverflowError, np.linalg.LinAlgError) as exc:
            raise DivergenceError(f"the arm's state stopped being finite during the step "
                                  f"({exc}): the coupled system diverged") from exc
        if not np.all(np.isfinite(z)):
            bad = STATE_NAMES[int(np.argmin(np.isfinite(z[:9])))] if not np.all(
                np.isfinite(z[:9])) else "the base copy"
            raise DivergenceError(f"the arm's state is not finite after the step ({bad}): "
                                  "the coupled system diverged")
        self.x = [float(v) for v in z[:9]]
        self.base = z[9:]
        self.time = t + h
        self._cache = None
        self._previous = (float(t), acc)
        self._impulse = impulse

    # ------------------------------------------------------------------ momentum exchange
    def _has_external_forces(self) -> bool:
        return bool(self.params.arm.hydrodynamics) or self.arm.params.gravity != 0.0

    def _external(self, z: FloatArray, k: FloatArray, nu_dot: FloatArray, position: FloatArray
                  ) -> tuple[FloatArray, FloatArray]:
        """At an RK4 stage: (the water's and the weight's wrench on the arm in the world
        about its origin (6,), the base position's rate (3,))."""
        quat, nu = z[9:13], z[13:19]
        motion = self.mount.base_motion(quat, nu, self.arm.params.gravity, self.current)
        f0 = self.arm.external_wrench(z[0:3], z[3:6], k[3:6], motion,
                                      self.mount.transform @ nu_dot)
        rot_v = quaternion_to_rotation(quat)
        rot0 = rot_v @ self.mount.rotation
        lin = rot0 @ np.array(f0[:3])
        ang = rot0 @ np.array(f0[3:]) + cross(position + rot_v @ self.mount.position, lin)
        return np.concatenate([lin, ang]), rot_v @ nu[:3]

    def momentum_interface(self) -> list[float]:
        """The 21 packed values of the locked rigid inertia at frame 0, the 6 of the
        relative momentum there (both from the state) and the 6 of the external
        impulse over the last step (world, about its origin), 33 floats."""
        q, dq = self.x[0:3], self.x[3:6]
        locked, relative = self.arm.rigid_momentum_map(q, dq)
        return [*pack_symmetric(locked), *(float(v) for v in relative),
                *(float(v) for v in self._impulse)]

    # ------------------------------------------------------------------ outputs
    def _base_now(self, quaternion: Sequence[float], nu: Sequence[float]) -> FloatArray:
        if self.base is not None:
            return self.base
        return np.concatenate([_unit(quaternion), np.asarray(nu, dtype=float)])

    def mount_dynamics(self, quaternion: Sequence[float], nu: Sequence[float]
                       ) -> MountDynamics:
        """The arm seen from its mount now; the inputs are used only before the first
        step (afterwards the plant's own copy of the base)."""
        base = self._base_now(quaternion, nu)
        key = tuple(base)
        if self._cache is None or self._cache[0] != key:
            self._cache = (key, self._dynamics(self.x, base))
        return self._cache[1]

    def mount_interface(self, quaternion: Sequence[float], nu: Sequence[float]
                        ) -> list[float]:
        """The 21 packed values of Lambda and the 6 of b (frame 0), 27 floats."""
        dyn = self.mount_dynamics(quaternion, nu)
        return [*pack_symmetric(dyn.inertia), *(float(v) for v in dyn.bias)]

    def interaction_wrench(self, quaternion: Sequence[float], nu: Sequence[float],
                           nu_dot: Sequence[float]) -> list[float]:
        """The wrench the arm exerts on the vehicle at frame 0, -(Lambda A0 + b), (6,)."""
        dyn = self.mount_dynamics(quaternion, nu)
        acc0 = self.mount.transform @ np.asarray(nu_dot, dtype=float)
        return [float(v) for v in -dyn.base_wrench(acc0)]

    def end_effector(self) -> list[float]:
        """End-effector position in frame 0, (3,), m."""
        return [float(v) for v in self._end_effector()]

    def _end_effector(self) -> FloatArray:
        # Read twice per communication point (frame 0 and world): once per state.
        if self._ee is None or self._ee[0] != self.x:
            self._ee = (list(self.x), self.arm.end_effector(self.x[0:3]))
        return self._ee[1]

    def end_effector_world(self, position: Sequence[float], quaternion: Sequence[float]
                           ) -> list[float]:
        """The end effector in the world for the vehicle's position and attitude, (3,), m."""
        rot = quaternion_to_rotation(_unit(quaternion))
        local = self.mount.position + self.mount.rotation @ self._end_effector()
        return [float(v) for v in np.asarray(position, dtype=float) + rot @ local]

    # ------------------------------------------------------------------ state
    def get_state(self) -> tuple[float, ...]:
        """(time, *x, has_base, *base, has_previous, t_previous, *previous nu_dot,
        *external impulse): everything that determines the plant's future, 35 floats."""
        base = self.base if self.base is not None else np.zeros(10)
        prev = self._previous
        tail = (0.0, 0.0, *[0.0] * 6) if prev is None else (1.0, prev[0], *prev[1])
        return (self.time, *self.x, 0.0 if self.base is None else 1.0,
                *(float(v) for v in base), *(float(v) for v in tail),
                *(float(v) for v in self._impulse))

    def set_state(self, state: Sequence[float]) -> None:
        """Restore a state from :meth:`get_state`."""
        if len(state) != 35:
            raise ValueError(f"moving-base plant state must have 35 values, got {len(state)}")
        self.time = float(state[0])
        self.x = [float(v) for v in state[1:10]]
        self.base = np.array(state[11:21], dtype=float) if state[10] else None
        self._previous = ((float(state[22]), np.array(state[23:29], dtype=float))
                          if state[21] else None)
        self._impulse = np.array(state[29:35], dtype=float)
        self._cache = None


def _unit(quaternion: Sequence[float]) -> FloatArray:
    q = np.asarray(quaternion, dtype=float)
    norm = float(np.linalg.norm(q))
    if not norm > 0.0:
        raise ValueError(f"base quaternion must be non-zero, got {tuple(q)}")
    return q / norm
