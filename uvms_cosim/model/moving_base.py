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
        self._fast: list | None = None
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
        return self._composite_inertia(q, self._total)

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
        bias_tau, bias_wrench = (np.array(v) for v in self.bias(q, dq, base, _ZERO6))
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


    # ------------------------------------------------------------------ fast path
    def bias_torques(self, q, dq, base: BaseMotion, base_acceleration) -> tuple:
        """The joint torques of :meth:`inverse_dynamics` at ddq = 0, (3 floats)."""
        return self.bias(q, dq, base, base_acceleration)[0]

    def bias(self, q, dq, base: BaseMotion, base_acceleration) -> tuple:
        """(joint torques (3 floats), base wrench (6 floats)) of :meth:`inverse_dynamics`
        at ddq = 0.

        The same recursion written on floats (a step of the moving-base plant calls
        it four times, and numpy's per-call cost dominates on 3-vectors); the tests
        hold it to :meth:`inverse_dynamics`.
        """
        if self._fast is None:
            self._fast = self._fast_constants()
        v = tuple(float(c) for c in base.twist[:3])
        w = tuple(float(c) for c in base.twist[3:])
        av = tuple(float(c) for c in base_acceleration[:3])
        aw = tuple(float(c) for c in base_acceleration[3:])
        c0 = tuple(float(c) for c in base.current)
        g0 = tuple(float(c) for c in base.gravity)
        rot0 = ((1.0, 0.0, 0.0), (0.0, 1.0, 0.0), (0.0, 0.0, 1.0))
        forces = []
        rots = []
        for k, (rf, t, ax, m, com, ic, pl, ln, wet, kd, nodes) in enumerate(self._fast):
            cq, sq = math.cos(float(q[k])), math.sin(float(q[k]))
            rot = tuple((cq * r[0] + sq * r[1], -sq * r[0] + cq * r[1], r[2]) for r in rf)
            rots.append(rot)
            wq = float(dq[k])
            # Into the link's axes: v' = R^T (v - t x w), w' = R^T w; then the joint.
            v = _tmul(rot, _sub(v, _cross(t, w)))
            w = _tmul(rot, w)
            av = _tmul(rot, _sub(av, _cross(t, aw)))
            aw = _tmul(rot, aw)
            w = (w[0], w[1], w[2] + wq)
            av = (av[0] + v[1] * wq, av[1] - v[0] * wq, av[2])
            aw = (aw[0] + w[1] * wq, aw[1] - w[0] * wq, aw[2])
            rot0 = _matmul(rot0, rot)
            # Rigid body: I a + V x* I V.
            f_lin, f_ang = _rigid_times(m, com, ic, av, aw)
            h_lin, h_ang = _rigid_times(m, com, ic, v, w)
            f_lin = _add(f_lin, _cross(w, h_lin))
            f_ang = _add(f_ang, _add(_cross(v, h_lin), _cross(w, h_ang)))
            if pl != 0.0 or kd != 0.0 or wet != 0.0:
                current = _tmul(rot0, c0)
                vr = _sub(v, current)
                avr = _add(av, _cross(w, current))
                if pl != 0.0:
                    a_lin, a_ang = _slender_times(pl, ln, ax, avr, aw)
                    h_lin, h_ang = _slender_times(pl, ln, ax, vr, w)
                    f_lin = _add(f_lin, _add(a_lin, _cross(w, h_lin)))
                    f_ang = _add(f_ang, _add(a_ang, _add(_cross(vr, h_lin),
                                                         _cross(w, h_ang))))
                if kd != 0.0:
                    a = tuple(0.0 if j == ax else vr[j] for j in range(3))
                    e = _UNIT[ax]
                    b = _cross(w, e)
                    j0, j1, j2 = speed_moments_floats(a, b, ln, nodes)
                    f_lin = _add(f_lin, tuple(kd * (a[j] * j0 + b[j] * j1) for j in range(3)))
                    f_ang = _add(f_ang, _cross(e, tuple(kd * (a[j] * j1 + b[j] * j2)
                                                        for j in range(3))))
                if wet != 0.0:
                    weight = tuple(wet * c for c in _tmul(rot0, g0))
                    f_lin = _sub(f_lin, weight)
                    f_ang = _sub(f_ang, _cross(com, weight))
            forces.append([f_lin, f_ang])
        tau = [0.0, 0.0, 0.0]
        for k in (2, 1, 0):
            f_lin, f_ang = forces[k]
            tau[k] = f_ang[2]
            rot, t = rots[k], self._fast[k][1]
            lin = _mul(rot, f_lin)
            ang = _add(_cross(t, lin), _mul(rot, f_ang))
            if k > 0:
                parent = forces[k - 1]
                parent[0] = _add(parent[0], lin)
                parent[1] = _add(parent[1], ang)
        return tuple(tau), (*lin, *ang)

    def _fast_constants(self) -> list:
        p = self.params
        out = []
        for k in range(3):
            r_fix, t_fix = self._placements[k]
            ax = int(np.argmax(self._axes[k]))
            mi, li, ri = p.m[k], p.l[k], p.r[k]
            inertia = [mi * (3.0 * ri * ri + li * li) / 12.0] * 3
            inertia[ax] = mi * ri * ri / 2.0
            per_length = p.Ca * p.rho * math.pi * ri * ri if p.hydrodynamics else 0.0
            out.append((tuple(tuple(float(c) for c in row) for row in r_fix),
                        tuple(float(c) for c in t_fix), ax, float(mi),
                        tuple(float(c) for c in self._com[k]), tuple(inertia),
                        float(per_length), float(li), float(self._wet[k]), float(self._kd[k]),
                        self._nodes[k]))
        return out


    # ------------------------------------------------------------------ momentum exchange
    def rigid_momentum_map(self, q: FloatArray, dq: FloatArray
                           ) -> tuple[FloatArray, FloatArray]:
        """(A (6, 6), c (6,)): the arm's rigid momentum at frame 0 (frame-0 axes) is
        A V0 + c, with A the rigid inertia of the arm locked at q and c its momentum
        when frame 0 is still. Added mass is not part of it (the momentum exchange
        counts rigid momentum only)."""
        full = self._composite_inertia(q, self._rigid)
        return full[:6, :6], full[:6, 6:] @ np.asarray(dq, dtype=float)

    def _composite_inertia(self, q: FloatArray, inertias) -> FloatArray:
        out = np.zeros((9, 9))
        jac = np.zeros((6, 9))
        jac[:, :6] = np.eye(6)
        for k in range(3):
            r_fix, t_fix = self._placements[k]
            jac = motion_transform(r_fix @ _rz(float(q[k])), t_fix) @ jac
            jac[5, 6 + k] = 1.0  # joint k turns about its own z
            out += jac.T @ inertias[k] @ jac
        return 0.5 * (out + out.T)

    def has_external_forces(self, base: BaseMotion) -> bool:
        """Whether water or weight act on the arm for this base motion."""
        return bool(self.params.hydrodynamics) or any(float(g) != 0.0 for g in base.gravity)

    def external_wrench(self, q, dq, ddq, base: BaseMotion, base_acceleration) -> tuple:
        """The wrench of the water and of the weight on the whole arm, about frame 0's
        origin in its axes (6 floats): everything that changes the links' rigid
        momentum besides the base's wrench F0. With the links' rigid momenta P,
        dP/dt = F0 + this.

        Per link, the wet weight minus the added-mass and drag wrenches of
        :meth:`inverse_dynamics` at the given joint and base accelerations. Written
        on floats like :meth:`bias`, which it follows link by link.
        """
        if not self.has_external_forces(base):
            return _ZERO6
        if self._fast is None:
            self._fast = self._fast_constants()
        v = tuple(float(c) for c in base.twist[:3])
        w = tuple(float(c) for c in base.twist[3:])
        av = tuple(float(c) for c in base_acceleration[:3])
        aw = tuple(float(c) for c in base_acceleration[3:])
        c0 = tuple(float(c) for c in base.current)
        g0 = tuple(float(c) for c in base.gravity)
        rot0 = ((1.0, 0.0, 0.0), (0.0, 1.0, 0.0), (0.0, 0.0, 1.0))
        origin0 = (0.0, 0.0, 0.0)
        total_lin, total_ang = (0.0, 0.0, 0.0), (0.0, 0.0, 0.0)
        for k, (rf, t, ax, _, com, _, pl, ln, wet, kd, nodes) in enumerate(self._fast):
            cq, sq = math.cos(float(q[k])), math.sin(float(q[k]))
            rot = tuple((cq * r[0] + sq * r[1], -sq * r[0] + cq * r[1], r[2]) for r in rf)
            wq, aq = float(dq[k]), float(ddq[k])
            v = _tmul(rot, _sub(v, _cross(t, w)))
            w = _tmul(rot, w)
            av = _tmul(rot, _sub(av, _cross(t, aw)))
            aw = _tmul(rot, aw)
            w = (w[0], w[1], w[2] + wq)
            av = (av[0] + v[1] * wq, av[1] - v[0] * wq, av[2])
            aw = (aw[0] + w[1] * wq, aw[1] - w[0] * wq, aw[2] + aq)
            origin0 = _add(origin0, _mul(rot0, t))
            rot0 = _matmul(rot0, rot)
            f_lin, f_ang = (0.0, 0.0, 0.0), (0.0, 0.0, 0.0)
            current = _tmul(rot0, c0)
            vr = _sub(v, current)
            if pl != 0.0:
                avr = _add(av, _cross(w, current))
                a_lin, a_ang = _slender_times(pl, ln, ax, avr, aw)
                h_lin, h_ang = _slender_times(pl, ln, ax, vr, w)
                f_lin = _sub(f_lin, _add(a_lin, _cross(w, h_lin)))
                f_ang = _sub(f_ang, _add(a_ang, _add(_cross(vr, h_lin), _cross(w, h_ang))))
            if kd != 0.0:
                a = tuple(0.0 if j == ax else vr[j] for j in range(3))
                e = _UNIT[ax]
                b = _cross(w, e)
                j0, j1, j2 = speed_moments_floats(a, b, ln, nodes)
                f_lin = _sub(f_lin, tuple(kd * (a[j] * j0 + b[j] * j1) for j in range(3)))
                f_ang = _sub(f_ang, _cross(e, tuple(kd * (a[j] * j1 + b[j] * j2)
                                                    for j in range(3))))
            if wet != 0.0:
                weight = tuple(wet * c for c in _tmul(rot0, g0))
                f_lin = _add(f_lin, weight)
                f_ang = _add(f_ang, _cross(com, weight))
            lin = _mul(rot0, f_lin)
            total_lin = _add(total_lin, lin)
            total_ang = _add(total_ang, _add(_cross(origin0, lin), _mul(rot0, f_ang)))
        return (*total_lin, *total_ang)


