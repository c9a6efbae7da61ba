"""The fixed-step RK4 step of the reference integrations with a vehicle in the state."""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from .spatial import FloatArray


def rk4_step(f: Callable[..., FloatArray], x: FloatArray, h: float, *inputs) -> FloatArray:
    """One classic RK4 step of h (s) of dx/dt = f(x, *inputs) with the inputs held, for a
    state whose entries 3:7 are the vehicle's attitude quaternion: renormalised after
    the step."""
    x = np.asarray(x, dtype=float)
    k1 = f(x, *inputs)
    k2 = f(x + 0.5 * h * k1, *inputs)
    k3 = f(x + 0.5 * h * k2, *inputs)
    k4 = f(x + h * k3, *inputs)
    out = x + (h / 6.0) * (k1 + 2.0 * (k2 + k3) + k4)
    out[3:7] /= np.linalg.norm(out[3:7])
    return out
