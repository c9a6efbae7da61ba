"""The vehicle-interaction torque and the end-effector pulse."""

from __future__ import annotations

import math

import numpy as np
import pytest

from uvms_cosim.model.disturbance import Disturbances, uniform_sample
from uvms_cosim.model.parameters import DisturbanceParameters, PlantParameters
from uvms_cosim.model.plant import UvmsPlant

Q0 = (0.3, 0.5, -0.7)
DQ0 = (1.5, -2.0, 2.5)
U = (100.0, 10.0, 5.0)


def drive(plant: UvmsPlant, comm_step: float, n: int, t0: float = 0.0, every: int = 1):
    """Step the plant n times from t0 under constant voltages U.

    Returns
    -------
    (times, w, states): every ``every``-th communication time, the external torque
    reported there and the plant's x, as arrays.
    """
    times, torques, states = [], [], []
    for k in range(n + 1):
        if k % every == 0:
            times.append(plant.time)
            torques.append(plant.external_torque())
            states.append(list(plant.x))
        if k < n:
            plant.step(t0 + k * comm_step, comm_step, U)
    return np.array(times), np.array(torques), np.array(states)


# ---------------------------------------------------------------------- the samples
def test_samples_do_not_depend_on_the_communication_step():
    # Common instants of the 1, 0.5 and 0.3 ms grids: every 3 ms, over 0.3 s.
    runs = {}
    for h, every in ((1e-3, 3), (5e-4, 6), (3e-4, 10)):
        plant = UvmsPlant(PlantParameters(q0=Q0, dq0=DQ0, max_step=1e-4))
        runs[h] = drive(plant, h, round(0.3 / h), every=every)
    times, w_ref, x_ref = runs[1e-3]
    dist = Disturbances(DisturbanceParameters())
    assert len(times) == 101
    for t, w, x in runs.values():
        np.testing.assert_allclose(t, times, atol=1e-15)
        # The torque on joint 1 is the very same sample at each common instant...
        assert np.array_equal(w[:, 0], w_ref[:, 0])
        assert np.array_equal(w[:, 0], [dist.interaction_at(3e-3 * k) for k in range(101)])
        # ...and the torque applied in between is too: with the same 0.1 ms internal
        # grid, a sample applied a fraction of a step late would show at O(1e-4).
        assert np.abs(x - x_ref).max() < 1e-10
    assert len(set(w_ref[:, 0])) == 101


def test_sample_is_held_over_its_period():
    dist = Disturbances(DisturbanceParameters(w_period=2e-3, seed=5))
    for k in (0, 1, 7, 499):
        value = dist.interaction(k)
        for t in (2e-3 * k, 2e-3 * k + 1e-4, 2e-3 * k + 1.9999e-3):
            assert dist.interaction_at(t) == value
        assert dist.interaction_at(2e-3 * (k + 1)) != value
    # Floating-point instants that should be a boundary belong to the new sample.
    assert dist.sample_index(0.1 + 0.2) == 150
    default = Disturbances(DisturbanceParameters())
    assert 0.7 - 0.4 < 0.3 and default.sample_index(0.7 - 0.4) == 300
    assert default.sample_index(0.3 - 1e-7) == 299


def test_interaction_is_a_pure_function_of_seed_and_index():
    a = Disturbances(DisturbanceParameters(seed=3))
    b = Disturbances(DisturbanceParameters(seed=3))
    forward = [a.interaction(k) for k in range(200)]
    backward = [b.interaction(k) for k in reversed(range(200))][::-1]
    assert forward == backward
    assert forward == [200.0 * uniform_sample(3, k) for k in range(200)]


def test_different_seeds_differ():
    n = 1000
    s1 = np.array([uniform_sample(1, k) for k in range(n)])
    s2 = np.array([uniform_sample(2, k) for k in range(n)])
    assert np.count_nonzero(s1 == s2) == 0
    # Not a shifted copy either: nearly uncorrelated at every small lag.
    for lag in range(-5, 6):
        a, b = s1[max(0, lag): n + min(0, lag)], s2[max(0, -lag): n - max(0, lag)]
        assert abs(np.corrcoef(a, b)[0, 1]) < 0.15


@pytest.mark.parametrize("seed", [1, 0, 12345])
def test_interaction_is_uniform_between_bounds(seed):
    n = 20000
    dist = Disturbances(DisturbanceParameters(seed=seed))
    w = np.array([dist.interaction(k) for k in range(n)])
    assert w.min() >= 0.0 and w.max() <= 200.0
    # Mean of U[0, 200]: 100, standard error 200 / sqrt(12 n).
    assert abs(w.mean() - 100.0) < 4.0 * 200.0 / math.sqrt(12.0 * n)
    # Kolmogorov-Smirnov distance; by the Dvoretzky-Kiefer-Wolfowitz inequality a
    # truly uniform sample exceeds sqrt(ln(2 / p) / (2 n)) with probability < p.
    x = np.sort(w) / 200.0
    ranks = np.arange(1, n + 1) / n
    distance = max(np.max(ranks - x), np.max(x - (ranks - 1.0 / n)))
    assert distance < math.sqrt(math.log(2.0 / 1e-6) / (2.0 * n))
    # And it spans the interval.
    assert w.min() < 0.1 and w.max() > 199.9