def speed_moments_floats(a: tuple, b: tuple, length: float, nodes) -> tuple:
    """:func:`speed_moments` on 3-tuples of floats."""
    big_b = b[0] * b[0] + b[1] * b[1] + b[2] * b[2]
    aa = a[0] * a[0] + a[1] * a[1] + a[2] * a[2]
    if big_b <= 1e-24 * (aa + 1e-300):
        speed = math.sqrt(aa)
        return speed * length, speed * length**2 / 2.0, speed * length**3 / 3.0
    ab = a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
    s0 = -ab / big_b
    if abs(s0) > 4.0 * length:
        j0 = j1 = j2 = 0.0
        for s, wt in nodes:
            x, y, z = a[0] + b[0] * s, a[1] + b[1] * s, a[2] + b[2] * s
            sp = wt * math.sqrt(x * x + y * y + z * z)
            j0 += sp
            j1 += sp * s
            j2 += sp * s * s
        return j0, j1, j2
    n = _cross(a, b)
    h2 = (n[0] * n[0] + n[1] * n[1] + n[2] * n[2]) / (big_b * big_b)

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


def _cross(a, b) -> tuple:
    return (a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0])


def _add(a, b) -> tuple:
    return (a[0] + b[0], a[1] + b[1], a[2] + b[2])


