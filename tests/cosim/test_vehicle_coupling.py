"""The vehicle and the arm coupled through the FMUs against the monolithic model.

The Vehicle and UvmsArm (moving base) FMUs exchange the arm's mount interface and
the vehicle's motion through the master's Gauss-Seidel exchange; the declared
dependencies order it arm -> vehicle -> arm. ``coupled.MotorizedSystem`` integrates
the same vehicle, arm and motors as one system (its equations are checked against
Pinocchio in ``tests/model/test_moving_base.py``), with the same PD joint controller
sampled at the communication points.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from uvms_cosim.cosim.master import exchange_order
from uvms_cosim.cosim.service import execute, prepare
from uvms_cosim.model.controllers import PDController
from uvms_cosim.model.coupled import MotorizedSystem, VehicleArmSystem
from uvms_cosim.model.moving_base import Mount, MovingBaseArm
from uvms_cosim.model.parameters import (
    VEHICLE_PRESETS,
    ArmParameters,
    MotorParameters,
    MountParameters,
    PDParameters,
    TrajectoryParameters,
)
from uvms_cosim.model.trajectory import SinusoidalTrajectory
from uvms_cosim.model.vehicle import VehicleModel, initial_state
from uvms_cosim.studies.momentum import free_floating_system
from uvms_cosim.studies.run_metrics import run_metrics

H = 1e-3
STOP = 10.0
CURRENT = (0.2, -0.1, 0.05)
SMALL_ARM = {"l": (0.15, 0.25, 0.25), "m": (0.40, 0.35, 0.35), "r": (0.02, 0.02, 0.02)}
SMALL_MOTOR = {"L": (0.01,) * 3, "R": (1.0,) * 3, "K": (0.5,) * 3, "Km": (0.5,) * 3}
CASES = {
    "rexrov": ({}, {}, MountParameters(position=(0.8, 0.1, 0.8), rpy=(0.1, 0.0, 0.3)),
               PDParameters()),
    "bluerov2-heavy": (SMALL_ARM, SMALL_MOTOR,
                       MountParameters(position=(0.2, 0.0, -0.12), rpy=(math.pi, 0.1, 0.0)),
                       PDParameters(lambda1=2.0, lambda2=20.0)),
}
"""Arm, motors, an oblique mount and PD gains per vehicle preset."""

CONNECTIONS = [
    ("plant.q", "ctrl.q"), ("plant.dq", "ctrl.dq"), ("traj.q_d", "ctrl.q_d"),
    ("traj.dq_d", "ctrl.dq_d"), ("ctrl.u_e", "plant.u_e"),
    ("plant.mount_inertia", "vehicle.mount_inertia"), ("plant.mount_bias", "vehicle.mount_bias"),
    ("plant.mount_locked_inertia", "vehicle.mount_locked_inertia"),
    ("plant.mount_momentum", "vehicle.mount_momentum"),
    ("plant.external_impulse", "vehicle.arm_external_impulse"),
    ("vehicle.position", "plant.base_position"), ("vehicle.quaternion", "plant.base_quaternion"),
    ("vehicle.nu", "plant.base_nu"), ("vehicle.nu_dot", "plant.base_nu_dot"),
]


def _toml(value) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, (tuple, list)):
        return "[" + ", ".join(repr(float(v)) for v in value) + "]"
    return repr(float(value))


def _table(values: dict) -> str:
    return "{ " + ", ".join(f"{k} = {_toml(v)}" for k, v in values.items()) + " }"


def vehicle_values(preset: str) -> dict:
    v = VEHICLE_PRESETS[preset]
    return {"mass": v.mass, "inertia": v.inertia, "r_g": v.r_g, "r_b": v.r_b,
            "volume": v.volume, "rho": v.rho, "added_mass": v.added_mass,
            "linear_damping": v.linear_damping, "quadratic_damping": v.quadratic_damping}


def scenario(tmp_path: Path, preset: str, stop: float = STOP) -> Path:
    arm, motor, mount, gains = CASES[preset]
    where = {"mount_position": mount.position, "mount_rpy": mount.rpy, "current": CURRENT}
    plant = {"moving_base": True, **where, **arm, **motor}
    vehicle = {**vehicle_values(preset), **where}
    lines = ["connections = ["]
    lines += [f'    ["{a}", "{b}"],' for a, b in CONNECTIONS]
    lines += ["]", "", "[experiment]", "start = 0.0", f"stop = {stop!r}", f"step = {H!r}", "",
              "[components.plant]", 'fmu = "UvmsArm"', f"parameters = {_table(plant)}", "",
              "[components.vehicle]", 'fmu = "Vehicle"', f"parameters = {_table(vehicle)}", "",
              "[components.traj]", 'fmu = "JointTrajectory"', "",
              "[components.ctrl]", 'fmu = "PDController"',
              f"parameters = {_table({'lambda1': gains.lambda1, 'lambda2': gains.lambda2})}"]
    path = tmp_path / f"coupled-{preset}.toml"
    path.write_text("\n".join(lines) + "\n", encoding="utf-8")
    return path


def monolithic(preset: str, stop: float = STOP) -> np.ndarray:
    """The rows (vehicle position, joint angles) at every communication point of the
    coupled model, one RK4 step of H per communication step, the PD sampled at t_k."""
    arm, motor, mount, gains = CASES[preset]
    vp = VEHICLE_PRESETS[preset]
    vp = type(vp)(**{**vp.__dict__, "current": CURRENT})
    ap = ArmParameters(**arm)
    mp = MotorParameters(**motor)
    model = MotorizedSystem(VehicleArmSystem(VehicleModel(vp), MovingBaseArm(ap), Mount(mount)),
                            mp)
    trajectory = SinusoidalTrajectory(TrajectoryParameters())
    ctrl = PDController(gains)
    x = np.concatenate([initial_state(), (0.0, 1.0, 0.0), np.zeros(6)])
    rows = [np.concatenate([x[:3], x[13:16]])]
    for k in range(round(stop / H)):
        q_d, dq_d, ddq_d = trajectory.evaluate(k * H)
        u = np.array(ctrl.output(x[13:16], x[16:19], x[19:22], q_d, dq_d, ddq_d))
        x = model.step(x, H, np.zeros(6), u)
        rows.append(np.concatenate([x[:3], x[13:16]]))
    return np.array(rows)


def test_dependencies_order_arm_then_vehicle(fmus, tmp_path):
    """The arm's mount interface does not depend on its inputs, the vehicle's nu_dot
    does: the arm is read first, then the vehicle, whose motion the arm receives."""
    prepared = prepare(scenario(tmp_path, "rexrov"), fmu_dir=next(iter(fmus.values())).parent,
                       build=False)
    order = exchange_order(prepared.system.models, prepared.system.connections)
    assert order.index("plant") < order.index("vehicle")
    assert order.index("plant") < order.index("ctrl")


@pytest.mark.slow
@pytest.mark.parametrize("preset", sorted(CASES))
def test_cosimulation_matches_the_monolithic_model_over_10_s(fmus, tmp_path, preset):
    prepared = prepare(scenario(tmp_path, preset), fmu_dir=next(iter(fmus.values())).parent,
                       build=False)
    result = execute(prepared, progress=False)
    assert result.partial is None
    got = np.column_stack([result.signal(f"vehicle.position[{k}]") for k in (1, 2, 3)]
                          + [result.signal(f"plant.q[{k}]") for k in (1, 2, 3)])
    expected = monolithic(preset)
    assert got.shape == expected.shape
    moved = np.abs(expected[:, :3] - expected[0, :3]).max()
    assert moved > 1e-2  # the vehicle really moved (buoyancy, current, the arm)
    assert np.abs(got[:, :3] - expected[:, :3]).max() <= 1e-4
    assert np.abs(got[:, 3:] - expected[:, 3:]).max() <= 1e-4


SHIPPED = ["free-floating", "uvms-rexrov-nn", "uvms-rexrov-pd", "uvms-bluerov-nn",
           "uvms-bluerov-pd"]


@pytest.mark.parametrize("name", SHIPPED)
def test_shipped_vehicle_scenarios_run_and_report_the_vehicle(fmus, name):
    """Every input connected (strict), a short run completes, and the vehicle metrics
    are there; the mount pose of the arm and the vehicle agree."""
    path = Path(__file__).resolve().parents[2] / "scenarios" / f"{name}.toml"
    prepared = prepare(path, fmu_dir=next(iter(fmus.values())).parent, build=False,
                       stop=0.05)
    system = prepared.system
    assert system.unconnected.get("plant", ()) == ()
    for key in ("mount_position", "mount_rpy", "current"):
        for k in (1, 2, 3):
            name_k = f"{key}[{k}]"
            plant = system.values["plant"].get(name_k, 0.0)
            vehicle = system.values["vehicle"].get(name_k, 0.0)
            assert plant == vehicle, name_k
    result = execute(prepared, progress=False)
    assert result.partial is None and result.steps == 50
    metrics = run_metrics(prepared, result, [])
    for key in ("vehicle_max_offset", "vehicle_max_tilt", "rms_ee_world"):
        assert metrics[key] is not None and metrics[key] >= 0.0
    assert (metrics["momentum_drift"] is not None) == (name == "free-floating")


def test_moving_base_inputs_count_as_unconnected_only_on_a_moving_base(fmus):
    paper = Path(__file__).resolve().parents[2] / "scenarios" / "paper-pd.toml"
    folder = next(iter(fmus.values())).parent
    for in_process in (False, True):
        fixed = prepare(paper, fmu_dir=folder, build=False, in_process=in_process)
        assert fixed.system.unconnected == {}
    moving = prepare(paper, fmu_dir=folder, build=False, overrides=["plant.moving_base=true"])
    inputs = moving.system.unconnected["plant"]
    assert inputs[0] == "base_position[1]" and inputs[-1] == "base_nu_dot[6]"
    assert len(inputs) == 19


def test_in_process_refuses_the_moving_base():
    from uvms_cosim.cosim.scenario import ScenarioError

    paper = Path(__file__).resolve().parents[2] / "scenarios" / "paper-pd.toml"
    with pytest.raises(ScenarioError, match=r"components\.plant\.parameters\.moving_base: "
                                            "--in-process runs the paper's fixed base only"):
        prepare(paper, in_process=True, overrides=["plant.moving_base=true"])


SCENARIOS_DIR = Path(__file__).resolve().parents[2] / "scenarios"


MOMENTUM_CONNECTIONS = (
    '    ["plant.mount_locked_inertia", "vehicle.mount_locked_inertia"],\n'
    '    ["plant.mount_momentum", "vehicle.mount_momentum"],\n'
    '    ["plant.external_impulse", "vehicle.arm_external_impulse"],\n')


@pytest.fixture(scope="module")
def free_floating(fmus, tmp_path_factory):
    """metrics.json of the free-floating scenario over 1 s: as shipped (with the momentum
    exchange) at 1 ms, and without the arm's momentum interface at 1 and 0.5 ms."""
    folder = next(iter(fmus.values())).parent
    shipped = SCENARIOS_DIR / "free-floating.toml"
    text = shipped.read_text(encoding="utf-8")
    assert text.count(MOMENTUM_CONNECTIONS) == 1
    without = tmp_path_factory.mktemp("no-exchange") / "free-floating.toml"
    without.write_text(text.replace(MOMENTUM_CONNECTIONS, ""), encoding="utf-8")
    runs = {}
    for key, source, step in (("exchange", shipped, 1e-3), ("interface", without, 1e-3),
                              ("interface fine", without, 5e-4)):
        prepared = prepare(source, fmu_dir=folder, build=False, stop=1.0, step=step)
        result = execute(prepared, progress=False)
        runs[key] = run_metrics(prepared, result, [])
    return runs


