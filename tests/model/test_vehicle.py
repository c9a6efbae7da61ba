"""The 6-DOF vehicle against Pinocchio, conservation laws and the published presets.

The rigid body is compared with Pinocchio's free-flyer (whose local-frame velocity is
the marine nu); the added-mass, current and restoring terms, which Pinocchio does not
model, are checked by what they must conserve or leave invariant.
"""

from __future__ import annotations

import math

import numpy as np
import pinocchio as pin
import pytest

from uvms_cosim.model.parameters import VEHICLE_PRESETS, VehicleParameters, vehicle_preset
from uvms_cosim.model.spatial import (
    quaternion_to_rotation,
    rotation_to_quaternion,
    rpy_to_rotation,
)
from uvms_cosim.model.vehicle import VehicleModel, initial_state

RNG_SEED = 20261216
ZERO6 = (0.0,) * 6
DRY = dict(added_mass=ZERO6, linear_damping=ZERO6, quadratic_damping=ZERO6)


def random_quaternion(rng: np.random.Generator) -> np.ndarray:
    quat = rng.normal(size=4)
    return quat / np.linalg.norm(quat)


def random_state(rng: np.random.Generator, speed: float = 1.0) -> np.ndarray:
    return initial_state(rng.normal(size=3), random_quaternion(rng), speed * rng.normal(size=6))


