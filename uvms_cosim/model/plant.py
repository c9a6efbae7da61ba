"""The plant: the arm of eq. 2 driven by the DC motors of eqs. 3-4, with disturbances.

State x = (q, dq, I), nine floats: joint angles (rad), rates (rad/s) and armature
currents (A). Input: the armature voltages u_e (V), held constant over a step.

    M(q) ddq + C(q, dq) dq + D(q, dq) dq + g(q) + b dq + w = Km I
    L dI/dt + R I + K dq = u_e

where w = (w_int(t), 0, 0) - J(q)^T F(t) collects the vehicle-interaction torque on
joint 1 and the end-effector pulse F.
"""

from __future__ import annotations

import math

from .arm import ArmModel, end_effector_position
from .disturbance import Disturbances
from .divergence import DivergenceError, all_finite, first_non_finite
from .parameters import PlantParameters

STATE_NAMES = tuple(f"{v}[{k}]" for v in ("q", "dq", "i") for k in (1, 2, 3))
"""Names of the entries of the plant state x."""


class UvmsPlant:
    """Arm + motors + disturbances, advanced by fixed-step RK4.

    Parameters
    ----------
    params : the plant's parameters; defaults are those of ``docs/model.md``.

    Notes
    -----
    :meth:`step` splits the interval at every jump of the disturbance (sample
    boundaries and pulse edges) and takes equal RK4 steps of at most ``max_step``
    inside each piece, so that an h that ``max_step`` does not divide is handled and
    the result does not depend on where the communication points fall.
    """

    def __init__(self, params: PlantParameters | None = None) -> None:
        p = params if params is not None else PlantParameters()
        self.params = p
        self.arm = ArmModel(p.arm)
        self.disturbances = Disturbances(p.disturbance)
        mp = p.motor
        self._L = mp.L
        self._R = mp.R
        self._K = mp.K
        self._Km = mp.Km
        self._b = p.arm.b
        # Km, b, R, K, L per joint, unpacked at once in the derivative.
        self._motor = (*mp.Km, *p.arm.b, *mp.R, *mp.K, *mp.L)
        self.time = 0.0
        self.x: list[float] = []
        self.reset()

    def reset(self, time: float = 0.0) -> None:
        """Return to the initial state q0, dq0, i0 at ``time`` (s)."""
        p = self.params
        self.time = float(time)
        self.x = [*p.q0, *p.dq0, *p.i0]

    # ------------------------------------------------------------------ dynamics
    def derivative(
        self, x: list[float], u: tuple[float, float, float] | list[float], w1: float,
        force: tuple[float, float, float] | None,
    ) -> list[float]:
        """dx/dt for state x, voltages u (V), joint-1 torque w1 (N m), EE force (N)."""
        q1, q2, q3, dq1, dq2, dq3, i1, i2, i3 = x
        arm = self.arm
        c2, c3, c23, m11, m22, m23, m33, a2, a3, d22, d23, g2, g3 = arm._configuration_terms(
            q2, q3
        )
        # h = C(q, dq) dq from the Christoffel symbols (see ArmModel.terms).
        h1 = dq1 * (a2 * dq2 + a3 * dq3)
        h2 = -0.5 * a2 * dq1 * dq1 + d22 * dq2 * dq3 + d23 * dq3 * dq3
        h3 = -0.5 * a3 * dq1 * dq1 - 0.5 * d22 * dq2 * dq2
        if arm._has_drag:
            d1, d2, d3 = arm._drag(c2, c3, c23, dq1, dq2, dq3)
        else:
            d1 = d2 = d3 = 0.0
        km1, km2, km3, b1, b2, b3, r1_, r2_, r3_, k1, k2, k3, l1, l2, l3 = self._motor
        r1 = km1 * i1 - h1 - d1 - b1 * dq1 - w1
        r2 = km2 * i2 - h2 - g2 - d2 - b2 * dq2
        r3 = km3 * i3 - h3 - g3 - d3 - b3 * dq3
        if force is not None:
            t1, t2, t3 = self._jacobian_transpose_times(q1, q2, q3, force)
            r1 += t1
            r2 += t2
            r3 += t3
        det = m22 * m33 - m23 * m23
        return [
            dq1,
            dq2,
            dq3,
            r1 / m11,
            (m33 * r2 - m23 * r3) / det,
            (m22 * r3 - m23 * r2) / det,
            (u[0] - r1_ * i1 - k1 * dq1) / l1,
            (u[1] - r2_ * i2 - k2 * dq2) / l2,
            (u[2] - r3_ * i3 - k3 * dq3) / l3,
        ]

    def _jacobian_transpose_times(self, q1: float, q2: float, q3: float, f) -> tuple:
        arm = self.arm
        c1, s1 = math.cos(q1), math.sin(q1)
        c2, s2 = math.cos(q2), math.sin(q2)
        c23, s23 = math.cos(q2 + q3), math.sin(q2 + q3)
        radius = arm.l2 * c2 + arm.l3 * c23
        dr2 = -(arm.l2 * s2 + arm.l3 * s23)
        dr3 = -arm.l3 * s23
        horizontal = c1 * f[0] + s1 * f[1]
        return (
            radius * (c1 * f[1] - s1 * f[0]),
            dr2 * horizontal + radius * f[2],
            dr3 * horizontal + arm.l3 * c23 * f[2],
        )

    def _rk4(self, x: list[float], h: float, u, w1: float, force) -> list[float]:
        # Written out per state: list comprehensions over zip() cost more than the
        # arithmetic on 9 elements, and this runs once per internal step.
        f = self.derivative
        x0, x1, x2, x3, x4, x5, x6, x7, x8 = x
        a0, a1, a2, a3, a4, a5, a6, a7, a8 = f(x, u, w1, force)
        hh = 0.5 * h
        b0, b1, b2, b3, b4, b5, b6, b7, b8 = f(
            [x0 + hh * a0, x1 + hh * a1, x2 + hh * a2, x3 + hh * a3, x4 + hh * a4,
             x5 + hh * a5, x6 + hh * a6, x7 + hh * a7, x8 + hh * a8], u, w1, force)
        c0, c1, c2, c3, c4, c5, c6, c7, c8 = f(
            [x0 + hh * b0, x1 + hh * b1, x2 + hh * b2, x3 + hh * b3, x4 + hh * b4,
             x5 + hh * b5, x6 + hh * b6, x7 + hh * b7, x8 + hh * b8], u, w1, force)
        d0, d1, d2, d3, d4, d5, d6, d7, d8 = f(
            [x0 + h * c0, x1 + h * c1, x2 + h * c2, x3 + h * c3, x4 + h * c4,
             x5 + h * c5, x6 + h * c6, x7 + h * c7, x8 + h * c8], u, w1, force)
        h6 = h / 6.0
        return [
            x0 + h6 * (a0 + 2.0 * (b0 + c0) + d0),
            x1 + h6 * (a1 + 2.0 * (b1 + c1) + d1),
            x2 + h6 * (a2 + 2.0 * (b2 + c2) + d2),
            x3 + h6 * (a3 + 2.0 * (b3 + c3) + d3),
            x4 + h6 * (a4 + 2.0 * (b4 + c4) + d4),
            x5 + h6 * (a5 + 2.0 * (b5 + c5) + d5),
            x6 + h6 * (a6 + 2.0 * (b6 + c6) + d6),
            x7 + h6 * (a7 + 2.0 * (b7 + c7) + d7),
            x8 + h6 * (a8 + 2.0 * (b8 + c8) + d8),
        ]

    def step(self, t: float, h: float, u_e) -> None:
        """Advance from t to t + h (s) with the voltages u_e (V, 3) held constant.

        Raises
        ------
        DivergenceError
            If the state stops being finite (the closed loop diverged); the plant
            then keeps its state at t.
        """
        if not h > 0.0:
            raise ValueError(f"step size must be > 0, got {h}")
        u = (float(u_e[0]), float(u_e[1]), float(u_e[2]))
        t_end = t + h
        dist = self.disturbances
        inner = dist.breakpoints(t, t_end)
        edges = [t, *inner, t_end] if inner else (t, t_end)
        x = self.x
        max_step = self.params.max_step
        pulse = dist.pulse_vector
        rk4 = self._rk4
        try:
            for j in range(len(edges) - 1):
                ta, tb = edges[j], edges[j + 1]
                mid = 0.5 * (ta + tb)
                w1 = dist.interaction_at(mid)
                force = pulse if dist.pulse_active(mid) else None
                n = max(1, math.ceil((tb - ta) / max_step - 1e-9))
                hs = (tb - ta) / n
                for _ in range(n):
                    x = rk4(x, hs, u, w1, force)
        except (ValueError, OverflowError) as exc:  # math.cos(inf), or a float overflow
            raise DivergenceError(f"the arm's state stopped being finite during the step "
                                  f"({exc}): the closed loop diverged") from exc
        if not all_finite(x):
            raise DivergenceError(f"the arm's state is not finite after the step "
                                  f"({first_non_finite(STATE_NAMES, x)}): the closed loop "
                                  "diverged")
        self.x = x
        self.time = t_end

    # ------------------------------------------------------------------ outputs
    @property
    def q(self) -> list[float]:
        """Joint angles, rad (3)."""
        return self.x[0:3]

    @property
    def dq(self) -> list[float]:
        """Joint rates, rad/s (3)."""
        return self.x[3:6]

    @property
    def current(self) -> list[float]:
        """Armature currents, A (3)."""
        return self.x[6:9]

    def end_effector(self) -> tuple[float, float, float]:
        """End-effector position in frame 0, m (3)."""
        arm = self.arm
        return end_effector_position(self.x[0:3], (arm.l1, arm.l2, arm.l3))

    def external_torque(self) -> tuple[float, float, float]:
        """w of eq. 2 at the current time and state, N m (3)."""
        dist = self.disturbances
        w1 = dist.interaction_at(self.time)
        if dist.pulse_active(self.time):
            t1, t2, t3 = self._jacobian_transpose_times(*self.x[0:3], dist.pulse_vector)
            return (w1 - t1, -t2, -t3)
        return (w1, 0.0, 0.0)

    def mechanical_energy(self) -> float:
        """Kinetic (with added mass) plus potential (gravity minus buoyancy) energy, J."""
        q, dq = self.x[0:3], self.x[3:6]
        return self.arm.kinetic_energy(q, dq) + self.arm.potential_energy(q)

    # ------------------------------------------------------------------ state
    def get_state(self) -> tuple[float, ...]:
        """(time, *x): everything that determines the future of the plant."""
        return (self.time, *self.x)

    def set_state(self, state) -> None:
        """Restore a state from :meth:`get_state`."""
        if len(state) != 10:
            raise ValueError(f"plant state must have 10 values, got {len(state)}")
        self.time = float(state[0])
        self.x = [float(v) for v in state[1:]]
