"""The saturation-aware NN controller: the paper's law with an achievable current command.

Under a supply limit the paper's controller clips each voltage on its own. The arm's
joints 2 and 3 are coupled through M23, so the current command of one joint contains
the torque that accompanies the commanded acceleration of the other. When joint s
saturates it cannot deliver that acceleration, and the unclipped partner o then
pushes for a motion that does not happen; its reaction drives joint s further away.

This controller replaces the current command by one the supply can follow, in the
spirit of command-filtered backstepping with a compensating system (Farrell,
Polycarpou, Sharma and Dong, IEEE TAC 54(6), 2009), for the last step of this plant:

    v      = the paper's command (eqs. 5, 6, 13, 14) for I_d
    d_s    = (sat(v_s) - v_s) / (R_s + alpha2 L_s)      current the clipped voltage gives up
    delta_o = (M_os / M_ss) (Km_s / Km_o) d_s            coupling share it no longer needs
    I_d <- I_d + delta,  then v is recomputed and clipped: u_e = sat(v)

and a compensating state chi tracks what the command changes cost the mechanical
error, ``M dchi = -alpha1 M chi - Km (d + delta)``, so that xi - chi obeys the
unconstrained error equations (docs/model.md, "Saturation-aware variant"). The weight
laws are the paper's, on the measured errors. Without a limit, or while the command
stays inside it, d = delta = chi = 0 and the output is the paper controller's.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence

import numpy as np

from .controllers import NNController
from .parameters import NNParameters


class SaturationAwareNNController(NNController):
    """The NN controller with the achievable current command (``antiwindup = true``).

    Extra attributes after :meth:`output`: ``du`` (V, 3), the saturation deficit
    sat(v) - v of the final command; after :meth:`step`, ``chi`` (rad/s, 3), the
    compensating state.
    """

    def __init__(self, params: NNParameters | None = None) -> None:
        p = params if params is not None else NNParameters(antiwindup=True)
        # The parent computes the unclipped command; the limit is applied here.
        super().__init__(dataclasses.replace(p, u_max=0.0))
        self.params = p
        mot = p.motor
        self._gain = [r + p.alpha2 * ell for r, ell in zip(mot.R, mot.L)]
        self.du = [0.0, 0.0, 0.0]
        self.chi = [0.0, 0.0, 0.0]
        self._drive = [0.0, 0.0, 0.0]

    def reset(self) -> None:
        super().reset()
        self.du = [0.0, 0.0, 0.0]
        self.chi = [0.0, 0.0, 0.0]
        self._drive = [0.0, 0.0, 0.0]

    def output(self, q, dq, i, q_d, dq_d, ddq_d) -> list[float]:
        v = super().output(q, dq, i, q_d, dq_d, ddq_d)
        u_max = self.params.u_max
        if u_max <= 0.0 or all(abs(x) <= u_max for x in v):
            self.du = [0.0, 0.0, 0.0]
            self._drive = [0.0, 0.0, 0.0]
            return v
        gain = self._gain
        km = self.params.motor.Km
        d = [(min(u_max, max(-u_max, x)) - x) / g for x, g in zip(v, gain)]
        m11, m22, m23, m33 = self.model.control_terms(q, dq, dq_d)[:4]
        # Joint 1 is decoupled (M is block diagonal); 2 and 3 shed each other's share.
        delta = [0.0, m23 / m33 * km[2] / km[1] * d[2], m23 / m22 * km[1] / km[2] * d[1]]
        if delta[1] != 0.0 or delta[2] != 0.0:
            v = self._recompute(v, delta)
        u = [min(u_max, max(-u_max, x)) for x in v]
        self.du = [a - b for a, b in zip(u, v)]
        # Command change relative to the paper's I_d: delta plus the current the final
        # clipped voltage gives up; its torque -Km (.) drives chi through M^-1.
        c = [km[k] * (delta[k] + self.du[k] / gain[k]) for k in range(3)]
        det = m22 * m33 - m23 * m23
        self._drive = [
            -c[0] / m11,
            -(m33 * c[1] - m23 * c[2]) / det,
            -(m22 * c[2] - m23 * c[1]) / det,
        ]
        return u

    def _recompute(self, v: list[float], delta: list[float]) -> list[float]:
        """v for I_d + delta: the linear terms shift by (R + alpha2 L) delta, and the
        second network sees the new eta."""
        ell = self.params.motor.L
        eta = [e + dl for e, dl in zip(self.eta, delta)]
        self.V1_value += 0.5 * sum(
            ell[k] * (eta[k] ** 2 - self.eta[k] ** 2) for k in range(3))
        self.eta = eta
        phi_old = self._phi2.copy()
        x2 = self._X2
        x2[3:6] = eta
        phi = np.tanh(np.dot(self._V2_half, x2), out=self._phi2)
        np.multiply(phi, 0.5, out=phi)
        np.add(phi, 0.5, out=phi)
        change = np.dot(phi - phi_old, self.W2).tolist()
        return [v[k] + self._gain[k] * delta[k] + change[k] for k in range(3)]

    def step(self, h: float) -> None:
        super().step(h)
        a1 = self.params.alpha1
        if a1 * h < 1e-12:
            decay, gain = 1.0, h
        else:
            decay, gain = math.exp(-a1 * h), -math.expm1(-a1 * h) / a1
        self.chi = [c * decay + f * gain for c, f in zip(self.chi, self._drive)]

    def get_state(self) -> list[float]:
        """The paper controller's state, then chi, du and the held drive of chi."""
        return [*super().get_state(), *self.chi, *self.du, *self._drive]

    def set_state(self, state: Sequence[float]) -> None:
        values = [float(x) for x in state]
        expected = 6 * self.params.hidden + 2 + 6 + 2 * self.params.hidden + 1 + 9
        if len(values) != expected:
            raise ValueError(f"saturation-aware NN controller state must have {expected} "
                             f"values, got {len(values)}")
        super().set_state(values[:-9])
        self.chi, self.du, self._drive = values[-9:-6], values[-6:-3], values[-3:]