def world_impulse(model: VehicleModel, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Linear and angular (about the world origin) momentum of body and carried fluid."""
    rot = quaternion_to_rotation(x[3:7])
    h = model.mass @ x[7:13]
    linear = rot @ h[:3]
    return linear, rot @ h[3:] + np.cross(x[:3], linear)


# ---------------------------------------------------------------------- presets
def test_presets_are_the_published_numbers():
    rex = vehicle_preset("rexrov")
    assert (rex.mass, rex.inertia) == (1862.87, (525.39, 794.2, 691.23))
    assert rex.added_mass == (779.79, 1222.0, 3659.9, 534.9, 842.69, 224.32)
    assert rex.linear_damping == (74.82, 69.48, 728.4, 268.8, 309.77, 105.0)
    assert rex.quadratic_damping == (748.22, 992.53, 1821.01, 672.0, 774.44, 523.27)
    assert (rex.volume, rex.rho) == (1.83826, 1028.0)
    assert np.subtract(rex.r_b, rex.r_g).tolist() == [0.0, 0.0, 0.3]
    blue = vehicle_preset("bluerov2-heavy")
    assert (blue.mass, blue.volume, blue.rho) == (13.5, 0.0134, 1000.0)
    assert blue.inertia == (0.26, 0.23, 0.37)
    assert blue.added_mass == (6.36, 7.12, 18.68, 0.189, 0.135, 0.222)
    assert blue.linear_damping == (13.7, 0.0, 33.0, 0.0, 0.8, 0.0)
    assert blue.quadratic_damping == (141.0, 217.0, 190.0, 1.19, 0.47, 1.5)
    assert np.subtract(blue.r_b, blue.r_g).tolist() == [0.0, 0.0, 0.01]
    assert sorted(VEHICLE_PRESETS) == ["bluerov2-heavy", "rexrov"]
    # As published, RexROV floats up (B - W = g (rho V - m)) and BlueROV2 Heavy sinks.
    assert rex.buoyancy - rex.weight == pytest.approx(9.81 * (1028 * 1.83826 - 1862.87))
    assert rex.buoyancy - rex.weight == pytest.approx(263.5, abs=0.1)
    assert blue.buoyancy - blue.weight == pytest.approx(-0.981, abs=1e-9)


def test_unknown_preset_and_bad_values_are_refused_with_one_line():
    with pytest.raises(ValueError, match=r"^vehicle preset must be one of bluerov2-heavy, "
                       r"rexrov, got 'nautilus'$"):
        vehicle_preset("nautilus")
    cases = [
        (dict(mass=0.0), "vehicle.mass must be > 0, got 0.0"),
        (dict(inertia=(1.0, -1.0, 1.0)), "vehicle.inertia[2] must be > 0, got -1.0"),
        (dict(added_mass=(1.0,) * 5), "vehicle.added_mass must have 6 elements, got 5"),
        (dict(linear_damping=(0.0,) * 5 + (-1.0,)),
         "vehicle.linear_damping[6] must be >= 0, got -1.0"),
        (dict(quadratic_damping=(math.nan,) + (0.0,) * 5),
         "vehicle.quadratic_damping[1] must be finite, got nan"),
        (dict(volume=-0.1), "vehicle.volume must be >= 0, got -0.1"),
        (dict(current=(0.0, math.inf, 0.0)), "vehicle.current[2] must be finite, got inf"),
    ]
    for kwargs, message in cases:
        with pytest.raises(ValueError) as err:
            VehicleParameters(**kwargs)
        assert str(err.value) == message


# ---------------------------------------------------------------------- rigid body
def pinocchio_vehicle(p: VehicleParameters) -> pin.Model:
    model = pin.Model()
    model.gravity = pin.Motion(np.array([0.0, 0.0, -p.gravity, 0.0, 0.0, 0.0]))
    joint = model.addJoint(0, pin.JointModelFreeFlyer(), pin.SE3.Identity(), "vehicle")
    model.appendBodyToJoint(joint, pin.Inertia(p.mass, np.array(p.r_g), np.diag(p.inertia)),
                            pin.SE3.Identity())
    return model


def pinocchio_configuration(x: np.ndarray) -> np.ndarray:
    return np.concatenate([x[:3], x[[4, 5, 6, 3]]])  # Pinocchio's quaternion is (x, y, z, w)


@pytest.mark.parametrize("preset", sorted(VEHICLE_PRESETS))
def test_dry_vehicle_matches_pinocchio_free_flyer(preset):
    rng = np.random.default_rng(RNG_SEED)
    # An off-centre centre of gravity exercises every block of M_RB and C_RB.
    p = VehicleParameters(**{**VEHICLE_PRESETS[preset].__dict__, **DRY,
                             "r_g": (0.03, -0.02, -0.05), "r_b": (0.01, 0.02, 0.2)})
    ours = VehicleModel(p)
    model = pinocchio_vehicle(p)
    data = model.createData()
    worst = 0.0
    for _ in range(200):
        x = random_state(rng, speed=2.0)
        tau = rng.normal(size=6) * p.mass
        rot = quaternion_to_rotation(x[3:7])
        f_b = rot.T @ np.array([0.0, 0.0, p.buoyancy])
        fext = [pin.Force.Zero(), pin.Force(f_b, np.cross(p.r_b, f_b))]
        ref = pin.aba(model, data, pinocchio_configuration(x), x[7:13], tau, fext)
        worst = max(worst, np.abs(ours.acceleration(x, tau) - ref).max() / np.abs(ref).max())
        # Pinocchio's integration of the free flyer is the kinematics eta_dot = J nu.
        h = 1e-7
        moved = pin.integrate(model, pinocchio_configuration(x), h * x[7:13])
        eta_dot = ours.kinematics(x)
        np.testing.assert_allclose(moved[:3], x[:3] + h * eta_dot[:3], atol=1e-12)
        moved_quat = moved[[6, 3, 4, 5]] * np.sign(moved[6] * x[3])
        np.testing.assert_allclose(moved_quat, x[3:7] + h * eta_dot[3:], atol=1e-12)
    assert worst < 1e-13


def test_rotation_helpers_agree():
    rng = np.random.default_rng(RNG_SEED + 1)
    for _ in range(100):
        quat = random_quaternion(rng)
        rot = quaternion_to_rotation(quat)
        np.testing.assert_allclose(rot @ rot.T, np.eye(3), atol=1e-15)
        assert np.linalg.det(rot) == pytest.approx(1.0, abs=1e-14)
        np.testing.assert_allclose(rotation_to_quaternion(rot), quat * np.sign(quat[0]),
                                   atol=1e-14)
        np.testing.assert_allclose(
            rot, pin.Quaternion(*quat).matrix(), atol=1e-15)  # pin takes (w, x, y, z) here
        rpy = rng.uniform(-math.pi, math.pi, 3)
        np.testing.assert_allclose(rpy_to_rotation(rpy), pin.rpy.rpyToMatrix(rpy), atol=1e-15)


def test_constant_spin_integrates_to_the_exact_rotation():
    p = VehicleParameters(**{**DRY, "inertia": (2.0, 2.0, 2.0), "gravity": 0.0})
    model = VehicleModel(p)
    axis = np.array([1.0, -2.0, 0.5]) / np.linalg.norm([1.0, -2.0, 0.5])
    x = initial_state(nu=np.concatenate([[0.3, 0.0, 0.0], 1.5 * axis]))
    for _ in range(1000):
        x = model.step(x, 1e-3, np.zeros(6))
    # A sphere-like body keeps its spin; the body-frame surge turns into a helix.
    angle = 1.5
    expected = pin.AngleAxis(angle, axis).matrix()
    np.testing.assert_allclose(quaternion_to_rotation(x[3:7]), expected, atol=1e-12)
    assert np.linalg.norm(x[3:7]) == pytest.approx(1.0, abs=1e-15)


# ---------------------------------------------------------------------- restoring
def test_restoring_rights_the_vehicle_and_is_the_gradient_of_the_potential():
    p = vehicle_preset("rexrov")
    model = VehicleModel(p)
    # Upright, only the net buoyancy: g = -(0, 0, B - W, 0, 0, 0).
    np.testing.assert_allclose(model.restoring(np.array([1.0, 0.0, 0.0, 0.0])),
                               [0.0, 0.0, p.weight - p.buoyancy, 0.0, 0.0, 0.0], atol=1e-12)
    # Rolled by phi: the righting moment B (z_b - z_g) sin(phi) opposes the roll.
    phi = 0.3
    quat = rotation_to_quaternion(rpy_to_rotation((phi, 0.0, 0.0)))
    g = model.restoring(quat)
    assert g[3] == pytest.approx(p.buoyancy * 0.3 * math.sin(phi), rel=1e-14)
    assert g[4] == pytest.approx(0.0, abs=1e-12) and g[5] == 0.0
    # g(eta) . nu = d/dt of the potential along eta_dot = J nu.
    rng = np.random.default_rng(RNG_SEED + 2)
    tilted = VehicleModel(VehicleParameters(r_g=(0.05, -0.1, 0.02), r_b=(-0.1, 0.2, 0.3)))
    for _ in range(50):
        x = random_state(rng)
        h = 1e-6
        xp, xm = x.copy(), x.copy()
        eta_dot = tilted.kinematics(x)
        xp[:7] += h * eta_dot
        xm[:7] -= h * eta_dot
        xp[3:7] /= np.linalg.norm(xp[3:7])
        xm[3:7] /= np.linalg.norm(xm[3:7])
        rate = (tilted.potential_energy(xp) - tilted.potential_energy(xm)) / (2 * h)
        power = tilted.restoring(x[3:7]) @ x[7:13]
        assert power == pytest.approx(rate, rel=1e-7, abs=1e-6)


# ---------------------------------------------------------------------- fluid terms
@pytest.mark.parametrize("preset", sorted(VEHICLE_PRESETS))
def test_added_mass_conserves_energy_and_fluid_impulse(preset):
    """No damping, no restoring, no thrust: the Kirchhoff terms are conservative, and
    the rigid momentum plus the fluid impulse is constant in the world frame."""
    p = VehicleParameters(**{**VEHICLE_PRESETS[preset].__dict__, "linear_damping": ZERO6,
                             "quadratic_damping": ZERO6, "gravity": 0.0,
                             "r_g": (0.02, 0.0, -0.04)})
    model = VehicleModel(p)
    rng = np.random.default_rng(RNG_SEED + 3)
    x = random_state(rng, speed=0.5)
    e0 = model.kinetic_energy(x[7:13])
    lin0, ang0 = world_impulse(model, x)
    for _ in range(1000):
        x = model.step(x, 2e-3, np.zeros(6))
    lin, ang = world_impulse(model, x)
    assert abs(model.kinetic_energy(x[7:13]) - e0) <= 1e-10 * e0
    assert np.abs(lin - lin0).max() <= 1e-10 * np.abs(lin0).max()
    assert np.abs(ang - ang0).max() <= 1e-10 * np.abs(ang0).max()
    # Without the added-mass Coriolis terms neither would hold (the test can fail).
    assert np.abs(model.added_mass).max() > 0.1 * np.abs(model.rigid_mass).max()


def test_damping_dissipates_and_is_quadratic_plus_linear():
    model = VehicleModel(vehicle_preset("rexrov"))
    nu = np.array([0.5, -0.2, 0.1, 0.05, -0.3, 0.2])
    d = model.damping(nu)
    p = model.params
    np.testing.assert_allclose(
        d, [(dl + dq * abs(v)) * v for dl, dq, v in zip(p.linear_damping,
                                                         p.quadratic_damping, nu)], rtol=1e-15)
    assert d @ nu > 0.0


def test_current_is_galilean():
    """In a uniform current v_c, the motion relative to the water is that of still
    water: x_c(t) = x_0(t) + v_c t, nu_c = nu_0 + (R^T v_c, 0)."""
    current = np.array([0.4, -0.3, 0.1])
    base = VEHICLE_PRESETS["bluerov2-heavy"].__dict__
    still = VehicleModel(VehicleParameters(**{**base, "r_g": (0.0, 0.01, -0.02)}))
    moving = VehicleModel(VehicleParameters(**{**base, "r_g": (0.0, 0.01, -0.02),
                                               "current": tuple(current)}))
    rng = np.random.default_rng(RNG_SEED + 4)
    x0 = random_state(rng, speed=0.5)
    xc = x0.copy()
    xc[7:10] += quaternion_to_rotation(x0[3:7]).T @ current
    tau = np.array([5.0, -2.0, 1.0, 0.2, -0.1, 0.3])
    h, n = 2e-3, 500
    for _ in range(n):
        x0 = still.step(x0, h, tau)
        xc = moving.step(xc, h, tau)
    np.testing.assert_allclose(xc[:3], x0[:3] + current * h * n, atol=1e-10)
    np.testing.assert_allclose(xc[3:7], x0[3:7], atol=1e-12)
    rel = xc[7:13].copy()
    rel[:3] -= quaternion_to_rotation(xc[3:7]).T @ current
    np.testing.assert_allclose(rel, x0[7:13], atol=1e-11)
    # And a neutral vehicle with linear damping on every axis, left alone, drifts
    # with the water (relative velocity decaying with time constants under 2 s).
    neutral = VehicleModel(VehicleParameters(**{
        **base, "volume": 13.5 / 1000.0, "current": tuple(current),
        "linear_damping": (13.7, 13.7, 33.0, 0.5, 0.8, 0.5)}))
    x = initial_state()
    for _ in range(2000):
        x = neutral.step(x, 1e-2, np.zeros(6))
    world_velocity = quaternion_to_rotation(x[3:7]) @ x[7:10]
    np.testing.assert_allclose(world_velocity, current, atol=1e-6)


def test_initial_state_refuses_a_zero_quaternion():
    with pytest.raises(ValueError) as err:
        initial_state(quaternion=(0.0, 0.0, 0.0, 0.0))
    assert str(err.value) == "vehicle quaternion must be non-zero, got (0.0, 0.0, 0.0, 0.0)"
