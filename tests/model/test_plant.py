"""The plant: its ODE, energy balance, motors and RK4 integration."""

from __future__ import annotations

import numpy as np
import pytest

from uvms_cosim.model.parameters import (
    ArmParameters,
    DisturbanceParameters,
    MotorParameters,
    PlantParameters,
)
from uvms_cosim.model.plant import UvmsPlant

Q0 = (0.3, 0.5, -0.7)
DQ0 = (1.5, -2.0, 2.5)
QUIET = DisturbanceParameters(w_min=0.0, w_max=0.0, pulse_force=0.0)


def run(plant: UvmsPlant, comm_step: float, n: int, u=(0.0, 0.0, 0.0), t0: float = 0.0,
        record=None) -> list:
    """Step the plant n times at a fixed communication step with constant voltages.

    Parameters
    ----------
    plant : the plant, advanced in place.
    comm_step : communication step, s.
    n : number of steps.
    u : armature voltages held over the whole run, V.
    t0 : start time, s.
    record : optional callable(plant) evaluated at every communication point.

    Returns
    -------
    The values of ``record`` at t0, t0 + h, ..., t0 + n h (empty without it).
    """
    out = [] if record is None else [record(plant)]
    for k in range(n):
        plant.step(t0 + k * comm_step, comm_step, u)
        if record is not None:
            out.append(record(plant))
    return out


def conservative_parameters(**arm) -> PlantParameters:
    """No drag, no friction, no disturbance and no motor torque (Km = 0); ``arm``
    overrides the arm parameters (e.g. ``Cd=1.1`` puts the drag back)."""
    return PlantParameters(
        arm=ArmParameters(**{"Cd": 0.0, **arm}),
        motor=MotorParameters(Km=(0.0, 0.0, 0.0)),
        disturbance=QUIET, q0=Q0, dq0=DQ0, max_step=1e-3,
    )


def energies(params: PlantParameters, seconds: float = 2.0, step: float = 1e-3) -> np.ndarray:
    plant = UvmsPlant(params)
    return np.array(run(plant, step, round(seconds / step),
                        record=UvmsPlant.mechanical_energy))


@pytest.fixture(scope="module")
def conservative_energy() -> np.ndarray:
    return energies(conservative_parameters())


# ---------------------------------------------------------------------- the ODE
def test_derivative_is_eq2_and_eq4():
    """dx/dt against eqs. 2 and 4 assembled from the arm's public terms."""
    rng = np.random.default_rng(11)
    params = PlantParameters(
        arm=ArmParameters(b=(0.3, 0.2, 0.1)),
        motor=MotorParameters(L=(0.1, 0.2, 0.05), R=(1.0, 1.5, 0.7), K=(0.5, 0.4, 0.6),
                              Km=(1.0, 1.2, 0.8)),
    )
    plant = UvmsPlant(params)
    arm = plant.arm
    b = np.array(params.arm.b)
    mp = params.motor
    for _ in range(50):
        q, dq, i = rng.uniform(-2, 2, 3), rng.uniform(-2, 2, 3), rng.uniform(-5, 5, 3)
        u = rng.uniform(-50, 50, 3)
        w1 = rng.uniform(0, 200)
        force = tuple(rng.uniform(-100, 100, 3))
        for f in (None, force):
            dx = np.array(plant.derivative([*q, *dq, *i], tuple(u), w1, f))
            tau = np.array(mp.Km) * i - np.array([w1, 0.0, 0.0])
            if f is not None:
                tau += arm.jacobian(q).T @ np.array(f)
            rhs = tau - arm.coriolis_matrix(q, dq) @ dq - arm.drag(q, dq) - arm.gravity(q) - b * dq
            ddq = np.linalg.solve(arm.mass_matrix(q), rhs)
            di = (u - np.array(mp.R) * i - np.array(mp.K) * dq) / np.array(mp.L)
            np.testing.assert_allclose(dx[:3], dq, rtol=0, atol=0)
            np.testing.assert_allclose(dx[3:6], ddq, rtol=1e-10, atol=1e-9)
            np.testing.assert_allclose(dx[6:], di, rtol=1e-13, atol=1e-12)


