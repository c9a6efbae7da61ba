"""The vehicle metrics from recorded signals (the runs that produce them:
``tests/cosim/test_vehicle_coupling.py``)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from uvms_cosim.model.spatial import rotation_to_quaternion, rpy_to_rotation
from uvms_cosim.studies.metrics import compute_metrics

ROLES = {"vehicle_position": ("vehicle", "position"),
         "vehicle_quaternion": ("vehicle", "quaternion"),
         "ee_world": ("plant", "ee_world"), "ee_d": ("traj", "ee_d")}


def _signals(position, quaternion, ee_world, ee_d) -> dict:
    out = {}
    for name, rows in (("vehicle.position", position), ("vehicle.quaternion", quaternion),
                       ("plant.ee_world", ee_world), ("traj.ee_d", ee_d)):
        for k in range(rows.shape[1]):
            out[f"{name}[{k + 1}]"] = rows[:, k]
    return out


def test_offset_tilt_and_world_end_effector_error():
    time = np.linspace(0.0, 1.0, 11)
    start = np.array([1.0, -2.0, 3.0])
    position = start + np.outer(np.sin(3.0 * time), [0.3, 0.4, 0.0])  # |offset| <= 0.5
    angles = [(0.2 * math.sin(5.0 * t), -0.3 * t, 1.0 + t) for t in time]
    quaternion = np.array([rotation_to_quaternion(rpy_to_rotation(a)) for a in angles])
    mount_rot, mount_pos = rpy_to_rotation((0.0, 0.5, 0.0)), np.array([0.8, 0.0, 0.8])
    ee_d = np.column_stack([np.cos(time), np.sin(time), 1.0 + time])
    r0 = rpy_to_rotation(angles[0])
    reference = start + (mount_pos + ee_d @ mount_rot.T) @ r0.T
    offset = np.array([0.0, 0.03, -0.04])  # 0.05 m off the reference at every point
    out = compute_metrics(time, _signals(position, quaternion, reference + offset, ee_d),
                          ROLES, mount=(mount_rot, mount_pos))
    assert out["vehicle_max_offset"] == pytest.approx(
        0.5 * np.max(np.abs(np.sin(3.0 * time))), rel=1e-12)
    assert out["vehicle_max_tilt"] == pytest.approx(0.3, rel=1e-9)  # pitch at t = 1 s
    assert out["rms_ee_world"] == pytest.approx(0.05, rel=1e-12)
    # On the fixed base the world is frame 0: rms_ee_world is the error against ee_d.
    fixed = compute_metrics(time, _signals(position, quaternion, ee_d + offset, ee_d), ROLES)
    assert fixed["rms_ee_world"] == pytest.approx(0.05, rel=1e-12)
