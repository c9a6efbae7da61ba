"""The arm's dynamics against physical properties and independent computations.

The independent reference is a brute-force 3-D strip model written here from the DH
rows of the model description: the points of each link are placed by the DH chain,
their velocities and Jacobians are taken by central finite differences, and the
added-mass energy, the drag and the potential are integrated strip by strip. The dry
arm is also compared with Pinocchio.
"""

from __future__ import annotations

import math

import numpy as np
import pinocchio as pin
import pytest

from uvms_cosim.model.arm import ArmModel, end_effector_position
from uvms_cosim.model.parameters import ArmParameters

RNG_SEED = 20240611
FD_EPS = 1e-6

# Poses near the kinematic singularities: arm straight up or down (joint 1 sees only
# the axial inertias), fully folded, and nearly so.
SPECIAL_POSES = [
    (0.0, 0.0, 0.0),
    (0.4, math.pi / 2, 0.0),
    (-1.0, -math.pi / 2, 0.0),
    (0.0, math.pi / 2 - 1e-9, 1e-9),
    (2.0, 0.3, math.pi),
    (0.0, math.pi / 2, math.pi),
    (1.0, -0.7, math.pi - 1e-8),
    (0.0, 0.0, 1e-12),
]


# ---------------------------------------------------------------------- references
def _dh(a: float, alpha: float, d: float, theta: np.ndarray) -> np.ndarray:
    """Homogeneous DH transforms Rz(theta) Tz(d) Tx(a) Rx(alpha), (n, 4, 4)."""
    ct, st = np.cos(theta), np.sin(theta)
    ca, sa = math.cos(alpha), math.sin(alpha)
    t = np.zeros((theta.shape[0], 4, 4))
    t[:, 0, 0], t[:, 0, 1], t[:, 0, 2], t[:, 0, 3] = ct, -st * ca, st * sa, a * ct
    t[:, 1, 0], t[:, 1, 1], t[:, 1, 2], t[:, 1, 3] = st, ct * ca, -ct * sa, a * st
    t[:, 2, 1], t[:, 2, 2], t[:, 2, 3] = sa, ca, d
    t[:, 3, 3] = 1.0
    return t


def frame_origins(q: np.ndarray, lengths) -> np.ndarray:
    """Origins of DH frames 0..3 for joint angles q.

    Parameters
    ----------
    q : (n, 3) or (3,) joint angles, rad.
    lengths : (l1, l2, l3), m.

    Returns
    -------
    (n, 4, 3) array; frame i's origin is the far end of link i, frame 3's the end
    effector.
    """
    q = np.atleast_2d(np.asarray(q, dtype=float))
    l1, l2, l3 = lengths
    rows = [(0.0, math.pi / 2, l1), (l2, 0.0, 0.0), (l3, 0.0, 0.0)]
    t = np.broadcast_to(np.eye(4), (q.shape[0], 4, 4))
    out = [t[:, :3, 3]]
    for k, (a, alpha, d) in enumerate(rows):
        t = t @ _dh(a, alpha, d, q[:, k])
        out.append(t[:, :3, 3])
    return np.stack(out, axis=1)


def link_points(q: np.ndarray, lengths, fractions: np.ndarray) -> np.ndarray:
    """Points at the given fractions of each link's length, (n, 3 links, m, 3).

    Each DH row has either a = 0 or d = 0, so every link is the straight segment from
    the origin of frame i-1 to that of frame i.
    """
    o = frame_origins(q, lengths)
    start, end = o[:, :-1, None, :], o[:, 1:, None, :]
    return start + fractions[None, None, :, None] * (end - start)


def link_directions(q: np.ndarray, lengths) -> np.ndarray:
    """Unit vectors along the links, (n, 3, 3)."""
    o = frame_origins(q, lengths)
    return (o[:, 1:] - o[:, :-1]) / np.asarray(lengths, dtype=float)[None, :, None]


