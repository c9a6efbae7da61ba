"""The co-simulation split of the vehicle and the arm against the coupled model.

``VehiclePlant`` and ``MovingBasePlant`` are the cores of the Vehicle FMU and of the
UvmsArm FMU on a moving base; ``coupled.VehicleArmSystem`` (checked against
Pinocchio in ``test_moving_base.py``) integrates the same equations as one system.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from uvms_cosim.model.controllers import PDController
from uvms_cosim.model.coupled import VehicleArmSystem
from uvms_cosim.model.moving_base import BaseMotion, Mount, MovingBaseArm
from uvms_cosim.model.moving_base_plant import MovingBasePlant
from uvms_cosim.model.parameters import (
    VEHICLE_PRESETS,
    ArmParameters,
    MotorParameters,
    MountParameters,
    PDParameters,
    PlantParameters,
    TrajectoryParameters,
)
from uvms_cosim.model.spatial import force_cross, pack_symmetric, unpack_symmetric
from uvms_cosim.model.trajectory import SinusoidalTrajectory
from uvms_cosim.model.vehicle import VehicleModel, initial_state
from uvms_cosim.model.vehicle_plant import VehiclePlant

SMALL_ARM = ArmParameters(l=(0.15, 0.25, 0.25), m=(0.40, 0.35, 0.35), r=(0.02, 0.02, 0.02))
SMALL_MOTOR = MotorParameters(L=(0.01,) * 3, R=(1.0,) * 3, K=(0.5,) * 3, Km=(0.5,) * 3)
CASES = {
    "rexrov": (PlantParameters(), MountParameters(position=(0.8, 0.1, 0.8), rpy=(0.1, 0.0, 0.3)),
               PDParameters()),
    "bluerov2-heavy": (PlantParameters(arm=SMALL_ARM, motor=SMALL_MOTOR),
                       MountParameters(position=(0.2, 0.0, -0.12), rpy=(math.pi, 0.1, 0.0)),
                       PDParameters(lambda1=2.0, lambda2=20.0)),
}
"""Arm and motors, an oblique mount and PD gains per vehicle preset."""
CURRENT = (0.2, -0.1, 0.05)


def monolithic(preset: str):
    """The coupled model with the motors, f(x, u) for x = (vehicle 13, q, dq, I)."""
    plant, mount, _ = CASES[preset]
    vp = VEHICLE_PRESETS[preset]
    vp = type(vp)(**{**vp.__dict__, "current": CURRENT})
    system = VehicleArmSystem(VehicleModel(vp), MovingBaseArm(plant.arm), Mount(mount))
    km, b = np.array(plant.motor.Km), np.array(plant.arm.b)
    r, k, ell = (np.array(v) for v in (plant.motor.R, plant.motor.K, plant.motor.L))

    def f(x, u):
        nu_dot, ddq, _ = system.accelerations(x[:19], np.zeros(6),
                                              km * x[19:22] - b * x[16:19])
        return np.concatenate([system.vehicle.kinematics(x[:13]), nu_dot, x[16:19], ddq,
                               (u - r * x[19:22] - k * x[16:19]) / ell])

    return system, f


def split(preset: str, h: float):
    plant, mount, _ = CASES[preset]
    vp = VEHICLE_PRESETS[preset]
    vp = type(vp)(**{**vp.__dict__, "current": CURRENT})
    return (MovingBasePlant(plant, mount, CURRENT),
            VehiclePlant(vp, mount, max_step=h))


def exchange_step(arm: MovingBasePlant, vehicle: VehiclePlant, t: float, h: float,
                  u_e, tau, exchange: bool) -> None:
    """One Gauss-Seidel communication step, arm -> vehicle -> arm, as the master does
    it; ``exchange`` connects the arm's momentum interface too."""
    interface = arm.mount_interface(vehicle.quaternion, vehicle.nu)
    momentum = arm.momentum_interface() if exchange else [0.0] * 33
    x = vehicle.exchanged_state(momentum[:21], momentum[21:27], momentum[27:])
    nu_dot = vehicle.acceleration(tau, interface[:21], interface[21:], state=x)
    arm.step(t, h, u_e, x[3:7], x[7:13], nu_dot, x[0:3])
    vehicle.step(t, h, tau, interface[:21], interface[21:], momentum[:21], momentum[21:27],
                 momentum[27:])