def test_interaction_bounds_are_honoured():
    dist = Disturbances(DisturbanceParameters(w_min=-50.0, w_max=30.0))
    w = np.array([dist.interaction(k) for k in range(5000)])
    assert w.min() >= -50.0 and w.max() <= 30.0
    assert w.mean() == pytest.approx(-10.0, abs=4 * 80.0 / math.sqrt(12 * 5000))
    constant = Disturbances(DisturbanceParameters(w_min=7.0, w_max=7.0))
    assert {constant.interaction(k) for k in range(100)} == {7.0}


# ---------------------------------------------------------------------- state restore
def test_restored_state_reproduces_the_future_exactly():
    params = PlantParameters(q0=Q0, dq0=DQ0)
    plant = UvmsPlant(params)
    h = 1e-3
    for k in range(1400):
        plant.step(k * h, h, U)
    saved = plant.get_state()
    # Over the pulse, with a communication step that does not divide the sample period.
    h2 = 7e-4
    first = drive(plant, h2, 500, t0=1.4)
    plant.set_state(saved)
    again = drive(plant, h2, 500, t0=1.4)
    other = UvmsPlant(params)
    other.set_state(saved)
    fresh = drive(other, h2, 500, t0=1.4)
    for a, b in ((first, again), (first, fresh)):
        for x, y in zip(a, b):
            assert np.array_equal(x, y)


# ---------------------------------------------------------------------- the pulse
def _fd_jacobian(plant: UvmsPlant, q) -> np.ndarray:
    q = np.asarray(q, dtype=float)
    jac = np.empty((3, 3))
    for j in range(3):
        e = np.zeros(3)
        e[j] = 1e-6
        jac[:, j] = (plant.arm.end_effector(q + e) - plant.arm.end_effector(q - e)) / 2e-6
    return jac


def test_pulse_is_jacobian_transpose_force_only_during_its_window():
    plant = UvmsPlant(PlantParameters(q0=Q0))
    force = np.array([0.0, 0.0, -200.0])
    for t in (0.0, 1.0, 1.4999, 1.5, 1.55, 1.6999, 1.7, 1.7001, 3.0):
        plant.set_state((t, *Q0, *DQ0, 0.0, 0.0, 0.0))
        w = np.array(plant.external_torque())
        w1 = plant.disturbances.interaction_at(t)
        # w sits on the left of eq. 2: the pulse enters as -J^T F.
        expected = np.array([w1, 0.0, 0.0])
        if 1.5 <= t < 1.7:
            expected -= _fd_jacobian(plant, Q0).T @ force
            assert np.abs(expected[1:]).max() > 50.0
        np.testing.assert_allclose(w, expected, rtol=1e-9, atol=1e-9)


def test_pulse_direction_is_normalised():
    dist = Disturbances(DisturbanceParameters(pulse_force=50.0, pulse_dir=(0.0, 3.0, 4.0)))
    np.testing.assert_allclose(dist.pulse_vector, (0.0, 30.0, 40.0), rtol=1e-15)
    assert not dist.pulse_active(1.4999) and dist.pulse_active(1.5)
    assert dist.pulse_active(1.6999) and not dist.pulse_active(1.7)


def test_pulse_acts_on_the_dynamics_only_during_its_window():
    # Two plants, with and without the pulse: identical until 1.5 s, then different.
    quiet = DisturbanceParameters(pulse_force=0.0)
    with_pulse = UvmsPlant(PlantParameters(q0=Q0, dq0=DQ0))
    without = UvmsPlant(PlantParameters(q0=Q0, dq0=DQ0, disturbance=quiet))
    h = 7e-4  # 1.5 s falls inside a communication step
    for k in range(round(1.4994 / h)):
        with_pulse.step(k * h, h, U)
        without.step(k * h, h, U)
    assert with_pulse.x == without.x
    t = with_pulse.time
    assert t < 1.5 < t + h
    with_pulse.step(t, h, U)
    without.step(t, h, U)
    assert with_pulse.x != without.x
    # From the same state, the two plants part only while the pulse is on.
    for t, same in ((1.4, True), (1.6999, False), (1.7, True), (2.0, True)):
        with_pulse.set_state((t, *Q0, *DQ0, 0.0, 0.0, 0.0))
        without.set_state((t, *Q0, *DQ0, 0.0, 0.0, 0.0))
        with_pulse.step(t, 1e-3, U)
        without.step(t, 1e-3, U)
        assert (with_pulse.x == without.x) is same
    # The pulse's acceleration is M^-1 J^T F.
    x = with_pulse.x
    f = with_pulse.disturbances.pulse_vector
    diff = np.subtract(with_pulse.derivative(x, U, 0.0, f), with_pulse.derivative(x, U, 0.0, None))
    m = with_pulse.arm.mass_matrix(x[:3])
    np.testing.assert_allclose(m @ diff[3:6], _fd_jacobian(with_pulse, x[:3]).T @ np.array(f),
                               rtol=1e-8, atol=1e-8)
