"""Dynamics of the RRR arm of the UVMS (eq. 2 of the paper), in closed form.

Joint 1 turns the vertical column about z0; joints 2 and 3 are horizontal, so the
links 2 and 3 move in a vertical plane that turns with q1. In that geometry the
inertia matrix is block diagonal, M = diag(M11, [[M22, M23], [M23, M33]]): the
out-of-plane motion (dq1) and the in-plane motion (dq2, dq3) are orthogonal for
every point of every link, and the cylinders are symmetric about their axes.

All terms are written as scalar closed forms: on 3x3 problems numpy's per-call
cost is larger than the arithmetic, and the plant evaluates them four times per
RK4 step.

Underwater terms (strip theory, ``docs/model.md``):

* buoyancy: the wet mass m_i - rho pi r_i^2 l_i acts at the centre of each link;
* added mass: Ca rho pi r_i^2 per unit length on the velocity normal to the link,
  integrated in closed form into M(q);
* drag: 1/2 rho Cd (2 r_i) |v_n| v_n per unit length on the normal velocity. On link 2
  the normal velocity is s w with a fixed w, so its integral is closed; on link 3 it
  is a + b s with a, b in the plane normal to the link, and the integrals of
  |a + b s| s^k have closed forms too (see ``ArmModel._drag``), with a
  Gauss-Legendre rule of ``strips`` nodes where those would be ill-conditioned.
"""

from __future__ import annotations

import math
from math import asinh, cos, sin, sqrt

import numpy as np

from .parameters import ArmParameters

FloatArray = np.ndarray