def errors(preset: str, h: float, stop: float, exchange: bool = False) -> tuple[float, float]:
    """Largest vehicle-position and joint-angle difference of the split (Gauss-Seidel
    exchange at steps of h, arm -> vehicle -> arm) against the coupled model at h/2,
    with the PD joint controller sampled at h in both."""
    plant, _, gains = CASES[preset]
    arm, vehicle = split(preset, h)
    _, f = monolithic(preset)
    trajectory = SinusoidalTrajectory(TrajectoryParameters())
    ctrl = PDController(gains)
    x = np.concatenate([initial_state(), plant.q0, plant.dq0, plant.i0])
    err_p = err_q = 0.0
    for k in range(round(stop / h)):
        t = k * h
        q_d, dq_d, ddq_d = trajectory.evaluate(t)
        u = ctrl.output(arm.x[0:3], arm.x[3:6], arm.x[6:9], q_d, dq_d, ddq_d)
        exchange_step(arm, vehicle, t, h, u, np.zeros(6), exchange)
        u = np.array(ctrl.output(x[13:16], x[16:19], x[19:22], q_d, dq_d, ddq_d))
        hs = 0.5 * h
        for _ in range(2):
            k1 = f(x, u)
            k2 = f(x + 0.5 * hs * k1, u)
            k3 = f(x + 0.5 * hs * k2, u)
            k4 = f(x + hs * k3, u)
            x = x + hs / 6.0 * (k1 + 2.0 * (k2 + k3) + k4)
            x[3:7] /= np.linalg.norm(x[3:7])
        err_p = max(err_p, float(np.abs(vehicle.position - x[:3]).max()))
        err_q = max(err_q, float(np.abs(np.array(arm.x[0:3]) - x[13:16]).max()))
    return err_p, err_q


def test_packing_of_a_symmetric_matrix_round_trips():
    rng = np.random.default_rng(3)
    a = rng.normal(size=(6, 6))
    sym = a + a.T
    packed = pack_symmetric(sym)
    assert len(packed) == 21 and packed[:6] == list(sym[0]) and packed[6] == sym[1, 1]
    np.testing.assert_array_equal(unpack_symmetric(packed), sym)
    with pytest.raises(ValueError, match="21 values, got 20"):
        unpack_symmetric(packed[:20])


@pytest.mark.parametrize("preset", sorted(CASES))
def test_split_accelerations_are_the_coupled_ones_at_an_instant(preset):
    """Given the same state, the vehicle's nu_dot from the arm's mount interface and
    the arm's ddq from that nu_dot are those of the coupled model: no delay."""
    system, _ = monolithic(preset)
    arm, vehicle = split(preset, 1e-3)
    rng = np.random.default_rng(7)
    xv = initial_state(rng.normal(size=3), rng.normal(size=4), 0.3 * rng.normal(size=6))
    q, dq, current = rng.normal(size=3), rng.normal(size=3), 5.0 * rng.normal(size=3)
    vehicle.x = xv.copy()
    arm.x = [*q, *dq, *current]
    tau_j = arm.joint_torques(arm.x)
    nu_dot, ddq, wrench = system.accelerations(np.concatenate([xv, q, dq]), np.zeros(6), tau_j)
    interface = arm.mount_interface(xv[3:7], xv[7:13])
    got = vehicle.acceleration(np.zeros(6), interface[:21], interface[21:])
    np.testing.assert_allclose(got, nu_dot, rtol=1e-12, atol=1e-12)
    z = np.concatenate([arm.x, xv[3:13]])
    dz = arm.derivative(z, np.zeros(3), got)
    np.testing.assert_allclose(dz[3:6], ddq, rtol=1e-10, atol=1e-10)
    np.testing.assert_allclose(arm.interaction_wrench(xv[3:7], xv[7:13], got), wrench,
                               rtol=1e-10, atol=1e-10)


def test_vehicle_without_arm_steps_as_the_vehicle_model():
    vp = VEHICLE_PRESETS["bluerov2-heavy"]
    vehicle = VehiclePlant(vp, rpy0=(0.1, -0.2, 0.3), max_step=5e-4)
    model = VehicleModel(vp)
    x = vehicle.x.copy()
    tau = np.array([5.0, -3.0, 2.0, 0.1, 0.2, -0.3])
    zero21, zero6 = [0.0] * 21, [0.0] * 6
    for k in range(5):
        vehicle.step(k * 1e-3, 1e-3, tau, zero21, zero6)
        for _ in range(2):
            x = model.step(x, 5e-4, tau)
    np.testing.assert_array_equal(vehicle.x, x)


