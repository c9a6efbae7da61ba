"""External disturbances: the vehicle-interaction torque and the end-effector pulse.

The interaction torque on joint 1 is piecewise constant, one sample per
``w_period``. Sample ``k`` is a pure function of ``(seed, k)`` (a SplitMix64 hash),
so the disturbance seen at time t does not depend on the communication step, on the
internal integration step, or on whether the state was saved and restored.
"""

from __future__ import annotations

import math

from .parameters import DisturbanceParameters

_MASK64 = (1 << 64) - 1


def _splitmix64(x: int) -> int:
    z = (x + 0x9E3779B97F4A7C15) & _MASK64
    z = ((z ^ (z >> 30)) * 0xBF58476D1CE4E5B9) & _MASK64
    z = ((z ^ (z >> 27)) * 0x94D049BB133111EB) & _MASK64
    return z ^ (z >> 31)


def uniform_sample(seed: int, index: int) -> float:
    """The index-th sample of the stream ``seed``, uniform in [0, 1)."""
    return _stream_sample(_splitmix64(int(seed)), index)


def _stream_sample(stream: int, index: int) -> float:
    """:func:`uniform_sample` for the hashed seed ``stream = _splitmix64(seed)``."""
    return (_splitmix64((stream + int(index)) & _MASK64) >> 11) * (1.0 / (1 << 53))


class Disturbances:
    """The disturbance inputs of the plant as functions of time.

    Parameters
    ----------
    params : bounds, period and seed of the interaction torque, and the pulse.
    """

    def __init__(self, params: DisturbanceParameters | None = None) -> None:
        p = params if params is not None else DisturbanceParameters()
        self.params = p
        self._span = p.w_max - p.w_min
        norm = math.hypot(*p.pulse_dir)
        scale = p.pulse_force / norm if norm > 0.0 else 0.0
        self.pulse_vector: tuple[float, float, float] = tuple(scale * d for d in p.pulse_dir)
        self._stream = _splitmix64(int(p.seed))
        # The last sample, since consecutive steps mostly ask for the same one.
        self._cached_index = -1
        self._cached_value = 0.0

    def sample_index(self, t: float) -> int:
        """Index of the interaction sample that holds at time t (s)."""
        # The tolerance keeps t = k * period, computed in floating point, in sample k.
        return math.floor(t / self.params.w_period + 1e-9)

    def interaction(self, index: int) -> float:
        """Interaction torque on joint 1 of sample ``index``, N m."""
        if index != self._cached_index:
            self._cached_value = self.params.w_min + self._span * _stream_sample(
                self._stream, index
            )
            self._cached_index = index
        return self._cached_value

    def interaction_at(self, t: float) -> float:
        """Interaction torque on joint 1 at time t, N m."""
        return self.interaction(self.sample_index(t))

    def pulse_active(self, t: float) -> bool:
        """True while the end-effector pulse acts (pulse_start <= t < pulse_stop)."""
        p = self.params
        return p.pulse_start <= t < p.pulse_stop

    def breakpoints(self, t0: float, t1: float) -> list[float]:
        """Times in (t0, t1) where an input jumps: sample boundaries and pulse edges."""
        p = self.params
        points = []
        k = self.sample_index(t0) + 1
        tk = k * p.w_period
        while tk < t1 - 1e-12 * max(1.0, abs(t1)):
            if tk > t0:
                points.append(tk)
            k += 1
            tk = k * p.w_period
        for edge in (p.pulse_start, p.pulse_stop):
            if t0 < edge < t1 and edge not in points:
                points.append(edge)
        points.sort()
        return points