def test_free_floating_run_keeps_its_momentum(free_floating):
    """With the arm's momentum interface connected the total momentum of vehicle and
    arm holds to rounding (the target is 1e-8)."""
    assert free_floating["exchange"]["momentum_drift"] <= 1e-12
    assert free_floating["exchange"]["vehicle_max_offset"] > 1e-4  # the vehicle moved


def test_without_the_momentum_interface_the_drift_falls_with_the_step(free_floating):
    """The mount interface alone keeps the momentum to its order: halving the step
    must cut the drift at least fourfold (a sign, frame or missing-term error would
    leave a drift that does not fall)."""
    coarse = free_floating["interface"]["momentum_drift"]
    fine = free_floating["interface fine"]["momentum_drift"]
    assert 0.0 < fine <= coarse / 4.0
    assert 1e-6 < coarse < 1e-2


def test_a_run_in_water_has_no_momentum_drift(fmus):
    folder = next(iter(fmus.values())).parent
    prepared = prepare(SCENARIOS_DIR / "uvms-rexrov-pd.toml", fmu_dir=folder, build=False)
    assert free_floating_system(prepared.system) is None
    prepared = prepare(SCENARIOS_DIR / "free-floating.toml", fmu_dir=folder, build=False,
                       overrides=["vehicle.gravity=9.81"])
    assert free_floating_system(prepared.system) is None
    prepared = prepare(SCENARIOS_DIR / "free-floating.toml", fmu_dir=folder, build=False,
                       overrides=["vehicle.tau[2]=1.0"])
    assert free_floating_system(prepared.system) is None
    prepared = prepare(SCENARIOS_DIR / "free-floating.toml", fmu_dir=folder, build=False)
    assert free_floating_system(prepared.system) is not None