def test_state_outputs_and_errors():
    plant = UvmsPlant(PlantParameters(q0=Q0, dq0=DQ0, i0=(1.0, 2.0, 3.0)))
    assert plant.q == list(Q0) and plant.dq == list(DQ0) and plant.current == [1.0, 2.0, 3.0]
    assert plant.get_state() == (0.0, *Q0, *DQ0, 1.0, 2.0, 3.0)
    np.testing.assert_allclose(plant.end_effector(), plant.arm.end_effector(np.array(Q0)),
                               rtol=1e-15)
    plant.step(0.0, 0.01, (1.0, 2.0, 3.0))
    assert plant.time == pytest.approx(0.01) and plant.q != list(Q0)
    plant.reset(0.5)
    assert plant.time == 0.5 and plant.x == [*Q0, *DQ0, 1.0, 2.0, 3.0]
    with pytest.raises(ValueError) as info:
        plant.step(0.0, 0.0, (0.0, 0.0, 0.0))
    assert str(info.value) == "step size must be > 0, got 0.0"
    with pytest.raises(ValueError) as info:
        plant.step(0.0, -1e-3, (0.0, 0.0, 0.0))
    assert str(info.value) == "step size must be > 0, got -0.001"
    with pytest.raises(ValueError) as info:
        plant.set_state((0.0, 1.0, 2.0))
    assert str(info.value) == "plant state must have 10 values, got 3"


# ---------------------------------------------------------------------- energy
def test_energy_is_conserved_without_dissipation(conservative_energy):
    e = conservative_energy
    kinetic0 = UvmsPlant(conservative_parameters()).arm.kinetic_energy(Q0, DQ0)
    assert kinetic0 > 5.0  # a non-trivial motion, not a test at rest
    drift = np.abs(e - e[0]).max() / abs(e[0])
    assert drift < 1e-6


def test_energy_is_conserved_by_the_dry_arm_too():
    e = energies(conservative_parameters(hydrodynamics=False), seconds=1.0)
    assert np.abs(e - e[0]).max() / abs(e[0]) < 1e-6


def test_drag_never_increases_energy(conservative_energy):
    # In the conservative run every change of E over a step is RK4 error; the same
    # motion with drag may not gain more than ten times that in any step.
    rk4_error = np.abs(np.diff(conservative_energy)).max()
    assert rk4_error < 1e-8
    plant = UvmsPlant(conservative_parameters(Cd=1.1))
    arm = plant.arm

    def record(p):
        return (p.mechanical_energy(), float(np.dot(p.dq, arm.drag(p.q, p.dq))))

    e, power = np.array(run(plant, 1e-3, 2000, record=record)).T
    assert np.diff(e).max() <= 10.0 * rk4_error
    # The loss is the drag's power, integrated by the trapezoidal rule.
    loss = np.sum(0.5 * (power[1:] + power[:-1])) * 1e-3
    assert e[0] - e[-1] == pytest.approx(loss, rel=1e-3)
    assert e[0] - e[-1] > 10.0  # the drag is not negligible


def test_friction_dissipates_its_power():
    b = np.array([0.3, 0.2, 0.1])
    plant = UvmsPlant(conservative_parameters(b=tuple(b)))

    def record(p):
        return (p.mechanical_energy(), float(np.dot(b * np.array(p.dq), p.dq)))

    e, power = np.array(run(plant, 1e-3, 1000, record=record)).T
    loss = np.sum(0.5 * (power[1:] + power[:-1])) * 1e-3
    assert np.all(np.diff(e) < 0.0)
    assert e[0] - e[-1] == pytest.approx(loss, rel=1e-4)


# ---------------------------------------------------------------------- motors
def test_locked_rotor_current():
    """Locked rotor: I = u/R (1 - exp(-R t / L)) per motor, whatever the arm does."""
    u = np.array([2.0, 3.0, -4.0])
    r = np.array([1.0, 2.0, 0.5])
    ell = np.array([0.1, 0.05, 0.08])
    # The derivative itself at dq = 0.
    plant = UvmsPlant(PlantParameters(motor=MotorParameters(L=tuple(ell), R=tuple(r))))
    for i in (np.zeros(3), u / r, np.array([1.0, -1.0, 0.5])):
        dx = plant.derivative([0.1, 0.2, 0.3, 0.0, 0.0, 0.0, *i], tuple(u), 0.0, None)
        np.testing.assert_allclose(dx[6:], (u - r * i) / ell, rtol=1e-15, atol=1e-15)
    # Integrated, with links so heavy (and weightless) that the rotors cannot turn.
    params = PlantParameters(
        arm=ArmParameters(m=(1e12, 1e12, 1e12), hydrodynamics=False, gravity=0.0),
        motor=MotorParameters(L=tuple(ell), R=tuple(r)),
        disturbance=QUIET, q0=Q0,
    )
    plant = UvmsPlant(params)
    currents = np.array(run(plant, 0.01, 200, u=u, record=lambda p: p.current))
    t = 0.01 * np.arange(201)[:, None]
    expected = u / r * (1.0 - np.exp(-t * r / ell))
    # RK4 error of the fastest pole (h R / L = 0.04): ~ (0.04)^4 / 120 of u / R.
    np.testing.assert_allclose(currents, expected, rtol=0, atol=5e-8)
    # After 12.5 time constants of the slowest motor: the steady current u/R.
    np.testing.assert_allclose(currents[-1], u / r, rtol=1e-5)
    np.testing.assert_allclose(plant.q, Q0, atol=1e-9)


