"""Parameter sets of the UVMS arm model, in SI units.

Every default is the one stated in ``docs/model.md``: the seed paper's values where
it gives them, the documented choices elsewhere. Each set validates itself on
construction and raises :class:`ValueError` naming the bad field and what was
expected, so that an invalid parameter never reaches the integrator.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, fields

Vector3 = tuple[float, float, float]


def _check_vector(owner: str, name: str, value: Vector3) -> None:
    if len(value) != 3:
        raise ValueError(f"{owner}.{name} must have 3 elements, got {len(value)}")
    for k, v in enumerate(value, start=1):
        if not math.isfinite(v):
            raise ValueError(f"{owner}.{name}[{k}] must be finite, got {v}")


def _check_positive(owner: str, name: str, value: Vector3 | float) -> None:
    values = value if isinstance(value, tuple) else (value,)
    for k, v in enumerate(values, start=1):
        label = f"{owner}.{name}[{k}]" if isinstance(value, tuple) else f"{owner}.{name}"
        if not (math.isfinite(v) and v > 0.0):
            raise ValueError(f"{label} must be > 0, got {v}")


def _check_non_negative(owner: str, name: str, value: Vector3 | float) -> None:
    values = value if isinstance(value, tuple) else (value,)
    for k, v in enumerate(values, start=1):
        label = f"{owner}.{name}[{k}]" if isinstance(value, tuple) else f"{owner}.{name}"
        if not (math.isfinite(v) and v >= 0.0):
            raise ValueError(f"{label} must be >= 0, got {v}")


def _as_vectors(obj: object) -> None:
    """Turn list-valued fields into tuples so that frozen instances stay hashable."""
    for f in fields(obj):  # type: ignore[arg-type]
        value = getattr(obj, f.name)
        if isinstance(value, list):
            object.__setattr__(obj, f.name, tuple(float(v) for v in value))


@dataclass(frozen=True)
class ArmParameters:
    """Rigid-body and hydrodynamic parameters of the RRR arm.

    Attributes
    ----------
    l : link lengths (3,), m.
    m : link masses (3,), kg.
    r : link radii of the uniform solid cylinders (3,), m.
    b : linear viscous joint friction (3,), N m s/rad.
    hydrodynamics : buoyancy, added mass and drag together; False gives the dry arm.
    rho : water density, kg/m^3.
    Ca : transverse added-mass coefficient, dimensionless.
    Cd : cross-flow drag coefficient, dimensionless.
    strips : Gauss-Legendre nodes of the drag integral along link 3 where its closed
        form would be ill-conditioned (the velocity profile's closest approach to zero
        lies more than four link lengths away, so the speed is nearly affine along
        the link). Elsewhere the drag of links 2 and 3 is integrated exactly.
    gravity : gravitational acceleration along -z0, m/s^2.
    """

    l: Vector3 = (1.0, 1.0, 1.0)
    m: Vector3 = (1.0, 1.0, 2.0)
    r: Vector3 = (0.015, 0.015, 0.015)
    b: Vector3 = (0.0, 0.0, 0.0)
    hydrodynamics: bool = True
    rho: float = 1025.0
    Ca: float = 1.0
    Cd: float = 1.1
    strips: int = 20
    gravity: float = 9.81

    def __post_init__(self) -> None:
        _as_vectors(self)
        owner = "arm"
        for name in ("l", "m", "r", "b"):
            _check_vector(owner, name, getattr(self, name))
        _check_positive(owner, "l", self.l)
        _check_positive(owner, "m", self.m)
        _check_positive(owner, "r", self.r)
        _check_non_negative(owner, "b", self.b)
        _check_non_negative(owner, "rho", self.rho)
        _check_non_negative(owner, "Ca", self.Ca)
        _check_non_negative(owner, "Cd", self.Cd)
        _check_non_negative(owner, "gravity", self.gravity)
        if int(self.strips) != self.strips or self.strips < 1:
            raise ValueError(f"{owner}.strips must be an integer >= 1, got {self.strips}")
        object.__setattr__(self, "strips", int(self.strips))


@dataclass(frozen=True)
class MotorParameters:
    """Armature-controlled DC motors of eqs. 3-4 (one per joint).

    Attributes
    ----------
    L : armature inductance (3,), H.
    R : armature resistance (3,), Ohm.
    K : back-EMF constant (3,), V s/rad.
    Km : torque constant (3,), N m/A.
    """

    L: Vector3 = (0.1, 0.1, 0.1)
    R: Vector3 = (1.0, 1.0, 1.0)
    K: Vector3 = (0.5, 0.5, 0.5)
    Km: Vector3 = (1.0, 1.0, 1.0)

    def __post_init__(self) -> None:
        _as_vectors(self)
        owner = "motor"
        for name in ("L", "R", "K", "Km"):
            _check_vector(owner, name, getattr(self, name))
        _check_positive(owner, "L", self.L)
        _check_non_negative(owner, "R", self.R)
        _check_non_negative(owner, "K", self.K)
        _check_non_negative(owner, "Km", self.Km)


@dataclass(frozen=True)
class DisturbanceParameters:
    """Vehicle-interaction torque on joint 1 and the end-effector force pulse.

    Attributes
    ----------
    w_min, w_max : bounds of the uniform interaction torque, N m.
    w_period : hold time of one disturbance sample, s.
    seed : seed of the disturbance sequence.
    pulse_start, pulse_stop : the pulse acts for pulse_start <= t < pulse_stop, s.
    pulse_force : pulse magnitude, N.
    pulse_dir : pulse direction in frame 0 (normalised internally).
    """

    w_min: float = 0.0
    w_max: float = 200.0
    w_period: float = 1e-3
    seed: int = 1
    pulse_start: float = 1.5
    pulse_stop: float = 1.7
    pulse_force: float = 200.0
    pulse_dir: Vector3 = (0.0, 0.0, -1.0)

    def __post_init__(self) -> None:
        _as_vectors(self)
        owner = "disturbance"
        for name in ("w_min", "w_max", "pulse_start", "pulse_stop", "pulse_force"):
            if not math.isfinite(getattr(self, name)):
                raise ValueError(f"{owner}.{name} must be finite, got {getattr(self, name)}")
        if self.w_min > self.w_max:
            raise ValueError(
                f"{owner}.w_min must be <= w_max, got w_min={self.w_min} > w_max={self.w_max}"
            )
        _check_positive(owner, "w_period", self.w_period)
        if self.pulse_stop < self.pulse_start:
            raise ValueError(
                f"{owner}.pulse_stop must be >= pulse_start, got "
                f"pulse_stop={self.pulse_stop} < pulse_start={self.pulse_start}"
            )
        _check_vector(owner, "pulse_dir", self.pulse_dir)
        if self.pulse_force != 0.0 and math.hypot(*self.pulse_dir) == 0.0:
            raise ValueError(f"{owner}.pulse_dir must be a non-zero vector, got {self.pulse_dir}")
        if int(self.seed) != self.seed or self.seed < 0:
            raise ValueError(f"{owner}.seed must be an integer >= 0, got {self.seed}")
        object.__setattr__(self, "seed", int(self.seed))


@dataclass(frozen=True)
class PlantParameters:
    """The whole plant: arm, motors, disturbances, initial state and integrator.

    Attributes
    ----------
    q0, dq0, i0 : initial joint angles (rad), rates (rad/s) and currents (A), each (3,).
    max_step : largest internal RK4 step, s.
    """

    arm: ArmParameters = field(default_factory=ArmParameters)
    motor: MotorParameters = field(default_factory=MotorParameters)
    disturbance: DisturbanceParameters = field(default_factory=DisturbanceParameters)
    q0: Vector3 = (0.0, 1.0, 0.0)
    dq0: Vector3 = (0.0, 0.0, 0.0)
    i0: Vector3 = (0.0, 0.0, 0.0)
    max_step: float = 1e-3

    def __post_init__(self) -> None:
        _as_vectors(self)
        for name in ("q0", "dq0", "i0"):
            _check_vector("plant", name, getattr(self, name))
        _check_positive("plant", "max_step", self.max_step)


@dataclass(frozen=True)
class TrajectoryParameters:
    """q_d = offset + amplitude sin(omega t + phase), per joint; defaults give
    q_d = [sin t, cos t, sin t] rad.

    Attributes
    ----------
    offset : rad (3,). amplitude : rad (3,). omega : rad/s (3,). phase : rad (3,).
    l : link lengths used for the reference end-effector position, m (3,).
    """

    offset: Vector3 = (0.0, 0.0, 0.0)
    amplitude: Vector3 = (1.0, 1.0, 1.0)
    omega: Vector3 = (1.0, 1.0, 1.0)
    phase: Vector3 = (0.0, math.pi / 2, 0.0)
    l: Vector3 = (1.0, 1.0, 1.0)

    def __post_init__(self) -> None:
        _as_vectors(self)
        for name in ("offset", "amplitude", "omega", "phase", "l"):
            _check_vector("trajectory", name, getattr(self, name))
        _check_positive("trajectory", "l", self.l)


def _check_u_max(owner: str, u_max: float) -> None:
    if math.isnan(u_max) or u_max < 0.0:
        raise ValueError(f"{owner}.u_max must be >= 0 (0 disables the limit), got {u_max}")


@dataclass(frozen=True)
class NNParameters:
    """The paper's NN controller (eqs. 5, 6, 13, 14, 16, 17).

    Attributes
    ----------
    alpha : error filter gain of xi = de + alpha e, 1/s.
    alpha1, alpha2 : robust gains of u1 and u2, 1/s.
    k1, k2 : weight learning rate and sigma-modification gain.
    hidden : sigmoid neurons per network.
    seed : seed of the fixed input weights, drawn from U[-1, 1].
    u_max : supply limit |u_e| <= u_max, V; 0 disables it.
    antiwindup : the saturation-aware variant (``model/antiwindup.py``); False is the
        paper's controller, whose command is only clipped to the limit.
    arm, motor : the controller's nominal model.
    """

    alpha: float = 5.0
    alpha1: float = 200.0
    alpha2: float = 200.0
    k1: float = 50.0
    k2: float = 0.8
    hidden: int = 20
    seed: int = 7
    u_max: float = 0.0
    antiwindup: bool = False
    arm: ArmParameters = field(default_factory=ArmParameters)
    motor: MotorParameters = field(default_factory=MotorParameters)

    def __post_init__(self) -> None:
        owner = "nn"
        for name in ("alpha", "alpha1", "alpha2", "k1", "k2"):
            _check_non_negative(owner, name, getattr(self, name))
        if int(self.hidden) != self.hidden or self.hidden < 1:
            raise ValueError(f"{owner}.hidden must be an integer >= 1, got {self.hidden}")
        object.__setattr__(self, "hidden", int(self.hidden))
        if int(self.seed) != self.seed or self.seed < 0:
            raise ValueError(f"{owner}.seed must be an integer >= 0, got {self.seed}")
        object.__setattr__(self, "seed", int(self.seed))
        _check_u_max(owner, self.u_max)
        if self.antiwindup not in (True, False):
            raise ValueError(f"{owner}.antiwindup must be true or false, got {self.antiwindup!r}")
        object.__setattr__(self, "antiwindup", bool(self.antiwindup))
        _check_positive("nn.model", "Km", self.motor.Km)


@dataclass(frozen=True)
class PDParameters:
    """The PD baseline of eq. 22: u_e = lambda1 de + lambda2 e.

    Attributes
    ----------
    lambda1 : derivative gain, V s/rad. lambda2 : proportional gain, V/rad.
    u_max : supply limit |u_e| <= u_max, V; 0 disables it.
    """

    lambda1: float = 300.0
    lambda2: float = 300.0
    u_max: float = 0.0

    def __post_init__(self) -> None:
        for name in ("lambda1", "lambda2"):
            if not math.isfinite(getattr(self, name)):
                raise ValueError(f"pd.{name} must be finite, got {getattr(self, name)}")
        _check_u_max("pd", self.u_max)


Vector6 = tuple[float, float, float, float, float, float]


def _check_vector6(owner: str, name: str, value: Vector6) -> None:
    if len(value) != 6:
        raise ValueError(f"{owner}.{name} must have 6 elements, got {len(value)}")
    for k, v in enumerate(value, start=1):
        if not math.isfinite(v):
            raise ValueError(f"{owner}.{name}[{k}] must be finite, got {v}")


@dataclass(frozen=True)
class VehicleParameters:
    """Rigid body, hydrodynamics and restoring forces of a 6-DOF vehicle.

    World frame z up, body frame x forward, y to port, z up (FLU); the body origin is
    the reference point of every coefficient. The published diagonal coefficients of
    a north-east-down / forward-right-down model are valid unchanged in these frames
    (``docs/model.md``). Six-vectors are ordered (surge, sway, heave, roll, pitch, yaw).

    Attributes
    ----------
    mass : kg.
    inertia : principal moments (Ixx, Iyy, Izz) about the centre of gravity, body
        axes, kg m^2.
    r_g, r_b : centres of gravity and buoyancy in the body frame, m.
    volume : displaced volume, m^3.
    rho : water density, kg/m^3.
    gravity : gravitational acceleration along -z of the world, m/s^2.
    added_mass : diagonal of M_A, kg (1-3) and kg m^2 (4-6).
    linear_damping : diagonal of D_l, N s/m and N m s/rad.
    quadratic_damping : diagonal of D_q (D = D_l + D_q |nu_r|), N s^2/m^2 and N m s^2.
    current : constant ocean current in the world frame, m/s.
    """

    mass: float = 1862.87
    inertia: Vector3 = (525.39, 794.2, 691.23)
    r_g: Vector3 = (0.0, 0.0, 0.0)
    r_b: Vector3 = (0.0, 0.0, 0.3)
    volume: float = 1.83826
    rho: float = 1028.0
    gravity: float = 9.81
    added_mass: Vector6 = (779.79, 1222.0, 3659.9, 534.9, 842.69, 224.32)
    linear_damping: Vector6 = (74.82, 69.48, 728.4, 268.8, 309.77, 105.0)
    quadratic_damping: Vector6 = (748.22, 992.53, 1821.01, 672.0, 774.44, 523.27)
    current: Vector3 = (0.0, 0.0, 0.0)

    def __post_init__(self) -> None:
        _as_vectors(self)
        owner = "vehicle"
        for name in ("inertia", "r_g", "r_b", "current"):
            _check_vector(owner, name, getattr(self, name))
        for name in ("added_mass", "linear_damping", "quadratic_damping"):
            _check_vector6(owner, name, getattr(self, name))
            _check_non_negative(owner, name, getattr(self, name))
        _check_positive(owner, "mass", self.mass)
        _check_positive(owner, "inertia", self.inertia)
        for name in ("volume", "rho", "gravity"):
            _check_non_negative(owner, name, getattr(self, name))

    @property
    def weight(self) -> float:
        """m g, N."""
        return self.mass * self.gravity

    @property
    def buoyancy(self) -> float:
        """rho g V, N."""
        return self.rho * self.gravity * self.volume


VEHICLE_PRESETS: dict[str, VehicleParameters] = {
    # UUV Simulator's RexROV, a work-class ROV.
    "rexrov": VehicleParameters(),
    # BlueROV2 Heavy: von Benzon et al., J. Mar. Sci. Eng. 10(12):1898, 2022.
    "bluerov2-heavy": VehicleParameters(
        mass=13.5,
        inertia=(0.26, 0.23, 0.37),
        r_g=(0.0, 0.0, 0.0),
        r_b=(0.0, 0.0, 0.01),
        volume=0.0134,
        rho=1000.0,
        added_mass=(6.36, 7.12, 18.68, 0.189, 0.135, 0.222),
        linear_damping=(13.7, 0.0, 33.0, 0.0, 0.8, 0.0),
        quadratic_damping=(141.0, 217.0, 190.0, 1.19, 0.47, 1.5),
    ),
}
"""The vehicle presets by name; their sources are given in ``docs/model.md``."""


def vehicle_preset(name: str) -> VehicleParameters:
    """The preset ``name`` (one of :data:`VEHICLE_PRESETS`)."""
    try:
        return VEHICLE_PRESETS[name]
    except KeyError:
        known = ", ".join(sorted(VEHICLE_PRESETS))
        raise ValueError(f"vehicle preset must be one of {known}, got {name!r}") from None


@dataclass(frozen=True)
class MountParameters:
    """Pose of the arm's frame 0 (joint 1 on its z axis) in the vehicle's body frame.

    Attributes
    ----------
    position : origin of frame 0 in the body frame, m.
    rpy : roll, pitch, yaw of frame 0 relative to the body axes (R = Rz Ry Rx), rad.
    """

    position: Vector3 = (0.0, 0.0, 0.0)
    rpy: Vector3 = (0.0, 0.0, 0.0)

    def __post_init__(self) -> None:
        _as_vectors(self)
        _check_vector("mount", "position", self.position)
        _check_vector("mount", "rpy", self.rpy)


@dataclass(frozen=True)
class StationKeepingParameters:
    """Gains, limits and set point of the vehicle's station-keeping PID.

    The defaults suit the ``rexrov`` preset: per axis, kp = M w^2 and kd = 2 M w with
    M the rigid plus added mass (or inertia) of that axis and w = 0.6 rad/s, ki about
    kp w / 10, rounded; the limits are of the order of the RexROV's thrusters.

    Attributes
    ----------
    position_d : position to hold, world, m.
    rpy_d : attitude to hold (roll, pitch, yaw), rad.
    kp, ki, kd : proportional, integral and derivative gains per body axis (6,).
    tau_max : thrust limit per body axis (6,), N and N m; 0 means no limit.
    """

    position_d: Vector3 = (0.0, 0.0, 0.0)
    rpy_d: Vector3 = (0.0, 0.0, 0.0)
    kp: Vector6 = (1000.0, 1100.0, 2000.0, 400.0, 600.0, 350.0)
    ki: Vector6 = (60.0, 70.0, 120.0, 25.0, 35.0, 20.0)
    kd: Vector6 = (3200.0, 3700.0, 6600.0, 1300.0, 2000.0, 1100.0)
    tau_max: Vector6 = (2000.0, 2000.0, 2000.0, 1000.0, 1000.0, 1000.0)

    def __post_init__(self) -> None:
        _as_vectors(self)
        owner = "station_keeping"
        for name in ("position_d", "rpy_d"):
            _check_vector(owner, name, getattr(self, name))
        for name in ("kp", "ki", "kd", "tau_max"):
            _check_vector6(owner, name, getattr(self, name))
            _check_non_negative(owner, name, getattr(self, name))
