"""The arm on a moving base: the vehicle's motion enters the arm, the arm pushes back.

The arm of ``arm.py`` is written here as a chain of three bodies and solved by
recursive Newton-Euler in the links' own frames, with frame 0 (the mount) moving with
twist V0 and acceleration A0 (frame-0 axes). Gravity and buoyancy act along the
world's -z and +z seen in frame 0; added mass and drag act on each link's velocity
relative to the water (``docs/model.md``, "Arm on a moving base"):

* link i carries its rigid spatial inertia I_i and the added-mass matrix M_A,i of
  1/2 integral of Ca rho pi r^2 |v_n|^2 ds along it, whose Kirchhoff force is
  M_A,i A_r + V_r x* (M_A,i V_r) on the relative twist V_r = V - (c, 0), c the current
  in link axes;
* the drag density rho Cd r |v_n| v_n is integrated along the link in closed form;
* the wet weight (m_i - rho pi r_i^2 l_i) g acts at mid-link.

The wrench F0 that the base exerts on link 1 at frame 0 includes the joint-1 torque,
so the arm's wrench on the vehicle, -F0, contains the motor reaction. F0 is affine
in A0 once the joint torques are given: F0 = Lambda A0 + b, with Lambda the arm's
apparent (articulated) inertia at the mount.

The fixed base of the paper does not use this module: ``plant.py`` keeps its closed
forms. At rest and upright this module reproduces them (``tests/model``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .parameters import ArmParameters, MountParameters
from .spatial import (
    FloatArray,
    cross,
    force_cross,
    motion_cross,
    motion_transform,
    quaternion_to_rotation,
    rigid_inertia,
    rpy_to_rotation,
    skew,
)

_Z = np.array([0.0, 0.0, 1.0])
# Joint 2's frame: x along link 2 at q2 = 0, z horizontal (a rotation of pi/2 about
# x, written exactly so that the upright arm has no 6e-17 tilt).
_RX90 = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]])


def speed_moments(a: FloatArray, b: FloatArray, length: float, nodes) -> tuple:
    """J_k = integral over [0, length] of |a + b s| s^k ds for k = 0, 1, 2.

    With |a + b s|^2 = B ((s - s0)^2 + h^2) the integrals are closed forms in
    u = s - s0; when s0 is far outside the link those cancel, and the speed is then
    nearly affine along it, so the Gauss-Legendre ``nodes`` ((s, weight) pairs on
    [0, length]) are used instead.
    """
    big_b = float(b @ b)
    aa = float(a @ a)
    if big_b <= 1e-24 * (aa + 1e-300):
        speed = math.sqrt(aa)
        return speed * length, speed * length**2 / 2.0, speed * length**3 / 3.0
    s0 = -float(a @ b) / big_b
    if abs(s0) > 4.0 * length:
        j0 = j1 = j2 = 0.0
        for s, w in nodes:
            sp = w * float(np.linalg.norm(a + b * s))
            j0 += sp
            j1 += sp * s
            j2 += sp * s * s
        return j0, j1, j2
    normal = cross(a, b)
    h2 = float(normal @ normal) / (big_b * big_b)

    def antiderivatives(u: float):
        root = math.sqrt(u * u + h2)
        log_term = h2 * math.asinh(u / math.sqrt(h2)) if h2 > 1e-30 * (u * u + 1e-300) else 0.0
        f0 = 0.5 * (u * root + log_term)
        cube = root**3
        return f0, cube / 3.0, 0.25 * (u * cube - h2 * f0)

    f0a, f1a, f2a = antiderivatives(-s0)
    f0b, f1b, f2b = antiderivatives(length - s0)
    e0, e1, e2 = f0b - f0a, f1b - f1a, f2b - f2a
    root_b = math.sqrt(big_b)
    return (root_b * e0, root_b * (e1 + s0 * e0), root_b * (e2 + 2.0 * s0 * e1 + s0 * s0 * e0))


def slender_added_mass(per_length: float, length: float, axis: FloatArray) -> FloatArray:
    """Added-mass matrix (6, 6) about a link's origin of a slender body along ``axis``
    from 0 to ``length``: the kinetic energy 1/2 per_length integral |v_n|^2 ds of the
    velocity normal to the axis (no axial added mass)."""
    e = np.asarray(axis, dtype=float)
    normal = np.eye(3) - np.outer(e, e)
    s = skew(e)
    out = np.zeros((6, 6))
    out[:3, :3] = length * normal
    out[:3, 3:] = -0.5 * length**2 * s
    out[3:, :3] = 0.5 * length**2 * s
    out[3:, 3:] = length**3 / 3.0 * normal
    return per_length * out


@dataclass(frozen=True)
class BaseMotion:
    """What the arm sees of the vehicle, all in frame-0 axes.

    Attributes
    ----------
    twist : V0 = (v, w) of frame 0, (6,).
    gravity : the gravitational acceleration vector, (3,), m/s^2.
    current : the ocean current, (3,), m/s.
    """

    twist: FloatArray
    gravity: FloatArray
    current: FloatArray


@dataclass(frozen=True)
class MountDynamics:
    """The arm seen from its mount, for given joint torques (``MovingBaseArm``).

    Attributes
    ----------
    inertia : Lambda, (6, 6): the base's wrench on the arm is Lambda A0 + bias.
    bias : b, (6,).
    free_acceleration : ddq for A0 = 0, (3,).
    coupling : ddq = free_acceleration - coupling A0, (3, 6).
    """

    inertia: FloatArray
    bias: FloatArray
    free_acceleration: FloatArray
    coupling: FloatArray

    def joint_acceleration(self, base_acceleration: FloatArray) -> FloatArray:
        """ddq for the base acceleration A0, (3,)."""
        return self.free_acceleration - self.coupling @ np.asarray(base_acceleration)

    def base_wrench(self, base_acceleration: FloatArray) -> FloatArray:
        """F0 = Lambda A0 + b, the base's wrench on link 1, (6,)."""
        return self.inertia @ np.asarray(base_acceleration) + self.bias


