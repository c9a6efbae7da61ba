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

from .parameters import VehicleParameters
from .spatial import (
    FloatArray,
    cross,
    force_cross,
    quaternion_rate,
    quaternion_to_rotation,
    rigid_inertia,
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
        x = np.asarray(x, dtype=float)
        quat, nu = x[3:7], x[7:13]
        c_b = self.current_body(quat)
        nu_r = nu.copy()
        nu_r[:3] -= c_b
        # The current is constant in the world, so in body axes it turns with -w.
        nu_c_dot = np.concatenate([-cross(nu[3:], c_b), np.zeros(3)])
        rhs = (
            np.asarray(tau, dtype=float)
            - force_cross(nu, self.rigid_mass @ nu)
            - force_cross(nu_r, self.added_mass @ nu_r)
            - self.damping(nu_r)
            - self.restoring(quat)
            + self.added_mass @ nu_c_dot
        )
        mass = self.mass
        if extra_inertia is not None:
            mass = mass + extra_inertia
        if extra_bias is not None:
            rhs = rhs - extra_bias
        return np.linalg.solve(mass, rhs)

    def has_external_forces(self, tau: FloatArray) -> bool:
        """Whether anything but the arm acts on the vehicle: thrust, water or weight."""
        p = self.params
        return (any(float(v) != 0.0 for v in tau) or p.gravity != 0.0
                or any(p.added_mass) or any(p.linear_damping) or any(p.quadratic_damping))

    def external_wrench(self, x: FloatArray, tau: FloatArray, nu_dot: FloatArray) -> FloatArray:
        """Everything that changes the vehicle's rigid momentum besides the arm: the
        thrust, the water (added mass at this nu_dot, damping) and the restoring
        wrench, about the body origin in body axes, (6,). Zero, exactly, in a dry run
        without thrust: M_RB nu_dot + C_RB(nu) nu = this + the arm's wrench."""
        x = np.asarray(x, dtype=float)
        quat, nu = x[3:7], x[7:13]
        c_b = self.current_body(quat)
        nu_r = nu.copy()
        nu_r[:3] -= c_b
        nu_c_dot = np.concatenate([-cross(nu[3:], c_b), np.zeros(3)])
        return (np.asarray(tau, dtype=float) - force_cross(nu_r, self.added_mass @ nu_r)
                - self.damping(nu_r) - self.restoring(quat)
                - self.added_mass @ (np.asarray(nu_dot, dtype=float) - nu_c_dot))

    def kinematics(self, x: FloatArray) -> FloatArray:
        """eta_dot = (R(q) v, 1/2 q (0, w)), (7,)."""
        x = np.asarray(x, dtype=float)
        quat, nu = x[3:7], x[7:13]
        return np.concatenate(
            [quaternion_to_rotation(quat) @ nu[:3], quaternion_rate(quat, nu[3:])]
        )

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
        x = np.asarray(x, dtype=float)
        load = (extra_inertia, extra_bias)
        k1 = self.derivative(x, tau, *load)
        k2 = self.derivative(x + 0.5 * h * k1, tau, *load)
        k3 = self.derivative(x + 0.5 * h * k2, tau, *load)
        k4 = self.derivative(x + h * k3, tau, *load)
        out = x + (h / 6.0) * (k1 + 2.0 * (k2 + k3) + k4)
        out[3:7] /= np.linalg.norm(out[3:7])
        return out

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
