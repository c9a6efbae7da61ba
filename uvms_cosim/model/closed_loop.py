"""The closed loop in plain Python: plant, reference and controller, no FMI.

It steps exactly as the co-simulation master does at a fixed communication step:
at each t_k the reference and the plant outputs are read, the controller's u_e at
t_k is computed from them (direct feedthrough, no delay), u_e is held over the step,
and then every component advances to t_k + h. It is the reference path of
``uvms-cosim run --in-process`` and of the benchmarks.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from .antiwindup import SaturationAwareNNController
from .controllers import Controller, NNController
from .divergence import DivergenceError
from .plant import UvmsPlant
from .trajectory import SinusoidalTrajectory


def _vector_names(name: str) -> list[str]:
    return [f"{name}[{k}]" for k in (1, 2, 3)]


PLANT_OUTPUTS = [n for v in ("q", "dq", "i", "ee", "w") for n in _vector_names(v)]
TRAJECTORY_OUTPUTS = [n for v in ("q_d", "dq_d", "ddq_d", "ee_d") for n in _vector_names(v)]
NN_OUTPUTS = [
    *_vector_names("u_e"), *_vector_names("xi"), *_vector_names("eta"),
    "V1", "W1_norm", "W2_norm", *_vector_names("du"), *_vector_names("chi"),
]
PD_OUTPUTS = _vector_names("u_e")
_ZERO6 = (0.0,) * 6


@dataclass
class ClosedLoopResult:
    """Recorded signals at every communication point.

    Attributes
    ----------
    time : (n + 1,) s.
    signals : role-qualified FMU variable name ("plant.q[1]", "controller.u_e[2]",
        "trajectory.q_d[3]") -> (n + 1,) array in the variable's unit.
    """

    time: np.ndarray
    signals: dict[str, np.ndarray]
    failure: Failure | None = None


@dataclass(frozen=True)
class Failure:
    """Where a run stopped because a component diverged.

    Attributes
    ----------
    time : t_k, s: the rows up to t_k are recorded when ``call`` is "step", those
        before t_k when it is "output".
    component : "plant" or "controller".
    call : "output" (u_e at t_k) or "step" (from t_k to t_k + h).
    steps : communication steps completed.
    message : what stopped being finite (:class:`DivergenceError`'s text).
    """

    time: float
    component: str
    call: str
    steps: int
    message: str


def step_count(start: float, stop: float, step: float) -> int:
    """Number of communication steps from start to stop; step must divide the span."""
    if not step > 0.0:
        raise ValueError(f"communication step must be > 0, got {step}")
    if not stop > start:
        raise ValueError(f"stop must be > start, got start={start}, stop={stop}")
    n = round((stop - start) / step)
    if n < 1 or not math.isclose(n * step, stop - start, rel_tol=1e-9, abs_tol=1e-12):
        raise ValueError(
            f"communication step {step} s does not divide the interval [{start}, {stop}] s"
        )
    return n


def simulate(
    plant: UvmsPlant,
    trajectory: SinusoidalTrajectory,
    controller: Controller,
    start: float,
    stop: float,
    step: float,
    progress: Callable[[int, int], None] | None = None,
) -> ClosedLoopResult:
    """Run the closed loop from start to stop at the communication step ``step`` (s).

    The plant and controller are reset to their initial state at ``start``.
    ``progress(k, n)`` is called every 100 steps when given. When a component
    diverges (:class:`DivergenceError`), the run stops there and the result holds the
    rows recorded so far and the :class:`Failure`.
    """
    n = step_count(start, stop, step)
    plant.reset(start)
    controller.reset()
    is_nn = isinstance(controller, NNController)
    is_aw = isinstance(controller, SaturationAwareNNController)
    rows = []
    append = rows.append
    failure = None
    t, k, component, call = start, 0, "controller", "output"
    try:
        for k in range(n + 1):
            t = start + k * step
            x = plant.x
            q, dq, i = x[0:3], x[3:6], x[6:9]
            q_d, dq_d, ddq_d = trajectory.evaluate(t)
            component, call = "controller", "output"
            u = controller.output(q, dq, i, q_d, dq_d, ddq_d)
            if is_nn:
                aux = (*controller.du, *controller.chi) if is_aw else _ZERO6
                extra = (*controller.xi, *controller.eta, controller.V1_value,
                         controller.W1_norm, controller.W2_norm, *aux)
            else:
                extra = ()
            append((t, *x, *plant.end_effector(), *plant.external_torque(),
                    *q_d, *dq_d, *ddq_d, *trajectory.end_effector(q_d), *u, *extra))
            if k == n:
                break
            component, call = "plant", "step"
            plant.step(t, step, u)
            component = "controller"
            controller.step(step)
            if progress is not None and k % 100 == 0:
                progress(k, n)
    except DivergenceError as exc:
        failure = Failure(t, component, call, k, str(exc))
    names = (
        [f"plant.{v}" for v in PLANT_OUTPUTS]
        + [f"trajectory.{v}" for v in TRAJECTORY_OUTPUTS]
        + [f"controller.{v}" for v in (NN_OUTPUTS if is_nn else PD_OUTPUTS)]
    )
    data = np.array(rows).reshape(len(rows), len(names) + 1)
    signals = {name: data[:, j + 1] for j, name in enumerate(names)}
    if progress is not None and failure is None:
        progress(n, n)
    return ClosedLoopResult(time=data[:, 0], signals=signals, failure=failure)