def strip_kinematics(q: np.ndarray, dq: np.ndarray, lengths, fractions: np.ndarray):
    """Normal velocities and point Jacobians of the strips, by central differences.

    Returns
    -------
    v_n : (n, 3 links, m, 3) velocity normal to the link, m/s.
    jac : (3 joints, n, 3 links, m, 3) d(point)/dq_j, m/rad.
    """
    q, dq = np.atleast_2d(q), np.atleast_2d(dq)
    # Differences along the unit direction of dq, scaled back: accurate at any speed.
    speed = np.linalg.norm(dq, axis=1)
    unit = dq / np.where(speed > 0.0, speed, 1.0)[:, None]
    v = (
        link_points(q + FD_EPS * unit, lengths, fractions)
        - link_points(q - FD_EPS * unit, lengths, fractions)
    ) / (2.0 * FD_EPS)
    v *= speed[:, None, None, None]
    t = link_directions(q, lengths)[:, :, None, :]
    v_n = v - np.sum(v * t, axis=-1, keepdims=True) * t
    jac = []
    for j in range(3):
        e = np.zeros(3)
        e[j] = FD_EPS
        jac.append(
            (link_points(q + e, lengths, fractions) - link_points(q - e, lengths, fractions))
            / (2.0 * FD_EPS)
        )
    return v_n, np.stack(jac)


def midpoint_rule(n: int) -> tuple[np.ndarray, np.ndarray]:
    """Fractions and weights (summing to 1) of n midpoint strips on [0, 1]."""
    return (np.arange(n) + 0.5) / n, np.full(n, 1.0 / n)


def gauss_rule(n: int) -> tuple[np.ndarray, np.ndarray]:
    """Fractions and weights (summing to 1) of n Gauss-Legendre nodes on [0, 1]."""
    x, w = np.polynomial.legendre.leggauss(n)
    return 0.5 * (x + 1.0), 0.5 * w


def strip_added_mass_energy(q, dq, p: ArmParameters, rule) -> np.ndarray:
    """Kinetic energy of the transverse added mass, 1/2 sum of Ca rho pi r^2 |v_n|^2 ds.

    Parameters
    ----------
    q, dq : (n, 3) states.
    p : arm parameters (lengths, radii, rho, Ca).
    rule : (fractions, weights) of the quadrature along each link.

    Returns
    -------
    (n,) energies, J.
    """
    fractions, weights = rule
    v_n, _ = strip_kinematics(q, dq, p.l, fractions)
    per_length = p.Ca * p.rho * math.pi * np.asarray(p.r) ** 2 * np.asarray(p.l)
    speed2 = np.sum(v_n * v_n, axis=-1)  # (n, links, m)
    return 0.5 * np.einsum("nlm,m,l->n", speed2, weights, per_length)


