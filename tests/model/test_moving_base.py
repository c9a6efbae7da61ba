"""The arm on a moving base and the coupled vehicle-arm system against independent models.

The reference is one Pinocchio multibody tree: a free flyer carrying the vehicle's
rigid body, the arm's three cylinders at the mount. The fluid terms it lacks are
built here independently from its Jacobians: added mass and drag by midpoint strips
along each link, buoyancy as external forces. What cannot be isolated that way (the
added-mass Coriolis terms) is checked by conservation of energy and of momentum plus
fluid impulse, and the fixed-base limit by a vehicle of 1e9 kg.
"""

from __future__ import annotations

import math

import numpy as np
import pinocchio as pin
import pytest

from uvms_cosim.model.arm import ArmModel
from uvms_cosim.model.coupled import VehicleArmSystem
from uvms_cosim.model.moving_base import (
    BaseMotion,
    Mount,
    MovingBaseArm,
    slender_added_mass,
    speed_moments,
    speed_moments_floats,
)
from uvms_cosim.model.parameters import (
    VEHICLE_PRESETS,
    ArmParameters,
    MountParameters,
    VehicleParameters,
)
from uvms_cosim.model.spatial import quaternion_to_rotation, rpy_to_rotation
from uvms_cosim.model.vehicle import VehicleModel, initial_state

RNG_SEED = 20261217
ZERO6 = (0.0,) * 6
RX90 = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]])
AXES = [2, 0, 0]  # each link's axis in its joint frame
SMALL_ARM = dict(l=(0.15, 0.25, 0.25), m=(0.40, 0.35, 0.35), r=(0.02, 0.02, 0.02))
"""A BlueROV2-class arm (1.1 kg in air)."""

CASES = {
    "rexrov": (VEHICLE_PRESETS["rexrov"], ArmParameters(),
               MountParameters(position=(1.0, 0.2, -0.6), rpy=(math.pi, 0.1, 0.3))),
    "bluerov2-heavy": (VEHICLE_PRESETS["bluerov2-heavy"], ArmParameters(**SMALL_ARM),
                       MountParameters(position=(0.2, 0.0, -0.12), rpy=(0.2, -0.3, 0.5))),
}
"""Vehicle, arm and mount per preset; the mounts are deliberately oblique."""


def with_(params, **changes):
    return type(params)(**{**params.__dict__, **changes})


def system(vp: VehicleParameters, ap: ArmParameters, mp: MountParameters) -> VehicleArmSystem:
    return VehicleArmSystem(VehicleModel(vp), MovingBaseArm(ap), Mount(mp))


# ---------------------------------------------------------------------- the reference
def _cylinder(mass: float, length: float, radius: float, axis: int) -> pin.Inertia:
    diag = np.full(3, mass * (3.0 * radius**2 + length**2) / 12.0)
    diag[axis] = mass * radius**2 / 2.0
    com = np.zeros(3)
    com[axis] = length / 2.0
    return pin.Inertia(mass, com, np.diag(diag))


def pinocchio_uvms(vp: VehicleParameters, ap: ArmParameters, mp: MountParameters) -> pin.Model:
    """The vehicle (free flyer, joint 1) and the arm (joints 2-4) as one tree."""
    model = pin.Model()
    model.gravity = pin.Motion(np.array([0.0, 0.0, -ap.gravity, 0.0, 0.0, 0.0]))
    jv = model.addJoint(0, pin.JointModelFreeFlyer(), pin.SE3.Identity(), "vehicle")
    model.appendBodyToJoint(jv, pin.Inertia(vp.mass, np.array(vp.r_g), np.diag(vp.inertia)),
                            pin.SE3.Identity())
    l1, l2, l3 = ap.l
    placements = [pin.SE3(rpy_to_rotation(mp.rpy), np.array(mp.position)),
                  pin.SE3(RX90, np.array([0.0, 0.0, l1])),
                  pin.SE3(np.eye(3), np.array([l2, 0.0, 0.0]))]
    parent = jv
    for k in range(3):
        parent = model.addJoint(parent, pin.JointModelRZ(), placements[k], f"joint{k + 1}")
        model.appendBodyToJoint(parent, _cylinder(ap.m[k], ap.l[k], ap.r[k], AXES[k]),
                                pin.SE3.Identity())
    return model


