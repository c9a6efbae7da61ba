"""The two joint controllers behind one interface: the paper's NN controller and PD.

A controller is sampled like a co-simulation component: :meth:`Controller.output`
computes u_e at t_k from the measurements and the reference at t_k (direct
feedthrough), the master holds u_e over the step, and :meth:`Controller.step`
advances the controller's own state (the NN weights) from t_k to t_k + h with the
errors of t_k held.
"""

from __future__ import annotations

import math
from abc import ABC, abstractmethod
from collections.abc import Sequence

import numpy as np

from .arm import ArmModel
from .divergence import DivergenceError, all_finite
from .parameters import NNParameters, PDParameters

Vec = Sequence[float]


def _limit(u: list[float], u_max: float) -> list[float]:
    """Clip each voltage to [-u_max, u_max]; u_max = 0 means no supply limit."""
    if u_max <= 0.0:
        return u
    return [min(u_max, max(-u_max, v)) for v in u]


class Controller(ABC):
    """Measurements and reference in, armature voltages out."""

    @abstractmethod
    def output(self, q: Vec, dq: Vec, i: Vec, q_d: Vec, dq_d: Vec, ddq_d: Vec) -> list[float]:
        """u_e (V, 3) at t_k from q (rad), dq (rad/s), i (A) and the reference at t_k."""

    def step(self, h: float) -> None:  # noqa: B027 - a stateless controller has nothing to do
        """Advance the internal state over a step of h seconds."""

    def reset(self) -> None:  # noqa: B027
        """Return to the initial internal state."""

    def get_state(self) -> list[float]:
        """The internal state as a flat list of floats."""
        return []

    def set_state(self, state: Sequence[float]) -> None:
        """Restore a state from :meth:`get_state`."""
        if len(state) != 0:
            raise ValueError(f"{type(self).__name__} state must be empty, got {len(state)}")


class PDController(Controller):
    """u_e = lambda1 de + lambda2 e (eq. 22), optionally limited to |u_e| <= u_max."""

    def __init__(self, params: PDParameters | None = None) -> None:
        self.params = params if params is not None else PDParameters()

    def output(self, q, dq, i, q_d, dq_d, ddq_d) -> list[float]:
        lam1, lam2 = self.params.lambda1, self.params.lambda2
        u = [lam1 * (dq_d[k] - dq[k]) + lam2 * (q_d[k] - q[k]) for k in range(3)]
        if not all_finite(u):
            raise _not_finite("the PD controller's output u_e is", u)
        return _limit(u, self.params.u_max)


def _sigmoid(v_half: np.ndarray, x: np.ndarray, out: np.ndarray, half: np.ndarray
             ) -> np.ndarray:
    """phi(V x) into ``out``, for the halved input weights v_half = V / 2.

    The tanh form cannot overflow, unlike 1 / (1 + exp(-V x)) for large negative V x.
    ``half`` is an array of 0.5 the size of ``out``: a ufunc with an array operand
    skips the per-call conversion of a Python float.
    """
    phi = np.tanh(np.dot(v_half, x), out=out)
    np.multiply(phi, half, out=phi)
    np.add(phi, half, out=phi)
    return phi


