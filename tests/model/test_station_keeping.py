"""The station-keeping PID against an independent evaluation of its law (SciPy's
rotations for the pose error)."""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation

from uvms_cosim.model.parameters import StationKeepingParameters
from uvms_cosim.model.station_keeping import StationKeepingController, attitude_error

RNG_SEED = 20261219


def scalar_first(rotation: Rotation) -> np.ndarray:
    x, y, z, w = rotation.as_quat()
    return np.array([w, x, y, z])


def test_attitude_error_is_the_rotation_vector_from_the_attitude_to_the_set_point():
    rng = np.random.default_rng(RNG_SEED)
    for _ in range(200):
        now, desired = Rotation.random(random_state=rng), Rotation.random(random_state=rng)
        expected = (now.inv() * desired).as_rotvec()  # body axes, angle in [0, pi]
        got = attitude_error(scalar_first(now), scalar_first(desired))
        np.testing.assert_allclose(got, expected, rtol=1e-12, atol=1e-12)
    assert np.array_equal(attitude_error([1.0, 0.0, 0.0, 0.0], [1.0, 0.0, 0.0, 0.0]),
                          np.zeros(3))


def test_a_step_is_the_saturated_pid_with_conditional_integration():
    """Every axis of a few random samples against the law written out with numpy: raw
    = kp e + ki integral - kd nu, tau = raw clipped to the limit (none where it is 0),
    and the integral frozen on an axis that saturates towards its error."""
    rng = np.random.default_rng(RNG_SEED + 1)
    params = StationKeepingParameters(position_d=(0.5, -0.2, 1.0), rpy_d=(0.1, -0.2, 0.3),
                                      tau_max=(50.0, 0.0, 2000.0, 30.0, 1000.0, 0.0))
    controller = StationKeepingController(params)
    desired = Rotation.from_euler("ZYX", params.rpy_d[::-1])
    integral = np.zeros(6)
    limit = np.array(params.tau_max)
    saturated_seen = free_seen = 0
    h = 1e-2
    for _ in range(40):
        position = rng.normal(size=3)
        attitude = Rotation.random(random_state=rng)
        nu = rng.normal(size=6) * 0.05
        quat = 3.0 * scalar_first(attitude)  # the controller normalises it
        controller.step(h, position, quat, nu)
        e = np.concatenate([attitude.inv().apply(np.array(params.position_d) - position),
                            (attitude.inv() * desired).as_rotvec()])
        raw = np.array(params.kp) * e + np.array(params.ki) * integral - np.array(
            params.kd) * nu
        expected = np.where(limit > 0.0, np.clip(raw, -limit, limit), raw)
        np.testing.assert_allclose(controller.output(), expected, rtol=1e-12, atol=1e-9)
        frozen = (limit > 0.0) & (np.abs(raw) > limit) & (np.sign(raw) == np.sign(e))
        integral = integral + np.where(frozen, 0.0, e * h)
        np.testing.assert_allclose(controller.get_state()[:6], integral, rtol=1e-12,
                                   atol=1e-12)
        saturated_seen += int(frozen.sum())
        free_seen += int((~frozen).sum())
    assert saturated_seen > 0 and free_seen > 0  # both branches were taken