class ArmModel:
    """M(q), C(q, dq), D(q, dq) dq, g(q), kinematics and energies of the arm.

    Parameters
    ----------
    params : the arm's rigid-body and hydrodynamic parameters.

    Notes
    -----
    Sign convention of eq. 2: ``M ddq + C dq + D dq + g + w = tau``. ``drag`` returns
    the term D(q, dq) dq (it opposes the motion), ``gravity`` returns g(q) (gravity
    minus buoyancy, the gradient of :meth:`potential_energy`).
    """

    def __init__(self, params: ArmParameters | None = None) -> None:
        p = params if params is not None else ArmParameters()
        self.params = p
        l1, l2, l3 = p.l
        m1, m2, m3 = p.m
        r1, r2, r3 = p.r
        hydro = p.hydrodynamics
        area = [math.pi * ri * ri for ri in p.r]
        # Added mass per unit length, wet mass, drag per unit length and |v_n| v_n.
        ma = [p.Ca * p.rho * a if hydro else 0.0 for a in area]
        wet = [mi - (p.rho * a * li if hydro else 0.0) for mi, a, li in zip(p.m, area, p.l)]
        kd = [p.rho * p.Cd * ri if hydro else 0.0 for ri in p.r]
        self.l1, self.l2, self.l3 = l1, l2, l3
        self._g = p.gravity
        self._wet2, self._wet3 = wet[1], wet[2]
        # Inertia coefficients (see the module docstring for the geometry).
        i1_axial = m1 * r1 * r1 / 2.0
        i2_axial = m2 * r2 * r2 / 2.0
        i3_axial = m3 * r3 * r3 / 2.0
        i2_trans = m2 * (3.0 * r2 * r2 + l2 * l2) / 12.0
        i3_trans = m3 * (3.0 * r3 * r3 + l3 * l3) / 12.0
        ma3_total = ma[2] * l3
        self._i1a = i1_axial
        self._i2a = i2_axial
        self._i3a = i3_axial
        self._i3t = i3_trans
        self._m3 = m3
        self._ma3 = ma3_total
        # Link 2 about joint 2 (rigid + added), transverse.
        self._p2 = m2 * l2 * l2 / 4.0 + i2_trans + ma[1] * l2**3 / 3.0
        # In-plane block: M22 = A + B + 2X, M23 = B + X, M33 = B with
        # A = a0 + a1 c3^2, X = x1 c3 (the c3^2 term: axial added mass is neglected).
        self._a0 = self._p2 + m3 * l2 * l2
        self._a1 = ma3_total * l2 * l2
        self._b = m3 * l3 * l3 / 4.0 + i3_trans + ma[2] * l3**3 / 3.0
        self._x1 = l2 * l3 * (m3 + ma3_total) / 2.0
        # Drag: link 2 closed form, link 3 Gauss-Legendre nodes on [0, l3].
        self._kd2 = kd[1] * l2**4 / 4.0
        self._kd3 = kd[2]
        nodes, weights = np.polynomial.legendre.leggauss(int(p.strips))
        self._s3 = [float(0.5 * l3 * (x + 1.0)) for x in nodes]
        self._w3 = [float(0.5 * l3 * w) for w in weights]
        self._nodes3 = list(zip(self._s3, self._w3))
        self._has_drag = hydro and (kd[1] > 0.0 or kd[2] > 0.0)
        # The hot path's constants, unpacked at once (the products keep the order of
        # the original expressions, so the results are unchanged bit for bit).
        self._cfg = (l2, l3, m3, ma3_total, i3_trans, i1_axial, i2_axial, i3_axial,
                     self._p2, self._x1, self._b, self._a0, self._a1,
                     self._g * self._wet3 * 0.5, self._g * (0.5 * self._wet2 + self._wet3))
        self._drag_cfg = (l2, self._kd2, self._kd3, l3)

    # ------------------------------------------------------------------ scalar core
    def _configuration_terms(self, q2: float, q3: float):
        """Everything that depends on the angles only, fused for the hot path.

        Returns
        -------
        (c2, c3, c23, m11, m22, m23, m33, a2, a3, d22, d23, g2, g3): cosines, the
        entries of M, its nonzero partials a2 = dM11/dq2, a3 = dM11/dq3,
        d22 = dM22/dq3, d23 = dM23/dq3, and g = (0, g2, g3).
        """
        # One unpack of a tuple costs less than a dozen attribute loads.
        (l2, l3, m3, ma3, i3t, i1a, i2a, i3a, p2, x1, bb, a0, a1,
         g3_k, g2_k) = self._cfg
        c2, s2 = cos(q2), sin(q2)
        c3, s3 = cos(q3), sin(q3)
        c23, s23 = cos(q2 + q3), sin(q2 + q3)
        rho3 = l2 * c2 + 0.5 * l3 * c23  # horizontal radius of link 3's centre
        l2c2 = l2 * c2
        l3c23 = l3 * c23
        m11 = (
            i1a
            + p2 * c2 * c2
            + i2a * s2 * s2
            + m3 * rho3 * rho3
            + i3t * c23 * c23
            + i3a * s23 * s23
            + ma3 * (l2c2 * l2c2 + l2c2 * l3c23 + l3c23 * l3c23 / 3.0)
        )
        xx = x1 * c3
        m22 = a0 + a1 * c3 * c3 + bb + 2.0 * xx
        m23 = bb + xx
        # Partials: d(c2)/dq2 = -s2, d(c23)/dq2 = d(c23)/dq3 = -s23.
        a3 = (
            -m3 * rho3 * l3 * s23
            + 2.0 * (i3a - i3t) * s23 * c23
            - ma3 * l3 * s23 * (l2c2 + 2.0 * l3c23 / 3.0)
        )
        a2 = (
            a3
            + 2.0 * (i2a - p2) * s2 * c2
            - 2.0 * m3 * rho3 * l2 * s2
            - ma3 * l2 * s2 * (2.0 * l2c2 + l3c23)
        )
        d23 = -x1 * s3
        d22 = -2.0 * a1 * c3 * s3 + 2.0 * d23
        # g3_k, g2_k are the leading constant factors, multiplied first as before.
        g3 = g3_k * l3c23
        g2 = g2_k * l2c2 + g3
        return c2, c3, c23, m11, m22, m23, bb, a2, a3, d22, d23, g2, g3

    def _drag(self, c2: float, c3: float, c23: float, dq1: float, dq2: float, dq3: float):
        """D(q, dq) dq as three floats (opposes the motion).

        Link 3 needs J_k = integral over [0, l3] of |a + b s| s^k ds, k = 0, 1, 2. With
        |a + b s|^2 = B ((s - s0)^2 + h^2), s0 = -a.b / B, h = |a x b| / B, they have
        closed forms in u = s - s0 built on the antiderivatives of S = sqrt(u^2 + h^2),
        u S and u^2 S. Those are used whenever s0 lies within a few link lengths,
        where they are well conditioned; farther away the speed is nearly affine
        along the link and the Gauss-Legendre rule of ``strips`` nodes is accurate,
        while the closed forms would cancel. Everything is inlined: this runs four
        times per RK4 step.
        """
        l2, kd2, kd3, length = self._drag_cfg
        # Link 2: v_n(s) = s (dq1 c2, dq2) in the (out-of-plane, in-plane normal) basis.
        wt = dq1 * c2
        k2 = kd2 * sqrt(wt * wt + dq2 * dq2)
        # Link 3: v(s) = a + b s in the (out-of-plane, in-plane normal) basis, with
        # a = (l2 c2 dq1, l2 c3 dq2) and b = (c23 dq1, dq2 + dq3).
        l2c2 = l2 * c2
        at, an = l2c2 * dq1, l2 * c3 * dq2
        bt, bn = c23 * dq1, dq2 + dq3
        big_b = bt * bt + bn * bn
        aa = at * at + an * an
        if big_b <= 1e-24 * (aa + 1e-300):
            speed = sqrt(aa)  # v is constant along the link
            j0, j1, j2 = speed * length, speed * length**2 / 2.0, speed * length**3 / 3.0
        else:
            s0 = -(at * bt + an * bn) / big_b
            if abs(s0) > 4.0 * length:
                j0, j1, j2 = self._gauss_moments(at, an, bt, bn)
            else:
                cross = at * bn - an * bt
                h2 = cross * cross / (big_b * big_b)
                # The antiderivatives at u = -s0 and at u = length - s0; h2 asinh(u / h)
                # -> 0 as h -> 0, and below the threshold it is under 1e-30 u^2.
                u = -s0
                root = sqrt(u * u + h2)
                log_term = h2 * asinh(u / sqrt(h2)) if h2 > 1e-30 * (u * u + 1e-300) else 0.0
                f0a = 0.5 * (u * root + log_term)
                cube = root * root * root
                f1a, f2a = cube / 3.0, 0.25 * (u * cube - h2 * f0a)
                u = length - s0
                root = sqrt(u * u + h2)
                log_term = h2 * asinh(u / sqrt(h2)) if h2 > 1e-30 * (u * u + 1e-300) else 0.0
                f0b = 0.5 * (u * root + log_term)
                cube = root * root * root
                f1b, f2b = cube / 3.0, 0.25 * (u * cube - h2 * f0b)
                e0, e1, e2 = f0b - f0a, f1b - f1a, f2b - f2a
                root_b = sqrt(big_b)
                j0 = root_b * e0
                j1 = root_b * (e1 + s0 * e0)
                j2 = root_b * (e2 + 2.0 * s0 * e1 + s0 * s0 * e0)
        # The integrals of |v| v and |v| v s, then their projections on the joints.
        i0t, i1t = at * j0 + bt * j1, at * j1 + bt * j2
        i0n, i1n = an * j0 + bn * j1, an * j1 + bn * j2
        d1 = k2 * wt * c2 + kd3 * (l2c2 * i0t + c23 * i1t)
        d2 = k2 * dq2 + kd3 * (l2 * c3 * i0n + i1n)
        d3 = 0.0 + kd3 * i1n
        return d1, d2, d3

    def _gauss_moments(self, at: float, an: float, bt: float, bn: float):
        """The moments J_0, J_1, J_2 of :meth:`_drag` by the Gauss-Legendre rule."""
        j0 = j1 = j2 = 0.0
        for s, w in self._nodes3:
            vt = at + bt * s
            vn = an + bn * s
            sp = w * sqrt(vt * vt + vn * vn)
            j0 += sp
            j1 += sp * s
            j2 += sp * s * s
        return j0, j1, j2

    def terms(self, q1: float, q2: float, q3: float, dq1: float, dq2: float, dq3: float):
        """All of eq. 2's state-dependent terms as floats, for the integrator.

        Returns
        -------
        (m11, m22, m23, m33, h1, h2, h3, g2, g3, d1, d2, d3) where h = C(q, dq) dq,
        g = (0, g2, g3) and d = D(q, dq) dq.
        """
        c2, c3, c23, m11, m22, m23, m33, a2, a3, d22, d23, g2, g3 = (
            self._configuration_terms(q2, q3)
        )
        h1 = dq1 * (a2 * dq2 + a3 * dq3)
        h2 = -0.5 * a2 * dq1 * dq1 + d22 * dq2 * dq3 + d23 * dq3 * dq3
        h3 = -0.5 * a3 * dq1 * dq1 - 0.5 * d22 * dq2 * dq2
        if self._has_drag:
            d1, d2, d3 = self._drag(c2, c3, c23, dq1, dq2, dq3)
        else:
            d1 = d2 = d3 = 0.0
        return m11, m22, m23, m33, h1, h2, h3, g2, g3, d1, d2, d3

    def control_terms(self, q, dq, v):
        """The model terms a computed-torque law needs, as floats.

        Parameters
        ----------
        q, dq : joint angles (rad) and rates (rad/s), 3 each.
        v : the velocity that multiplies C(q, dq), rad/s (3).

        Returns
        -------
        (m11, m22, m23, m33, cv1, cv2, cv3, g2, g3, d1, d2, d3) with cv = C(q, dq) v,
        g = (0, g2, g3) and d = D(q, dq) dq.
        """
        dq1, dq2, dq3 = dq
        v1, v2, v3 = v
        c2, c3, c23, m11, m22, m23, m33, a2, a3, d22, d23, g2, g3 = (
            self._configuration_terms(q[1], q[2])
        )
        cv1 = 0.5 * (a2 * dq2 + a3 * dq3) * v1 + 0.5 * dq1 * (a2 * v2 + a3 * v3)
        cv2 = -0.5 * a2 * dq1 * v1 + 0.5 * d22 * dq3 * v2 + (0.5 * d22 * dq2 + d23 * dq3) * v3
        cv3 = -0.5 * a3 * dq1 * v1 - 0.5 * d22 * dq2 * v2
        if self._has_drag:
            d1, d2, d3 = self._drag(c2, c3, c23, dq1, dq2, dq3)
        else:
            d1 = d2 = d3 = 0.0
        return m11, m22, m23, m33, cv1, cv2, cv3, g2, g3, d1, d2, d3

    # ------------------------------------------------------------------ public API
    def mass_matrix(self, q: FloatArray) -> FloatArray:
        """Total inertia M(q) including added mass, (3, 3), kg m^2."""
        _, _, _, m11, m22, m23, m33, *_ = self._configuration_terms(float(q[1]), float(q[2]))
        return np.array([[m11, 0.0, 0.0], [0.0, m22, m23], [0.0, m23, m33]])

    def mass_matrix_derivatives(self, q: FloatArray) -> FloatArray:
        """dM/dq_k stacked as (3, 3, 3): element [k, i, j] = dM_ij/dq_k."""
        *_, a2, a3, d22, d23, _, _ = self._configuration_terms(float(q[1]), float(q[2]))
        dm = np.zeros((3, 3, 3))
        dm[1, 0, 0] = a2
        dm[2, 0, 0] = a3
        dm[2, 1, 1] = d22
        dm[2, 1, 2] = dm[2, 2, 1] = d23
        return dm

    def coriolis_matrix(self, q: FloatArray, dq: FloatArray) -> FloatArray:
        """C(q, dq) from the Christoffel symbols of the total M, (3, 3), kg m^2/s."""
        dm = self.mass_matrix_derivatives(q)
        gamma = 0.5 * (
            np.einsum("kij->ijk", dm) + np.einsum("jik->ijk", dm) - np.einsum("ijk->ijk", dm)
        )
        return np.einsum("ijk,k->ij", gamma, np.asarray(dq, dtype=float))

    def coriolis_product(self, q: FloatArray, dq: FloatArray, v: FloatArray) -> FloatArray:
        """C(q, dq) v without forming C, (3,), N m."""
        terms = self.control_terms(
            [float(a) for a in q], [float(a) for a in dq], [float(a) for a in v]
        )
        return np.array(terms[4:7])

    def gravity(self, q: FloatArray) -> FloatArray:
        """g(q): gravity minus buoyancy on the joints, (3,), N m."""
        *_, g2, g3 = self._configuration_terms(float(q[1]), float(q[2]))
        return np.array([0.0, g2, g3])

    def drag(self, q: FloatArray, dq: FloatArray) -> FloatArray:
        """D(q, dq) dq, the cross-flow drag on the joints, (3,), N m."""
        if not self._has_drag:
            return np.zeros(3)
        q2, q3 = float(q[1]), float(q[2])
        dq1, dq2, dq3 = (float(v) for v in dq)
        return np.array(
            self._drag(math.cos(q2), math.cos(q3), math.cos(q2 + q3), dq1, dq2, dq3)
        )

    def end_effector(self, q: FloatArray) -> FloatArray:
        """End-effector position in frame 0, (3,), m."""
        return np.array(end_effector_position(q, (self.l1, self.l2, self.l3)))

    def jacobian(self, q: FloatArray) -> FloatArray:
        """Geometric (linear-velocity) Jacobian of the end effector, (3, 3), m/rad."""
        q1, q2, q3 = (float(v) for v in q)
        l2, l3 = self.l2, self.l3
        c1, s1 = math.cos(q1), math.sin(q1)
        c2, s2 = math.cos(q2), math.sin(q2)
        c23, s23 = math.cos(q2 + q3), math.sin(q2 + q3)
        radius = l2 * c2 + l3 * c23
        dr2 = -(l2 * s2 + l3 * s23)
        dr3 = -l3 * s23
        return np.array(
            [
                [-s1 * radius, c1 * dr2, c1 * dr3],
                [c1 * radius, s1 * dr2, s1 * dr3],
                [0.0, l2 * c2 + l3 * c23, l3 * c23],
            ]
        )

    def kinetic_energy(self, q: FloatArray, dq: FloatArray) -> float:
        """1/2 dq^T M(q) dq including the added mass, J."""
        dq = np.asarray(dq, dtype=float)
        return float(0.5 * dq @ self.mass_matrix(q) @ dq)

    def potential_energy(self, q: FloatArray) -> float:
        """Gravity minus buoyancy potential, zero with links 2 and 3 horizontal, J."""
        q2, q3 = float(q[1]), float(q[2])
        s2, s23 = math.sin(q2), math.sin(q2 + q3)
        height2 = 0.5 * self.l2 * s2
        height3 = self.l2 * s2 + 0.5 * self.l3 * s23
        return self._g * (self._wet2 * height2 + self._wet3 * height3)

    def forward_dynamics(self, q: FloatArray, dq: FloatArray, tau: FloatArray) -> FloatArray:
        """ddq = M^-1 (tau - C dq - D dq - g), (3,), rad/s^2."""
        m11, m22, m23, m33, h1, h2, h3, g2, g3, d1, d2, d3 = self.terms(
            *(float(v) for v in q), *(float(v) for v in dq)
        )
        r1 = float(tau[0]) - h1 - d1
        r2 = float(tau[1]) - h2 - g2 - d2
        r3 = float(tau[2]) - h3 - g3 - d3
        det = m22 * m33 - m23 * m23
        return np.array([r1 / m11, (m33 * r2 - m23 * r3) / det, (m22 * r3 - m23 * r2) / det])


def end_effector_position(q, lengths) -> tuple[float, float, float]:
    """End-effector position of the RRR arm for joint angles q (rad) and lengths (m)."""
    q1, q2, q3 = q  # math.cos and math.sin take numpy scalars as they are
    l1, l2, l3 = lengths
    radius = l2 * cos(q2) + l3 * cos(q2 + q3)
    return (
        cos(q1) * radius,
        sin(q1) * radius,
        l1 + l2 * sin(q2) + l3 * sin(q2 + q3),
    )
