"""Build the core objects of each FMU from FMI-named parameter values.

The FMU slaves and the in-process path both go through these functions, so that a
scenario's parameters mean the same thing with and without FMI.
"""

from __future__ import annotations

from collections.abc import Mapping

from ..model.antiwindup import SaturationAwareNNController
from ..model.controllers import NNController, PDController
from ..model.moving_base_plant import MovingBasePlant
from ..model.parameters import (
    ArmParameters,
    DisturbanceParameters,
    MotorParameters,
    MountParameters,
    NNParameters,
    PDParameters,
    PlantParameters,
    StationKeepingParameters,
    TrajectoryParameters,
    VehicleParameters,
)
from ..model.plant import UvmsPlant
from ..model.station_keeping import StationKeepingController
from ..model.trajectory import SinusoidalTrajectory
from ..model.vehicle_plant import VehiclePlant
from .declarations import COMPONENTS, Value


def parameter_values(component: str, overrides: Mapping[str, Value] | None = None) -> dict:
    """All parameter values of ``component``: the declared starts, then ``overrides``.

    Raises
    ------
    KeyError
        If an override names no parameter of the component.
    """
    decl = COMPONENTS[component]
    values = {v.name: v.start for v in decl.variables if v.causality == "parameter"}
    for name, value in (overrides or {}).items():
        if name not in values:
            raise KeyError(f"{component} has no parameter '{name}'")
        values[name] = value
    return values


def _vec(values: Mapping[str, Value], name: str, n: int = 3) -> tuple[float, ...]:
    return tuple(float(values[f"{name}[{k}]"]) for k in range(1, n + 1))


def mount_parameters(values: Mapping[str, Value]) -> MountParameters:
    """MountParameters from ``mount_position`` and ``mount_rpy``."""
    return MountParameters(position=_vec(values, "mount_position"),
                           rpy=_vec(values, "mount_rpy"))


def vehicle_parameters(values: Mapping[str, Value]) -> VehicleParameters:
    """VehicleParameters from the Vehicle parameter values."""
    return VehicleParameters(
        mass=float(values["mass"]), inertia=_vec(values, "inertia"),
        r_g=_vec(values, "r_g"), r_b=_vec(values, "r_b"), volume=float(values["volume"]),
        rho=float(values["rho"]), gravity=float(values["gravity"]),
        added_mass=_vec(values, "added_mass", 6),
        linear_damping=_vec(values, "linear_damping", 6),
        quadratic_damping=_vec(values, "quadratic_damping", 6),
        current=_vec(values, "current"),
    )


def station_keeping_parameters(values: Mapping[str, Value]) -> StationKeepingParameters:
    """StationKeepingParameters from the VehicleController parameter values."""
    return StationKeepingParameters(
        position_d=_vec(values, "position_d"), rpy_d=_vec(values, "rpy_d"),
        kp=_vec(values, "kp", 6), ki=_vec(values, "ki", 6), kd=_vec(values, "kd", 6),
        tau_max=_vec(values, "tau_max", 6),
    )


def arm_motor_parameters(values: Mapping[str, Value], prefix: str = ""):
    """(ArmParameters, MotorParameters) from FMI names, optionally under ``prefix``."""
    p = prefix
    arm = ArmParameters(
        l=_vec(values, f"{p}l"), m=_vec(values, f"{p}m"), r=_vec(values, f"{p}r"),
        b=_vec(values, f"{p}b"), hydrodynamics=bool(values[f"{p}hydrodynamics"]),
        rho=float(values[f"{p}rho"]), Ca=float(values[f"{p}Ca"]), Cd=float(values[f"{p}Cd"]),
        strips=int(values[f"{p}strips"]), gravity=float(values[f"{p}gravity"]),
    )
    motor = MotorParameters(
        L=_vec(values, f"{p}L"), R=_vec(values, f"{p}R"), K=_vec(values, f"{p}K"),
        Km=_vec(values, f"{p}Km"),
    )
    return arm, motor


def plant_parameters(values: Mapping[str, Value]) -> PlantParameters:
    """PlantParameters from the UvmsArm parameter values (FMI names)."""
    arm, motor = arm_motor_parameters(values)
    disturbance = DisturbanceParameters(
        w_min=float(values["w_min"]), w_max=float(values["w_max"]),
        w_period=float(values["w_period"]), seed=int(values["seed"]),
        pulse_start=float(values["pulse_start"]), pulse_stop=float(values["pulse_stop"]),
        pulse_force=float(values["pulse_force"]), pulse_dir=_vec(values, "pulse_dir"),
    )
    return PlantParameters(
        arm=arm, motor=motor, disturbance=disturbance, q0=_vec(values, "q0"),
        dq0=_vec(values, "dq0"), i0=_vec(values, "i0"), max_step=float(values["max_step"]),
    )


def trajectory_parameters(values: Mapping[str, Value]) -> TrajectoryParameters:
    """TrajectoryParameters from the JointTrajectory parameter values."""
    return TrajectoryParameters(
        offset=_vec(values, "offset"), amplitude=_vec(values, "amplitude"),
        omega=_vec(values, "omega"), phase=_vec(values, "phase"), l=_vec(values, "l"),
    )


def nn_parameters(values: Mapping[str, Value]) -> NNParameters:
    """NNParameters from the NNController parameter values."""
    arm, motor = arm_motor_parameters(values, "model.")
    return NNParameters(
        alpha=float(values["alpha"]), alpha1=float(values["alpha1"]),
        alpha2=float(values["alpha2"]), k1=float(values["k1"]), k2=float(values["k2"]),
        hidden=int(values["hidden"]), seed=int(values["seed"]), u_max=float(values["u_max"]),
        antiwindup=bool(values["antiwindup"]), arm=arm, motor=motor,
    )


def pd_parameters(values: Mapping[str, Value]) -> PDParameters:
    """PDParameters from the PDController parameter values."""
    return PDParameters(lambda1=float(values["lambda1"]), lambda2=float(values["lambda2"]),
                        u_max=float(values["u_max"]))


def build(component: str, overrides: Mapping[str, Value] | None = None):
    """The core object behind FMU ``component`` with the given parameter values.

    Raises
    ------
    KeyError
        For an unknown component or parameter name.
    ValueError
        For a physically invalid parameter (the message names it).
    """
    values = parameter_values(component, overrides)
    if component == "UvmsArm":
        if bool(values["moving_base"]):
            return MovingBasePlant(plant_parameters(values), mount_parameters(values),
                                   _vec(values, "current"))
        return UvmsPlant(plant_parameters(values))
    if component == "Vehicle":
        return VehiclePlant(vehicle_parameters(values), mount_parameters(values),
                            _vec(values, "position0"), _vec(values, "rpy0"),
                            float(values["max_step"]))
    if component == "VehicleController":
        return StationKeepingController(station_keeping_parameters(values))
    if component == "JointTrajectory":
        return SinusoidalTrajectory(trajectory_parameters(values))
    if component == "NNController":
        params = nn_parameters(values)
        if params.antiwindup:
            return SaturationAwareNNController(params)
        return NNController(params)
    if component == "PDController":
        return PDController(pd_parameters(values))
    raise KeyError(f"unknown component '{component}'")
