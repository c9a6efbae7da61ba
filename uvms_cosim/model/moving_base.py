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
        self.rotation_floats = tuple(float(c) for c in self.rotation.ravel())
        """The rotation's entries row by row, 9 floats."""
        self.position_floats = tuple(float(c) for c in self.position)

    def base_motion(self, quat: FloatArray, nu: FloatArray, gravity: float,
                    current: FloatArray) -> BaseMotion:
        """Frame 0's twist and the world's gravity and current in frame-0 axes."""
        twist, down, flow = self.motion_floats([float(c) for c in quat],
                                               [float(c) for c in nu], float(gravity),
                                               [float(c) for c in current])
        return BaseMotion(twist=np.array(twist), gravity=np.array(down),
                          current=np.array(flow))

    def to_frame0(self, motion) -> tuple:
        """X m for a motion vector of the body (6 floats): (R^T (v - p x w), R^T w)."""
        vx, vy, vz, wx, wy, wz = motion
        px, py, pz = self.position_floats
        r00, r01, r02, r10, r11, r12, r20, r21, r22 = self.rotation_floats
        x, y, z = vx - (py * wz - pz * wy), vy - (pz * wx - px * wz), vz - (px * wy - py * wx)
        return (r00 * x + r10 * y + r20 * z, r01 * x + r11 * y + r21 * z,
                r02 * x + r12 * y + r22 * z, r00 * wx + r10 * wy + r20 * wz,
                r01 * wx + r11 * wy + r21 * wz, r02 * wx + r12 * wy + r22 * wz)

    def motion_floats(self, quat, nu, gravity: float, current) -> tuple:
        """:meth:`base_motion` on floats: (twist (6), gravity (3), current (3)) in
        frame-0 axes for the vehicle's quaternion (4 floats) and nu (6 floats), the
        magnitude of gravity and the world's current (3 floats)."""
        w, x, y, z = quat
        cx, cy, cz = current
        # R(q)^T c and the world's -z in body axes (R(q)^T (0, 0, -1): its third row).
        bx = (1.0 - 2.0 * (y * y + z * z)) * cx + 2.0 * (x * y + w * z) * cy \
            + 2.0 * (x * z - w * y) * cz
        by = 2.0 * (x * y - w * z) * cx + (1.0 - 2.0 * (x * x + z * z)) * cy \
            + 2.0 * (y * z + w * x) * cz
        bz = 2.0 * (x * z + w * y) * cx + 2.0 * (y * z - w * x) * cy \
            + (1.0 - 2.0 * (x * x + y * y)) * cz
        gx, gy = -2.0 * gravity * (x * z - w * y), -2.0 * gravity * (y * z + w * x)
        gz = -gravity * (1.0 - 2.0 * (x * x + y * y))
        r00, r01, r02, r10, r11, r12, r20, r21, r22 = self.rotation_floats
        return (self.to_frame0(nu),
                (r00 * gx + r10 * gy + r20 * gz, r01 * gx + r11 * gy + r21 * gz,
                 r02 * gx + r12 * gy + r22 * gz),
                (r00 * bx + r10 * by + r20 * bz, r01 * bx + r11 * by + r21 * bz,
                 r02 * bx + r12 * by + r22 * bz))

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
        Written on floats (:meth:`mount_floats`): the plant needs it at every
        communication point.
        """
        lam, bias, free, coupling = self.mount_floats(
            q, dq, tau, [float(c) for c in base.twist], [float(c) for c in base.gravity],
            [float(c) for c in base.current])
        return MountDynamics(inertia=np.array(lam), bias=np.array(bias),
                             free_acceleration=np.array(free), coupling=np.array(coupling))

    def mount_floats(self, q, dq, tau, twist, gravity, current) -> tuple:
        """:meth:`mount_dynamics` on floats, for frame 0's twist (6 floats) and the
        gravity and current in its axes (3 floats each): (Lambda as 6 rows of 6, b (6),
        free acceleration (3), coupling as 3 rows of 6)."""
        q = [float(v) for v in q]
        (t1, t2, t3), wrench = self.recursion(q, [float(v) for v in dq], twist, _ZERO6,
                                              gravity, current)
        h_aa, columns, ((a, b, c), (_, d, e), (_, _, f)) = self.mount_inertia_terms(q)
        # H^-1 by cofactors (symmetric positive definite, 3 x 3).
        c11, c12, c13 = d * f - e * e, c * e - b * f, b * e - c * d
        c22, c23, c33 = a * f - c * c, b * c - a * e, a * d - b * b
        det = a * c11 + b * c12 + c * c13
        inverse = ((c11 / det, c12 / det, c13 / det), (c12 / det, c22 / det, c23 / det),
                   (c13 / det, c23 / det, c33 / det))
        r1, r2, r3 = float(tau[0]) - t1, float(tau[1]) - t2, float(tau[2]) - t3
        free = [x * r1 + y * r2 + z * r3 for x, y, z in inverse]
        s1, s2, s3 = columns
        # coupling = H^-1 H_aq^T (3 rows of 6); Lambda = H_aa - H_aq coupling, of which
        # the upper triangle is computed and mirrored.
        coupling = [[x * p + y * q_ + z * w for p, q_, w in zip(s1, s2, s3)]
                    for x, y, z in inverse]
        k1, k2, k3 = coupling
        lam = [[0.0] * 6 for _ in range(6)]
        for i in range(6):
            row, x, y, z = h_aa[i], s1[i], s2[i], s3[i]
            for j in range(i, 6):
                lam[i][j] = lam[j][i] = row[j] - (x * k1[j] + y * k2[j] + z * k3[j])
        f1, f2, f3 = free
        bias = [w + x * f1 + y * f2 + z * f3 for w, x, y, z in zip(wrench, s1, s2, s3)]
        return lam, bias, free, coupling

    def mount_inertia_terms(self, q, rigid: bool = False) -> tuple:
        """The blocks of :meth:`system_mass_matrix` on floats: (H_aa as 6 rows of 6,
        the 3 columns of H_aq (6 floats each), H_qq as 3 rows of 3); with ``rigid``
        those of the links' rigid inertias alone (no added mass).

        Each link's inertia (rigid plus added) about its origin is of the axial form
        of :func:`_axial_times`; moved to frame 0, with its axis u and origin o in
        frame-0 coordinates, a = o x u and d = m_a - m_n, its blocks are
        [[m_n 1 + d u u^T, B], [B^T, C]] with B = -c S(u) - m_n S(o) + d u a^T and
        C = i_n 1 + (i_a - i_n) u u^T - c (u o^T + o u^T) + (2 c o.u + m_n |o|^2) 1
        - m_n o o^T + d a a^T. H_aq's column j is the inertia of links j..3 times
        joint j's twist (o_j x z_j, z_j); H_qq[i][j] = twist_i . column_j for i <= j.
        """
        if self._fast is None:
            self._fast = self._fast_constants()
        r = (1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0)
        ox = oy = oz = 0.0
        links = []
        for k in (0, 1, 2):
            rf, t, ax, rigid_inertia_k, _, total, *_ = self._fast[k]
            if rigid:
                total = rigid_inertia_k
            tx, ty, tz = t or (0.0, 0.0, 0.0)
            rf = rf or _IDENTITY
            r00, r01, r02, r10, r11, r12, r20, r21, r22 = r
            ox, oy, oz = (ox + r00 * tx + r01 * ty + r02 * tz, oy + r10 * tx + r11 * ty + r12 * tz,
                          oz + r20 * tx + r21 * ty + r22 * tz)
            f00, f01, f02, f10, f11, f12, f20, f21, f22 = rf
            # R = R_parent R_fix Rz(q)
            p00 = r00 * f00 + r01 * f10 + r02 * f20
            p01 = r00 * f01 + r01 * f11 + r02 * f21
            p10 = r10 * f00 + r11 * f10 + r12 * f20
            p11 = r10 * f01 + r11 * f11 + r12 * f21
            p20 = r20 * f00 + r21 * f10 + r22 * f20
            p21 = r20 * f01 + r21 * f11 + r22 * f21
            cq, sq = math.cos(q[k]), math.sin(q[k])
            r = (cq * p00 + sq * p01, cq * p01 - sq * p00, r00 * f02 + r01 * f12 + r02 * f22,
                 cq * p10 + sq * p11, cq * p11 - sq * p10, r10 * f02 + r11 * f12 + r12 * f22,
                 cq * p20 + sq * p21, cq * p21 - sq * p20, r20 * f02 + r21 * f12 + r22 * f22)
            ux, uy, uz = r[ax], r[3 + ax], r[6 + ax]
            zx, zy, zz = r[2], r[5], r[8]
            m_a, m_n, c, i_a, i_n = total
            d, di = m_a - m_n, i_a - i_n
            ax_, ay_, az_ = oy * uz - oz * uy, oz * ux - ox * uz, ox * uy - oy * ux
            diag = i_n + 2.0 * c * (ox * ux + oy * uy + oz * uz) + m_n * (ox * ox + oy * oy
                                                                         + oz * oz)
            cux, cuy, cuz = c * ux, c * uy, c * uz
            mox, moy, moz = m_n * ox, m_n * oy, m_n * oz
            dux, duy, duz = d * ux, d * uy, d * uz
            dax, day, daz = d * ax_, d * ay_, d * az_
            # Upper triangle of A (6), B row by row (9), upper triangle of C (6).
            links.append((
                m_n + dux * ux, dux * uy, dux * uz, m_n + duy * uy, duy * uz, m_n + duz * uz,
                dux * ax_, cuz + moz + dux * ay_, -cuy - moy + dux * az_,
                -cuz - moz + duy * ax_, duy * ay_, cux + mox + duy * az_,
                cuy + moy + duz * ax_, -cux - mox + duz * ay_, duz * az_,
                diag + di * ux * ux - 2.0 * cux * ox - mox * ox + dax * ax_,
                di * ux * uy - cux * oy - cuy * ox - mox * oy + dax * ay_,
                di * ux * uz - cux * oz - cuz * ox - mox * oz + dax * az_,
                diag + di * uy * uy - 2.0 * cuy * oy - moy * oy + day * ay_,
                di * uy * uz - cuy * oz - cuz * oy - moy * oz + day * az_,
                diag + di * uz * uz - 2.0 * cuz * oz - moz * oz + daz * az_,
                (oy * zz - oz * zy, oz * zx - ox * zz, ox * zy - oy * zx, zx, zy, zz)))
        columns = [None, None, None]
        twists = [link[21] for link in links]
        total = links[2][:21]
        for j in (2, 1, 0):
            if j < 2:
                total = [x + y for x, y in zip(total, links[j])]
            a00, a01, a02, a11, a12, a22, b00, b01, b02, b10, b11, b12, b20, b21, b22, \
                c00, c01, c02, c11, c12, c22 = total
            vx, vy, vz, wx, wy, wz = twists[j]
            columns[j] = (a00 * vx + a01 * vy + a02 * vz + b00 * wx + b01 * wy + b02 * wz,
                          a01 * vx + a11 * vy + a12 * vz + b10 * wx + b11 * wy + b12 * wz,
                          a02 * vx + a12 * vy + a22 * vz + b20 * wx + b21 * wy + b22 * wz,
                          b00 * vx + b10 * vy + b20 * vz + c00 * wx + c01 * wy + c02 * wz,
                          b01 * vx + b11 * vy + b21 * vz + c01 * wx + c11 * wy + c12 * wz,
                          b02 * vx + b12 * vy + b22 * vz + c02 * wx + c12 * wy + c22 * wz)
        h_aa = ((a00, a01, a02, b00, b01, b02), (a01, a11, a12, b10, b11, b12),
                (a02, a12, a22, b20, b21, b22), (b00, b10, b20, c00, c01, c02),
                (b01, b11, b21, c01, c11, c12), (b02, b12, b22, c02, c12, c22))
        (s1, s2, s3), (c1, c2, c3) = twists, columns
        h11, h12, h13 = _dot6(s1, c1), _dot6(s1, c2), _dot6(s1, c3)
        h22, h23, h33 = _dot6(s2, c2), _dot6(s2, c3), _dot6(s3, c3)
        return h_aa, columns, ((h11, h12, h13), (h12, h22, h23), (h13, h23, h33))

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
    def bias(self, q, dq, base: BaseMotion, base_acceleration) -> tuple:
        """(joint torques (3 floats), base wrench (6 floats)) of :meth:`inverse_dynamics`
        at ddq = 0; :meth:`recursion` on the values of ``base``."""
        return self.recursion(q, dq, [float(c) for c in base.twist],
                              [float(c) for c in base_acceleration],
                              [float(c) for c in base.gravity],
                              [float(c) for c in base.current])

    def recursion(self, q, dq, twist, acceleration, gravity, current, ddq=None,
                  external: bool = False) -> tuple:
        """(joint torques (3 floats), base wrench (6 floats)) of :meth:`inverse_dynamics`
        at ddq = 0 (or at ``ddq``), for frame 0's twist and acceleration (6 floats each)
        and the gravity and current in frame-0 axes (3 floats each). With ``external``
        a third item: the wrench of the water and the weight on the arm at frame 0
        (6 floats, :meth:`external_wrench`).

        The same recursion written out on floats: a step of the moving-base plant
        runs it five times, and numpy's per-call cost dominates on 3-vectors. Each
        link's axis is a coordinate axis of its frame and its centre on that axis, so
        the inertia products are written per component (:func:`_axial_times`); the
        tests hold it to
        :meth:`inverse_dynamics`.
        """
        if self._fast is None:
            self._fast = self._fast_constants()
        vx, vy, vz, wx, wy, wz = twist
        avx, avy, avz, awx, awy, awz = acceleration
        gx, gy, gz = gravity
        cx, cy, cz = current
        # In still water the added mass joins the rigid inertia, unless the external
        # part is asked for on its own.
        still = cx == 0.0 and cy == 0.0 and cz == 0.0
        merged = still and not external
        links = []
        outside = []
        for k, (rf, t, ax, rigid, added, total, ln, wet, kd, nodes) in enumerate(self._fast):
            # Into the link's axes, R^T = Rz(q)^T R_fix^T, after moving the reference
            # point to the joint: v - t x w, a_v - t x a_w (R_fix = 1 and t = 0 skipped).
            if t is not None:
                tx, ty, tz = t
                vx, vy, vz = (vx - (ty * wz - tz * wy), vy - (tz * wx - tx * wz),
                              vz - (tx * wy - ty * wx))
                avx, avy, avz = (avx - (ty * awz - tz * awy), avy - (tz * awx - tx * awz),
                                 avz - (tx * awy - ty * awx))
            if rf is not None:
                f00, f01, f02, f10, f11, f12, f20, f21, f22 = rf
                vx, vy, vz = (f00 * vx + f10 * vy + f20 * vz, f01 * vx + f11 * vy + f21 * vz,
                              f02 * vx + f12 * vy + f22 * vz)
                wx, wy, wz = (f00 * wx + f10 * wy + f20 * wz, f01 * wx + f11 * wy + f21 * wz,
                              f02 * wx + f12 * wy + f22 * wz)
                avx, avy, avz = (f00 * avx + f10 * avy + f20 * avz,
                                 f01 * avx + f11 * avy + f21 * avz,
                                 f02 * avx + f12 * avy + f22 * avz)
                awx, awy, awz = (f00 * awx + f10 * awy + f20 * awz,
                                 f01 * awx + f11 * awy + f21 * awz,
                                 f02 * awx + f12 * awy + f22 * awz)
                gx, gy, gz = (f00 * gx + f10 * gy + f20 * gz, f01 * gx + f11 * gy + f21 * gz,
                              f02 * gx + f12 * gy + f22 * gz)
                if not still:
                    cx, cy, cz = (f00 * cx + f10 * cy + f20 * cz,
                                  f01 * cx + f11 * cy + f21 * cz, f02 * cx + f12 * cy + f22 * cz)
            cq, sq = math.cos(q[k]), math.sin(q[k])
            vx, vy = cq * vx + sq * vy, cq * vy - sq * vx
            wx, wy = cq * wx + sq * wy, cq * wy - sq * wx
            avx, avy = cq * avx + sq * avy, cq * avy - sq * avx
            awx, awy = cq * awx + sq * awy, cq * awy - sq * awx
            gx, gy = cq * gx + sq * gy, cq * gy - sq * gx
            if not still:
                cx, cy = cq * cx + sq * cy, cq * cy - sq * cx
            # The joint: w += (0, 0, dq), a += V x (0, 0, 0, 0, 0, dq).
            wq = dq[k]
            wz += wq
            avx, avy = avx + vy * wq, avy - vx * wq
            awx, awy = awx + wy * wq, awy - wx * wq
            if ddq is not None:
                awz += ddq[k]
            # Rigid body, I A + V x* (I V), and in still water the added mass alike:
            # with them together in ``total``, T A + V x* (T V).
            fx, fy, fz, nx, ny, nz = _axial_times(ax, total if merged else rigid,
                                                  avx, avy, avz, awx, awy, awz)
            hx, hy, hz, kx, ky, kz = _axial_times(ax, total if merged else rigid,
                                                  vx, vy, vz, wx, wy, wz)
            fx += wy * hz - wz * hy
            fy += wz * hx - wx * hz
            fz += wx * hy - wy * hx
            nx += vy * hz - vz * hy + wy * kz - wz * ky
            ny += vz * hx - vx * hz + wz * kx - wx * kz
            nz += vx * hy - vy * hx + wx * ky - wy * kx
            if external:
                rfx, rfy, rfz, rnx, rny, rnz = fx, fy, fz, nx, ny, nz
            # Relative to the water: V_r = V - (c, 0), A_r = A + (w x c, 0).
            if still:  # (the current's terms are zero)
                rx, ry, rz, arx, ary, arz = vx, vy, vz, avx, avy, avz
            else:
                rx, ry, rz = vx - cx, vy - cy, vz - cz
                arx, ary, arz = (avx + wy * cz - wz * cy, avy + wz * cx - wx * cz,
                                 avz + wx * cy - wy * cx)
            if added is not None and not merged:
                # Added mass: M_A A_r + V_r x* (M_A V_r).
                px, py, pz, lx, ly, lz = _axial_times(ax, added, arx, ary, arz, awx, awy, awz)
                hx, hy, hz, kx, ky, kz = _axial_times(ax, added, rx, ry, rz, wx, wy, wz)
                fx += px + wy * hz - wz * hy
                fy += py + wz * hx - wx * hz
                fz += pz + wx * hy - wy * hx
                nx += lx + ry * hz - rz * hy + wy * kz - wz * ky
                ny += ly + rz * hx - rx * hz + wz * kx - wx * kz
                nz += lz + rx * hy - ry * hx + wx * ky - wy * kx
            if kd != 0.0:
                # The drag on the velocity normal to the link: a at the origin, growing
                # by b = w x e per metre; force kd (a J0 + b J1), moment e x kd (a J1 +
                # b J2), per axis (the axial components are 0).
                if ax == 0:
                    j0, j1, j2 = speed_moments_floats((0.0, ry, rz), (0.0, wz, -wy), ln, nodes)
                    fy += kd * (ry * j0 + wz * j1)
                    fz += kd * (rz * j0 - wy * j1)
                    ny -= kd * (rz * j1 - wy * j2)
                    nz += kd * (ry * j1 + wz * j2)
                elif ax == 1:
                    j0, j1, j2 = speed_moments_floats((rx, 0.0, rz), (-wz, 0.0, wx), ln, nodes)
                    fx += kd * (rx * j0 - wz * j1)
                    fz += kd * (rz * j0 + wx * j1)
                    nx += kd * (rz * j1 + wx * j2)
                    nz -= kd * (rx * j1 - wz * j2)
                else:
                    j0, j1, j2 = speed_moments_floats((rx, ry, 0.0), (wy, -wx, 0.0), ln, nodes)
                    fx += kd * (rx * j0 + wy * j1)
                    fy += kd * (ry * j0 - wx * j1)
                    nx -= kd * (ry * j1 - wx * j2)
                    ny += kd * (rx * j1 + wy * j2)
            if wet != 0.0:
                # Wet weight at mid-link: the force and its moment about the origin.
                bx, by, bz = wet * gx, wet * gy, wet * gz
                fx, fy, fz = fx - bx, fy - by, fz - bz
                arm = 0.5 * ln
                if ax == 0:
                    ny, nz = ny + arm * bz, nz - arm * by
                elif ax == 1:
                    nx, nz = nx - arm * bz, nz + arm * bx
                else:
                    nx, ny = nx + arm * by, ny - arm * bx
            links.append((cq, sq, fx, fy, fz, nx, ny, nz))
            if external:
                # f = the rigid part - (water and weight): what is left is theirs.
                outside.append((cq, sq, rfx - fx, rfy - fy, rfz - fz, rnx - nx, rny - ny,
                                rnz - nz))
        tau, wrench = self._backward(links)
        if not external:
            return tau, wrench
        if external == _PER_LINK:
            return tau, wrench, outside
        return tau, wrench, self._backward(outside)[1]

    def stage_external(self, q, dq, twist, acceleration, gravity, current) -> tuple:
        """(joint torques, base wrench, the per-link external wrenches) of
        :meth:`recursion` at ddq = 0 with ``external``, the last for
        :meth:`external_at`: a stage of the plant's step needs the bias first, and the
        external wrench at the joint accelerations that the bias gives."""
        return self.recursion(q, dq, twist, acceleration, gravity, current,
                              external=_PER_LINK)

    def external_at(self, q, ddq, outside: list[tuple]) -> tuple:
        """The external wrench of :meth:`recursion` at the joint accelerations ``ddq``
        (frame 0, 6 floats) from the per-link ones at ddq = 0 of :meth:`stage_external`.

        The two differ by the links' added mass times the accelerations that ddq alone
        gives them (frame 0 still, the joints at rest): a forward pass of those, then
        one backward pass of the difference.
        """
        vx = vy = vz = wx = wy = wz = 0.0
        links = []
        for k, (rf, t, ax, _, added, *_) in enumerate(self._fast):
            cq, sq, fx, fy, fz, nx, ny, nz = outside[k]
            if added is None:  # no water: nothing depends on ddq
                links.append(outside[k])
                continue
            # a_k = X_k a_(k-1) + (0, 0, 0, 0, 0, ddq_k), as in recursion.
            if t is not None:
                tx, ty, tz = t
                vx, vy, vz = (vx - (ty * wz - tz * wy), vy - (tz * wx - tx * wz),
                              vz - (tx * wy - ty * wx))
            if rf is not None:
                vx, vy, vz = _rotate_back(rf, vx, vy, vz)
                wx, wy, wz = _rotate_back(rf, wx, wy, wz)
            vx, vy = cq * vx + sq * vy, cq * vy - sq * vx
            wx, wy = cq * wx + sq * wy, cq * wy - sq * wx
            wz += ddq[k]
            px, py, pz, lx, ly, lz = _axial_times(ax, added, vx, vy, vz, wx, wy, wz)
            links.append((cq, sq, fx - px, fy - py, fz - pz, nx - lx, ny - ly, nz - lz))
        return self._backward(links)[1]

    def _backward(self, links: list[tuple]) -> tuple:
        """(the moments about each joint's z, the sum at frame 0) of one wrench per link
        (about its origin, in its axes), each link given as (cos q, sin q, wrench)."""
        # The joint torque is the moment about the joint's z; the parent gets
        # X^T f = (R f, t x R f + R n), R = R_fix Rz(q).
        tau = [0.0, 0.0, 0.0]
        ux = uy = uz = ox = oy = oz = 0.0
        for k in (2, 1, 0):
            cq, sq, fx, fy, fz, nx, ny, nz = links[k]
            rf, t = self._fast[k][:2]
            fx, fy, fz = fx + ux, fy + uy, fz + uz
            nx, ny, nz = nx + ox, ny + oy, nz + oz
            tau[k] = nz
            ux, uy, uz = cq * fx - sq * fy, sq * fx + cq * fy, fz
            ox, oy, oz = cq * nx - sq * ny, sq * nx + cq * ny, nz
            if rf is not None:
                ux, uy, uz = _rotate(rf, ux, uy, uz)
                ox, oy, oz = _rotate(rf, ox, oy, oz)
            if t is not None:
                tx, ty, tz = t
                ox, oy, oz = ox + ty * uz - tz * uy, oy + tz * ux - tx * uz, oz + tx * uy - ty * ux
        return tuple(tau), (ux, uy, uz, ox, oy, oz)

    def _fast_constants(self) -> list:
        """Per link: R_fix (9 floats, row-major; None for the identity), t (None for
        0), the axis index, the rigid, the added (None without) and the total inertia
        in :func:`_axial_times` form, length, wet mass, drag factor and quadrature
        nodes."""
        p = self.params
        out = []
        for k in range(3):
            r_fix, t_fix = self._placements[k]
            ax = int(np.argmax(self._axes[k]))
            mi, li, ri = float(p.m[k]), float(p.l[k]), float(p.r[k])
            half = 0.5 * li
            # Rotational inertia about the origin: about the centre plus m (l/2)^2 across.
            normal = mi * (3.0 * ri * ri + li * li) / 12.0 + mi * half * half
            rigid = (mi, mi, mi * half, mi * ri * ri / 2.0, normal)
            per_length = p.Ca * p.rho * math.pi * ri * ri if p.hydrodynamics else 0.0
            added = ((0.0, per_length * li, 0.5 * per_length * li * li, 0.0,
                      per_length * li ** 3 / 3.0) if per_length != 0.0 else None)
            total = rigid if added is None else tuple(x + y for x, y in zip(rigid, added))
            rf = tuple(float(c) for c in np.asarray(r_fix).ravel())
            t = tuple(float(c) for c in t_fix)
            out.append((None if rf == _IDENTITY else rf, None if t == (0.0, 0.0, 0.0) else t,
                        ax, rigid, added, total, li, float(self._wet[k]), float(self._kd[k]),
                        self._nodes[k]))
        return out


    # ------------------------------------------------------------------ momentum exchange
    def rigid_momentum_map(self, q, dq) -> tuple[tuple, tuple]:
        """(A as 6 rows of 6, c (6 floats)): the arm's rigid momentum at frame 0
        (frame-0 axes) is A V0 + c, with A the rigid inertia of the arm locked at q and
        c its momentum when frame 0 is still. Added mass is not part of it (the
        momentum exchange counts rigid momentum only)."""
        locked, columns, _ = self.mount_inertia_terms([float(v) for v in q], rigid=True)
        w1, w2, w3 = (float(v) for v in dq)
        (a1, a2, a3, a4, a5, a6), (b1, b2, b3, b4, b5, b6), (c1, c2, c3, c4, c5, c6) = columns
        return locked, (a1 * w1 + b1 * w2 + c1 * w3, a2 * w1 + b2 * w2 + c2 * w3,
                        a3 * w1 + b3 * w2 + c3 * w3, a4 * w1 + b4 * w2 + c4 * w3,
                        a5 * w1 + b5 * w2 + c5 * w3, a6 * w1 + b6 * w2 + c6 * w3)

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
        dP/dt = F0 + this. Per link, the wet weight minus the added-mass and drag
        wrenches of :meth:`inverse_dynamics`, at the joint accelerations ``ddq`` and
        the base acceleration given (:meth:`recursion` with ``external``)."""
        if not self.has_external_forces(base):
            return _ZERO6
        return self.recursion(q, dq, [float(c) for c in base.twist],
                              [float(c) for c in base_acceleration],
                              [float(c) for c in base.gravity],
                              [float(c) for c in base.current], ddq=ddq, external=True)[2]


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
    a0, a1, a2 = a
    b0, b1, b2 = b
    n0, n1, n2 = a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0
    h2 = (n0 * n0 + n1 * n1 + n2 * n2) / (big_b * big_b)
    # The antiderivatives of speed_moments at both ends, written out (no closure).
    u, v = -s0, length - s0
    root_u, root_v = math.sqrt(u * u + h2), math.sqrt(v * v + h2)
    h = math.sqrt(h2)
    log_u = h2 * math.asinh(u / h) if h2 > 1e-30 * (u * u + 1e-300) else 0.0
    log_v = h2 * math.asinh(v / h) if h2 > 1e-30 * (v * v + 1e-300) else 0.0
    f0u, f0v = 0.5 * (u * root_u + log_u), 0.5 * (v * root_v + log_v)
    cube_u, cube_v = root_u**3, root_v**3
    e0, e1 = f0v - f0u, cube_v / 3.0 - cube_u / 3.0
    e2 = 0.25 * (v * cube_v - h2 * f0v) - 0.25 * (u * cube_u - h2 * f0u)
    root_b = math.sqrt(big_b)
    return (root_b * e0, root_b * (e1 + s0 * e0), root_b * (e2 + 2.0 * s0 * e1 + s0 * s0 * e0))


def _rotate(r: tuple, x: float, y: float, z: float) -> tuple:
    """R (x, y, z) for the 9 entries of R row by row."""
    return (r[0] * x + r[1] * y + r[2] * z, r[3] * x + r[4] * y + r[5] * z,
            r[6] * x + r[7] * y + r[8] * z)


def _rotate_back(r: tuple, x: float, y: float, z: float) -> tuple:
    """R^T (x, y, z) for the 9 entries of R row by row."""
    return (r[0] * x + r[3] * y + r[6] * z, r[1] * x + r[4] * y + r[7] * z,
            r[2] * x + r[5] * y + r[8] * z)


def _dot6(a, b) -> float:
    return a[0] * b[0] + a[1] * b[1] + a[2] * b[2] + a[3] * b[3] + a[4] * b[4] + a[5] * b[5]


def _axial_times(ax: int, inertia: tuple, lx: float, ly: float, lz: float,
                 ox: float, oy: float, oz: float) -> tuple:
    """A spatial inertia about a link's origin times a motion (l, o), (6 floats).

    The inertia is that of a body symmetric about the coordinate axis ``ax`` with its
    centre on it: ``inertia`` = (mass along the axis, mass across it, coupling c,
    rotational inertia about the axis, across it), all about the origin. That is
    the rigid link (masses m, c = m l/2) and the slender added mass (no axial mass,
    c = per-length l^2/2), whose matrices are [[m_a e e^T + m_n N, -c S(e)],
    [c S(e), i_a e e^T + i_n N]], N = 1 - e e^T.
    """
    m_a, m_n, c, i_a, i_n = inertia
    if ax == 0:
        return (m_a * lx, m_n * ly + c * oz, m_n * lz - c * oy,
                i_a * ox, i_n * oy - c * lz, i_n * oz + c * ly)
    if ax == 1:
        return (m_n * lx - c * oz, m_a * ly, m_n * lz + c * ox,
                i_n * ox + c * lz, i_a * oy, i_n * oz - c * lx)
    return (m_n * lx + c * oy, m_n * ly - c * ox, m_a * lz,
            i_n * ox - c * ly, i_n * oy + c * lx, i_a * oz)


_ZERO6 = (0.0,) * 6
# recursion's ``external`` for the per-link wrenches, unsummed (stage_external).
_PER_LINK = "per link"
_IDENTITY = (1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0)


def _rz(angle: float) -> FloatArray:
    c, s = math.cos(angle), math.sin(angle)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