class Mount:
    """The constant pose of frame 0 in the vehicle's body frame."""

    def __init__(self, params: MountParameters | None = None) -> None:
        p = params if params is not None else MountParameters()
        self.params = p
        self.position = np.array(p.position, dtype=float)
        self.rotation = rpy_to_rotation(p.rpy)
        self.transform = motion_transform(self.rotation, self.position)
        """X: twist_0 = X nu, and a frame-0 wrench is X^T times it at the body origin."""

    def base_motion(self, quat: FloatArray, nu: FloatArray, gravity: float,
                    current: FloatArray) -> BaseMotion:
        """Frame 0's twist and the world's gravity and current in frame-0 axes."""
        r0 = quaternion_to_rotation(quat) @ self.rotation
        return BaseMotion(
            twist=self.transform @ np.asarray(nu, dtype=float),
            gravity=r0.T @ np.array([0.0, 0.0, -gravity]),
            current=r0.T @ np.asarray(current, dtype=float),
        )

    def world_pose(self, x_vehicle: FloatArray) -> tuple[FloatArray, FloatArray]:
        """(rotation, origin) of frame 0 in the world for a vehicle state."""
        r_v = quaternion_to_rotation(x_vehicle[3:7])
        return r_v @ self.rotation, x_vehicle[:3] + r_v @ self.position


