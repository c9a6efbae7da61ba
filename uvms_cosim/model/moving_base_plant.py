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

from .arm import ArmModel, end_effector_position
from .divergence import DivergenceError, all_finite, first_non_finite
from .moving_base import Mount, MountDynamics, MovingBaseArm
from .parameters import MountParameters, PlantParameters
from .plant import STATE_NAMES
from .spatial import FloatArray, rotation_floats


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
        self._motor = tuple(tuple(float(v) for v in values)
                            for values in (mp.Km, p.arm.b, mp.R, mp.K, mp.L))
        self._gravity = float(p.arm.gravity)
        self._current = tuple(float(v) for v in self.current)
        self.time = 0.0
        self.x: list[float] = []
        self.base: list[float] | None = None
        self._cache: tuple | None = None
        self._momentum: tuple | None = None
        self._previous: tuple[float, list[float]] | None = None
        self._impulse = [0.0] * 6
        self.reset()

    def reset(self, time: float = 0.0) -> None:
        """Initial state q0, dq0, i0 at ``time`` (s); the base copy is forgotten."""
        p = self.params
        self.time = float(time)
        self.x = [*p.q0, *p.dq0, *p.i0]
        self.base = None
        self._cache = None
        self._previous = None
        self._impulse = [0.0] * 6

    # ------------------------------------------------------------------ dynamics
    def joint_torques(self, x: Sequence[float]) -> FloatArray:
        """Km I - b dq, (3,), N m."""
        return self._km * np.asarray(x[6:9]) - self._b * np.asarray(x[3:6])

    def _interface_floats(self, x: Sequence[float], base: Sequence[float]) -> tuple:
        """(Lambda's rows, b) at frame 0 for the plant state x and the base copy."""
        twist, gravity, current = self.mount.motion_floats(base[:4], base[4:], self._gravity,
                                                           self._current)
        (km1, km2, km3), (f1, f2, f3), *_ = self._motor
        tau = (km1 * x[6] - f1 * x[3], km2 * x[7] - f2 * x[4], km3 * x[8] - f3 * x[5])
        return self.arm.mount_floats(x[0:3], x[3:6], tau, twist, gravity, current)

    def derivative(self, z: FloatArray, u: FloatArray, nu_dot: FloatArray) -> FloatArray:
        """d/dt of z = (q, dq, I, quaternion, nu), (19,), for the vehicle's nu_dot."""
        return np.array(self._rates([float(v) for v in z], [float(v) for v in u],
                                    [float(v) for v in nu_dot]))

    def _rates(self, z: list[float], u, nu_dot, external: bool = False):
        """d/dt of z on floats; with ``external`` the pair (rates, the water's and the
        weight's wrench on the arm at frame 0 at this stage's accelerations)."""
        # On floats: the plant's RK4 runs this four times per step.
        q1, q2, q3, w1, w2, w3, i1, i2, i3, qw, qx, qy, qz = z[:13]
        nu = z[13:19]
        mount = self.mount
        twist, gravity, current = mount.motion_floats((qw, qx, qy, qz), nu, self._gravity,
                                                      self._current)
        arm = self.arm
        if external:
            (b1, b2, b3), _, outside = arm.stage_external(
                (q1, q2, q3), (w1, w2, w3), twist, mount.to_frame0(nu_dot), gravity, current)
        else:
            (b1, b2, b3), _ = arm.recursion((q1, q2, q3), (w1, w2, w3), twist,
                                            mount.to_frame0(nu_dot), gravity, current)
        (km1, km2, km3), (f1, f2, f3), (r1_, r2_, r3_), (k1, k2, k3), (l1, l2, l3) = self._motor
        r1, r2, r3 = km1 * i1 - f1 * w1 - b1, km2 * i2 - f2 * w2 - b2, km3 * i3 - f3 * w3 - b3
        # H(q) is the fixed base's (the base's motion enters the bias only): its closed
        # form, block diagonal, solved by hand.
        m11, m22, m23, m33 = self._joint_inertia._configuration_terms(q2, q3)[3:7]
        det = m22 * m33 - m23 * m23
        p, q, r = nu[3:6]
        ddq = (r1 / m11, (m33 * r2 - m23 * r3) / det, (m22 * r3 - m23 * r2) / det)
        rates = [w1, w2, w3, *ddq,
                 (u[0] - r1_ * i1 - k1 * w1) / l1, (u[1] - r2_ * i2 - k2 * w2) / l2,
                 (u[2] - r3_ * i3 - k3 * w3) / l3,
                 0.5 * (-qx * p - qy * q - qz * r), 0.5 * (qw * p + qy * r - qz * q),
                 0.5 * (qw * q + qz * p - qx * r), 0.5 * (qw * r + qx * q - qy * p),
                 *nu_dot]
        if not external:
            return rates
        # The external wrench at this ddq from the per-link ones at ddq = 0 (linear in
        # ddq through the added mass alone).
        return rates, arm.external_at((q1, q2, q3), ddq, outside)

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
        u = [float(v) for v in u_e]
        acc = [float(v) for v in nu_dot]
        slope = [0.0] * 6
        if self._previous is not None and self._previous[0] < t:
            t0, acc0 = self._previous
            slope = [(a - b) / (t - t0) for a, b in zip(acc, acc0)]
        z = [*self.x, *_unit(quaternion), *(float(v) for v in nu)]
        n = max(1, math.ceil(h / self.params.max_step - 1e-9))
        hs = h / n
        hh, h6 = 0.5 * hs, hs / 6.0
        f = self._rates
        # The external impulse needs the base's position too: integrated alongside,
        # with the same stages, only while water or weight act on the arm.
        p = [float(v) for v in position] if self._has_external_forces() else None
        impulse = [0.0] * 6
        try:
            for j in range(n):
                s = j * hs
                start = [a + b * s for a, b in zip(acc, slope)]
                mid = [a + b * (s + hh) for a, b in zip(acc, slope)]
                end = [a + b * (s + hs) for a, b in zip(acc, slope)]
                if p is None:
                    k1 = f(z, u, start)
                    k2 = f([a + hh * b for a, b in zip(z, k1)], u, mid)
                    k3 = f([a + hh * b for a, b in zip(z, k2)], u, mid)
                    k4 = f([a + hs * b for a, b in zip(z, k3)], u, end)
                else:
                    k1, f1 = f(z, u, start, True)
                    k2, f2 = f(z2 := [a + hh * b for a, b in zip(z, k1)], u, mid, True)
                    k3, f3 = f(z3 := [a + hh * b for a, b in zip(z, k2)], u, mid, True)
                    k4, f4 = f(z4 := [a + hs * b for a, b in zip(z, k3)], u, end, True)
                    e1, v1 = self._external(z, f1, p)
                    e2, v2 = self._external(z2, f2, [a + hh * b for a, b in zip(p, v1)])
                    e3, v3 = self._external(z3, f3, [a + hh * b for a, b in zip(p, v2)])
                    e4, v4 = self._external(z4, f4, [a + hs * b for a, b in zip(p, v3)])
                    impulse = [i + h6 * (a + 2.0 * (b + c) + d)
                               for i, a, b, c, d in zip(impulse, e1, e2, e3, e4)]
                    p = [a + h6 * (b + 2.0 * (c + d) + e)
                         for a, b, c, d, e in zip(p, v1, v2, v3, v4)]
                z = [a + h6 * (b + 2.0 * (c + d) + e) for a, b, c, d, e in zip(z, k1, k2, k3, k4)]
                qw, qx, qy, qz = z[9:13]
                norm = math.sqrt(qw * qw + qx * qx + qy * qy + qz * qz)
                z[9:13] = qw / norm, qx / norm, qy / norm, qz / norm
        except (ValueError, OverflowError, ZeroDivisionError) as exc:
            raise DivergenceError(f"the arm's state stopped being finite during the step "
                                  f"({exc}): the coupled system diverged") from exc
        if not all_finite(z):
            bad = (first_non_finite(STATE_NAMES, z[:9]) if not all_finite(z[:9])
                   else "the base copy")
            raise DivergenceError(f"the arm's state is not finite after the step ({bad}): "
                                  "the coupled system diverged")
        self.x = z[:9]
        self.base = z[9:]
        self.time = t + h
        self._cache = None
        self._previous = (float(t), acc)
        self._impulse = impulse

    # ------------------------------------------------------------------ momentum exchange
    def _has_external_forces(self) -> bool:
        return bool(self.params.arm.hydrodynamics) or self._gravity != 0.0

    def _external(self, z: list[float], wrench: list[float], position: list[float]
                  ) -> tuple[list[float], list[float]]:
        """At an RK4 stage, for the water's and the weight's wrench on the arm at frame 0
        (:meth:`_rates`): (that wrench in world axes about the world origin (6 floats),
        the base position's rate (3 floats))."""
        quat, nu = z[9:13], z[13:19]
        mount = self.mount
        fx, fy, fz, mx, my, mz = wrench
        # Frame 0 to the body (R_m, p_m), then the body to the world (R(q), p).
        m00, m01, m02, m10, m11, m12, m20, m21, m22 = mount.rotation_floats
        bx, by, bz = (m00 * fx + m01 * fy + m02 * fz, m10 * fx + m11 * fy + m12 * fz,
                      m20 * fx + m21 * fy + m22 * fz)
        px, py, pz = mount.position_floats
        cx, cy, cz = (m00 * mx + m01 * my + m02 * mz + py * bz - pz * by,
                      m10 * mx + m11 * my + m12 * mz + pz * bx - px * bz,
                      m20 * mx + m21 * my + m22 * mz + px * by - py * bx)
        w, qx, qy, qz = quat
        r00, r01, r02, r10, r11, r12, r20, r21, r22 = rotation_floats(w, qx, qy, qz)
        lx = r00 * bx + r01 * by + r02 * bz
        ly = r10 * bx + r11 * by + r12 * bz
        lz = r20 * bx + r21 * by + r22 * bz
        ox, oy, oz = position
        vx, vy, vz = nu[0:3]
        return ([lx, ly, lz, r00 * cx + r01 * cy + r02 * cz + oy * lz - oz * ly,
                 r10 * cx + r11 * cy + r12 * cz + oz * lx - ox * lz,
                 r20 * cx + r21 * cy + r22 * cz + ox * ly - oy * lx],
                [r00 * vx + r01 * vy + r02 * vz, r10 * vx + r11 * vy + r12 * vz,
                 r20 * vx + r21 * vy + r22 * vz])

    def momentum_interface(self) -> list[float]:
        """The 21 packed values of the locked rigid inertia at frame 0, the 6 of the
        relative momentum there (both from the state) and the 6 of the external
        impulse over the last step (world, about its origin), 33 floats."""
        # The outputs read it twice per communication point, for the same state.
        cached = self._momentum
        if cached is None or cached[0] != self.x:
            locked, relative = self.arm.rigid_momentum_map(self.x[0:3], self.x[3:6])
            cached = self._momentum = (list(self.x), [*(locked[i][j] for i in range(6)
                                                  for j in range(i, 6)), *relative])
        return [*cached[1], *self._impulse]

    # ------------------------------------------------------------------ outputs
    def _base_now(self, quaternion: Sequence[float], nu: Sequence[float]) -> FloatArray:
        if self.base is not None:
            return self.base
        return [*_unit(quaternion), *(float(v) for v in nu)]

    def mount_dynamics(self, quaternion: Sequence[float], nu: Sequence[float]
                       ) -> MountDynamics:
        """The arm seen from its mount now; the inputs are used only before the first
        step (afterwards the plant's own copy of the base)."""
        lam, bias, free, coupling = self._interface(quaternion, nu)[1]
        return MountDynamics(inertia=np.array(lam), bias=np.array(bias),
                             free_acceleration=np.array(free), coupling=np.array(coupling))

    def _interface(self, quaternion: Sequence[float], nu: Sequence[float]) -> tuple:
        # (key, mount floats, packed interface): the outputs read it twice per
        # communication point, for the mount interface and the interaction wrench.
        base = self._base_now(quaternion, nu)
        key = tuple(base)
        if self._cache is None or self._cache[0] != key:
            dyn = self._interface_floats(self.x, base)
            rows = dyn[0]
            packed = [rows[i][j] for i in range(6) for j in range(i, 6)]
            self._cache = (key, dyn, [*packed, *dyn[1]])
        return self._cache

    def mount_interface(self, quaternion: Sequence[float], nu: Sequence[float]
                        ) -> list[float]:
        """The 21 packed values of Lambda and the 6 of b (frame 0), 27 floats."""
        return list(self._interface(quaternion, nu)[2])

    def interaction_wrench(self, quaternion: Sequence[float], nu: Sequence[float],
                           nu_dot: Sequence[float]) -> list[float]:
        """The wrench the arm exerts on the vehicle at frame 0, -(Lambda A0 + b), (6,)."""
        _, (rows, bias, _, _), _ = self._interface(quaternion, nu)
        a1, a2, a3, a4, a5, a6 = self.mount.to_frame0([float(v) for v in nu_dot])
        return [-(r1 * a1 + r2 * a2 + r3 * a3 + r4 * a4 + r5 * a5 + r6 * a6 + b)
                for (r1, r2, r3, r4, r5, r6), b in zip(rows, bias)]

    def end_effector(self) -> list[float]:
        """End-effector position in frame 0, (3,), m."""
        return list(end_effector_position(self.x[0:3], self.arm.lengths))

    def end_effector_world(self, position: Sequence[float], quaternion: Sequence[float]
                           ) -> list[float]:
        """The end effector in the world for the vehicle's position and attitude, (3,), m."""
        x, y, z = end_effector_position(self.x[0:3], self.arm.lengths)
        (px, py, pz), r = self.mount.position_floats, self.mount.rotation_floats
        # In the body frame: the mount's position plus its rotation times the point.
        bx = px + r[0] * x + r[1] * y + r[2] * z
        by = py + r[3] * x + r[4] * y + r[5] * z
        bz = pz + r[6] * x + r[7] * y + r[8] * z
        qw, qx, qy, qz = _unit(quaternion)
        return [float(position[0]) + (1.0 - 2.0 * (qy * qy + qz * qz)) * bx
                + 2.0 * (qx * qy - qw * qz) * by + 2.0 * (qx * qz + qw * qy) * bz,
                float(position[1]) + 2.0 * (qx * qy + qw * qz) * bx
                + (1.0 - 2.0 * (qx * qx + qz * qz)) * by + 2.0 * (qy * qz - qw * qx) * bz,
                float(position[2]) + 2.0 * (qx * qz - qw * qy) * bx
                + 2.0 * (qy * qz + qw * qx) * by + (1.0 - 2.0 * (qx * qx + qy * qy)) * bz]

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
        self.base = [float(v) for v in state[11:21]] if state[10] else None
        self._previous = ((float(state[22]), [float(v) for v in state[23:29]])
                          if state[21] else None)
        self._impulse = [float(v) for v in state[29:35]]
        self._cache = None


def _unit(quaternion: Sequence[float]) -> list[float]:
    w, x, y, z = (float(c) for c in quaternion)
    norm = math.sqrt(w * w + x * x + y * y + z * z)
    if not norm > 0.0:
        raise ValueError(f"base quaternion must be non-zero, got {(w, x, y, z)}")
    return [w / norm, x / norm, y / norm, z / norm]