def _free_shaft(b1: float, u1: float, seconds: float):
    """Joint 1 alone, arm horizontal, no gravity, no water: an exact 2nd-order system.

    Returns the plant's (q1, dq1, I1) at 10 ms intervals, the analytic solution at the
    same times, and the plant. Light links keep the mechanical time constant short.
    """
    params = PlantParameters(
        arm=ArmParameters(m=(0.01, 0.01, 0.01), hydrodynamics=False, gravity=0.0,
                          b=(b1, 0.0, 0.0)),
        disturbance=QUIET, q0=(0.0, 0.0, 0.0),
    )
    plant = UvmsPlant(params)
    mp = params.motor
    inertia = plant.arm.mass_matrix(np.zeros(3))[0, 0]
    ell, r, k, km = mp.L[0], mp.R[0], mp.K[0], mp.Km[0]
    # x = (dq1, I1): x' = A x + B u1.
    a = np.array([[-b1 / inertia, km / inertia], [-k / ell, -r / ell]])
    x_ss = -np.linalg.solve(a, np.array([0.0, u1 / ell]))
    lam, vec = np.linalg.eig(a)
    vinv = np.linalg.inv(vec)
    n = round(seconds / 0.01)
    times = 0.01 * np.arange(n + 1)
    analytic = []
    for t in times:
        expm = (vec @ np.diag(np.exp(lam * t)) @ vinv).real
        x = x_ss + expm @ (-x_ss)
        # q1 = integral of dq1: the steady drift plus A^-1 (e^{At} - 1) (x0 - x_ss).
        q1 = x_ss[0] * t + np.linalg.solve(a, (expm - np.eye(2)) @ (-x_ss))[0]
        analytic.append((q1, x[0], x[1]))
    states = run(plant, 0.01, n, u=(u1, 0.0, 0.0),
                 record=lambda p: (p.x[0], p.x[3], p.x[6], *p.x[1:3], *p.x[4:6]))
    return np.array(states), np.array(analytic), plant


@pytest.mark.parametrize("b1", [0.0, 0.05])
def test_free_shaft_speed(b1):
    u1 = 2.0
    states, analytic, plant = _free_shaft(b1, u1, 4.0)
    mp = plant.params.motor
    steady = mp.Km[0] * u1 / (mp.R[0] * b1 + mp.Km[0] * mp.K[0])
    if b1 == 0.0:
        assert steady == u1 / mp.K[0]
    # The other joints stay exactly put: the arm is horizontal and weightless.
    assert np.all(states[:, 3:] == 0.0)
    np.testing.assert_allclose(states[:, :3], analytic, rtol=0, atol=1e-7 * steady)
    assert states[-1, 1] == pytest.approx(steady, rel=1e-6)
    assert states[-1, 2] == pytest.approx(b1 * steady / mp.Km[0], abs=1e-6)


# ---------------------------------------------------------------------- integration
def _own_rk4(plant: UvmsPlant, x: list, h: float, u, w1: float, force) -> list:
    """One classical RK4 step on the plant's derivative."""
    f = plant.derivative
    x = np.array(x)
    k1 = np.array(f(list(x), u, w1, force))
    k2 = np.array(f(list(x + 0.5 * h * k1), u, w1, force))
    k3 = np.array(f(list(x + 0.5 * h * k2), u, w1, force))
    k4 = np.array(f(list(x + h * k3), u, w1, force))
    return list(x + h / 6.0 * (k1 + 2.0 * k2 + 2.0 * k3 + k4))