def strip_drag(q, dq, p: ArmParameters, rule) -> np.ndarray:
    """Generalized drag forces D(q, dq) dq by strip integration, (n, 3), N m.

    Each strip of length ds carries 1/2 rho Cd (2 r) |v_n| v_n ds (a force along the
    motion, which eq. 2 puts on the left-hand side), mapped to the joints by the
    strip's Jacobian.
    """
    fractions, weights = rule
    k = 0.5 * p.rho * p.Cd * 2.0 * np.asarray(p.r) * np.asarray(p.l)  # per link, x length
    q, dq = np.atleast_2d(q), np.atleast_2d(dq)
    out = np.empty((q.shape[0], 3))
    chunk = max(1, 20000 // len(fractions))  # keeps the arrays in cache
    for start in range(0, q.shape[0], chunk):
        part = slice(start, start + chunk)
        v_n, jac = strip_kinematics(q[part], dq[part], p.l, fractions)
        force = np.linalg.norm(v_n, axis=-1, keepdims=True) * v_n
        force *= weights[None, None, :, None] * k[None, :, None, None]
        out[part] = np.sum(jac * force[None], axis=(2, 3, 4)).T
    return out


def strip_potential(q, p: ArmParameters) -> np.ndarray:
    """Gravity minus buoyancy potential: g sum (m_i - rho V_i) z(centre_i), (n,), J.

    Without hydrodynamics the buoyancy is off and the dry masses count.
    """
    centres = link_points(q, p.l, np.array([0.5]))[:, :, 0, :]
    rho = p.rho if p.hydrodynamics else 0.0
    wet = np.asarray(p.m) - rho * math.pi * np.asarray(p.r) ** 2 * np.asarray(p.l)
    return p.gravity * centres[:, :, 2] @ wet


def random_states(rng: np.random.Generator, n: int, speed: float = 3.0):
    q = rng.uniform(-math.pi, math.pi, size=(n, 3))
    dq = rng.uniform(-speed, speed, size=(n, 3))
    return q, dq


# ---------------------------------------------------------------------- fixtures
@pytest.fixture(scope="module")
def arm() -> ArmModel:
    return ArmModel(ArmParameters())


@pytest.fixture(scope="module")
def dry_arm() -> ArmModel:
    return ArmModel(ArmParameters(hydrodynamics=False))


@pytest.fixture(scope="module", params=["wet", "dry"])
def any_arm(request) -> ArmModel:
    return ArmModel(ArmParameters(hydrodynamics=request.param == "wet"))


# ---------------------------------------------------------------------- kinematics
def test_end_effector_on_hand_computed_poses(arm):
    # q2 is the elevation above the horizontal plane, q3 relative to link 2.
    cases = {
        (0.0, 0.0, 0.0): (2.0, 0.0, 1.0),
        (math.pi / 2, 0.0, 0.0): (0.0, 2.0, 1.0),
        (0.0, math.pi / 2, 0.0): (0.0, 0.0, 3.0),
        (0.0, 0.0, math.pi / 2): (1.0, 0.0, 2.0),
        (0.0, math.pi / 2, -math.pi / 2): (1.0, 0.0, 2.0),
        (math.pi, -math.pi / 2, 0.0): (0.0, 0.0, -1.0),
        (0.0, 0.0, math.pi): (0.0, 0.0, 1.0),
    }
    for q, expected in cases.items():
        np.testing.assert_allclose(arm.end_effector(np.array(q)), expected, atol=1e-15)
        np.testing.assert_allclose(end_effector_position(q, (1.0, 1.0, 1.0)), expected,
                                   atol=1e-15)


def test_end_effector_matches_dh_chain():
    rng = np.random.default_rng(RNG_SEED)
    lengths = (0.7, 1.3, 0.9)
    model = ArmModel(ArmParameters(l=lengths))
    q, _ = random_states(rng, 200)
    chain = frame_origins(q, lengths)[:, 3]
    ours = np.array([model.end_effector(qi) for qi in q])
    np.testing.assert_allclose(ours, chain, atol=1e-14)


def test_jacobian_is_derivative_of_end_effector(arm):
    rng = np.random.default_rng(RNG_SEED + 1)
    q, _ = random_states(rng, 200)
    for qi in [*q, *np.array(SPECIAL_POSES)]:
        fd = np.empty((3, 3))
        for j in range(3):
            e = np.zeros(3)
            e[j] = FD_EPS
            fd[:, j] = (arm.end_effector(qi + e) - arm.end_effector(qi - e)) / (2 * FD_EPS)
        np.testing.assert_allclose(arm.jacobian(qi), fd, atol=1e-9)


# ---------------------------------------------------------------------- rigid-body structure
def test_mass_matrix_symmetric_positive_definite(any_arm):
    rng = np.random.default_rng(RNG_SEED + 2)
    q, _ = random_states(rng, 500)
    poses = [*q, *np.array(SPECIAL_POSES)]
    smallest = math.inf
    for qi in poses:
        m = any_arm.mass_matrix(qi)
        assert np.array_equal(m, m.T)
        eig = np.linalg.eigvalsh(m)
        smallest = min(smallest, eig[0] / eig[-1])
        np.linalg.cholesky(m)  # raises if not positive definite
    # Straight up, joint 1 turns only the slim cylinders about their axes: the
    # smallest eigenvalue is their axial inertia, positive but ~1e-4 of the largest.
    assert 0.0 < smallest < 1e-3
    vertical = any_arm.mass_matrix(np.array([0.0, math.pi / 2, 0.0]))
    p = any_arm.params
    axial = sum(mi * ri * ri / 2.0 for mi, ri in zip(p.m, p.r))
    assert vertical[0, 0] == pytest.approx(axial, rel=1e-12)


def test_mass_matrix_derivative_minus_twice_coriolis_is_skew(any_arm):
    rng = np.random.default_rng(RNG_SEED + 3)
    q, dq = random_states(rng, 300)
    for qi, dqi in zip(q, dq):
        m_dot = (
            any_arm.mass_matrix(qi + FD_EPS * dqi) - any_arm.mass_matrix(qi - FD_EPS * dqi)
        ) / (2 * FD_EPS)
        n = m_dot - 2.0 * any_arm.coriolis_matrix(qi, dqi)
        scale = max(1.0, np.abs(m_dot).max())
        assert np.abs(n + n.T).max() <= 1e-8 * scale


def test_coriolis_matrix_is_christoffel_form_of_total_mass_matrix(any_arm):
    rng = np.random.default_rng(RNG_SEED + 4)
    q, dq = random_states(rng, 100)
    for qi, dqi in zip(q, dq):
        dm = np.empty((3, 3, 3))  # [k, i, j] = dM_ij / dq_k, by central differences
        for k in range(3):
            e = np.zeros(3)
            e[k] = FD_EPS
            dm[k] = (any_arm.mass_matrix(qi + e) - any_arm.mass_matrix(qi - e)) / (2 * FD_EPS)
        c = np.zeros((3, 3))
        for i in range(3):
            for j in range(3):
                for k in range(3):
                    c[i, j] += 0.5 * (dm[k, i, j] + dm[j, i, k] - dm[i, j, k]) * dqi[k]
        np.testing.assert_allclose(any_arm.coriolis_matrix(qi, dqi), c, atol=1e-8)
        np.testing.assert_allclose(any_arm.mass_matrix_derivatives(qi), dm, atol=1e-8)


def test_gravity_is_gradient_of_potential(any_arm):
    rng = np.random.default_rng(RNG_SEED + 5)
    q, _ = random_states(rng, 200)
    p = any_arm.params
    base = strip_potential(q, p)
    for idx, qi in enumerate(q):
        grad = np.empty(3)
        for j in range(3):
            e = np.zeros(3)
            e[j] = FD_EPS
            grad[j] = (
                strip_potential((qi + e)[None], p)[0] - strip_potential((qi - e)[None], p)[0]
            ) / (2 * FD_EPS)
        np.testing.assert_allclose(any_arm.gravity(qi), grad, atol=1e-8)
        # The model's potential is ours up to its zero (links 2 and 3 horizontal).
        assert any_arm.potential_energy(qi) - any_arm.potential_energy(q[0]) == pytest.approx(
            base[idx] - base[0], abs=1e-12
        )
    assert any_arm.potential_energy(np.array([0.7, 0.0, 0.0])) == 0.0


def test_buoyancy_reduces_gravity_to_wet_weight(arm, dry_arm):
    # Horizontal arm: g2 = g (m2 l2 / 2 + m3 (l2 + l3 / 2)) with wet or dry masses.
    q = np.array([0.3, 0.0, 0.0])
    p = arm.params
    wet = [mi - p.rho * math.pi * ri**2 * li for mi, ri, li in zip(p.m, p.r, p.l)]
    assert arm.gravity(q)[1] == pytest.approx(p.gravity * (wet[1] / 2 + wet[2] * 1.5), rel=1e-12)
    assert dry_arm.gravity(q)[1] == pytest.approx(p.gravity * (1.0 / 2 + 2.0 * 1.5), rel=1e-12)
    # The links are heavier than water, so the wet arm still sinks.
    assert 0.0 < arm.gravity(q)[1] < dry_arm.gravity(q)[1]


def test_model_terms_agree_with_coriolis_matrix(any_arm):
    rng = np.random.default_rng(RNG_SEED + 6)
    q, dq = random_states(rng, 100)
    v = rng.uniform(-2.0, 2.0, size=(100, 3))
    for qi, dqi, vi in zip(q, dq, v):
        m = any_arm.mass_matrix(qi)
        c = any_arm.coriolis_matrix(qi, dqi)
        g = any_arm.gravity(qi)
        d = any_arm.drag(qi, dqi)
        np.testing.assert_allclose(any_arm.coriolis_product(qi, dqi, vi), c @ vi,
                                   rtol=1e-12, atol=1e-12)
        ct = any_arm.control_terms(list(qi), list(dqi), list(vi))
        m11, m22, m23, m33, cv1, cv2, cv3, g2, g3, d1, d2, d3 = ct
        np.testing.assert_allclose([m11, m22, m23, m33], [m[0, 0], m[1, 1], m[1, 2], m[2, 2]],
                                   rtol=1e-14)
        np.testing.assert_allclose([cv1, cv2, cv3], c @ vi, rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose([g2, g3], g[1:], rtol=1e-14)
        np.testing.assert_allclose([d1, d2, d3], d, rtol=1e-14, atol=1e-14)
        tt = any_arm.terms(*qi, *dqi)
        np.testing.assert_allclose(tt[4:7], c @ dqi, rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(tt[7:9], g[1:], rtol=1e-14)
        np.testing.assert_allclose(tt[9:12], d, rtol=1e-14, atol=1e-14)
        # forward_dynamics solves eq. 2 (without w) for ddq.
        tau = rng.uniform(-10.0, 10.0, size=3)
        ddq = any_arm.forward_dynamics(qi, dqi, tau)
        np.testing.assert_allclose(m @ ddq + c @ dqi + d + g, tau, atol=1e-10)
        assert any_arm.kinetic_energy(qi, dqi) == pytest.approx(0.5 * dqi @ m @ dqi, rel=1e-14)


# ---------------------------------------------------------------------- hydrodynamics
def test_added_mass_equals_strip_integrated_energy(arm, dry_arm):
    rng = np.random.default_rng(RNG_SEED + 7)
    q, dq = random_states(rng, 60)
    # Include the singular poses with a velocity.
    q = np.vstack([q, SPECIAL_POSES])
    dq = np.vstack([dq, rng.uniform(-3.0, 3.0, size=(len(SPECIAL_POSES), 3))])
    reference = strip_added_mass_energy(q, dq, arm.params, midpoint_rule(2000))
    ours = np.array(
        [arm.kinetic_energy(a, b) - dry_arm.kinetic_energy(a, b) for a, b in zip(q, dq)]
    )
    # |v_n|^2 is quadratic along a link: 2000 midpoint strips are exact to ~1e-7.
    np.testing.assert_allclose(ours, reference, rtol=1e-6, atol=1e-12)
    assert np.all(reference >= 0.0) and reference.max() > 1.0


def test_added_mass_scales_with_density_and_coefficient():
    q, dq = np.array([0.2, 0.4, -1.1]), np.array([1.0, -0.5, 0.8])
    dry = ArmModel(ArmParameters(hydrodynamics=False)).kinetic_energy(q, dq)
    base = ArmModel(ArmParameters()).kinetic_energy(q, dq) - dry
    doubled = ArmModel(ArmParameters(Ca=2.0)).kinetic_energy(q, dq) - dry
    fresh = ArmModel(ArmParameters(rho=1000.0)).kinetic_energy(q, dq) - dry
    assert doubled == pytest.approx(2.0 * base, rel=1e-12)
    assert fresh == pytest.approx(base * 1000.0 / 1025.0, rel=1e-12)


def _drag_states(rng: np.random.Generator, n: int):
    """Random states plus the degenerate ones: rest, pure joint-1 spin, planar motion
    (normal speed crossing zero along link 3), joint 3 alone, and singular poses."""
    q, dq = random_states(rng, n)
    extra_q = [
        (0.3, 0.4, -0.6), (0.3, 0.4, -0.6), (0.0, 0.2, 2.5), (1.0, -0.3, 0.9),
        (0.0, math.pi / 2, 0.0), (0.5, 0.3, math.pi), (0.0, 0.7, -2.0),
    ]
    extra_dq = [
        (0.0, 0.0, 0.0), (2.0, 0.0, 0.0), (0.0, 1.0, -1.7), (0.0, 0.0, 1.5),
        (1.0, 0.5, -0.5), (0.0, 1.0, -2.0), (1e-9, 1.0, -1.5),
    ]
    return np.vstack([q, extra_q]), np.vstack([dq, extra_dq])


def test_drag_equals_strip_integrated_drag():
    rng = np.random.default_rng(RNG_SEED + 8)
    p = ArmParameters(strips=400)
    model = ArmModel(p)
    q, dq = _drag_states(rng, 60)
    reference = strip_drag(q, dq, p, midpoint_rule(4000))
    ours = np.array([model.drag(a, b) for a, b in zip(q, dq)])
    scale = np.maximum(np.linalg.norm(reference, axis=1), 1e-300)
    err = np.linalg.norm(ours - reference, axis=1)
    # Midpoint error with a kink in |v_n| v_n: O(1/n^2) ~ 1e-7 relative.
    assert np.all(err <= 1e-6 * scale)
    assert np.array_equal(ours[-7], np.zeros(3))  # at rest
    # Drag dissipates: dq . D(q, dq) dq >= 0, and it is quadratic in the speed.
    assert np.all(np.einsum("ij,ij->i", ours, dq) >= 0.0)
    np.testing.assert_allclose(
        [model.drag(a, 3.0 * b) for a, b in zip(q, dq)], 9.0 * ours, rtol=1e-12, atol=1e-300
    )


def test_drag_in_degenerate_regimes(arm):
    """Nearly planar motion, nearly pure joint-1 spin, link 3 nearly translating,
    very slow and very fast motion: where closed forms of the drag integral cancel."""
    rng = np.random.default_rng(RNG_SEED + 11)
    n = 100
    q = rng.uniform(-math.pi, math.pi, size=(5 * n, 3))
    dq = rng.uniform(-2.0, 2.0, size=(5 * n, 3))
    tiny = 10.0 ** rng.uniform(-12.0, -2.0, size=n)
    dq[:n, 0] *= tiny  # dq1 -> 0: the normal speed of link 3 nearly crosses zero
    dq[n: 2 * n, 1:] *= tiny[:, None]  # dq2, dq3 -> 0
    dq[2 * n: 3 * n, 2] = -dq[2 * n: 3 * n, 1] * (1.0 + tiny)  # dq2 + dq3 -> 0
    dq[3 * n: 4 * n] *= 1e-8
    dq[4 * n:] *= 1e4
    reference = strip_drag(q, dq, arm.params, gauss_rule(400))
    ours = np.array([arm.drag(a, b) for a, b in zip(q, dq)])
    err = np.linalg.norm(ours - reference, axis=1) / np.linalg.norm(reference, axis=1)
    assert err.max() < 1e-6


def test_default_strips_at_least_as_accurate_as_twenty_midpoint_strips():
    rng = np.random.default_rng(RNG_SEED + 9)
    p = ArmParameters()
    model = ArmModel(p)
    q, dq = random_states(rng, 2000, speed=2.0)
    reference = strip_drag(q, dq, p, gauss_rule(400))
    midpoint = strip_drag(q, dq, p, midpoint_rule(20))
    default = np.array([model.drag(a, b) for a, b in zip(q, dq)])
    norm = np.linalg.norm(reference, axis=1)

    def stats(x):
        err = np.linalg.norm(x - reference, axis=1) / norm
        return np.median(err), np.percentile(err, 95), err.max()

    ours, theirs = stats(default), stats(midpoint)
    for a, b in zip(ours, theirs):
        assert a <= b
    # The 20 midpoint strips are themselves a fair comparison (~1e-3, not garbage).
    assert 1e-5 < theirs[0] < 1e-2


def test_hydrodynamics_off_removes_all_water_terms(dry_arm):
    q, dq = np.array([0.3, 0.4, -0.6]), np.array([1.0, -2.0, 0.5])
    assert np.array_equal(dry_arm.drag(q, dq), np.zeros(3))
    no_drag = ArmModel(ArmParameters(Cd=0.0))
    assert np.array_equal(no_drag.drag(q, dq), np.zeros(3))


# ---------------------------------------------------------------------- Pinocchio
def _cylinder(mass: float, length: float, radius: float, axis: int) -> pin.Inertia:
    """Uniform solid cylinder along ``axis`` of the joint frame, from 0 to length."""
    diag = np.full(3, mass * (3.0 * radius**2 + length**2) / 12.0)
    diag[axis] = mass * radius**2 / 2.0
    com = np.zeros(3)
    com[axis] = length / 2.0
    return pin.Inertia(mass, com, np.diag(diag))


def pinocchio_arm(p: ArmParameters):
    """The dry RRR arm as a Pinocchio model, and the end-effector frame id.

    Joint 1 turns about z0 at the base, link 1 along z0. Joint 2 sits at height l1;
    its frame is the DH frame 1 (x along link 2 at q2 = 0, z horizontal and such that
    a positive q2 lifts link 2). Joint 3 is at the end of link 2 with the same axis.
    """
    l1, l2, l3 = p.l
    model = pin.Model()
    model.gravity = pin.Motion(np.array([0.0, 0.0, -p.gravity, 0.0, 0.0, 0.0]))
    j1 = model.addJoint(0, pin.JointModelRZ(), pin.SE3.Identity(), "joint1")
    model.appendBodyToJoint(j1, _cylinder(p.m[0], l1, p.r[0], 2), pin.SE3.Identity())
    rx = pin.utils.rotate("x", math.pi / 2)
    j2 = model.addJoint(j1, pin.JointModelRZ(), pin.SE3(rx, np.array([0.0, 0.0, l1])),
                        "joint2")
    model.appendBodyToJoint(j2, _cylinder(p.m[1], l2, p.r[1], 0), pin.SE3.Identity())
    j3 = model.addJoint(j2, pin.JointModelRZ(), pin.SE3(np.eye(3), np.array([l2, 0.0, 0.0])),
                        "joint3")
    model.appendBodyToJoint(j3, _cylinder(p.m[2], l3, p.r[2], 0), pin.SE3.Identity())
    ee = model.addFrame(pin.Frame("ee", j3, pin.SE3(np.eye(3), np.array([l3, 0.0, 0.0])),
                                  pin.FrameType.OP_FRAME))
    return model, ee


@pytest.mark.parametrize(
    "params",
    [
        ArmParameters(hydrodynamics=False),
        ArmParameters(hydrodynamics=False, l=(0.6, 1.2, 0.8), m=(3.0, 1.5, 0.7),
                      r=(0.05, 0.03, 0.02), gravity=3.7),
    ],
    ids=["paper", "other"],
)
def test_dry_arm_matches_pinocchio(params):
    model, ee = pinocchio_arm(params)
    data = model.createData()
    ours = ArmModel(params)
    # The hand poses first: the Pinocchio frame chain is the arm of the model description.
    l1, l2, l3 = params.l
    for q, expected in [
        ((0.0, 0.0, 0.0), (l2 + l3, 0.0, l1)),
        ((math.pi / 2, 0.0, 0.0), (0.0, l2 + l3, l1)),
        ((0.0, math.pi / 2, 0.0), (0.0, 0.0, l1 + l2 + l3)),
        ((0.0, 0.0, math.pi / 2), (l2, 0.0, l1 + l3)),
    ]:
        pin.framesForwardKinematics(model, data, np.array(q))
        np.testing.assert_allclose(data.oMf[ee].translation, expected, atol=1e-15)
    rng = np.random.default_rng(RNG_SEED + 10)
    q, dq = random_states(rng, 300)
    q = np.vstack([q, SPECIAL_POSES])
    dq = np.vstack([dq, rng.uniform(-3.0, 3.0, size=(len(SPECIAL_POSES), 3))])
    worst = 0.0
    for qi, dqi in zip(q, dq):
        m_pin = pin.crba(model, data, qi)
        m_pin = np.triu(m_pin) + np.triu(m_pin, 1).T
        c_pin = pin.computeCoriolisMatrix(model, data, qi, dqi).copy()
        g_pin = pin.computeGeneralizedGravity(model, data, qi).copy()
        pin.framesForwardKinematics(model, data, qi)
        worst = max(
            worst,
            np.abs(ours.mass_matrix(qi) - m_pin).max(),
            np.abs(ours.coriolis_matrix(qi, dqi) - c_pin).max(),
            np.abs(ours.gravity(qi) - g_pin).max(),
            np.abs(ours.end_effector(qi) - data.oMf[ee].translation).max(),
        )
    assert worst < 1e-10