@pytest.mark.parametrize("exchange", [False, True], ids=["interface", "momentum exchange"])
@pytest.mark.parametrize("preset", sorted(CASES))
def test_split_matches_the_coupled_model_to_second_order(preset, exchange):
    """Over 0.4 s the split follows the coupled model closely, and halving the step
    divides the difference by about four: the exchange is second order (a held,
    first-order exchange would only halve it). The momentum exchange, in water with
    a current, keeps it so."""
    p1, q1 = errors(preset, 2e-3, 0.4, exchange)
    p2, q2 = errors(preset, 1e-3, 0.4, exchange)
    assert p1 > 0.0 and q1 > 0.0
    assert p2 < 1e-6 and q2 < 1e-5
    assert p1 / p2 > 3.0 and q1 / q2 > 3.0


@pytest.mark.parametrize("exchange", [False, True], ids=["interface", "momentum exchange"])
def test_states_round_trip_and_restore_the_future(exchange):
    arm, vehicle = split("bluerov2-heavy", 1e-3)
    for k in range(3):
        exchange_step(arm, vehicle, k * 1e-3, 1e-3, [1.0, 2.0, 3.0], np.ones(6), exchange)
    saved_arm, saved_vehicle = arm.get_state(), vehicle.get_state()

    def advance():
        exchange_step(arm, vehicle, 3e-3, 1e-3, [1.0, 2.0, 3.0], np.ones(6), exchange)
        return [*arm.get_state(), *vehicle.get_state()]

    first = advance()
    arm.set_state(saved_arm)
    vehicle.set_state(saved_vehicle)
    assert advance() == first
    with pytest.raises(ValueError, match="must have 35 values, got 3"):
        arm.set_state([0.0] * 3)
    with pytest.raises(ValueError, match="must have 56 values, got 3"):
        vehicle.set_state([0.0] * 3)


# ---------------------------------------------------------------------- momentum exchange
def test_external_wrench_is_what_water_and_weight_add_to_the_base_wrench():
    """F0 of the full arm = F0 of its rigid links alone (no water, no weight) minus the
    external wrench: checked on random states against the inverse dynamics."""
    rng = np.random.default_rng(11)
    wet, rigid = MovingBaseArm(ArmParameters()), MovingBaseArm(ArmParameters(hydrodynamics=False))
    for _ in range(5):
        q, dq, ddq, a0 = (rng.normal(size=n) for n in (3, 3, 3, 6))
        base = BaseMotion(twist=rng.normal(size=6), gravity=5.0 * rng.normal(size=3),
                          current=0.3 * rng.normal(size=3))
        bare = BaseMotion(twist=base.twist, gravity=np.zeros(3), current=np.zeros(3))
        _, f_wet = wet.inverse_dynamics(q, dq, ddq, base, a0)
        _, f_rigid = rigid.inverse_dynamics(q, dq, ddq, bare, a0)
        got = np.array(wet.external_wrench(q, dq, ddq, base, a0))
        np.testing.assert_allclose(got, f_rigid - f_wet, rtol=0, atol=1e-12 * np.abs(f_wet).max())
        assert np.abs(got).max() > 1.0
        assert rigid.external_wrench(q, dq, ddq, bare, a0) == (0.0,) * 6


@pytest.mark.parametrize("hydrodynamics", [True, False])
def test_stage_external_at_ddq_is_the_recursions_external_wrench(hydrodynamics):
    """The plant's stage path (one recursion at ddq = 0, then the added mass at ddq)
    gives the external wrench of the full recursion at ddq, and the same bias, at
    random states with and without current."""
    rng = np.random.default_rng(21)
    for params in (ArmParameters(hydrodynamics=hydrodynamics),
                   dataclasses.replace(SMALL_ARM, hydrodynamics=hydrodynamics)):
        arm = MovingBaseArm(params)
        for k in range(40):
            q, dq, ddq, twist, acc, down, flow = (
                rng.normal(size=n).tolist() for n in (3, 3, 3, 6, 6, 3, 3))
            current = flow if k % 2 else [0.0, 0.0, 0.0]
            gravity = [5.0 * g for g in down]
            tau, wrench, outside = arm.stage_external(q, dq, twist, acc, gravity, current)
            ref_tau, ref_wrench, ref = arm.recursion(q, dq, twist, acc, gravity, current,
                                                     ddq=ddq, external=True)
            got = np.array(arm.external_at(q, ddq, outside))
            assert np.abs(got - ref).max() <= 1e-12 * max(1.0, np.abs(ref).max())
            bias = np.concatenate(arm.recursion(q, dq, twist, acc, gravity, current))
            assert np.abs(np.concatenate([tau, wrench]) - bias).max() <= (
                1e-12 * np.abs(bias).max())


