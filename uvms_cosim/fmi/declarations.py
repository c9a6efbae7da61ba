"""The variables of each FMU, declared once.

This table is the public contract of ``docs/interface.md``. The FMU slaves register
their variables from it, the build fills modelDescription.xml (units, descriptions,
dependencies) and the FMI guard layer from it, the FMU readmes print it, and the
tests check the built FMUs against it. Start values of parameters come from the
defaults of the parameter dataclasses, so that a default is written only once.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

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

Value = float | int | bool


@dataclass(frozen=True)
class Variable:
    """One FMI scalar variable.

    Attributes
    ----------
    name : FMI name; vectors use structured names ``q[1]``.
    type : "Real", "Integer" or "Boolean".
    causality : "input", "output" or "parameter".
    unit : SI unit in FMI notation ("" when dimensionless).
    description : one line for modelDescription.xml and the readme.
    start : start value (inputs and parameters); outputs have none.
    depends : for an output, the inputs it depends on at the same instant.
    initial_depends : for an output, the inputs it depends on in initialization mode
        besides ``depends``.
    enabled_by : the Boolean parameter without which the FMU ignores this input or
        this output carries nothing of its own (zero, or a copy of another output);
        "" when it is always in use. Such an input need not be connected, and such an
        output is left out of a scenario's default record, while the parameter is off.
    """

    name: str
    type: str
    causality: str
    unit: str
    description: str
    start: Value | None = None
    depends: tuple[str, ...] = ()
    initial_depends: tuple[str, ...] = ()
    enabled_by: str = ""

    @property
    def variability(self) -> str:
        if self.causality == "parameter":
            return "fixed"
        return "continuous" if self.type == "Real" else "discrete"


@dataclass(frozen=True)
class Component:
    """An FMU: its model name, a one-line description, and its variables in order."""

    name: str
    description: str
    variables: tuple[Variable, ...]

    def by_name(self) -> dict[str, Variable]:
        return {v.name: v for v in self.variables}

    def names(self, causality: str) -> list[str]:
        return [v.name for v in self.variables if v.causality == causality]

    @property
    def direct_feedthrough(self) -> bool:
        """True when some output depends on an input at the same instant."""
        return any(v.depends for v in self.variables if v.causality == "output")


def element_description(description: str, k: int) -> str:
    """The description of element k (from 1) of a vector described by ``description``."""
    return f"{description}, joint/axis {k}"


def _vector(
    name: str, causality: str, unit: str, description: str, start=None, type_: str = "Real"
) -> list[Variable]:
    out = []
    for k in range(3):
        value = None if start is None else start[k]
        out.append(Variable(f"{name}[{k + 1}]", type_, causality, unit,
                            element_description(description, k + 1), value))
    return out


def _real(name: str, causality: str, unit: str, description: str, start=None) -> list[Variable]:
    return [Variable(name, "Real", causality, unit, description, start)]


def _names(name: str, n: int) -> tuple[str, ...]:
    return tuple(f"{name}[{k}]" for k in range(1, n + 1))


def _series(name: str, causality: str, units: tuple[str, ...], labels: tuple[str, ...],
            description: str, start=None, depends: tuple[str, ...] = (),
            initial_depends: tuple[str, ...] = (), enabled_by: str = "") -> list[Variable]:
    """A vector ``name[1..n]`` with a unit and a label per element."""
    out = []
    for k, (unit, label) in enumerate(zip(units, labels)):
        value = None if start is None else float(start[k])
        out.append(Variable(f"{name}[{k + 1}]", "Real", causality, unit,
                            f"{description}, {label}", value, depends, initial_depends,
                            enabled_by))
    return out


_AXES6 = ("surge x", "sway y", "heave z", "roll", "pitch", "yaw")
_XYZ = ("x", "y", "z")
_RPY = ("roll", "pitch", "yaw")
_QUAT = ("w", "x", "y", "z")
_SYMMETRIC = tuple(f"({i}, {j})" for i in range(1, 7) for j in range(i, 7))
_SYMMETRIC_UNITS = tuple("kg" if j <= 3 else "kg.m" if i <= 3 else "kg.m2"
                         for i in range(1, 7) for j in range(i, 7))


def _units6(linear: str, angular: str) -> tuple[str, ...]:
    return (linear,) * 3 + (angular,) * 3


def _param_vector(name, unit, description, start) -> list[Variable]:
    return _vector(name, "parameter", unit, description, tuple(float(v) for v in start))


def _arm_motor_parameters(prefix: str, arm: ArmParameters, motor: MotorParameters,
                          whose: str) -> list[Variable]:
    p = prefix
    return [
        *_param_vector(f"{p}l", "m", f"{whose} link length", arm.l),
        *_param_vector(f"{p}m", "kg", f"{whose} link mass", arm.m),
        *_param_vector(f"{p}r", "m", f"{whose} link cylinder radius", arm.r),
        *_param_vector(f"{p}L", "H", f"{whose} armature inductance", motor.L),
        *_param_vector(f"{p}R", "Ohm", f"{whose} armature resistance", motor.R),
        *_param_vector(f"{p}K", "V.s/rad", f"{whose} back-EMF constant", motor.K),
        *_param_vector(f"{p}Km", "N.m/A", f"{whose} motor torque constant", motor.Km),
        *_param_vector(f"{p}b", "N.m.s/rad", f"{whose} viscous joint friction", arm.b),
        Variable(f"{p}hydrodynamics", "Boolean", "parameter", "",
                 f"{whose} buoyancy, added mass and drag on (false: dry arm)",
                 arm.hydrodynamics),
        *_real(f"{p}rho", "parameter", "kg/m3", f"{whose} water density", arm.rho),
        *_real(f"{p}Ca", "parameter", "", f"{whose} transverse added-mass coefficient", arm.Ca),
        *_real(f"{p}Cd", "parameter", "", f"{whose} cross-flow drag coefficient", arm.Cd),
        Variable(f"{p}strips", "Integer", "parameter", "",
                 f"{whose} Gauss-Legendre nodes of link 3's drag where its closed form "
                 "is ill-conditioned", arm.strips),
        *_real(f"{p}gravity", "parameter", "m/s2", f"{whose} gravitational acceleration",
               arm.gravity),
    ]


def _uvms_arm() -> Component:
    plant = PlantParameters()
    d = DisturbanceParameters()
    mount = MountParameters()
    base_pose = (*_names("base_position", 3), *_names("base_quaternion", 4))
    moving = "moving_base"
    base_motion = (*_names("base_quaternion", 4), *_names("base_nu", 6))
    variables = [
        *_vector("u_e", "input", "V", "Armature voltage", (0.0, 0.0, 0.0)),
        *_series("base_position", "input", ("m",) * 3, _XYZ,
                 "Vehicle position in the world (moving base)", (0.0,) * 3, enabled_by=moving),
        *_series("base_quaternion", "input", ("",) * 4, _QUAT,
                 "Vehicle attitude quaternion (moving base)", (1.0, 0.0, 0.0, 0.0),
                 enabled_by=moving),
        *_series("base_nu", "input", _units6("m/s", "rad/s"), _AXES6,
                 "Vehicle body velocity nu (moving base)", (0.0,) * 6, enabled_by=moving),
        *_series("base_nu_dot", "input", _units6("m/s2", "rad/s2"), _AXES6,
                 "Vehicle body acceleration (moving base)", (0.0,) * 6, enabled_by=moving),
        *_vector("q", "output", "rad", "Joint angle"),
        *_vector("dq", "output", "rad/s", "Joint rate"),
        *_vector("i", "output", "A", "Armature current"),
        *_vector("ee", "output", "m", "End-effector position in frame 0"),
        *_vector("w", "output", "N.m", "External disturbance torque of eq. 2"),
        *_series("mount_inertia", "output", _SYMMETRIC_UNITS, _SYMMETRIC,
                 "Apparent inertia Lambda of the arm at frame 0, upper triangle "
                 "(moving base; 0 on a fixed base)", initial_depends=base_motion,
                 enabled_by=moving),
        *_series("mount_bias", "output", _units6("N", "N.m"), _AXES6,
                 "Bias wrench b at frame 0: the base pushes the arm with Lambda A0 + b "
                 "(moving base; 0 on a fixed base)", initial_depends=base_motion,
                 enabled_by=moving),
        *_series("mount_wrench", "output", _units6("N", "N.m"), _AXES6,
                 "Wrench of the arm on the vehicle at frame 0, -(Lambda A0 + b) "
                 "(moving base; 0 on a fixed base)",
                 depends=(*base_motion, *_names("base_nu_dot", 6)), enabled_by=moving),
        *_series("ee_world", "output", ("m",) * 3, _XYZ,
                 "End-effector position in the world (frame 0 on a fixed base)",
                 depends=base_pose, enabled_by=moving),
        *_series("mount_locked_inertia", "output", _SYMMETRIC_UNITS, _SYMMETRIC,
                 "Rigid inertia of the arm locked at q, at frame 0, upper triangle "
                 "(moving base; 0 on a fixed base)", enabled_by=moving),
        *_series("mount_momentum", "output", _units6("N.s", "N.m.s"), _AXES6,
                 "Rigid momentum of the arm at frame 0 with frame 0 still "
                 "(moving base; 0 on a fixed base)", enabled_by=moving),
        *_series("external_impulse", "output", _units6("N.s", "N.m.s"), _AXES6,
                 "Impulse of the water and the weight on the arm over the last step, "
                 "world axes about the world origin (moving base; 0 on a fixed base)",
                 enabled_by=moving),
        *_arm_motor_parameters("", plant.arm, plant.motor, "Plant"),
        *_real("w_min", "parameter", "N.m", "Lower bound of the interaction torque", d.w_min),
        *_real("w_max", "parameter", "N.m", "Upper bound of the interaction torque", d.w_max),
        *_real("w_period", "parameter", "s", "Hold time of one interaction sample", d.w_period),
        Variable("seed", "Integer", "parameter", "", "Seed of the interaction torque", d.seed),
        *_real("pulse_start", "parameter", "s", "End-effector pulse start", d.pulse_start),
        *_real("pulse_stop", "parameter", "s", "End-effector pulse stop", d.pulse_stop),
        *_real("pulse_force", "parameter", "N", "End-effector pulse magnitude", d.pulse_force),
        *_param_vector("pulse_dir", "", "End-effector pulse direction in frame 0", d.pulse_dir),
        *_param_vector("q0", "rad", "Initial joint angle", plant.q0),
        *_param_vector("dq0", "rad/s", "Initial joint rate", plant.dq0),
        *_param_vector("i0", "A", "Initial armature current", plant.i0),
        *_real("max_step", "parameter", "s", "Largest internal RK4 step", plant.max_step),
        Variable("moving_base", "Boolean", "parameter", "",
                 "Arm on a moving vehicle (base_* inputs, mount_* outputs); false: the "
                 "paper's fixed base", False),
        *_series("mount_position", "parameter", ("m",) * 3, _XYZ,
                 "Origin of frame 0 in the vehicle's body frame (moving base)", mount.position),
        *_series("mount_rpy", "parameter", ("rad",) * 3, _RPY,
                 "Attitude of frame 0 in the vehicle's body frame (moving base)", mount.rpy),
        *_series("current", "parameter", ("m/s",) * 3, _XYZ,
                 "Ocean current in the world frame (moving base)", (0.0,) * 3),
    ]
    return Component(
        "UvmsArm",
        "UVMS manipulator: RRR arm with strip-theory hydrodynamics, DC motors, "
        "vehicle-interaction torque and end-effector pulse",
        tuple(variables),
    )


def _joint_trajectory() -> Component:
    t = TrajectoryParameters()
    variables = [
        *_vector("q_d", "output", "rad", "Reference joint angle"),
        *_vector("dq_d", "output", "rad/s", "Reference joint rate"),
        *_vector("ddq_d", "output", "rad/s2", "Reference joint acceleration"),
        *_vector("ee_d", "output", "m", "Reference end-effector position in frame 0"),
        *_param_vector("offset", "rad", "Reference offset", t.offset),
        *_param_vector("amplitude", "rad", "Reference amplitude", t.amplitude),
        *_param_vector("omega", "rad/s", "Reference angular frequency", t.omega),
        *_param_vector("phase", "rad", "Reference phase", t.phase),
        *_param_vector("l", "m", "Link length for the reference end effector", t.l),
    ]
    return Component(
        "JointTrajectory",
        "Reference joint trajectory q_d = offset + amplitude sin(omega t + phase)",
        tuple(variables),
    )


def _vehicle() -> Component:
    v = VehicleParameters()
    mount = MountParameters()
    load = (*_names("tau", 6), *_names("mount_inertia", 21), *_names("mount_bias", 6))
    arm_momentum = (*_names("mount_locked_inertia", 21), *_names("mount_momentum", 6),
                    *_names("arm_external_impulse", 6))
    variables = [
        *_series("tau", "input", _units6("N", "N.m"), _AXES6,
                 "Thrust wrench about the body origin, body axes", (0.0,) * 6),
        *_series("mount_inertia", "input", _SYMMETRIC_UNITS, _SYMMETRIC,
                 "Apparent inertia Lambda of the arm at the mount (frame 0), upper triangle",
                 (0.0,) * 21),
        *_series("mount_bias", "input", _units6("N", "N.m"), _AXES6,
                 "Bias wrench b of the arm at the mount (frame 0)", (0.0,) * 6),
        *_series("mount_locked_inertia", "input", _SYMMETRIC_UNITS, _SYMMETRIC,
                 "Locked rigid inertia of the arm at the mount (frame 0), upper triangle; "
                 "all 0: no momentum exchange", (0.0,) * 21),
        *_series("mount_momentum", "input", _units6("N.s", "N.m.s"), _AXES6,
                 "Rigid momentum of the arm at the mount (frame 0) with the mount still",
                 (0.0,) * 6),
        *_series("arm_external_impulse", "input", _units6("N.s", "N.m.s"), _AXES6,
                 "Impulse of the water and the weight on the arm over the last step, "
                 "world axes about the world origin", (0.0,) * 6),
        *_series("position", "output", ("m",) * 3, _XYZ, "Position of the body origin, world"),
        *_series("quaternion", "output", ("",) * 4, _QUAT, "Attitude quaternion, body to world"),
        *_series("nu", "output", _units6("m/s", "rad/s"), _AXES6,
                 "Body velocity nu (with the momentum exchange: the velocity at which "
                 "vehicle and arm carry their total momentum)", depends=arm_momentum),
        *_series("nu_dot", "output", _units6("m/s2", "rad/s2"), _AXES6,
                 "Body acceleration d nu/dt", depends=(*load, *arm_momentum)),
        *_real("mass", "parameter", "kg", "Vehicle mass", v.mass),
        *_series("inertia", "parameter", ("kg.m2",) * 3, ("Ixx", "Iyy", "Izz"),
                 "Principal moment of inertia about the centre of gravity", v.inertia),
        *_series("r_g", "parameter", ("m",) * 3, _XYZ, "Centre of gravity, body frame", v.r_g),
        *_series("r_b", "parameter", ("m",) * 3, _XYZ, "Centre of buoyancy, body frame", v.r_b),
        *_real("volume", "parameter", "m3", "Displaced volume", v.volume),
        *_real("rho", "parameter", "kg/m3", "Water density", v.rho),
        *_real("gravity", "parameter", "m/s2", "Gravitational acceleration", v.gravity),
        *_series("added_mass", "parameter", _units6("kg", "kg.m2"), _AXES6,
                 "Added mass, diagonal", v.added_mass),
        *_series("linear_damping", "parameter", _units6("N.s/m", "N.m.s/rad"), _AXES6,
                 "Linear damping, diagonal", v.linear_damping),
        *_series("quadratic_damping", "parameter", _units6("N.s2/m2", "N.m.s2/rad2"), _AXES6,
                 "Quadratic damping, diagonal", v.quadratic_damping),
        *_series("current", "parameter", ("m/s",) * 3, _XYZ,
                 "Ocean current in the world frame", v.current),
        *_series("mount_position", "parameter", ("m",) * 3, _XYZ,
                 "Origin of the arm's frame 0 in the body frame", mount.position),
        *_series("mount_rpy", "parameter", ("rad",) * 3, _RPY,
                 "Attitude of the arm's frame 0 in the body frame", mount.rpy),
        *_series("position0", "parameter", ("m",) * 3, _XYZ, "Start position, world", (0.0,) * 3),
        *_series("rpy0", "parameter", ("rad",) * 3, _RPY, "Start attitude", (0.0,) * 3),
        *_real("max_step", "parameter", "s", "Largest internal RK4 step", 1e-3),
    ]
    return Component(
        "Vehicle",
        "6-DOF underwater vehicle (rigid body, added mass, linear and quadratic damping, "
        "restoring forces, ocean current) carrying an arm through its mount interface",
        tuple(variables),
    )


def _vehicle_controller() -> Component:
    k = StationKeepingParameters()
    variables = [
        *_series("position", "input", ("m",) * 3, _XYZ, "Measured position, world", (0.0,) * 3),
        *_series("quaternion", "input", ("",) * 4, _QUAT, "Measured attitude quaternion",
                 (1.0, 0.0, 0.0, 0.0)),
        *_series("nu", "input", _units6("m/s", "rad/s"), _AXES6, "Measured body velocity",
                 (0.0,) * 6),
        *_series("tau", "output", _units6("N", "N.m"), _AXES6,
                 "Thrust wrench command, body axes"),
        *_series("position_d", "parameter", ("m",) * 3, _XYZ, "Position to hold, world",
                 k.position_d),
        *_series("rpy_d", "parameter", ("rad",) * 3, _RPY, "Attitude to hold", k.rpy_d),
        *_series("kp", "parameter", _units6("N/m", "N.m/rad"), _AXES6, "Proportional gain",
                 k.kp),
        *_series("ki", "parameter", _units6("N/m.s", "N.m/rad.s"), _AXES6,
                 "Integral gain", k.ki),
        *_series("kd", "parameter", _units6("N.s/m", "N.m.s/rad"), _AXES6, "Derivative gain",
                 k.kd),
        *_series("tau_max", "parameter", _units6("N", "N.m"), _AXES6,
                 "Thrust limit |tau| <= tau_max (0: no limit)", k.tau_max),
    ]
    return Component(
        "VehicleController",
        "Station keeping: PID on the pose error in body axes, per-axis thrust limits, "
        "one sample of computation delay",
        tuple(variables),
    )


def _feedthrough(variables: list[Variable]) -> tuple[Variable, ...]:
    """The variables with every output depending on every input (direct feedthrough)."""
    inputs = tuple(v.name for v in variables if v.causality == "input")
    return tuple(replace(v, depends=inputs) if v.causality == "output" else v
                 for v in variables)


def _controller_inputs(with_current: bool, with_acceleration: bool) -> list[Variable]:
    zero = (0.0, 0.0, 0.0)
    out = [
        *_vector("q", "input", "rad", "Measured joint angle", zero),
        *_vector("dq", "input", "rad/s", "Measured joint rate", zero),
    ]
    if with_current:
        out += _vector("i", "input", "A", "Measured armature current", zero)
    out += _vector("q_d", "input", "rad", "Reference joint angle", zero)
    out += _vector("dq_d", "input", "rad/s", "Reference joint rate", zero)
    if with_acceleration:
        out += _vector("ddq_d", "input", "rad/s2", "Reference joint acceleration", zero)
    return out


def _nn_controller() -> Component:
    n = NNParameters()
    variables = [
        *_controller_inputs(True, True),
        *_vector("u_e", "output", "V", "Armature voltage command"),
        *_vector("xi", "output", "rad/s", "Filtered error xi = de + alpha e"),
        *_vector("eta", "output", "A", "Current error eta = I_d - I"),
        *_real("V1", "output", "", "Lyapunov function V1 of eq. 9 (mixed units)"),
        *_real("W1_norm", "output", "", "Frobenius norm of W1e"),
        *_real("W2_norm", "output", "", "Frobenius norm of W2e"),
        *_vector("du", "output", "V", "Saturation deficit sat(v) - v (0 unless antiwindup)"),
        *_vector("chi", "output", "rad/s",
                 "Compensating state of the saturation-aware variant (0 unless antiwindup)"),
        *_real("alpha", "parameter", "1/s", "Error filter gain alpha", n.alpha),
        *_real("alpha1", "parameter", "1/s", "Robust gain alpha1 of u1", n.alpha1),
        *_real("alpha2", "parameter", "1/s", "Robust gain alpha2 of u2", n.alpha2),
        *_real("k1", "parameter", "", "Weight learning rate k1", n.k1),
        *_real("k2", "parameter", "", "Sigma-modification gain k2", n.k2),
        Variable("hidden", "Integer", "parameter", "", "Sigmoid neurons per network", n.hidden),
        Variable("seed", "Integer", "parameter", "", "Seed of the fixed input weights", n.seed),
        *_real("u_max", "parameter", "V", "Supply limit |u_e| <= u_max (0: no limit)", n.u_max),
        Variable("antiwindup", "Boolean", "parameter", "",
                 "Saturation-aware variant: achievable current command under u_max",
                 n.antiwindup),
        *_arm_motor_parameters("model.", n.arm, n.motor, "Nominal"),
    ]
    return Component(
        "NNController",
        "Lyapunov-designed robust NN controller of the UVMS manipulator (seed paper, "
        "eqs. 5, 6, 13, 14, 16, 17)",
        _feedthrough(variables),
    )


def _pd_controller() -> Component:
    p = PDParameters()
    variables = [
        *_controller_inputs(False, False),
        *_vector("u_e", "output", "V", "Armature voltage command"),
        *_real("lambda1", "parameter", "V.s/rad", "Derivative gain lambda1", p.lambda1),
        *_real("lambda2", "parameter", "V/rad", "Proportional gain lambda2", p.lambda2),
        *_real("u_max", "parameter", "V", "Supply limit |u_e| <= u_max (0: no limit)", p.u_max),
    ]
    return Component("PDController", "PD joint controller u_e = lambda1 de + lambda2 e (eq. 22)",
                     _feedthrough(variables))


COMPONENTS: dict[str, Component] = {
    c.name: c for c in (_uvms_arm(), _joint_trajectory(), _nn_controller(), _pd_controller(),
                        _vehicle(), _vehicle_controller())
}
"""Every FMU of the project by model name."""
