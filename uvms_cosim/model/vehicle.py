"""The 6-DOF vehicle in the marine form (``docs/model.md``, "Vehicle").

    M_RB nu_dot + C_RB(nu) nu + M_A nu_r_dot + C_A(nu_r) nu_r + D(nu_r) nu_r + g(eta) = tau
    eta_dot = J(eta) nu:  p_dot = R(q) v,  q_dot = 1/2 q (0, w)

nu = (v, w) is the body-frame twist of the body origin, eta = (p, q) the world
position of the body origin and the attitude quaternion (w, x, y, z). nu_r = nu - nu_c
is the velocity relative to a constant, uniform ocean current nu_c = (R^T v_c, 0), so
nu_r_dot = nu_dot - (-w x R^T v_c, 0). Both Coriolis matrices are those of
:func:`force_cross`, D = D_l + D_q |nu_r| is diagonal, and g(eta) is the restoring
wrench of weight at r_g and buoyancy at r_b with the sign of the left-hand side.

State x = (p, q, nu): 13 floats.
"""

from __future__ import annotations

import numpy as np

from .integration import rk4_step
from .parameters import VehicleParameters
from .spatial import (
    FloatArray,
    cross,
    quaternion_to_rotation,
    rigid_inertia,
    rotation_floats,
)