class NNController(Controller):
    """The Lyapunov-designed NN controller of the paper (eqs. 5, 6, 13, 14, 16, 17).

    Two one-hidden-layer networks with fixed input weights V1 (hidden, 16) and
    V2 (hidden, 13) drawn once from U[-1, 1] with ``seed``, and adapted output
    weights W1e, W2e (hidden, 3), zero at the start:

        X1 = [e, de, q_d, dq_d, ddq_d, 1],  X2 = [xi, eta, dq, I, 1]
        u1 = W1e^T phi(V1 X1) + alpha1 M xi
        I_d = Km^-1 (M ddq_d + C dq_d + D dq + g + u1)
        u2 = W2e^T phi(V2 X2) + alpha2 L eta,  eta = I_d - I
        u_e = R I_d + K dq_d + u2

    M, C, D, g, L, R, K, Km are the controller's nominal model, ``params.arm`` and
    ``params.motor``. Over a step the errors are held, so eqs. 16-17 are linear ODEs
    with constant coefficients, dW = a - c W, and are integrated exactly:
    W(t + h) = W e^{-c h} + a (1 - e^{-c h}) / c, for any h > 0 (e^{-c h} may
    underflow to 0 at a long step or a large error: then W(t + h) = a / c).

    Errors, outputs or weights that stop being finite raise :class:`DivergenceError`.
    """

    def __init__(self, params: NNParameters | None = None) -> None:
        p = params if params is not None else NNParameters()
        self.params = p
        self.model = ArmModel(p.arm)
        rng = np.random.default_rng(p.seed)
        self.V1 = rng.uniform(-1.0, 1.0, size=(p.hidden, 16))
        self.V2 = rng.uniform(-1.0, 1.0, size=(p.hidden, 13))
        n = p.hidden
        # W1e = scale1 U1 and W2e = scale2 U2: the decay of eqs. 16-17 is then a scalar
        # product, and both updates are one small matrix product, [U1; U2] +=
        # [[phi1, 0], [0, phi2]] @ [[a1 / scale1], [a2 / scale2]].
        self._U = np.zeros((2 * n, 3))
        self._U1 = self._U[:n]
        self._U2 = self._U[n:]
        self._scale1 = 1.0
        self._scale2 = 1.0
        self._phi = np.zeros((2 * n, 2))
        self._phi1 = self._phi[:n, 0]
        self._phi2 = self._phi[n:, 1]
        # Halved copies: phi(x) = 1/2 + 1/2 tanh(x/2) costs one dot product and one tanh.
        self._V1_half = 0.5 * self.V1
        self._V2_half = 0.5 * self.V2
        self._half = np.full(n, 0.5)
        # Input buffers of the networks: filling one by slice assignment and passing
        # the array costs less than np.dot converting a Python list.
        self._X1 = np.empty(16)
        self._X2 = np.empty(13)
        # Coefficients of the weight step, [[c1 xi], [c2 eta]], and its product.
        self._A = np.empty((2, 3))
        self._A_flat = self._A.reshape(6)
        self._dU = np.empty((2 * n, 3))
        mot = p.motor
        self._consts = (p.alpha, p.alpha1, *mot.Km, *mot.R, *mot.K, *mot.L,
                        *(p.alpha2 * v for v in mot.L), p.u_max)
        self.xi = [0.0, 0.0, 0.0]
        self.eta = [0.0, 0.0, 0.0]
        self.V1_value = 0.0

    def reset(self) -> None:
        self._U[:] = 0.0
        self._scale1 = self._scale2 = 1.0
        self._phi[:] = 0.0
        self.xi = [0.0, 0.0, 0.0]
        self.eta = [0.0, 0.0, 0.0]
        self.V1_value = 0.0

    def output(self, q, dq, i, q_d, dq_d, ddq_d) -> list[float]:
        try:
            u = self._output(q, dq, i, q_d, dq_d, ddq_d)
        except OverflowError as exc:  # float ** beyond the float range
            raise DivergenceError(f"the NN controller's errors are beyond the float range "
                                  f"({exc}): the closed loop diverged") from exc
        if not all_finite((*u, self.V1_value)):
            raise _not_finite("the NN controller's output u_e is", u)
        return _limit(u, self._consts[-1])

    def _output(self, q, dq, i, q_d, dq_d, ddq_d) -> list[float]:
        (alpha, a1, km1, km2, km3, r1, r2, r3, k1, k2, k3, l1, l2, l3,
         a2l1, a2l2, a2l3, _u_max) = self._consts
        q1, q2, q3 = q
        dq1, dq2, dq3 = dq
        i1, i2, i3 = i
        qd1, qd2, qd3 = q_d
        dqd1, dqd2, dqd3 = dq_d
        ddqd1, ddqd2, ddqd3 = ddq_d
        e1, e2, e3 = qd1 - q1, qd2 - q2, qd3 - q3
        de1, de2, de3 = dqd1 - dq1, dqd2 - dq2, dqd3 - dq3
        xi1, xi2, xi3 = de1 + alpha * e1, de2 + alpha * e2, de3 + alpha * e3
        m11, m22, m23, m33, cv1, cv2, cv3, g2, g3, d1, d2, d3 = self.model.control_terms(
            q, dq, dq_d
        )
        x1 = self._X1
        x1[:] = (e1, e2, e3, de1, de2, de3, qd1, qd2, qd3, dqd1, dqd2, dqd3,
                 ddqd1, ddqd2, ddqd3, 1.0)
        phi1 = _sigmoid(self._V1_half, x1, self._phi1, self._half)
        n1, n2, n3 = np.dot(phi1, self._U1).tolist()
        scale = self._scale1
        u11 = scale * n1 + a1 * m11 * xi1
        u12 = scale * n2 + a1 * (m22 * xi2 + m23 * xi3)
        u13 = scale * n3 + a1 * (m23 * xi2 + m33 * xi3)
        id1 = (m11 * ddqd1 + cv1 + d1 + u11) / km1
        id2 = (m22 * ddqd2 + m23 * ddqd3 + cv2 + d2 + g2 + u12) / km2
        id3 = (m23 * ddqd2 + m33 * ddqd3 + cv3 + d3 + g3 + u13) / km3
        eta1, eta2, eta3 = id1 - i1, id2 - i2, id3 - i3
        x2 = self._X2
        x2[:] = (xi1, xi2, xi3, eta1, eta2, eta3, dq1, dq2, dq3, i1, i2, i3, 1.0)
        phi2 = _sigmoid(self._V2_half, x2, self._phi2, self._half)
        n1, n2, n3 = np.dot(phi2, self._U2).tolist()
        scale = self._scale2
        u = [
            r1 * id1 + k1 * dqd1 + scale * n1 + a2l1 * eta1,
            r2 * id2 + k2 * dqd2 + scale * n2 + a2l2 * eta2,
            r3 * id3 + k3 * dqd3 + scale * n3 + a2l3 * eta3,
        ]
        self.xi, self.eta = [xi1, xi2, xi3], [eta1, eta2, eta3]
        xi_m_xi = m11 * xi1**2 + m22 * xi2**2 + 2.0 * m23 * xi2 * xi3 + m33 * xi3**2
        self.V1_value = 0.5 * (
            e1**2 + e2**2 + e3**2
            + xi_m_xi
            + l1 * eta1**2 + l2 * eta2**2 + l3 * eta3**2
        )
        return u

    def step(self, h: float) -> None:
        p = self.params
        xi1, xi2, xi3 = self.xi
        eta1, eta2, eta3 = self.eta
        try:
            xi_norm = math.sqrt(xi1**2 + xi2**2 + xi3**2)
            zeta_norm = math.sqrt(xi_norm**2 + eta1**2 + eta2**2 + eta3**2)
        except OverflowError as exc:
            raise DivergenceError(f"the NN controller's errors are beyond the float range "
                                  f"({exc}): the closed loop diverged") from exc
        if not math.isfinite(zeta_norm):  # nan, or a sum beyond the float range
            raise _not_finite("the NN controller's held errors xi, eta are",
                              [*self.xi, *self.eta])
        # Finite from here on: decay is in [0, 1], gain <= min(h, 1 / c), so that
        # k1 gain |xi| / s <= k1 / (k2 s) with s >= _FOLD_BELOW.
        decay1, gain1 = _exact_decay(p.k2 * xi_norm, h)
        decay2, gain2 = _exact_decay(p.k2 * zeta_norm, h)
        s1 = self._scale1 * decay1
        if s1 < _FOLD_BELOW:  # too small to divide by (0 once e^{-c h} underflows)
            self._U1 *= s1
            s1 = 1.0
        s2 = self._scale2 * decay2
        if s2 < _FOLD_BELOW:
            self._U2 *= s2
            s2 = 1.0
        self._scale1, self._scale2 = s1, s2
        c1, c2 = p.k1 * gain1 / s1, p.k1 * gain2 / s2
        self._A_flat[:] = (c1 * xi1, c1 * xi2, c1 * xi3, c2 * eta1, c2 * eta2, c2 * eta3)
        # U += phi @ A, without temporaries.
        np.add(self._U, np.dot(self._phi, self._A, out=self._dU), out=self._U)
        if s1 < 1e-100 or s2 < 1e-100:
            self._renormalise()

    def _renormalise(self) -> None:
        """Fold the scales into U before they underflow (after a long, large error)."""
        self._U1 *= self._scale1
        self._U2 *= self._scale2
        self._scale1 = self._scale2 = 1.0

    @property
    def W1(self) -> np.ndarray:
        """The adapted weights W1e, (hidden, 3)."""
        return self._scale1 * self._U1

    @property
    def W2(self) -> np.ndarray:
        """The adapted weights W2e, (hidden, 3)."""
        return self._scale2 * self._U2

    @property
    def W1_norm(self) -> float:
        """Frobenius norm of W1e."""
        return self._scale1 * math.sqrt(float(np.vdot(self._U1, self._U1)))

    @property
    def W2_norm(self) -> float:
        """Frobenius norm of W2e."""
        return self._scale2 * math.sqrt(float(np.vdot(self._U2, self._U2)))

    def get_state(self) -> list[float]:
        """U1, U2 (row-major), their scales, and the held xi, eta, phi1, phi2, V1.

        W1e = scale1 U1 and W2e = scale2 U2; both factors are kept so that a restored
        controller continues bit for bit.
        """
        return [
            *self._U.ravel().tolist(),
            self._scale1,
            self._scale2,
            *self.xi,
            *self.eta,
            *self._phi1.tolist(),
            *self._phi2.tolist(),
            self.V1_value,
        ]

    def set_state(self, state: Sequence[float]) -> None:
        n = self.params.hidden
        size = 6 * n
        expected = size + 2 + 6 + 2 * n + 1
        if len(state) != expected:
            raise ValueError(f"NN controller state must have {expected} values, got {len(state)}")
        values = np.asarray(state, dtype=float)
        self._U[:] = values[0:size].reshape(2 * n, 3)
        self._scale1, self._scale2 = float(values[size]), float(values[size + 1])
        k = size + 2
        self.xi = values[k : k + 3].tolist()
        self.eta = values[k + 3 : k + 6].tolist()
        self._phi1[:] = values[k + 6 : k + 6 + n]
        self._phi2[:] = values[k + 6 + n : k + 6 + 2 * n]
        self.V1_value = float(values[-1])


def _not_finite(subject: str, values: Sequence[float]) -> DivergenceError:
    shown = ", ".join(f"{v:.6g}" for v in values)
    return DivergenceError(f"{subject} not finite ({shown}): the closed loop diverged")


_FOLD_BELOW = 1e-200
"""A scale below this is folded into U before the step's update divides by it."""


def _exact_decay(c: float, h: float) -> tuple[float, float]:
    """(e^{-c h}, (1 - e^{-c h}) / c) for c >= 0, the latter -> h as c -> 0."""
    if c * h < 1e-12:
        return 1.0, h
    return math.exp(-c * h), -math.expm1(-c * h) / c
