"""The momentum balance of a free-floating run of the vehicle and the arm.

With no fluid, no gravity and no thrust, the arm's motors only move momentum between
the arm and the vehicle: the sum is conserved, and its drift over a run measures
how consistently the co-simulation exchanges the interaction (``docs/interface.md``,
``momentum_drift``). The momenta are computed from the recorded signals with the
coupled model of ``uvms_cosim.model.coupled``, built from the run's parameters.
"""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np

from ..cosim.scenario import System
from ..fmi.components import (
    mount_parameters,
    parameter_values,
    plant_parameters,
    vehicle_parameters,
)
from ..model.coupled import VehicleArmSystem
from ..model.moving_base import Mount, MovingBaseArm
from ..model.vehicle import VehicleModel
from .metrics import role_matrix


def _values(system: System, inst: str) -> dict:
    model = system.models[inst]
    return parameter_values(model.model_name, {
        k: v for k, v in system.values[inst].items()
        if k in model.variables and model.variables[k].causality == "parameter"})


def free_floating_system(system: System) -> VehicleArmSystem | None:
    """The coupled model of a free-floating run, None if the run is not one: a
    moving-base UvmsArm and a Vehicle without fluid, gravity or thrust (none
    connected, the start values zero)."""
    roles = system.roles
    if "q" not in roles or "vehicle_position" not in roles:
        return None
    plant, vehicle = roles["q"][0], roles["vehicle_position"][0]
    if system.models[plant].model_name != "UvmsArm" or (
            system.models[vehicle].model_name != "Vehicle"):
        return None
    pv, vv = _values(system, plant), _values(system, vehicle)
    if not pv["moving_base"] or pv["hydrodynamics"] or pv["gravity"] != 0.0:
        return None
    vp = vehicle_parameters(vv)
    if vp.gravity != 0.0 or any(vp.added_mass) or any(vp.linear_damping) or any(
            vp.quadratic_damping):
        return None
    if any(c.dst == vehicle and c.dst_var.startswith("tau[") for c in system.connections):
        return None
    if any(system.values[vehicle].get(f"tau[{k}]", 0.0) != 0.0 for k in range(1, 7)):
        return None
    arm = plant_parameters(pv).arm
    return VehicleArmSystem(VehicleModel(vp), MovingBaseArm(arm), Mount(mount_parameters(pv)))


def momentum_drift(system: System, signals: Mapping[str, np.ndarray]) -> float | None:
    """``momentum_drift`` of a free-floating run (see ``metrics.py``), None otherwise."""
    model = free_floating_system(system)
    if model is None:
        return None
    roles = system.roles
    parts = [role_matrix(signals, roles.get(r)) for r in
             ("vehicle_position", "vehicle_quaternion", "vehicle_nu", "q", "dq")]
    if any(p is None for p in parts) or len(parts[0]) == 0:
        return None
    states = np.column_stack(parts)
    momenta = np.array([np.concatenate(model.momentum(x)) for x in states])
    worst = 0.0
    for k in (0, 3):  # linear, angular
        total, arm = momenta[:, k:k + 3], momenta[:, 6 + k:9 + k]
        scale = float(np.max(np.linalg.norm(arm, axis=1)))
        change = float(np.max(np.linalg.norm(total - total[0], axis=1)))
        if scale > 0.0:
            worst = max(worst, change / scale)
    return worst


def mount_pose(system: System) -> tuple[np.ndarray, np.ndarray] | None:
    """(rotation, position) of the arm's frame 0 on the vehicle, None on a fixed base."""
    inst = system.roles.get("q", (None, ""))[0]
    if inst is None or system.models[inst].model_name != "UvmsArm":
        return None
    values = _values(system, inst)
    if not values["moving_base"]:
        return None
    mount = Mount(mount_parameters(values))
    return mount.rotation, mount.position