def _sub(a, b) -> tuple:
    return (a[0] - b[0], a[1] - b[1], a[2] - b[2])


def _mul(r, v) -> tuple:
    """R v for a row-major 3x3 tuple."""
    (r00, r01, r02), (r10, r11, r12), (r20, r21, r22) = r
    x, y, z = v
    return (r00 * x + r01 * y + r02 * z, r10 * x + r11 * y + r12 * z,
            r20 * x + r21 * y + r22 * z)


def _tmul(r, v) -> tuple:
    """R^T v for a row-major 3x3 tuple."""
    (r00, r01, r02), (r10, r11, r12), (r20, r21, r22) = r
    x, y, z = v
    return (r00 * x + r10 * y + r20 * z, r01 * x + r11 * y + r21 * z,
            r02 * x + r12 * y + r22 * z)


def _matmul(a, b) -> tuple:
    bt = tuple(zip(*b))
    return tuple(tuple(row[0] * col[0] + row[1] * col[1] + row[2] * col[2] for col in bt)
                 for row in a)


def _rigid_times(m: float, c, ic, lin, ang) -> tuple:
    """The rigid spatial inertia (mass m, centre c, diagonal inertia ic about it) times
    a motion (lin, ang): (m (lin - c x ang), m c x lin + Ic ang - m c x (c x ang))."""
    cw = _cross(c, ang)
    ccw = _cross(c, cw)
    cv = _cross(c, lin)
    return ((m * (lin[0] - cw[0]), m * (lin[1] - cw[1]), m * (lin[2] - cw[2])),
            (m * (cv[0] - ccw[0]) + ic[0] * ang[0], m * (cv[1] - ccw[1]) + ic[1] * ang[1],
             m * (cv[2] - ccw[2]) + ic[2] * ang[2]))


def _slender_times(pl: float, ln: float, ax: int, lin, ang) -> tuple:
    """:func:`slender_added_mass` (axis the coordinate axis ``ax``) times a motion:
    pl (l N lin - l^2/2 e x ang, l^2/2 e x lin + l^3/3 N ang), N the normal projector."""
    e = _UNIT[ax]
    ew, ev = _cross(e, ang), _cross(e, lin)
    a = pl * ln
    half, third = 0.5 * a * ln, a * ln * ln / 3.0
    out_lin = [a * lin[0] - half * ew[0], a * lin[1] - half * ew[1], a * lin[2] - half * ew[2]]
    out_ang = [half * ev[0] + third * ang[0], half * ev[1] + third * ang[1],
               half * ev[2] + third * ang[2]]
    # No axial added mass: the projector N drops the axis component.
    out_lin[ax] -= a * lin[ax]
    out_ang[ax] -= third * ang[ax]
    return tuple(out_lin), tuple(out_ang)


_UNIT = ((1.0, 0.0, 0.0), (0.0, 1.0, 0.0), (0.0, 0.0, 1.0))
_ZERO6 = (0.0,) * 6


def _rz(angle: float) -> FloatArray:
    c, s = math.cos(angle), math.sin(angle)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
