"""The vehicle metrics and the momentum balance of a free-floating run."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from uvms_cosim.cosim.service import execute, prepare
from uvms_cosim.model.spatial import rotation_to_quaternion, rpy_to_rotation
from uvms_cosim.studies.metrics import compute_metrics
from uvms_cosim.studies.momentum import free_floating_system
from uvms_cosim.studies.run_metrics import run_metrics

SCENARIOS = Path(__file__).resolve().parents[2] / "scenarios"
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


@pytest.fixture(scope="module")
def free_floating(fmus):
    folder = next(iter(fmus.values())).parent
    runs = {}
    for step in (1e-3, 5e-4):
        prepared = prepare(SCENARIOS / "free-floating.toml", fmu_dir=folder, build=False,
                           stop=1.0, step=step)
        result = execute(prepared, progress=False)
        runs[step] = (prepared, run_metrics(prepared, result, []))
    return runs


def test_free_floating_momentum_drift_falls_with_the_step(free_floating):
    """The exchange keeps the momentum of vehicle and arm to its order: halving the
    step must cut the drift at least fourfold (a sign, frame or missing-term error
    would leave a drift that does not fall)."""
    coarse = free_floating[1e-3][1]["momentum_drift"]
    fine = free_floating[5e-4][1]["momentum_drift"]
    assert 0.0 < fine <= coarse / 4.0
    assert coarse < 1e-2
    assert free_floating[1e-3][1]["vehicle_max_offset"] > 1e-4  # the vehicle moved


def test_a_run_in_water_has_no_momentum_drift(fmus):
    folder = next(iter(fmus.values())).parent
    prepared = prepare(SCENARIOS / "uvms-rexrov-pd.toml", fmu_dir=folder, build=False)
    assert free_floating_system(prepared.system) is None
    prepared = prepare(SCENARIOS / "free-floating.toml", fmu_dir=folder, build=False,
                       overrides=["vehicle.gravity=9.81"])
    assert free_floating_system(prepared.system) is None
    prepared = prepare(SCENARIOS / "free-floating.toml", fmu_dir=folder, build=False,
                       overrides=["vehicle.tau[2]=1.0"])
    assert free_floating_system(prepared.system) is None
    prepared = prepare(SCENARIOS / "free-floating.toml", fmu_dir=folder, build=False)
    assert free_floating_system(prepared.system) is not None