def test_plant_stage_rates_and_external_wrench_are_the_references():
    """MovingBasePlant._rates with the external wrench: the same rates as without it,
    and the wrench of the recursion at the rates' own ddq, at random states."""
    rng = np.random.default_rng(22)
    plant = MovingBasePlant(mount=MountParameters(position=(0.3, -0.2, 0.5),
                                                  rpy=(0.2, 0.1, -0.4)), current=CURRENT)
    mount = plant.mount
    for _ in range(40):
        z = rng.normal(size=19).tolist()
        z[9:13] = (np.array(z[9:13]) / np.linalg.norm(z[9:13])).tolist()
        u, nu_dot = (50.0 * rng.normal(size=3)).tolist(), rng.normal(size=6).tolist()
        rates, wrench = plant._rates(z, u, nu_dot, True)
        plain = np.array(plant._rates(z, u, nu_dot))
        assert np.abs(np.array(rates) - plain).max() <= 1e-12 * np.abs(plain).max()
        twist, gravity, current = mount.motion_floats(z[9:13], z[13:19], plant._gravity,
                                                      plant._current)
        ref = plant.arm.recursion(z[0:3], z[3:6], twist, mount.to_frame0(nu_dot), gravity,
                                  current, ddq=rates[3:6], external=True)[2]
        assert np.abs(np.array(wrench) - ref).max() <= 1e-12 * np.abs(ref).max()


def test_body_floats_invert_the_world_map():
    """The balanced nu's map of T to body axes (on floats) is the inverse of the
    vehicle's body-to-world map, at random states."""
    rng = np.random.default_rng(23)
    for _ in range(40):
        x = initial_state(rng.normal(size=3) * 10.0, rng.normal(size=4), rng.normal(size=6))
        world = rng.normal(size=6) * 100.0
        body = VehiclePlant._body_floats(x.tolist(), world.tolist())
        back = VehiclePlant._to_world(x, np.array(body))
        assert np.abs(back - world).max() <= 1e-12 * np.abs(world).max()
        assert np.abs(np.array(body)).max() > 1.0


def test_momentum_interface_follows_the_state():
    """The momentum interface is kept between the two reads of a communication point,
    and not past a step or a restored state."""
    plant = MovingBasePlant(current=CURRENT)
    first = plant.momentum_interface()
    state = plant.get_state()
    plant.step(0.0, 1e-3, [30.0, -20.0, 10.0], (1.0, 0.0, 0.0, 0.0), [0.1] * 6, [0.2] * 6)
    after = plant.momentum_interface()
    assert after[21:27] != first[21:27]
    locked, relative = plant.arm.rigid_momentum_map(plant.x[0:3], plant.x[3:6])
    assert after[:27] == [*(locked[i][j] for i in range(6) for j in range(i, 6)), *relative]
    plant.set_state(state)
    assert plant.momentum_interface() == first


def test_locked_inertia_and_relative_momentum_are_the_links_momentum():
    rng = np.random.default_rng(12)
    arm = MovingBaseArm(ArmParameters())
    q, dq, twist0 = rng.normal(size=3), rng.normal(size=3), rng.normal(size=6)
    expected = np.zeros(6)
    for rot, origin, hk in arm.link_momenta(q, dq, twist0):
        lin = rot @ hk[:3]
        expected += np.concatenate([lin, rot @ hk[3:] + np.cross(origin, lin)])
    locked, relative = (np.array(v) for v in arm.rigid_momentum_map(q, dq))
    np.testing.assert_allclose(locked @ twist0 + relative, expected, rtol=1e-13, atol=1e-13)
    np.testing.assert_array_equal(locked, locked.T)


def test_vehicle_external_wrench_closes_its_rigid_momentum_balance():
    """M_RB nu_dot + C_RB(nu) nu = external wrench + the arm's wrench, with water, a
    current, thrust and an arm's load; exactly zero dry, without thrust."""
    rng = np.random.default_rng(13)
    vp = VEHICLE_PRESETS["rexrov"]
    model = VehicleModel(type(vp)(**{**vp.__dict__, "current": CURRENT}))
    x = initial_state(rng.normal(size=3), rng.normal(size=4), 0.3 * rng.normal(size=6))
    tau = 100.0 * rng.normal(size=6)
    a = rng.normal(size=(6, 6))
    load, bias = a @ a.T, 50.0 * rng.normal(size=6)
    nu_dot = model.acceleration(x, tau, load, bias)
    nu = x[7:13]
    lhs = model.rigid_mass @ nu_dot + force_cross(nu, model.rigid_mass @ nu)
    rhs = model.external_wrench(x, tau, nu_dot) - (load @ nu_dot + bias)
    np.testing.assert_allclose(lhs, rhs, rtol=1e-10, atol=1e-9)
    dry = VehicleModel(type(vp)(gravity=0.0, volume=0.0, added_mass=(0.0,) * 6,
                                linear_damping=(0.0,) * 6, quadratic_damping=(0.0,) * 6))
    assert np.all(dry.external_wrench(x, np.zeros(6), nu_dot) == 0.0)


