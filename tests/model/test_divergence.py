"""Every communication step a host may choose, from 1e-6 s to 1 s, on the models alone.

At a step too long for the closed loop the loop diverges; the components then stop
with a DivergenceError that says what stopped being finite, and ``simulate`` ends
the run there with the rows so far. Nothing else may escape: no ZeroDivisionError
from the weight law, no OverflowError, no inf or nan handed on as a value.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from uvms_cosim.model.closed_loop import simulate
from uvms_cosim.model.controllers import NNController, PDController
from uvms_cosim.model.divergence import DivergenceError
from uvms_cosim.model.parameters import NNParameters
from uvms_cosim.model.plant import UvmsPlant
from uvms_cosim.model.trajectory import SinusoidalTrajectory

STEPS = (1e-6, 1e-4, 1e-3, 2e-3, 5e-3, 1e-2, 2e-2, 5e-2, 0.1, 0.5, 1.0)
"""Communication steps, s: the grid of the FMI tests and the ends of the range."""


@pytest.mark.parametrize("controller", [NNController, PDController])
@pytest.mark.parametrize("h", STEPS)
def test_the_closed_loop_finishes_or_stops_at_a_divergence(controller, h):
    n = 40
    result = simulate(UvmsPlant(), SinusoidalTrajectory(), controller(), 0.0, n * h, h)
    rows = len(result.time)
    np.testing.assert_array_equal(result.time, np.arange(rows) * h)
    for name, values in result.signals.items():
        assert len(values) == rows and np.all(np.isfinite(values)), name
    failure = result.failure
    if failure is None:
        assert rows == n + 1
        return
    # A failed step keeps the row of its start; a failed output has none.
    assert failure.time == ((rows - 1) * h if failure.call == "step" else rows * h)
    assert failure.steps == round(failure.time / h)
    assert failure.component in ("plant", "controller")
    assert "not finite" in failure.message or "beyond the float range" in failure.message


def test_the_grid_holds_both_outcomes():
    """The grid above does reach a divergence: the paper's NN loop at 50 ms."""
    ok = simulate(UvmsPlant(), SinusoidalTrajectory(), NNController(), 0.0, 0.2, 1e-3)
    assert ok.failure is None
    diverged = simulate(UvmsPlant(), SinusoidalTrajectory(), NNController(), 0.0, 2.0, 0.05)
    failure = diverged.failure
    assert (failure.time, failure.component, failure.call, failure.steps) == (
        0.2, "plant", "step", 4)
    assert failure.message == ("the arm's state is not finite after the step (q[1] = nan): "
                               "the closed loop diverged")
    assert len(diverged.time) == 5


def _weights_after_exact_step(w1, w2, phi1, phi2, xi, eta, k1, k2, h):
    """W(t + h) of eqs. 16-17 with the errors held, computed directly in numpy."""
    out = []
    for w, phi, err, norm in ((w1, phi1, xi, np.linalg.norm(xi)),
                              (w2, phi2, eta, math.sqrt(xi @ xi + eta @ eta))):
        c = k2 * norm
        decay = math.exp(-c * h)
        out.append(w * decay + k1 * (1.0 - decay) / c * np.outer(phi, err))
    return out


@pytest.mark.parametrize("h", [1e-3, 0.05, 1.0, 1e3])
def test_the_weight_step_is_exact_when_the_decay_underflows(h):
    """k2 |xi| h up to ~1e6: e^{-k2 |xi| h} underflows to 0, the scales must not."""
    params = NNParameters()
    ctrl = NNController(params)
    rng = np.random.default_rng(5)
    for _ in range(3):  # non-zero weights, at ordinary errors
        ctrl.output(*[list(rng.uniform(-1, 1, 3)) for _ in range(6)])
        ctrl.step(1e-3)
    big = [list(rng.uniform(-1e3, 1e3, 3)) for _ in range(6)]
    ctrl.output(*big)
    w1, w2 = ctrl.W1, ctrl.W2
    xi, eta = np.array(ctrl.xi), np.array(ctrl.eta)
    expected = _weights_after_exact_step(w1, w2, ctrl._phi1.copy(), ctrl._phi2.copy(), xi,
                                         eta, params.k1, params.k2, h)
    ctrl.step(h)
    for got, want in zip((ctrl.W1, ctrl.W2), expected):
        assert np.all(np.isfinite(got))
        np.testing.assert_allclose(got, want, rtol=1e-12, atol=1e-12 * np.abs(want).max())
    # The next output is finite too, and so are the norms the FMU reports.
    ctrl.output(*big)
    assert math.isfinite(ctrl.W1_norm) and math.isfinite(ctrl.W2_norm)


def test_the_plant_stops_at_a_non_finite_state_and_keeps_its_last_one():
    plant = UvmsPlant()
    before = plant.get_state()
    with pytest.raises(DivergenceError) as caught:
        plant.step(0.0, 1.0, [1e12, -1e12, 1e12])
    assert str(caught.value).startswith("the arm's state ")
    assert str(caught.value).endswith(": the closed loop diverged")
    assert plant.get_state() == before


@pytest.mark.parametrize("controller", [NNController, PDController])
def test_controllers_report_errors_beyond_the_float_range(controller):
    ctrl = controller()
    huge = [1e307, -1e307, 1e307]
    zero = [0.0, 0.0, 0.0]
    with pytest.raises(DivergenceError, match=r"^the (NN|PD) controller's .* diverged$"):
        ctrl.output(zero, huge, zero, huge, zero, zero)


def test_the_nn_weight_step_refuses_held_errors_that_are_not_finite():
    ctrl = NNController()
    ctrl.output(*([[0.1, 0.2, 0.3]] * 6))
    state = ctrl.get_state()
    ctrl.xi = [1e200, 0.0, 0.0]
    with pytest.raises(DivergenceError, match="errors are beyond the float range"):
        ctrl.step(1e-3)
    ctrl.xi = [math.nan, 0.0, 0.0]
    with pytest.raises(DivergenceError) as caught:
        ctrl.step(1e-3)
    assert str(caught.value).startswith(
        "the NN controller's held errors xi, eta are not finite (nan, 0, 0, ")
    ctrl.xi = state[-(2 * ctrl.params.hidden + 7):][:3]
    assert ctrl.get_state() == state  # a refused step changed nothing