class MovingBaseArm:
    """The RRR arm of ``arm.py`` on a moving base, by recursive Newton-Euler.

    Parameters
    ----------
    params : the arm's parameters; ``params.gravity`` is the magnitude of the world's
        gravity (its direction comes from :class:`BaseMotion`).
    """

    def __init__(self, params: ArmParameters | None = None) -> None:
        p = params if params is not None else ArmParameters()
        self.params = p
        l1, l2, l3 = p.l
        self.lengths = (l1, l2, l3)
        # Parent-to-joint placements (rotation, origin) before the joint's Rz(q).
        self._placements = [
            (np.eye(3), np.zeros(3)),
            (_RX90, np.array([0.0, 0.0, l1])),
            (np.eye(3), np.array([l2, 0.0, 0.0])),
        ]
        axes = [np.array([0.0, 0.0, 1.0]), np.array([1.0, 0.0, 0.0]), np.array([1.0, 0.0, 0.0])]
        self._axes = axes
        hydro = p.hydrodynamics
        self._rigid = []
        self._added = []
        self._wet = []
        self._kd = []
        self._com = []
        for mi, li, ri, e in zip(p.m, p.l, p.r, axes):
            area = math.pi * ri * ri
            inertia = np.full(3, mi * (3.0 * ri * ri + li * li) / 12.0)
            inertia[int(np.argmax(e))] = mi * ri * ri / 2.0
            com = 0.5 * li * e
            self._com.append(com)
            self._rigid.append(rigid_inertia(mi, com, np.diag(inertia)))
            per_length = p.Ca * p.rho * area if hydro else 0.0
            self._added.append(slender_added_mass(per_length, li, e))
            self._wet.append(mi - (p.rho * area * li if hydro else 0.0))
            self._kd.append(p.rho * p.Cd * ri if hydro else 0.0)
        self._total = [a + b for a, b in zip(self._rigid, self._added)]
        x, w = np.polynomial.legendre.leggauss(int(p.strips))
        self._nodes = [
            [(float(0.5 * li * (xk + 1.0)), float(0.5 * li * wk)) for xk, wk in zip(x, w)]
            for li in p.l
        ]

    # ------------------------------------------------------------------ kinematics
    def link_frames(self, q: FloatArray) -> list[tuple[FloatArray, FloatArray]]:
        """(rotation, origin) of each link's joint frame in frame 0."""
        rot, origin = np.eye(3), np.zeros(3)
        out = []
        for (r_fix, t_fix), qi in zip(self._placements, q):
            origin = origin + rot @ t_fix
            rot = rot @ r_fix @ _rz(float(qi))
            out.append((rot, origin))
        return out

    def end_effector(self, q: FloatArray) -> FloatArray:
        """End-effector position in frame 0, (3,), m."""
        rot, origin = self.link_frames(q)[2]
        return origin + rot @ np.array([self.lengths[2], 0.0, 0.0])

    def _drag_wrench(self, k: int, twist_r: FloatArray) -> FloatArray:
        """The wrench about link k's origin needed to overcome its drag, (6,)."""
        kd = self._kd[k]
        if kd == 0.0:
            return np.zeros(6)
        e = self._axes[k]
        v, w = twist_r[:3], twist_r[3:]
        a = v - (v @ e) * e  # normal part of the origin's velocity
        b = cross(w, e)  # the normal velocity grows by b per metre along the link
        j0, j1, j2 = speed_moments(a, b, self.lengths[k], self._nodes[k])
        force = kd * (a * j0 + b * j1)
        moment = kd * cross(e, a * j1 + b * j2)
        return np.concatenate([force, moment])

    # ------------------------------------------------------------------ dynamics
    def inverse_dynamics(
        self, q: FloatArray, dq: FloatArray, ddq: FloatArray, base: BaseMotion | None,
        base_acceleration: FloatArray,
    ) -> tuple[FloatArray, FloatArray]:
        """Joint torques and the base's wrench on link 1 for given accelerations.

        Parameters
        ----------
        q, dq, ddq : joint angles, rates and accelerations, (3,) each.
        base : frame 0's motion, gravity and current; None for the inertial part only
            (no velocity, gravity, buoyancy, drag or current).
        base_acceleration : A0, the derivative of frame 0's twist in its axes, (6,).

        Returns
        -------
        (tau (3,), F0 (6,)): the torques the joints must apply and the wrench the base
        must apply to link 1, about frame 0's origin in its axes.
        """
        twist = np.zeros(6) if base is None else np.asarray(base.twist, dtype=float)
        acc = np.asarray(base_acceleration, dtype=float)
        rot0 = np.eye(3)
        transforms = []
        forces = []
        for k in range(3):
            r_fix, t_fix = self._placements[k]
            rot = r_fix @ _rz(float(q[k]))
            x = motion_transform(rot, t_fix)
            transforms.append(x)
            rot0 = rot0 @ rot
            joint = np.concatenate([np.zeros(3), _Z * float(dq[k])])
            twist = x @ twist + joint
            acc = x @ acc + np.concatenate([np.zeros(3), _Z * float(ddq[k])])
            if base is None:
                forces.append(self._total[k] @ acc)
                continue
            acc = acc + motion_cross(twist, joint)
            current = rot0.T @ np.asarray(base.current, dtype=float)
            twist_r = twist - np.concatenate([current, np.zeros(3)])
            # The current is constant in the world: in link axes it turns with -w.
            acc_r = acc + np.concatenate([cross(twist[3:], current), np.zeros(3)])
            rigid, added = self._rigid[k], self._added[k]
            weight = self._wet[k] * (rot0.T @ np.asarray(base.gravity, dtype=float))
            external = np.concatenate([weight, cross(self._com[k], weight)])
            forces.append(
                rigid @ acc + force_cross(twist, rigid @ twist)
                + added @ acc_r + force_cross(twist_r, added @ twist_r)
                + self._drag_wrench(k, twist_r) - external
            )
        tau = np.zeros(3)
        for k in (2, 1, 0):
            tau[k] = forces[k][5]
            parent = transforms[k].T @ forces[k]
            if k > 0:
                forces[k - 1] = forces[k - 1] + parent
            else:
                base_wrench = parent
        return tau, base_wrench

    def system_mass_matrix(self, q: FloatArray) -> FloatArray:
        """The (9, 9) inertia of (A0, ddq) in (F0, tau), rigid plus added mass.

        The sum over the links of J_k^T I_k J_k, with J_k the map from (A0, ddq) to
        link k's acceleration in its own axes (the velocity terms aside).
        """
        out = np.zeros((9, 9))
        jac = np.zeros((6, 9))
        jac[:, :6] = np.eye(6)
        for k in range(3):
            r_fix, t_fix = self._placements[k]
            jac = motion_transform(r_fix @ _rz(float(q[k])), t_fix) @ jac
            jac[5, 6 + k] = 1.0  # joint k turns about its own z
            out += jac.T @ self._total[k] @ jac
        return 0.5 * (out + out.T)

    def mass_matrix(self, q: FloatArray) -> FloatArray:
        """The joint-space inertia H(q) on a fixed base, rigid plus added mass, (3, 3)."""
        return self.system_mass_matrix(q)[6:, 6:]

    def forward_dynamics(
        self, q: FloatArray, dq: FloatArray, tau: FloatArray, base: BaseMotion,
        base_acceleration: FloatArray,
    ) -> FloatArray:
        """ddq for joint torques tau (N m) and the given base motion, (3,), rad/s^2."""
        zeros = np.zeros(3)
        bias, _ = self.inverse_dynamics(q, dq, zeros, base, base_acceleration)
        return np.linalg.solve(self.mass_matrix(q), np.asarray(tau, dtype=float) - bias)

    def mount_dynamics(
        self, q: FloatArray, dq: FloatArray, tau: FloatArray, base: BaseMotion,
    ) -> MountDynamics:
        """The arm's response to the base acceleration, for joint torques tau (N m).

        With H the joint inertia, H_aq the coupling of A0 into the joint equations and
        (tau_b, F_b) the inverse dynamics at ddq = 0, A0 = 0:
        ddq = H^-1 (tau - tau_b) - H^-1 H_aq^T A0, and F0 = Lambda A0 + b with
        Lambda = H_aa - H_aq H^-1 H_aq^T, b = F_b + H_aq H^-1 (tau - tau_b).
        """
        full = self.system_mass_matrix(q)
        h_aa, h_aq, h_qq = full[:6, :6], full[:6, 6:], full[6:, 6:]
        bias_tau, bias_wrench = self.inverse_dynamics(q, dq, np.zeros(3), base, np.zeros(6))
        rhs = np.column_stack([h_aq.T, np.asarray(tau, dtype=float) - bias_tau])
        solved = np.linalg.solve(h_qq, rhs)
        coupling, free = solved[:, :6], solved[:, 6]
        lam = h_aa - h_aq @ coupling
        return MountDynamics(
            inertia=0.5 * (lam + lam.T),
            bias=bias_wrench + h_aq @ free,
            free_acceleration=free,
            coupling=coupling,
        )

    def apparent_inertia(
        self, q: FloatArray, dq: FloatArray, tau: FloatArray, base: BaseMotion,
    ) -> tuple[FloatArray, FloatArray]:
        """(Lambda (6, 6), b (6,)) with F0 = Lambda A0 + b for joint torques tau.

        The arm's wrench on the vehicle at the mount is -(Lambda A0 + b). Lambda is the
        articulated inertia of the arm seen from frame 0, symmetric and positive
        semi-definite.
        """
        dyn = self.mount_dynamics(q, dq, tau, base)
        return dyn.inertia, dyn.bias

    def interaction_wrench(
        self, q: FloatArray, dq: FloatArray, ddq: FloatArray, base: BaseMotion,
        base_acceleration: FloatArray,
    ) -> FloatArray:
        """The wrench the arm exerts on the vehicle at frame 0, -F0, (6,)."""
        _, wrench = self.inverse_dynamics(q, dq, ddq, base, base_acceleration)
        return -wrench

    def kinetic_energy(self, q: FloatArray, dq: FloatArray, base_twist: FloatArray,
                       current: FloatArray | None = None) -> float:
        """Rigid plus added-mass kinetic energy of the links (added mass on the velocity
        relative to the water; ``current`` in frame-0 axes), J."""
        twist = np.asarray(base_twist, dtype=float)
        c0 = np.zeros(3) if current is None else np.asarray(current, dtype=float)
        rot0 = np.eye(3)
        energy = 0.0
        for k in range(3):
            r_fix, t_fix = self._placements[k]
            rot = r_fix @ _rz(float(q[k]))
            rot0 = rot0 @ rot
            twist = motion_transform(rot, t_fix) @ twist
            twist[5] += float(dq[k])
            twist_r = twist - np.concatenate([rot0.T @ c0, np.zeros(3)])
            energy += 0.5 * twist @ self._rigid[k] @ twist
            energy += 0.5 * twist_r @ self._added[k] @ twist_r
        return float(energy)


    def link_momenta(self, q: FloatArray, dq: FloatArray, base_twist: FloatArray
                     ) -> list[tuple[FloatArray, FloatArray, FloatArray]]:
        """Per link: (rotation, origin) of its frame in frame 0 and its rigid momentum
        I_k V_k (about its origin, its axes), (6,), for the base twist in frame-0 axes."""
        twist = np.asarray(base_twist, dtype=float)
        rot0, origin0 = np.eye(3), np.zeros(3)
        out = []
        for k in range(3):
            r_fix, t_fix = self._placements[k]
            rot = r_fix @ _rz(float(q[k]))
            origin0 = origin0 + rot0 @ t_fix
            rot0 = rot0 @ rot
            twist = motion_transform(rot, t_fix) @ twist
            twist[5] += float(dq[k])
            out.append((rot0, origin0, self._rigid[k] @ twist))
        return out


def _rz(angle: float) -> FloatArray:
    c, s = math.cos(angle), math.sin(angle)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