def free_fall(exchange: bool, stop: float = 0.5, h: float = 1e-3) -> float:
    """Largest relative change of the total (linear or angular) momentum of vehicle
    and arm over a dry, weightless free fall with the PD arm tracking its reference."""
    mount = MountParameters(position=(0.8, 0.0, 0.8))
    vp = type(VEHICLE_PRESETS["rexrov"])(gravity=0.0, volume=0.0, added_mass=(0.0,) * 6,
                                         linear_damping=(0.0,) * 6,
                                         quadratic_damping=(0.0,) * 6)
    plant = PlantParameters(arm=ArmParameters(hydrodynamics=False, gravity=0.0))
    arm, vehicle = MovingBasePlant(plant, mount), VehiclePlant(vp, mount)
    system = VehicleArmSystem(VehicleModel(vp), MovingBaseArm(plant.arm), Mount(mount))
    trajectory, ctrl = SinusoidalTrajectory(), PDController()
    momenta = []
    for k in range(round(stop / h) + 1):
        momentum = arm.momentum_interface() if exchange else [0.0] * 33
        xv = vehicle.exchanged_state(momentum[:21], momentum[21:27], momentum[27:])
        momenta.append(np.concatenate(system.momentum(np.concatenate([xv, arm.x[0:6]]))))
        q_d, dq_d, ddq_d = trajectory.evaluate(k * h)
        u = ctrl.output(arm.x[0:3], arm.x[3:6], arm.x[6:9], q_d, dq_d, ddq_d)
        exchange_step(arm, vehicle, k * h, h, u, np.zeros(6), exchange)
    momenta = np.array(momenta)
    worst = 0.0
    for j in (0, 3):
        total, of_arm = momenta[:, j:j + 3], momenta[:, 6 + j:9 + j]
        change = np.linalg.norm(total - total[0], axis=1).max()
        worst = max(worst, change / np.linalg.norm(of_arm, axis=1).max())
    return float(worst)


def test_momentum_exchange_conserves_the_total_momentum_of_a_free_fall():
    """With the momentum interface connected, the exchange moves momentum between arm
    and vehicle without making any: the total holds to rounding. Without it, the
    second-order exchange lets it drift (which is what the test must tell apart)."""
    assert free_fall(exchange=True) < 1e-13
    assert free_fall(exchange=False) > 1e-4


def test_asking_for_the_acceleration_does_not_change_the_step():
    """The step reuses the acceleration output for its first stage only when that was
    asked for the same state and inputs: with other inputs, or not asked at all, the
    steps agree (up to the solve's round-off), over held and extrapolated interfaces."""
    rng = np.random.default_rng(20261220)
    vp = VEHICLE_PRESETS["bluerov2-heavy"]
    mount = MountParameters(position=(0.2, 0.0, -0.12), rpy=(0.3, 0.1, 0.0))
    plants = [VehiclePlant(vp, mount, rpy0=(0.1, -0.2, 0.3)) for _ in range(3)]
    for k in range(4):
        lam = rng.normal(size=(6, 6)) * 0.3
        inertia = pack_symmetric(lam @ lam.T)
        bias, tau = list(rng.normal(size=6)), list(rng.normal(size=6) * 5.0)
        asked = plants[0].acceleration(tau, inertia, bias)
        model = plants[0].model
        np.testing.assert_allclose(asked, model.acceleration(
            plants[0].x, tau, *plants[0].load(inertia, bias)), rtol=1e-14, atol=1e-14)
        plants[1].acceleration(list(rng.normal(size=6)), inertia, bias)  # other thrust
        for plant in plants:
            plant.step(k * 0.01, 0.01, tau, inertia, bias)
        ref = plants[2].x
        for plant in plants[:2]:
            np.testing.assert_allclose(plant.x, ref, rtol=1e-13, atol=1e-15)