class VehicleModel:
    """The vehicle's equations of motion and their terms.

    Parameters
    ----------
    params : the vehicle's parameters (``VEHICLE_PRESETS`` for the presets).
    """

    def __init__(self, params: VehicleParameters | None = None) -> None:
        p = params if params is not None else VehicleParameters()
        self.params = p
        self.rigid_mass = rigid_inertia(p.mass, np.array(p.r_g), np.diag(p.inertia))
        self.added_mass = np.diag(np.array(p.added_mass, dtype=float))
        self.mass = self.rigid_mass + self.added_mass
        self._d_lin = np.array(p.linear_damping, dtype=float)
        self._d_quad = np.array(p.quadratic_damping, dtype=float)
        self._r_g = np.array(p.r_g, dtype=float)
        self._r_b = np.array(p.r_b, dtype=float)
        self._current = np.array(p.current, dtype=float)
        self._floats = (float(p.mass), tuple(float(v) for v in p.r_g),
                        tuple(float(v) for v in p.r_b), tuple(float(v) for v in p.inertia),
                        tuple(float(v) for v in p.added_mass), tuple(float(v) for v in self._d_lin),
                        tuple(float(v) for v in self._d_quad), float(p.weight),
                        float(p.buoyancy), tuple(float(v) for v in p.current))

    # ------------------------------------------------------------------ terms
    def current_body(self, quat: FloatArray) -> FloatArray:
        """The ocean current in body axes, R^T v_c, (3,), m/s."""
        return quaternion_to_rotation(quat).T @ self._current

    def relative_velocity(self, quat: FloatArray, nu: FloatArray) -> FloatArray:
        """nu_r = nu - (R^T v_c, 0), (6,)."""
        nu_r = np.array(nu, dtype=float)
        nu_r[:3] -= self.current_body(quat)
        return nu_r

    def damping(self, nu_r: FloatArray) -> FloatArray:
        """D(nu_r) nu_r = (D_l + D_q |nu_r|) nu_r, (6,), N and N m."""
        nu_r = np.asarray(nu_r, dtype=float)
        return (self._d_lin + self._d_quad * np.abs(nu_r)) * nu_r

    def restoring(self, quat: FloatArray) -> FloatArray:
        """g(eta): minus the wrench of weight and buoyancy about the body origin, (6,)."""
        rt = quaternion_to_rotation(quat).T
        p = self.params
        f_g = rt @ np.array([0.0, 0.0, -p.weight])
        f_b = rt @ np.array([0.0, 0.0, p.buoyancy])
        return -np.concatenate([f_g + f_b, cross(self._r_g, f_g) + cross(self._r_b, f_b)])

    def acceleration(
        self,
        x: FloatArray,
        tau: FloatArray,
        extra_inertia: FloatArray | None = None,
        extra_bias: FloatArray | None = None,
    ) -> FloatArray:
        """nu_dot for state x and body wrench tau (about the body origin), (6,).

        ``extra_inertia`` and ``extra_bias`` (body frame, about the body origin) add a
        load that exerts -(extra_inertia nu_dot + extra_bias) on the vehicle: the arm's
        apparent inertia and bias at the mount, folded into the mass matrix so that
        the coupled accelerations come out of one linear solve.
        """
        _, rhs = self.terms([float(v) for v in x], [float(v) for v in tau])
        if extra_bias is not None:
            rhs = [r - float(b) for r, b in zip(rhs, extra_bias)]
        mass = self.mass if extra_inertia is None else self.mass + extra_inertia
        return np.linalg.solve(mass, np.array(rhs))

    def has_external_forces(self, tau: FloatArray) -> bool:
        """Whether anything but the arm acts on the vehicle: thrust, water or weight."""
        p = self.params
        return (any(float(v) != 0.0 for v in tau) or p.gravity != 0.0
                or any(p.added_mass) or any(p.linear_damping) or any(p.quadratic_damping))

    def external_wrench(self, x: FloatArray, tau: FloatArray, nu_dot: FloatArray) -> FloatArray:
        """Everything that changes the vehicle's rigid momentum besides the arm: the
        thrust, the water (added mass at this nu_dot, damping) and the restoring
        wrench, about the body origin in body axes, (6,):
        M_RB nu_dot + C_RB(nu) nu = this + the arm's wrench."""
        xs = [float(v) for v in x]
        rhs = self.terms(xs, [float(v) for v in tau])[1]
        return np.array(self.external_from_terms(xs, rhs, [float(v) for v in nu_dot]))

    def external_from_terms(self, x: list[float], rhs: list[float], nu_dot: list[float]
                            ) -> list[float]:
        """:meth:`external_wrench` from the right-hand side of :meth:`terms` at x (6
        floats): rhs + C_RB(nu) nu - M_A nu_dot."""
        vx, vy, vz, p, q, r = x[7:13]
        lx, ly, lz, hx, hy, hz = self._rigid_momentum(vx, vy, vz, p, q, r)
        ma = self._floats[4]
        coriolis = (q * lz - r * ly, r * lx - p * lz, p * ly - q * lx,
                    vy * lz - vz * ly + q * hz - r * hy, vz * lx - vx * lz + r * hx - p * hz,
                    vx * ly - vy * lx + p * hy - q * hx)
        return [rhs[j] + coriolis[j] - ma[j] * nu_dot[j] for j in range(6)]

    def _rigid_momentum(self, vx: float, vy: float, vz: float, p: float, q: float,
                        r: float) -> tuple:
        """M_RB nu = (m (v - r_g x w), m r_g x v + I_c w - m r_g x (r_g x w)), 6 floats."""
        m, (gx, gy, gz), _, (i1, i2, i3), *_ = self._floats
        ex, ey, ez = gy * r - gz * q, gz * p - gx * r, gx * q - gy * p
        return (m * (vx - ex), m * (vy - ey), m * (vz - ez),
                m * (gy * vz - gz * vy - (gy * ez - gz * ey)) + i1 * p,
                m * (gz * vx - gx * vz - (gz * ex - gx * ez)) + i2 * q,
                m * (gx * vy - gy * vx - (gx * ey - gy * ex)) + i3 * r)

    def kinematics(self, x: FloatArray) -> FloatArray:
        """eta_dot = (R(q) v, 1/2 q (0, w)), (7,)."""
        return np.array(self.terms([float(v) for v in x], None)[0])

    def terms(self, x: list[float], tau: list[float] | None) -> tuple[list, list | None]:
        """(eta_dot (7 floats), the right-hand side M nu_dot = rhs (6 floats)) on floats,
        for the state x (13 floats) and the thrust wrench tau (6 floats; None for the
        kinematics only):

            rhs = tau - C_RB(nu) nu - C_A(nu_r) nu_r - D(nu_r) nu_r - g(eta) + M_A nu_c_dot

        The plant's RK4 evaluates it four times per step; on 3- and 6-vectors numpy's
        per-call cost would dominate.
        """
        _, _, _, w, qx, qy, qz, vx, vy, vz, p, q, r = x
        r00, r01, r02, r10, r11, r12, r20, r21, r22 = rotation_floats(w, qx, qy, qz)
        eta_dot = [r00 * vx + r01 * vy + r02 * vz, r10 * vx + r11 * vy + r12 * vz,
                   r20 * vx + r21 * vy + r22 * vz,
                   0.5 * (-qx * p - qy * q - qz * r), 0.5 * (w * p + qy * r - qz * q),
                   0.5 * (w * q + qz * p - qx * r), 0.5 * (w * r + qx * q - qy * p)]
        if tau is None:
            return eta_dot, None
        m, (gx, gy, gz), (bx, by, bz), (i1, i2, i3), ma, dl, dq, weight, buoyancy, \
            (ux, uy, uz) = self._floats
        # The current in body axes, R^T v_c, and nu_r = nu - (R^T v_c, 0).
        cx = r00 * ux + r10 * uy + r20 * uz
        cy = r01 * ux + r11 * uy + r21 * uz
        cz = r02 * ux + r12 * uy + r22 * uz
        nu_r = (vx - cx, vy - cy, vz - cz, p, q, r)
        # C_RB(nu) nu = nu x* (M_RB nu).
        lx, ly, lz, hx, hy, hz = self._rigid_momentum(vx, vy, vz, p, q, r)
        # M_A nu_r (diagonal) and the current's rate in body axes, -w x c.
        ax_, ay_, az_ = ma[0] * nu_r[0], ma[1] * nu_r[1], ma[2] * nu_r[2]
        kx, ky, kz = ma[3] * p, ma[4] * q, ma[5] * r
        rx, ry, rz = nu_r[0], nu_r[1], nu_r[2]
        # Restoring: weight -W (R^T e_z) at r_g, buoyancy B (R^T e_z) at r_b.
        fx, fy, fz = (buoyancy - weight) * r20, (buoyancy - weight) * r21, \
            (buoyancy - weight) * r22
        nx = weight * (gz * r21 - gy * r22) + buoyancy * (by * r22 - bz * r21)
        ny = weight * (gx * r22 - gz * r20) + buoyancy * (bz * r20 - bx * r22)
        nz = weight * (gy * r20 - gx * r21) + buoyancy * (bx * r21 - by * r20)
        coriolis = (
            q * lz - r * ly + q * az_ - r * ay_,
            r * lx - p * lz + r * ax_ - p * az_,
            p * ly - q * lx + p * ay_ - q * ax_,
            vy * lz - vz * ly + q * hz - r * hy + ry * az_ - rz * ay_ + q * kz - r * ky,
            vz * lx - vx * lz + r * hx - p * hz + rz * ax_ - rx * az_ + r * kx - p * kz,
            vx * ly - vy * lx + p * hy - q * hx + rx * ay_ - ry * ax_ + p * ky - q * kx,
        )
        current_rate = (-(q * cz - r * cy), -(r * cx - p * cz), -(p * cy - q * cx))
        restoring = (fx, fy, fz, nx, ny, nz)
        rhs = [tau[j] - coriolis[j] - (dl[j] + dq[j] * abs(nu_r[j])) * nu_r[j] + restoring[j]
               for j in range(6)]
        for j in range(3):
            rhs[j] += ma[j] * current_rate[j]
        return eta_dot, rhs

    def derivative(
        self,
        x: FloatArray,
        tau: FloatArray,
        extra_inertia: FloatArray | None = None,
        extra_bias: FloatArray | None = None,
    ) -> FloatArray:
        """dx/dt for state x = (p, q, nu) and body wrench tau, (13,); the load as in
        :meth:`acceleration`."""
        return np.concatenate([self.kinematics(x),
                               self.acceleration(x, tau, extra_inertia, extra_bias)])

    def step(
        self,
        x: FloatArray,
        h: float,
        tau: FloatArray,
        extra_inertia: FloatArray | None = None,
        extra_bias: FloatArray | None = None,
    ) -> FloatArray:
        """One RK4 step of h (s) with tau and the load held; the quaternion is
        renormalised after."""
        return rk4_step(self.derivative, x, h, tau, extra_inertia, extra_bias)

    # ------------------------------------------------------------------ invariants
    def kinetic_energy(self, nu: FloatArray, quat: FloatArray | None = None) -> float:
        """1/2 nu^T M_RB nu + 1/2 nu_r^T M_A nu_r (vehicle and the fluid it carries), J."""
        nu = np.asarray(nu, dtype=float)
        nu_r = nu if quat is None else self.relative_velocity(quat, nu)
        return float(0.5 * nu @ self.rigid_mass @ nu + 0.5 * nu_r @ self.added_mass @ nu_r)

    def potential_energy(self, x: FloatArray) -> float:
        """(W - B) z plus the moment arms of r_g and r_b, zero at the origin upright, J."""
        x = np.asarray(x, dtype=float)
        rot = quaternion_to_rotation(x[3:7])
        p = self.params
        z_g = x[2] + (rot @ self._r_g)[2] - self._r_g[2]
        z_b = x[2] + (rot @ self._r_b)[2] - self._r_b[2]
        return p.weight * z_g - p.buoyancy * z_b


def initial_state(
    position: FloatArray = (0.0, 0.0, 0.0),
    quaternion: FloatArray = (1.0, 0.0, 0.0, 0.0),
    nu: FloatArray = (0.0, 0.0, 0.0, 0.0, 0.0, 0.0),
) -> FloatArray:
    """A vehicle state x = (p, q, nu) with the quaternion normalised, (13,)."""
    quat = np.asarray(quaternion, dtype=float)
    norm = np.linalg.norm(quat)
    if not norm > 0.0:
        given = tuple(float(c) for c in quat)
        raise ValueError(f"vehicle quaternion must be non-zero, got {given}")
    return np.concatenate([np.asarray(position, dtype=float), quat / norm,
                           np.asarray(nu, dtype=float)])
