"""The PD law of eq. 22 and the NN controller of eqs. 5, 6, 9, 13, 14, 16, 17, each
against an independent evaluation with numpy matrices."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from uvms_cosim.model.arm import ArmModel
from uvms_cosim.model.controllers import NNController, PDController
from uvms_cosim.model.parameters import ArmParameters, MotorParameters, NNParameters, PDParameters

# A nominal model that differs from the plant's defaults in every entry, so that a
# controller using the wrong model, or a swapped index, shows.
NOMINAL_ARM = ArmParameters(m=(1.2, 0.8, 2.5), l=(0.9, 1.1, 0.95), Cd=0.9, b=(0.1, 0.2, 0.3))
NOMINAL_MOTOR = MotorParameters(L=(0.2, 0.1, 0.05), R=(1.5, 1.0, 0.8), K=(0.4, 0.5, 0.6),
                                Km=(1.2, 0.9, 1.1))
NN_PARAMS = NNParameters(alpha=4.0, alpha1=150.0, alpha2=250.0, k1=40.0, k2=0.6, hidden=12,
                         seed=3, arm=NOMINAL_ARM, motor=NOMINAL_MOTOR)


def sigmoid(x: np.ndarray) -> np.ndarray:
    """1 / (1 + e^-x), written with e^-|x| so that it cannot overflow."""
    z = np.exp(-np.abs(x))
    return np.where(x >= 0.0, 1.0 / (1.0 + z), z / (1.0 + z))


def random_inputs(rng: np.random.Generator):
    """(q, dq, i, q_d, dq_d, ddq_d) as lists."""
    return tuple(list(rng.uniform(lo, hi, 3)) for lo, hi in
                 ((-2, 2), (-2, 2), (-20, 20), (-2, 2), (-2, 2), (-2, 2)))


def train(ctrl: NNController, rng: np.random.Generator, steps: int = 40) -> None:
    """Give the controller non-zero weights by running its own update on random data."""
    for _ in range(steps):
        ctrl.output(*random_inputs(rng))
        ctrl.step(5e-3)
    assert ctrl.W1_norm > 1.0 and ctrl.W2_norm > 1.0


def computed_torque(params: NNParameters, v1, v2, w1, w2, q, dq, i, q_d, dq_d, ddq_d):
    """Eqs. 5, 6, 13, 14 and 9 evaluated with numpy matrices.

    Parameters
    ----------
    params : the controller's parameters (gains and nominal model).
    v1, v2 : fixed input weights (hidden, 16) and (hidden, 13).
    w1, w2 : output weights (hidden, 3).
    q, dq, i, q_d, dq_d, ddq_d : measurements and reference, (3,) each.

    Returns
    -------
    dict with u_e, xi, eta, V1, phi1, phi2.
    """
    q, dq, i, q_d, dq_d, ddq_d = (np.asarray(v, dtype=float) for v in (q, dq, i, q_d, dq_d,
                                                                         ddq_d))
    model = ArmModel(params.arm)
    mot = params.motor
    km, big_l, big_r, big_k = (np.diag(v) for v in (mot.Km, mot.L, mot.R, mot.K))
    m = model.mass_matrix(q)
    c = model.coriolis_matrix(q, dq)
    d = model.drag(q, dq)
    g = model.gravity(q)
    e, de = q_d - q, dq_d - dq
    xi = de + params.alpha * e
    phi1 = sigmoid(v1 @ np.concatenate([e, de, q_d, dq_d, ddq_d, [1.0]]))
    u1 = w1.T @ phi1 + params.alpha1 * m @ xi
    i_d = np.linalg.solve(km, m @ ddq_d + c @ dq_d + d + g + u1)
    eta = i_d - i
    phi2 = sigmoid(v2 @ np.concatenate([xi, eta, dq, i, [1.0]]))
    u2 = w2.T @ phi2 + params.alpha2 * big_l @ eta
    u_e = big_r @ i_d + big_k @ dq_d + u2
    v1_value = 0.5 * (e @ e + xi @ m @ xi + eta @ big_l @ eta)
    return {"u_e": u_e, "xi": xi, "eta": eta, "V1": v1_value, "phi1": phi1, "phi2": phi2}


# ---------------------------------------------------------------------- PD
def test_pd_is_eq22():
    ctrl = PDController(PDParameters(lambda1=30.0, lambda2=200.0))
    q, dq = [0.1, 0.2, 0.3], [1.0, -1.0, 0.5]
    q_d, dq_d = [0.0, 0.5, -0.3], [0.5, 0.0, 0.5]
    # By hand: u = 30 (dq_d - dq) + 200 (q_d - q).
    expected = [30 * -0.5 + 200 * -0.1, 30 * 1.0 + 200 * 0.3, 30 * 0.0 + 200 * -0.6]
    u = ctrl.output(q, dq, [9.0, 9.0, 9.0], q_d, dq_d, [9.0, 9.0, 9.0])
    np.testing.assert_allclose(u, expected, rtol=1e-15)
    assert expected == [-35.0, 90.0, -120.0]
    # Stateless: the same answer after any step, whatever the current and acceleration.
    ctrl.step(1e-3)
    assert ctrl.output(q, dq, [0.0] * 3, q_d, dq_d, [0.0] * 3) == u
    assert ctrl.get_state() == []
    ctrl.set_state([])
    with pytest.raises(ValueError) as info:
        ctrl.set_state([1.0])
    assert str(info.value) == "PDController state must be empty, got 1"


def test_pd_defaults_are_the_paper_gains():
    u = PDController().output([0.0] * 3, [0.0] * 3, [0.0] * 3, [0.01, 0.0, 0.0],
                              [0.0, 0.02, 0.0], [0.0] * 3)
    np.testing.assert_allclose(u, [3.0, 6.0, 0.0], rtol=1e-12)


def test_supply_limit_clips_pd():
    q, dq, q_d, dq_d = [0.0] * 3, [0.0] * 3, [1.0, 0.01, -1.0], [0.0] * 3
    assert PDController(PDParameters(u_max=50.0)).output(q, dq, q, q_d, dq_d, q) == [
        50.0, 3.0, -50.0,
    ]
    # 0 disables the limit.
    assert PDController(PDParameters(u_max=0.0)).output(q, dq, q, q_d, dq_d, q) == [
        300.0, 3.0, -300.0,
    ]


def test_supply_limit_clips_nn():
    rng = np.random.default_rng(5)
    free = NNController(NN_PARAMS)
    limited = NNController(dataclasses.replace(NN_PARAMS, u_max=40.0))
    clipped = 0
    for _ in range(20):
        args = random_inputs(rng)
        u = np.array(free.output(*args))
        np.testing.assert_allclose(limited.output(*args), np.clip(u, -40.0, 40.0), rtol=1e-15)
        clipped += np.count_nonzero(np.abs(u) > 40.0)
    assert clipped > 10


# ---------------------------------------------------------------------- NN
def test_input_weights_are_seeded_uniform():
    a, b, c = NNController(), NNController(), NNController(NNParameters(seed=8))
    assert a.V1.shape == (20, 16) and a.V2.shape == (20, 13)
    assert np.array_equal(a.V1, b.V1) and np.array_equal(a.V2, b.V2)
    assert not np.array_equal(a.V1, c.V1)
    for v in (a.V1, a.V2):
        assert -1.0 <= v.min() < -0.8 and 0.8 < v.max() <= 1.0
    assert np.array_equal(a.W1, np.zeros((20, 3))) and np.array_equal(a.W2, np.zeros((20, 3)))


def test_nn_with_zero_weights_is_the_computed_torque_law():
    rng = np.random.default_rng(6)
    ctrl = NNController(NN_PARAMS)
    zero = np.zeros((NN_PARAMS.hidden, 3))
    for _ in range(30):
        args = random_inputs(rng)
        ref = computed_torque(NN_PARAMS, ctrl.V1, ctrl.V2, zero, zero, *args)
        np.testing.assert_allclose(ctrl.output(*args), ref["u_e"], rtol=1e-12, atol=1e-9)
        np.testing.assert_allclose(ctrl.xi, ref["xi"], rtol=1e-14, atol=1e-14)
        np.testing.assert_allclose(ctrl.eta, ref["eta"], rtol=1e-12, atol=1e-10)


def test_nn_with_weights_adds_the_networks():
    rng = np.random.default_rng(7)
    ctrl = NNController(NN_PARAMS)
    train(ctrl, rng)
    w1, w2 = ctrl.W1, ctrl.W2
    assert ctrl.W1_norm == pytest.approx(np.linalg.norm(w1), rel=1e-14)
    assert ctrl.W2_norm == pytest.approx(np.linalg.norm(w2), rel=1e-14)
    for _ in range(30):
        args = random_inputs(rng)
        ref = computed_torque(NN_PARAMS, ctrl.V1, ctrl.V2, w1, w2, *args)
        np.testing.assert_allclose(ctrl.output(*args), ref["u_e"], rtol=1e-12, atol=1e-9)


def test_v1_is_eq9():
    rng = np.random.default_rng(8)
    ctrl = NNController(NN_PARAMS)
    zero = np.zeros((NN_PARAMS.hidden, 3))
    for _ in range(20):
        args = random_inputs(rng)
        ctrl.output(*args)
        ref = computed_torque(NN_PARAMS, ctrl.V1, ctrl.V2, zero, zero, *args)
        assert ctrl.V1_value == pytest.approx(ref["V1"], rel=1e-12)
        assert ctrl.V1_value > 0.0


def _euler_weights(w, phi, err, c, k1, h, n):
    """n explicit Euler steps of dW = k1 phi err^T - c W over h."""
    a = k1 * np.outer(phi, err)
    dt = h / n
    for _ in range(n):
        w = w + dt * (a - c * w)
    return w


def test_weight_step_is_the_exact_solution_of_eqs_16_17():
    rng = np.random.default_rng(9)
    ctrl = NNController(NN_PARAMS)
    train(ctrl, rng)
    w1, w2 = ctrl.W1, ctrl.W2
    args = ([0.5, -0.3, 0.2], [1.0, -2.0, 0.5], [3.0, -4.0, 10.0],
            [0.9, 0.1, -0.4], [-1.0, 1.5, 0.0], [0.3, 0.2, -0.5])
    ctrl.output(*args)
    ref = computed_torque(NN_PARAMS, ctrl.V1, ctrl.V2, w1, w2, *args)
    xi, eta = ref["xi"], ref["eta"]
    assert np.linalg.norm(eta) > 2.0 * np.linalg.norm(xi)  # the two norms differ clearly
    k1, k2 = NN_PARAMS.k1, NN_PARAMS.k2
    c1 = k2 * np.linalg.norm(xi)  # eq. 16: |xi|
    c2 = k2 * math.sqrt(xi @ xi + eta @ eta)  # eq. 17: |zeta|, zeta = [xi, eta]
    h = 0.05  # long enough for c h ~ 1: the decay is far from linear
    assert c2 * h > 1.0
    ctrl.step(h)
    # Euler is first order; Richardson extrapolation of 4000 and 8000 steps is second.
    for w0, phi, err, c, got in ((w1, ref["phi1"], xi, c1, ctrl.W1),
                                 (w2, ref["phi2"], eta, c2, ctrl.W2)):
        coarse = _euler_weights(w0, phi, err, c, k1, h, 4000)
        fine = _euler_weights(w0, phi, err, c, k1, h, 8000)
        extrapolated = 2.0 * fine - coarse
        scale = np.abs(extrapolated).max()
        assert np.abs(got - extrapolated).max() <= 1e-8 * scale
        assert np.abs(got - w0).max() > 0.1 * scale  # the step did change the weights


def test_zero_errors_leave_the_weights_alone():
    ctrl = NNController(NN_PARAMS)
    train(ctrl, np.random.default_rng(11))
    w1, w2 = ctrl.W1, ctrl.W2
    same = [0.2, 0.4, 0.1]
    ctrl.output(same, [0.0] * 3, [0.0] * 3, same, [0.0] * 3, [0.0] * 3)
    eta = np.array(ctrl.eta)
    ctrl.step(0.1)
    # xi = 0: eq. 16 has no input and no decay, so W1e is unchanged (to rounding).
    np.testing.assert_allclose(ctrl.W1, w1, rtol=1e-14, atol=0)
    assert np.linalg.norm(eta) > 0.0 and np.abs(ctrl.W2 - w2).max() > 1e-3


def test_state_round_trip_and_reset():
    rng = np.random.default_rng(10)
    a = NNController(NN_PARAMS)
    for _ in range(50):
        a.output(*random_inputs(rng))
        a.step(1e-3)
    a.output(*random_inputs(rng))  # held errors and activations are part of the state
    state = a.get_state()
    n = NN_PARAMS.hidden
    assert a.W1_norm > 0.0 and a.W2_norm > 0.0
    b = NNController(NN_PARAMS)
    b.set_state(state)
    assert b.get_state() == state
    # Same step from the restored state, then the same outputs.
    a.step(1e-3)
    b.step(1e-3)
    assert np.array_equal(a.W1, b.W1) and np.array_equal(a.W2, b.W2)
    args = random_inputs(rng)
    assert a.output(*args) == b.output(*args)
    with pytest.raises(ValueError) as info:
        b.set_state(state[:-1])
    assert str(info.value) == f"NN controller state must have {len(state)} values, got " \
                              f"{len(state) - 1}"
    b.reset()
    assert np.array_equal(b.W1, np.zeros((n, 3))) and np.array_equal(b.W2, np.zeros((n, 3)))
    zero = np.zeros((n, 3))
    ref = computed_torque(NN_PARAMS, b.V1, b.V2, zero, zero, *args)
    np.testing.assert_allclose(b.output(*args), ref["u_e"], rtol=1e-12, atol=1e-9)


def test_integral_float_sizes_accepted_by_validation_build_the_controller():
    # NNParameters accepts hidden = 20.0 and seed = 7.0 (integral values), as
    # ArmParameters accepts strips = 10.0; the controller must then work like the ints.
    ctrl = NNController(NNParameters(hidden=20.0, seed=7.0))
    reference = NNController(NNParameters(hidden=20, seed=7))
    assert np.array_equal(ctrl.V1, reference.V1)