def pinocchio_state(x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(configuration, velocity) of the tree for our state (p, q, nu, q_arm, dq_arm)."""
    return (np.concatenate([x[:3], x[[4, 5, 6, 3]], x[13:16]]),
            np.concatenate([x[7:13], x[16:19]]))


def random_system_state(rng: np.random.Generator, speed: float = 1.0) -> np.ndarray:
    quat = rng.normal(size=4)
    return np.concatenate([
        initial_state(rng.normal(size=3), quat, speed * rng.normal(size=6) * 0.5),
        rng.uniform(-math.pi, math.pi, 3), speed * rng.uniform(-2.0, 2.0, 3)])


def strip_added_mass(per_length: float, length: float, axis: int, n: int = 3):
    """The added-mass matrix of a link, the integral of |v_n|^2 along it by n-point
    Gauss-Legendre (exact: |v_n|^2 is quadratic along the link)."""
    e = np.zeros(3)
    e[axis] = 1.0
    normal = np.eye(3) - np.outer(e, e)
    out = np.zeros((6, 6))
    nodes, weights = np.polynomial.legendre.leggauss(n)
    for node, weight in zip(nodes, weights):
        s, ds = 0.5 * length * (node + 1.0), 0.5 * length * weight
        # Point velocity v + w x (s e) = [I, -S(s e)] twist, then its normal part.
        g = np.hstack([np.eye(3), -pin.skew(s * e)])
        out += per_length * ds * g.T @ normal @ g
    return out


def strip_drag_wrench(k_per_length: float, length: float, axis: int, twist, n: int = 2000):
    """Drag density k |v_n| v_n summed over midpoint strips, about the link origin."""
    e = np.zeros(3)
    e[axis] = 1.0
    s = (np.arange(n) + 0.5) * (length / n)
    points = s[:, None] * e[None, :]
    v = twist[:3][None, :] + np.cross(twist[3:][None, :], points)
    v_n = v - (v @ e)[:, None] * e[None, :]
    f = k_per_length * np.linalg.norm(v_n, axis=1)[:, None] * v_n * (length / n)
    return np.concatenate([f.sum(axis=0), np.cross(points, f).sum(axis=0)])


class Reference:
    """Pinocchio's tree plus the strip-integrated fluid terms of the arm and the
    vehicle's published added mass, damping and buoyancy."""

    def __init__(self, vp, ap, mp):
        self.vp, self.ap = vp, ap
        self.model = pinocchio_uvms(vp, ap, mp)
        self.data = self.model.createData()
        hydro = ap.hydrodynamics
        self.link_added = [
            strip_added_mass(ap.Ca * ap.rho * math.pi * r * r if hydro else 0.0, length, axis)
            for r, length, axis in zip(ap.r, ap.l, AXES)]

    def local_jacobians(self, qp):
        model, data = self.model, self.data
        pin.computeJointJacobians(model, data, qp)
        return [pin.getJointJacobian(model, data, j, pin.LOCAL) for j in (2, 3, 4)]

    def mass_matrix(self, qp):
        m = pin.crba(self.model, self.data, qp)
        m = np.triu(m) + np.triu(m, 1).T
        m[:6, :6] += np.diag(self.vp.added_mass)
        for jac, added in zip(self.local_jacobians(qp), self.link_added):
            m += jac.T @ added @ jac
        return m

    def weight_minus_buoyancy(self, qp):
        """Generalized gravity minus buoyancy, (9,)."""
        model, data = self.model, self.data
        pin.forwardKinematics(model, data, qp)
        up = np.array([0.0, 0.0, 1.0])
        fext = [pin.Force.Zero() for _ in range(model.njoints)]
        f_v = data.oMi[1].rotation.T @ up * self.vp.buoyancy
        fext[1] = pin.Force(f_v, np.cross(self.vp.r_b, f_v))
        ap = self.ap
        if ap.hydrodynamics:
            for k, j in enumerate((2, 3, 4)):
                lift = ap.rho * math.pi * ap.r[k] ** 2 * ap.l[k] * ap.gravity
                f = data.oMi[j].rotation.T @ up * lift
                com = np.zeros(3)
                com[AXES[k]] = ap.l[k] / 2.0
                fext[j] = pin.Force(f, np.cross(com, f))
        zero = np.zeros(model.nv)
        return pin.rnea(model, data, qp, zero, zero, fext).copy()

    def drag(self, qp, vp_):
        """Generalized drag of the arm's links and the vehicle's damping, (9,)."""
        model, data = self.model, self.data
        pin.forwardKinematics(model, data, qp, vp_)
        ap, veh = self.ap, self.vp
        nu = vp_[:6]
        out = np.zeros(model.nv)
        out[:6] = (np.array(veh.linear_damping) + np.array(veh.quadratic_damping)
                   * np.abs(nu)) * nu
        for k, jac in enumerate(self.local_jacobians(qp)):
            twist = data.v[2 + k].vector
            wrench = strip_drag_wrench(ap.rho * ap.Cd * ap.r[k], ap.l[k], AXES[k], twist)
            out += jac.T @ wrench
        return out


# ---------------------------------------------------------------------- building blocks
def test_speed_moments_match_fine_quadrature():
    rng = np.random.default_rng(RNG_SEED)
    length = 0.8
    x, w = np.polynomial.legendre.leggauss(20)
    nodes = list(zip(0.5 * length * (x + 1.0), 0.5 * length * w))
    fine = (np.arange(200000) + 0.5) * (length / 200000)
    cases = [rng.normal(size=(2, 3)) for _ in range(40)]
    # The zero of |a + b s| inside the link, far outside it, and b = 0.
    cases += [np.array([[0.3, 0.0, 0.0], [-1.0, 0.0, 0.0]]),
              np.array([[50.0, 1.0, 0.0], [0.1, -0.2, 0.0]]),
              np.array([[0.2, -0.1, 0.4], [0.0, 0.0, 0.0]])]
    for a, b in cases:
        speed = np.linalg.norm(a[None, :] + fine[:, None] * b[None, :], axis=1)
        expected = [np.sum(speed * fine**k) * (length / 200000) for k in range(3)]
        np.testing.assert_allclose(speed_moments(a, b, length, nodes), expected, rtol=1e-9)


def test_slender_added_mass_is_the_strip_energy():
    for axis in (0, 2):
        e = np.zeros(3)
        e[axis] = 1.0
        np.testing.assert_allclose(slender_added_mass(3.7, 0.9, e),
                                   strip_added_mass(3.7, 0.9, axis), rtol=1e-14, atol=1e-14)


@pytest.mark.parametrize("hydrodynamics", [False, True], ids=["dry", "wet"])
def test_at_rest_and_upright_it_is_the_fixed_base_arm(hydrodynamics):
    """Base still and upright, no current: the same M, C, D and g as ``arm.py``."""
    p = ArmParameters(hydrodynamics=hydrodynamics)
    fixed, moving = ArmModel(p), MovingBaseArm(p)
    base = BaseMotion(np.zeros(6), np.array([0.0, 0.0, -p.gravity]), np.zeros(3))
    rng = np.random.default_rng(RNG_SEED + 1)
    worst = 0.0
    for _ in range(200):
        q, dq = rng.uniform(-math.pi, math.pi, 3), rng.uniform(-3.0, 3.0, 3)
        tau = rng.uniform(-20.0, 20.0, 3)
        np.testing.assert_allclose(moving.mass_matrix(q), fixed.mass_matrix(q), atol=1e-14)
        ref = fixed.forward_dynamics(q, dq, tau)
        ours = moving.forward_dynamics(q, dq, tau, base, np.zeros(6))
        worst = max(worst, np.abs(ours - ref).max() / np.abs(ref).max())
        np.testing.assert_allclose(moving.end_effector(q), fixed.end_effector(q), atol=1e-15)
    assert worst < 1e-12
    # Held still, the arm presses on the mount with its wet weight and nothing else.
    q = np.array([0.4, 0.7, -1.1])
    held, _ = moving.inverse_dynamics(q, np.zeros(3), np.zeros(3), base, np.zeros(6))
    wrench = moving.interaction_wrench(q, np.zeros(3), np.zeros(3), base, np.zeros(6))
    wet = sum(m - (p.rho * math.pi * r * r * length if hydrodynamics else 0.0)
              for m, r, length in zip(p.m, p.r, p.l))
    np.testing.assert_allclose(wrench[:3], [0.0, 0.0, -wet * p.gravity], atol=1e-12)
    np.testing.assert_allclose(held, fixed.gravity(q), atol=1e-12)


def test_apparent_inertia_and_bias_predict_the_interaction():
    """-(Lambda A0 + b) is the wrench of the arm driven by any base motion: the inverse
    dynamics at the joint accelerations it implies give it, and the torques back."""
    p = ArmParameters()
    arm = MovingBaseArm(p)
    rng = np.random.default_rng(RNG_SEED + 7)
    for _ in range(50):
        down = rng.normal(size=3)
        base = BaseMotion(rng.normal(size=6), p.gravity * down / np.linalg.norm(down),
                          rng.normal(size=3) * 0.5)
        q, dq = rng.uniform(-math.pi, math.pi, 3), rng.uniform(-2.0, 2.0, 3)
        tau, acc0 = rng.normal(size=3) * 20.0, rng.normal(size=6)
        lam, bias = arm.apparent_inertia(q, dq, tau, base)
        ddq = arm.forward_dynamics(q, dq, tau, base, acc0)
        np.testing.assert_allclose(arm.mount_dynamics(q, dq, tau, base).joint_acceleration(acc0),
                                   ddq, rtol=1e-12, atol=1e-12)
        torques, wrench = arm.inverse_dynamics(q, dq, ddq, base, acc0)
        np.testing.assert_allclose(torques, tau, rtol=1e-12, atol=1e-11)
        np.testing.assert_allclose(wrench, lam @ acc0 + bias, rtol=1e-12, atol=1e-10)
        np.testing.assert_allclose(arm.interaction_wrench(q, dq, ddq, base, acc0), -wrench)
        # Joint 1 turns about z0 at frame 0's origin: the moment of the base on the arm
        # about z0 is the joint-1 torque, so the vehicle feels the motor's reaction.
        assert wrench[5] == pytest.approx(tau[0], rel=1e-12, abs=1e-12)
        # Lambda is an inertia: symmetric, positive semi-definite, and lighter than the
        # arm with its joints locked (H_aa).
        assert np.array_equal(lam, lam.T)
        locked = arm.system_mass_matrix(q)[:6, :6]
        assert np.linalg.eigvalsh(lam).min() > -1e-12
        assert np.linalg.eigvalsh(locked - lam).min() > -1e-12


# ---------------------------------------------------------------------- against the tree
@pytest.mark.parametrize("case", sorted(CASES))
def test_dry_coupled_system_matches_pinocchio(case):
    vp, ap, mp = CASES[case]
    vp = with_(vp, added_mass=ZERO6, linear_damping=ZERO6, quadratic_damping=ZERO6,
               r_g=(0.02, -0.01, -0.03))
    ap = with_(ap, hydrodynamics=False)
    ours, ref = system(vp, ap, mp), Reference(vp, ap, mp)
    model, data = ref.model, ref.data
    rng = np.random.default_rng(RNG_SEED + 2)
    worst_acc = worst_wrench = 0.0
    for _ in range(100):
        x = random_system_state(rng)
        tau_t = rng.normal(size=6) * vp.mass
        tau_j = rng.normal(size=3) * 5.0 * sum(ap.m)
        nu_dot, ddq, wrench = ours.accelerations(x, tau_t, tau_j)
        qp, vq = pinocchio_state(x)
        rot = quaternion_to_rotation(x[3:7])
        f_b = rot.T @ np.array([0.0, 0.0, vp.buoyancy])
        fext = [pin.Force.Zero() for _ in range(model.njoints)]
        fext[1] = pin.Force(f_b, np.cross(vp.r_b, f_b))
        tau = np.concatenate([tau_t, tau_j])
        acc = pin.aba(model, data, qp, vq, tau, fext).copy()
        worst_acc = max(worst_acc, np.abs(np.concatenate([nu_dot, ddq]) - acc).max()
                        / np.abs(acc).max())
        # The wrench across joint 1 (parent on child), in the world about its origin,
        # is minus the arm's wrench on the vehicle.
        pin.rnea(model, data, qp, vq, acc, fext)
        pin.forwardKinematics(model, data, qp)  # rnea leaves oMi as it was
        across = data.oMi[2].act(data.f[2]).vector
        r0, o0 = ours.mount.world_pose(x[:13])
        f_w = r0 @ wrench[:3]
        on_vehicle = np.concatenate([f_w, r0 @ wrench[3:] + np.cross(o0, f_w)])
        worst_wrench = max(worst_wrench, np.abs(on_vehicle + across).max()
                           / np.abs(across).max())
        # The end effector in the world, against the tree's frame chain.
        ee = data.oMi[4].rotation @ np.array([ap.l[2], 0.0, 0.0]) + data.oMi[4].translation
        np.testing.assert_allclose(ours.end_effector_world(x), ee, atol=1e-12)
    assert worst_acc < 1e-12
    assert worst_wrench < 1e-12


@pytest.mark.parametrize("case", sorted(CASES))
def test_wet_coupled_system_matches_strip_model(case):
    """Inertia (rigid + added), weight minus buoyancy, and drag, each isolated."""
    vp, ap, mp = CASES[case]
    vp = with_(vp, r_g=(0.01, 0.02, -0.02))
    ours, ref = system(vp, ap, mp), Reference(vp, ap, mp)
    no_drag = system(with_(vp, linear_damping=ZERO6, quadratic_damping=ZERO6),
                     with_(ap, Cd=0.0), mp)
    rng = np.random.default_rng(RNG_SEED + 3)
    worst = {"inertia": 0.0, "restoring": 0.0, "drag": 0.0}
    for _ in range(10):
        x = random_system_state(rng)
        qp, vq = pinocchio_state(x)
        m_ref = ref.mass_matrix(qp)
        tau_t, tau_j = rng.normal(size=6) * vp.mass, rng.normal(size=3) * sum(ap.m)
        # The accelerations are affine in the inputs: their slopes are M^-1.
        base = np.concatenate(ours.accelerations(x, tau_t, tau_j)[:2])
        slopes = np.empty((9, 9))
        for j in range(9):
            unit = np.zeros(9)
            unit[j] = 1.0
            moved = ours.accelerations(x, tau_t + unit[:6], tau_j + unit[6:])
            slopes[:, j] = np.concatenate(moved[:2]) - base
        inverse = np.linalg.inv(m_ref)
        worst["inertia"] = max(worst["inertia"],
                               np.abs(slopes - inverse).max() / np.abs(inverse).max())
        # At rest: only weight, buoyancy and the inputs.
        still = x.copy()
        still[7:13] = 0.0
        still[16:19] = 0.0
        acc = np.concatenate(ours.accelerations(still, tau_t, tau_j)[:2])
        expected = np.linalg.solve(m_ref, np.concatenate([tau_t, tau_j])
                                   - ref.weight_minus_buoyancy(qp))
        worst["restoring"] = max(worst["restoring"],
                                 np.abs(acc - expected).max() / np.abs(expected).max())
        # Moving: drag is the difference to the same system without it.
        diff = base - np.concatenate(no_drag.accelerations(x, tau_t, tau_j)[:2])
        expected = -np.linalg.solve(m_ref, ref.drag(qp, vq))
        worst["drag"] = max(worst["drag"], np.abs(diff - expected).max()
                            / np.abs(expected).max())
    # Added mass by exact quadrature; drag by midpoint strips, ~1e-6 with its kink.
    assert worst["inertia"] < 1e-11
    assert worst["restoring"] < 1e-11
    assert worst["drag"] < 1e-5


# ---------------------------------------------------------------------- invariants
def tree_momentum(ref: Reference, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Rigid linear and angular momentum (about the world origin) of the whole tree."""
    qp, vq = pinocchio_state(x)
    model, data = ref.model, ref.data
    pin.forwardKinematics(model, data, qp, vq)
    total = pin.Force.Zero()
    for j in range(1, model.njoints):
        total += data.oMi[j].act(model.inertias[j] * data.v[j])
    return total.linear.copy(), total.angular.copy()


def fluid_impulse(ref: Reference, ours: VehicleArmSystem, x: np.ndarray):
    """Linear and angular impulse (about the world origin) of the carried water."""
    qp, vq = pinocchio_state(x)
    model, data = ref.model, ref.data
    pin.forwardKinematics(model, data, qp, vq)
    total = pin.Force.Zero()
    added = [ours.vehicle.added_mass, *ref.link_added]
    for j, m_a in zip(range(1, 5), added):
        total += data.oMi[j].act(pin.Force(m_a @ data.v[j].vector))
    return total.linear.copy(), total.angular.copy()


def pd_torques(x: np.ndarray, t: float, gain: float) -> np.ndarray:
    """Joint torques that move the arm through a swing: forces internal to the system."""
    target = np.array([math.sin(2.0 * t), 1.0 + 0.5 * math.cos(3.0 * t), -0.5 * math.sin(t)])
    return gain * (target - x[13:16]) - 0.1 * gain * x[16:19]


@pytest.mark.parametrize("case", sorted(CASES))
def test_dry_momentum_is_conserved(case):
    """No fluid, no gravity, no thrust, motors swinging the arm: the vehicle and the arm
    exchange momentum and conserve its sum (the arm's own momentum sets the scale)."""
    vp, ap, mp = CASES[case]
    vp = with_(vp, added_mass=ZERO6, linear_damping=ZERO6, quadratic_damping=ZERO6,
               gravity=0.0, volume=0.0)
    ap = with_(ap, hydrodynamics=False, gravity=0.0)
    ours, ref = system(vp, ap, mp), Reference(vp, ap, mp)
    x = np.concatenate([initial_state(), [0.0, 1.0, 0.0], np.zeros(3)])
    gain = 2.0 * sum(ap.m) * sum(ap.l) ** 2
    lin0, ang0 = tree_momentum(ref, x)
    drift_lin = drift_ang = arm_lin = arm_ang = 0.0
    h = 2e-3
    for n in range(250):
        x = ours.step(x, h, np.zeros(6), pd_torques(x, n * h, gain))
        lin, ang = tree_momentum(ref, x)
        drift_lin = max(drift_lin, np.abs(lin - lin0).max())
        drift_ang = max(drift_ang, np.abs(ang - ang0).max())
        vehicle_only = x.copy()
        vehicle_only[16:19] = 0.0
        arm_lin = max(arm_lin, np.abs(lin - tree_momentum(ref, vehicle_only)[0]).max())
        arm_ang = max(arm_ang, np.abs(ang - tree_momentum(ref, vehicle_only)[1]).max())
    # The vehicle really moved, and the sum stayed put.
    assert np.linalg.norm(x[:3]) > 1e-4 and arm_lin > 0.0
    assert drift_lin <= 1e-9 * arm_lin
    assert drift_ang <= 1e-9 * arm_ang


@pytest.mark.parametrize("case", sorted(CASES))
def test_added_mass_conserves_momentum_plus_fluid_impulse_and_energy(case):
    """No drag, no gravity: rigid momentum plus the fluid impulse of every body is
    constant, and with the motors off so is the kinetic energy (added mass included).
    With the motors swinging the arm, RK4 conserves the impulse only to its order: the
    drift must fall 16-fold when the step is halved (a missing or wrong term would
    leave a drift that does not fall)."""
    vp, ap, mp = CASES[case]
    vp = with_(vp, linear_damping=ZERO6, quadratic_damping=ZERO6, gravity=0.0, volume=0.0,
               r_g=(0.01, 0.0, -0.02))
    ap = with_(ap, Cd=0.0, gravity=0.0)
    ours, ref = system(vp, ap, mp), Reference(vp, ap, mp)
    gain = 2.0 * sum(ap.m) * sum(ap.l) ** 2

    def total(x):
        rigid, fluid = tree_momentum(ref, x), fluid_impulse(ref, ours, x)
        return np.concatenate([rigid[0] + fluid[0], rigid[1] + fluid[1]])

    def energy(x):
        qp, vq = pinocchio_state(x)
        kinetic = pin.computeKineticEnergy(ref.model, ref.data, qp, vq)
        added = [ours.vehicle.added_mass, *ref.link_added]
        return kinetic + sum(0.5 * ref.data.v[j].vector @ m_a @ ref.data.v[j].vector
                             for j, m_a in zip(range(1, 5), added))

    start = random_system_state(np.random.default_rng(RNG_SEED + 4), speed=0.5)
    p0, e0 = total(start), energy(start)
    scale = np.abs(p0).max()
    x = start
    for _ in range(50):
        x = ours.step(x, 2e-3, np.zeros(6), np.zeros(3))
    assert np.abs(total(x) - p0).max() <= 1e-12 * scale
    assert abs(energy(x) - e0) <= 1e-11 * e0
    drift = []
    for h in (2e-3, 1e-3):
        x = start
        for n in range(round(0.1 / h)):
            x = ours.step(x, h, np.zeros(6), pd_torques(x, n * h, gain))
        drift.append(np.abs(total(x) - p0).max() / scale)
    assert drift[1] < 1e-9
    assert 12.0 < drift[0] / drift[1] < 20.0


def test_neutral_bodies_conserve_energy_under_gravity():
    """Every body neutral with buoyancy at its centre of gravity, no drag, motors off:
    the restoring forces cancel and the kinetic energy (added mass included) stays."""
    ap = ArmParameters(m=tuple(1025.0 * math.pi * 0.05**2 * length for length in (1.0,) * 3),
                       r=(0.05, 0.05, 0.05), Cd=0.0)
    vp = with_(VEHICLE_PRESETS["rexrov"], linear_damping=ZERO6, quadratic_damping=ZERO6,
               r_b=(0.0, 0.0, 0.0), volume=1862.87 / 1028.0)
    mp = CASES["rexrov"][2]
    ours, ref = system(vp, ap, mp), Reference(vp, ap, mp)
    rng = np.random.default_rng(RNG_SEED + 5)
    x = random_system_state(rng, speed=0.5)

    def energy(x):
        qp, vq = pinocchio_state(x)
        kinetic = pin.computeKineticEnergy(ref.model, ref.data, qp, vq)
        added = [ours.vehicle.added_mass, *ref.link_added]
        return kinetic + sum(0.5 * ref.data.v[j].vector @ m_a @ ref.data.v[j].vector
                             for j, m_a in zip(range(1, 5), added))

    e0 = energy(x)
    for _ in range(150):
        x = ours.step(x, 2e-3, np.zeros(6), np.zeros(3))
    assert abs(energy(x) - e0) <= 1e-10 * e0


def test_current_is_galilean_for_the_coupled_system():
    vp, ap, mp = CASES["bluerov2-heavy"]
    current = np.array([0.3, 0.2, -0.1])
    still = system(vp, ap, mp)
    moving = system(with_(vp, current=tuple(current)), ap, mp)
    rng = np.random.default_rng(RNG_SEED + 6)
    x0 = random_system_state(rng, speed=0.5)
    xc = x0.copy()
    xc[7:10] += quaternion_to_rotation(x0[3:7]).T @ current
    tau_t, tau_j = np.array([2.0, -1.0, 0.5, 0.1, 0.0, -0.1]), np.array([0.3, -0.2, 0.1])
    h, n = 2e-3, 100
    for _ in range(n):
        x0 = still.step(x0, h, tau_t, tau_j)
        xc = moving.step(xc, h, tau_t, tau_j)
    np.testing.assert_allclose(xc[:3], x0[:3] + current * h * n, atol=1e-12)
    np.testing.assert_allclose(xc[3:7], x0[3:7], atol=1e-12)
    np.testing.assert_allclose(xc[13:], x0[13:], atol=1e-11)
    # The current does act on the arm: at one state, its accelerations differ.
    assert not np.allclose(moving.accelerations(xc, tau_t, tau_j)[1],
                           still.accelerations(xc, tau_t, tau_j)[1])


def test_heavy_vehicle_is_the_fixed_base_arm():
    """A neutral vehicle of 1e9 kg and 1e9 kg m^2 hardly moves: the arm on it follows
    the fixed-base arm of ``arm.py`` (hydrodynamics on) under the same torques."""
    ap = ArmParameters()
    vp = VehicleParameters(mass=1e9, inertia=(1e9, 1e9, 1e9), r_b=(0.0, 0.0, 0.0),
                           volume=1e9 / 1028.0, added_mass=ZERO6, linear_damping=ZERO6,
                           quadratic_damping=ZERO6)
    heavy = system(vp, ap, MountParameters())
    fixed = ArmModel(ap)
    tau = np.array([20.0, 15.0, 5.0])
    x = np.concatenate([initial_state(), [0.0, 1.0, 0.0], np.zeros(3)])
    q, dq = np.array([0.0, 1.0, 0.0]), np.zeros(3)
    h = 2e-3

    def f(q, dq):
        return dq, fixed.forward_dynamics(q, dq, tau)

    worst = 0.0
    for _ in range(250):
        x = heavy.step(x, h, np.zeros(6), tau)
        k1 = f(q, dq)
        k2 = f(q + 0.5 * h * k1[0], dq + 0.5 * h * k1[1])
        k3 = f(q + 0.5 * h * k2[0], dq + 0.5 * h * k2[1])
        k4 = f(q + h * k3[0], dq + h * k3[1])
        q = q + h / 6.0 * (k1[0] + 2.0 * (k2[0] + k3[0]) + k4[0])
        dq = dq + h / 6.0 * (k1[1] + 2.0 * (k2[1] + k3[1]) + k4[1])
        worst = max(worst, np.abs(x[13:16] - q).max())
    assert np.abs(q - [0.0, 1.0, 0.0]).max() > 0.5  # the arm swung
    assert worst < 1e-7  # 2.8e-8 measured; it scales as 1 / (vehicle mass)


@pytest.mark.parametrize("case", sorted(CASES))
def test_momentum_is_the_multibody_trees(case):
    """The world momentum of VehicleArmSystem.momentum equals Pinocchio's of the tree
    (rigid bodies only), at random states, and the arm's share is its links' alone."""
    vp, ap, mp = CASES[case]
    vp = with_(vp, added_mass=ZERO6, linear_damping=ZERO6, quadratic_damping=ZERO6)
    ap = with_(ap, hydrodynamics=False)
    ours, ref = system(vp, ap, mp), Reference(vp, ap, mp)
    rng = np.random.default_rng(RNG_SEED)
    for _ in range(5):
        x = np.concatenate([initial_state(rng.normal(size=3), rng.normal(size=4),
                                          rng.normal(size=6)), rng.normal(size=6)])
        lin, ang, arm_lin, arm_ang = ours.momentum(x)
        lin_ref, ang_ref = tree_momentum(ref, x)
        scale = np.abs(lin_ref).max() + np.abs(ang_ref).max()
        assert np.abs(lin - lin_ref).max() <= 1e-13 * scale
        assert np.abs(ang - ang_ref).max() <= 1e-13 * scale
        # With the vehicle's own mass nearly zero, what remains is the arm's.
        light = system(with_(vp, mass=1e-12, inertia=(1e-12,) * 3), ap, mp)
        lin_l, ang_l, _, _ = light.momentum(x)
        np.testing.assert_allclose(lin_l, arm_lin, rtol=1e-9, atol=1e-9)
        np.testing.assert_allclose(ang_l, arm_ang, rtol=1e-9, atol=1e-9)


@pytest.mark.parametrize("hydrodynamics", [True, False])
def test_float_recursion_is_the_inverse_dynamics(hydrodynamics):
    """MovingBaseArm.bias (the plant's hot path, on floats) equals inverse_dynamics at
    ddq = 0, at random states that take both branches of the drag integrals."""
    rng = np.random.default_rng(RNG_SEED)
    for ap in (ArmParameters(hydrodynamics=hydrodynamics),
               ArmParameters(**SMALL_ARM, hydrodynamics=hydrodynamics)):
        arm = MovingBaseArm(ap)
        for k in range(60):
            q, dq = rng.normal(size=3), rng.normal(size=3) * (3.0 if k % 2 else 1e-3)
            base = BaseMotion(rng.normal(size=6), rng.normal(size=3) * 5.0, rng.normal(size=3))
            acc = rng.normal(size=6)
            tau, wrench = arm.inverse_dynamics(q, dq, np.zeros(3), base, acc)
            got_tau, got_wrench = arm.bias(q, dq, base, acc)
            scale = np.abs(np.concatenate([tau, wrench])).max()
            assert np.abs(np.array(got_tau) - tau).max() <= 1e-13 * scale
            assert np.abs(np.array(got_wrench) - wrench).max() <= 1e-13 * scale


def test_float_speed_moments_take_the_same_branches():
    nodes = [(0.5 * (x + 1.0), 0.5 * w) for x, w in zip(*np.polynomial.legendre.leggauss(20))]
    cases = [((0.3, 0.0, 0.1), (0.0, 0.0, 0.0)),  # uniform speed
             ((0.3, -0.2, 0.0), (-0.5, 0.4, 0.0)),  # closest approach on the link
             ((5.0, 0.0, 0.0), (0.01, 0.02, 0.0)),  # far away: quadrature
             ((0.0, 0.0, 0.0), (1.0, 0.0, 0.0))]  # zero at the root
    for a, b in cases:
        np.testing.assert_allclose(speed_moments_floats(a, b, 1.0, nodes),
                                   speed_moments(np.array(a), np.array(b), 1.0, nodes),
                                   rtol=1e-14, atol=1e-16)


@pytest.mark.parametrize("hydrodynamics", [True, False])
def test_float_mount_inertia_is_the_system_mass_matrix(hydrodynamics):
    """MovingBaseArm.mount_inertia_terms (the mount interface's hot path, on floats)
    gives the blocks of system_mass_matrix at random configurations."""
    rng = np.random.default_rng(RNG_SEED + 11)
    for ap in (ArmParameters(hydrodynamics=hydrodynamics),
               ArmParameters(**SMALL_ARM, hydrodynamics=hydrodynamics)):
        arm = MovingBaseArm(ap)
        for _ in range(60):
            q = rng.uniform(-math.pi, math.pi, 3)
            full = arm.system_mass_matrix(q)
            h_aa, columns, h_qq = arm.mount_inertia_terms(q.tolist())
            scale = np.abs(full).max()
            assert np.abs(np.array(h_aa) - full[:6, :6]).max() <= 1e-12 * scale
            assert np.abs(np.array(columns).T - full[:6, 6:]).max() <= 1e-12 * scale
            assert np.abs(np.array(h_qq) - full[6:, 6:]).max() <= 1e-12 * scale


@pytest.mark.parametrize("hydrodynamics", [True, False])
def test_float_recursion_in_still_water_is_the_inverse_dynamics(hydrodynamics):
    """Without current the float recursion takes its still-water branch (rigid and
    added mass as one inertia); it still equals inverse_dynamics."""
    rng = np.random.default_rng(RNG_SEED + 13)
    arms = [MovingBaseArm(ArmParameters(**size, hydrodynamics=hydrodynamics))
            for size in ({}, SMALL_ARM)]
    worst = 0.0
    for k in range(120):
        arm, rate = arms[k % 2], 3.0 if k % 4 < 2 else 1e-3
        q, dq, twist, down, acc = (rng.normal(size=n) for n in (3, 3, 6, 3, 6))
        still = BaseMotion(twist, 5.0 * down, np.zeros(3))
        ref = np.concatenate(arm.inverse_dynamics(q, rate * dq, np.zeros(3), still, acc))
        got = np.concatenate(arm.bias(q, rate * dq, still, acc))
        worst = max(worst, float(np.abs(got - ref).max() / np.abs(ref).max()))
    assert worst <= 1e-13