@pytest.mark.parametrize(
    ("t0", "h", "pieces"),
    [
        # max_step = 0.4 ms; disturbance samples change at every millisecond.
        (3e-4, 2.5e-3, [(3e-4, 1e-3, 2), (1e-3, 2e-3, 3), (2e-3, 2.8e-3, 2)]),
        (1e-3, 3.7e-4, [(1e-3, 1.37e-3, 1)]),
        # Across the pulse start at 1.5 s.
        (1.4993, 1.5e-3, [(1.4993, 1.5, 2), (1.5, 1.5008, 2)]),
    ],
)
def test_step_equals_its_internal_rk4_steps(t0, h, pieces):
    params = PlantParameters(q0=Q0, dq0=DQ0, max_step=4e-4)
    plant = UvmsPlant(params)
    u = (30.0, -20.0, 10.0)
    plant.step(t0, h, u)
    dist = plant.disturbances
    x = [*Q0, *DQ0, 0.0, 0.0, 0.0]
    for ta, tb, n in pieces:
        mid = 0.5 * (ta + tb)
        force = dist.pulse_vector if dist.pulse_active(mid) else None
        for _ in range(n):
            x = _own_rk4(plant, x, (tb - ta) / n, u, dist.interaction_at(mid), force)
    np.testing.assert_allclose(plant.x, x, rtol=1e-13, atol=1e-13)
    assert plant.time == pytest.approx(t0 + h, abs=1e-15)


def _open_loop_final_state(max_step: float, comm_step: float, t0: float = 1.4,
                           seconds: float = 0.4, w_period: float = 1e-3) -> np.ndarray:
    """The default plant (interaction torque and pulse on) under constant voltages,
    from t0 over a window that holds the whole pulse by default."""
    params = PlantParameters(q0=Q0, dq0=DQ0, max_step=max_step,
                             disturbance=DisturbanceParameters(w_period=w_period))
    plant = UvmsPlant(params)
    plant.reset(t0)
    run(plant, comm_step, round(seconds / comm_step), u=(100.0, 0.0, 0.0), t0=t0)
    return np.array(plant.x)


def test_result_does_not_depend_on_the_communication_step():
    steps = (1e-3, 5e-4, 2.5e-4)
    reference = _open_loop_final_state(1.25e-4, 1e-3)
    # max_step = 1 ms: a finer communication step refines the internal grid, so the
    # results agree to the RK4 error of the 1 ms grid.
    coarse = {h: _open_loop_final_state(1e-3, h) for h in steps}
    rk4_error = np.abs(coarse[1e-3] - reference).max()
    assert 0.0 < rk4_error < 1e-7
    for h in steps[1:]:
        assert np.abs(coarse[h] - coarse[1e-3]).max() <= 1.5 * rk4_error
    # max_step = 0.25 ms: the same internal grid for every communication step, so the
    # results agree to rounding (the step times differ in their last bits).
    fine = {h: _open_loop_final_state(2.5e-4, h) for h in steps}
    for h in steps[1:]:
        assert np.abs(fine[h] - fine[1e-3]).max() <= 1e-10
    # With binary fractions the grids are bit-for-bit identical, and so is the result.
    dyadic = [_open_loop_final_state(2**-12, h, t0=0.0, seconds=0.25, w_period=2**-10)
              for h in (2**-10, 2**-11, 2**-12)]
    assert np.array_equal(dyadic[0], dyadic[1]) and np.array_equal(dyadic[0], dyadic[2])


@pytest.mark.parametrize("cd", [0.0, 1.1])
def test_rk4_is_fourth_order(cd):
    params = {
        "arm": ArmParameters(Cd=cd),
        # A constant torque, held over a single sample: no breakpoints.
        "disturbance": DisturbanceParameters(w_min=20.0, w_max=20.0, w_period=10.0,
                                             pulse_force=0.0),
        "q0": Q0, "dq0": DQ0,
    }

    def final(max_step):
        plant = UvmsPlant(PlantParameters(max_step=max_step, **params))
        run(plant, 0.05, 20, u=(5.0, 3.0, -2.0))
        return np.array(plant.x)

    reference = final(5e-3 / 32)
    errors = [np.abs(final(h) - reference).max() for h in (5e-3, 2.5e-3, 1.25e-3)]
    for coarse, fine in zip(errors[:-1], errors[1:]):
        assert 12.0 < coarse / fine < 20.0
