"""The variables of each FMU, declared once.

This table is the public contract of ``docs/interface.md``. The FMU slaves register
their variables from it, the build fills modelDescription.xml (units, descriptions,
dependencies) and the FMI guard layer from it, the FMU readmes print it, and the
tests check the built FMUs against it. Start values of parameters come from the
defaults of the parameter dataclasses, so that a default is written only once.
"""

from __future__ import annotations

from dataclasses import dataclass

from ..model.parameters import (
    ArmParameters,
    DisturbanceParameters,
    MotorParameters,
    NNParameters,
    PDParameters,
    PlantParameters,
    TrajectoryParameters,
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
    """

    name: str
    type: str
    causality: str
    unit: str
    description: str
    start: Value | None = None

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
        """True when the outputs depend on the inputs at the same instant."""
        return self.name in ("NNController", "PDController")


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
    variables = [
        *_vector("u_e", "input", "V", "Armature voltage", (0.0, 0.0, 0.0)),
        *_vector("q", "output", "rad", "Joint angle"),
        *_vector("dq", "output", "rad/s", "Joint rate"),
        *_vector("i", "output", "A", "Armature current"),
        *_vector("ee", "output", "m", "End-effector position in frame 0"),
        *_vector("w", "output", "N.m", "External disturbance torque of eq. 2"),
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
        tuple(variables),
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
                     tuple(variables))


COMPONENTS: dict[str, Component] = {
    c.name: c for c in (_uvms_arm(), _joint_trajectory(), _nn_controller(), _pd_controller())
}
"""Every FMU of the project by model name."""
