"""The reference joint trajectory: q_d = offset + amplitude sin(omega t + phase)."""

from __future__ import annotations

import math

from .arm import end_effector_position
from .parameters import TrajectoryParameters


class SinusoidalTrajectory:
    """Per-joint sinusoids with their first two derivatives.

    Parameters
    ----------
    params : offset, amplitude, omega and phase of each joint, and the link lengths
        used for the reference end-effector position.
    """

    def __init__(self, params: TrajectoryParameters | None = None) -> None:
        self.params = params if params is not None else TrajectoryParameters()

    def evaluate(self, t: float) -> tuple[list[float], list[float], list[float]]:
        """(q_d, dq_d, ddq_d) at time t: rad, rad/s, rad/s^2, each a list of 3."""
        p = self.params
        q_d, dq_d, ddq_d = [], [], []
        for off, amp, om, ph in zip(p.offset, p.amplitude, p.omega, p.phase):
            angle = om * t + ph
            s, c = math.sin(angle), math.cos(angle)
            q_d.append(off + amp * s)
            dq_d.append(amp * om * c)
            ddq_d.append(-amp * om * om * s)
        return q_d, dq_d, ddq_d

    def end_effector(self, q_d) -> tuple[float, float, float]:
        """Reference end-effector position for the reference angles q_d, m."""
        return end_effector_position(q_d, self.params.l)
