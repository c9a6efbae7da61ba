"""The paper's closed loop in process: PD against the NN controller (5 s at 1 ms)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from uvms_cosim.model.arm import ArmModel
from uvms_cosim.model.closed_loop import simulate, step_count
from uvms_cosim.model.controllers import NNController, PDController
from uvms_cosim.model.parameters import NNParameters, PlantParameters
from uvms_cosim.model.plant import UvmsPlant
from uvms_cosim.model.trajectory import SinusoidalTrajectory


def paper_run(controller):
    return simulate(UvmsPlant(), SinusoidalTrajectory(), controller, 0.0, 5.0, 1e-3)


@pytest.fixture(scope="module")
def pd_run():
    return paper_run(PDController())


@pytest.fixture(scope="module")
def nn_run():
    return paper_run(NNController())


def rms(x: np.ndarray) -> float:
    return float(np.sqrt(np.mean(x**2)))


def joint_error(result, k: int) -> np.ndarray:
    s = result.signals
    return s[f"trajectory.q_d[{k}]"] - s[f"plant.q[{k}]"]


def ee_error(result) -> np.ndarray:
    """|ee_d - ee| at every communication point, m."""
    s = result.signals
    return np.sqrt(sum((s[f"trajectory.ee_d[{k}]"] - s[f"plant.ee[{k}]"]) ** 2
                       for k in (1, 2, 3)))


def test_pd_lags_on_joint_1_as_the_disturbance_predicts(pd_run):
    assert 0.20 <= rms(joint_error(pd_run, 1)) <= 0.35
    # The mean disturbance, 100 N m on the left of eq. 2, over the static stiffness
    # lambda2 Km / R = 300 N m/rad: joint 1 lags behind q_d by about 1/3 rad (a little
    # less, as the inertia and drag terms of the moving arm also take their share).
    assert 0.25 <= np.mean(joint_error(pd_run, 1)[1000:]) <= 100.0 / 300.0


def test_nn_tracks_at_least_five_times_closer_than_pd(pd_run, nn_run):
    assert rms(joint_error(nn_run, 1)) * 5.0 <= rms(joint_error(pd_run, 1))
    assert rms(ee_error(nn_run)) * 5.0 <= rms(ee_error(pd_run))
    for k in (2, 3):
        assert rms(joint_error(nn_run, k)) < rms(joint_error(pd_run, k))


def test_nn_weights_stay_bounded(nn_run):
    # With phi in (0, 1)^N, |phi| < sqrt(N). Eq. 16 gives d|W1|/dt <= |xi| (k1 |phi| -
    # k2 |W1|) and eq. 17, with |eta| <= |zeta|, d|W2|/dt <= |zeta| (k1 |phi| - k2 |W2|):
    # from W = 0 neither norm can pass k1 sqrt(N) / k2 (279.5 for the paper's values),
    # and the exact update over a held step is a convex combination that keeps it.
    p = NNParameters()
    bound = p.k1 * math.sqrt(p.hidden) / p.k2
    s = nn_run.signals
    for name in ("controller.W1_norm", "controller.W2_norm"):
        w = s[name]
        assert np.all(np.isfinite(w))
        assert w.max() < bound
        assert w.max() > 1.0  # the networks did learn
    assert all(np.all(np.isfinite(v)) for v in s.values())


def test_recorded_signals_are_consistent(nn_run):
    s = nn_run.signals
    t = nn_run.time
    assert len(t) == 5001 and t[0] == 0.0 and t[-1] == pytest.approx(5.0)
    traj = SinusoidalTrajectory()
    for idx in (0, 1234, 5000):
        q_d, dq_d, ddq_d = traj.evaluate(t[idx])
        for k in range(3):
            assert s[f"trajectory.q_d[{k + 1}]"][idx] == q_d[k]
            assert s[f"trajectory.ddq_d[{k + 1}]"][idx] == ddq_d[k]
    # The plant starts on the reference, at rest.
    for k in (1, 2, 3):
        assert s[f"plant.q[{k}]"][0] == s[f"trajectory.q_d[{k}]"][0]
    # V1 is eq. 9 of the recorded errors.
    model = ArmModel()
    for idx in (10, 2500, 4999):
        q = np.array([s[f"plant.q[{k}]"][idx] for k in (1, 2, 3)])
        xi = np.array([s[f"controller.xi[{k}]"][idx] for k in (1, 2, 3)])
        eta = np.array([s[f"controller.eta[{k}]"][idx] for k in (1, 2, 3)])
        e = np.array([s[f"trajectory.q_d[{k}]"][idx] for k in (1, 2, 3)]) - q
        v1 = 0.5 * (e @ e + xi @ model.mass_matrix(q) @ xi + 0.1 * eta @ eta)
        assert s["controller.V1"][idx] == pytest.approx(v1, rel=1e-10)
    # The interaction torque is recorded, and the pulse shows on joints 2 and 3 only
    # inside 1.5 <= t < 1.7.
    w2 = s["plant.w[2]"]
    inside = (t >= 1.5) & (t < 1.7 - 1e-9)
    assert np.all(np.abs(w2[inside]) > 0.0) and np.all(w2[~inside] == 0.0)
    assert 0.0 <= s["plant.w[1]"][~inside].min() and s["plant.w[1]"].max() <= 200.0


def test_simulate_is_the_sampled_loop():
    """simulate = read outputs at t_k, u_e(t_k) with no delay, hold it, advance all."""
    plant_a, plant_b = UvmsPlant(), UvmsPlant()
    traj = SinusoidalTrajectory()
    ctrl_a, ctrl_b = NNController(), NNController()
    h, n = 2e-3, 60
    result = simulate(plant_a, traj, ctrl_a, 0.0, n * h, h)
    plant_b.reset(0.0)
    for k in range(n + 1):
        t = k * h
        q_d, dq_d, ddq_d = traj.evaluate(t)
        u = ctrl_b.output(plant_b.q, plant_b.dq, plant_b.current, q_d, dq_d, ddq_d)
        for j in range(3):
            assert result.signals[f"controller.u_e[{j + 1}]"][k] == u[j]
            assert result.signals[f"plant.q[{j + 1}]"][k] == plant_b.q[j]
        if k < n:
            plant_b.step(t, h, u)
            ctrl_b.step(h)
    # simulate resets its components: a second run is the same run.
    again = simulate(plant_a, traj, ctrl_a, 0.0, n * h, h)
    for name, values in result.signals.items():
        assert np.array_equal(values, again.signals[name]), name


def test_simulate_starts_from_the_initial_state_at_start():
    plant = UvmsPlant(PlantParameters(q0=(0.0, 1.0, 0.0)))
    result = simulate(plant, SinusoidalTrajectory(), PDController(), 2.0, 2.01, 1e-3)
    assert result.time[0] == 2.0 and len(result.time) == 11
    assert result.signals["plant.q[2]"][0] == 1.0
    assert set(result.signals) >= {"controller.u_e[1]", "plant.ee[3]", "trajectory.ee_d[1]"}
    assert "controller.V1" not in result.signals


@pytest.mark.parametrize(
    ("args", "message"),
    [
        ((0.0, 1.0, 0.0), "communication step must be > 0, got 0.0"),
        ((1.0, 1.0, 1e-3), "stop must be > start, got start=1.0, stop=1.0"),
        ((0.0, 1e-3, 3e-4), "communication step 0.0003 s does not divide the interval "
                            "[0.0, 0.001] s"),
    ],
)
def test_step_count_errors(args, message):
    with pytest.raises(ValueError) as info:
        step_count(*args)
    assert str(info.value) == message


def test_step_count():
    assert step_count(0.0, 5.0, 1e-3) == 5000
    assert step_count(0.0, 0.3, 1e-4) == 3000
