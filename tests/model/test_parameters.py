"""Validation of the parameter sets: every invalid value is refused with a message
that names the field, and the defaults are the documented ones."""

from __future__ import annotations

import math

import pytest

from uvms_cosim.model.parameters import (
    ArmParameters,
    DisturbanceParameters,
    MotorParameters,
    NNParameters,
    PDParameters,
    PlantParameters,
    TrajectoryParameters,
)

INVALID = [
    # Arm: geometry and masses must be positive, everything else non-negative.
    (lambda: ArmParameters(m=(1.0, 0.0, 2.0)), "arm.m[2] must be > 0, got 0.0"),
    (lambda: ArmParameters(m=(-1.0, 1.0, 2.0)), "arm.m[1] must be > 0, got -1.0"),
    (lambda: ArmParameters(l=(1.0, 1.0, -0.5)), "arm.l[3] must be > 0, got -0.5"),
    (lambda: ArmParameters(l=(0.0, 1.0, 1.0)), "arm.l[1] must be > 0, got 0.0"),
    (lambda: ArmParameters(r=(0.015, 0.0, 0.015)), "arm.r[2] must be > 0, got 0.0"),
    (lambda: ArmParameters(r=(0.015, 0.015, -0.01)), "arm.r[3] must be > 0, got -0.01"),
    (lambda: ArmParameters(b=(0.0, -0.1, 0.0)), "arm.b[2] must be >= 0, got -0.1"),
    (lambda: ArmParameters(rho=-1.0), "arm.rho must be >= 0, got -1.0"),
    (lambda: ArmParameters(Ca=-0.5), "arm.Ca must be >= 0, got -0.5"),
    (lambda: ArmParameters(Cd=-1.1), "arm.Cd must be >= 0, got -1.1"),
    (lambda: ArmParameters(gravity=-9.81), "arm.gravity must be >= 0, got -9.81"),
    (lambda: ArmParameters(strips=0), "arm.strips must be an integer >= 1, got 0"),
    (lambda: ArmParameters(strips=-3), "arm.strips must be an integer >= 1, got -3"),
    (lambda: ArmParameters(strips=2.5), "arm.strips must be an integer >= 1, got 2.5"),
    (lambda: ArmParameters(l=(1.0, 1.0)), "arm.l must have 3 elements, got 2"),
    (lambda: ArmParameters(m=(math.nan, 1.0, 2.0)), "arm.m[1] must be finite, got nan"),
    (lambda: ArmParameters(r=(0.015, math.inf, 0.015)), "arm.r[2] must be finite, got inf"),
    # Motors: the inductance divides the current ODE, so it must be > 0.
    (lambda: MotorParameters(L=(0.1, 0.0, 0.1)), "motor.L[2] must be > 0, got 0.0"),
    (lambda: MotorParameters(R=(-1.0, 1.0, 1.0)), "motor.R[1] must be >= 0, got -1.0"),
    (lambda: MotorParameters(K=(0.5, 0.5, -0.5)), "motor.K[3] must be >= 0, got -0.5"),
    (lambda: MotorParameters(Km=(1.0, -1.0, 1.0)), "motor.Km[2] must be >= 0, got -1.0"),
    (lambda: MotorParameters(L=(0.1, 0.1, 0.1, 0.1)), "motor.L must have 3 elements, got 4"),
    # Disturbances.
    (
        lambda: DisturbanceParameters(w_min=10.0, w_max=5.0),
        "disturbance.w_min must be <= w_max, got w_min=10.0 > w_max=5.0",
    ),
    (lambda: DisturbanceParameters(w_period=0.0), "disturbance.w_period must be > 0, got 0.0"),
    (
        lambda: DisturbanceParameters(w_period=-0.001),
        "disturbance.w_period must be > 0, got -0.001",
    ),
    (lambda: DisturbanceParameters(w_max=math.inf), "disturbance.w_max must be finite, got inf"),
    (
        lambda: DisturbanceParameters(pulse_force=math.nan),
        "disturbance.pulse_force must be finite, got nan",
    ),
    (
        lambda: DisturbanceParameters(pulse_start=1.7, pulse_stop=1.5),
        "disturbance.pulse_stop must be >= pulse_start, got pulse_stop=1.5 < pulse_start=1.7",
    ),
    (
        lambda: DisturbanceParameters(pulse_dir=(0.0, 0.0, 0.0)),
        "disturbance.pulse_dir must be a non-zero vector, got (0.0, 0.0, 0.0)",
    ),
    (lambda: DisturbanceParameters(seed=-1), "disturbance.seed must be an integer >= 0, got -1"),
    (lambda: DisturbanceParameters(seed=1.5), "disturbance.seed must be an integer >= 0, got 1.5"),
    # Plant.
    (lambda: PlantParameters(max_step=0.0), "plant.max_step must be > 0, got 0.0"),
    (lambda: PlantParameters(max_step=-1e-3), "plant.max_step must be > 0, got -0.001"),
    (lambda: PlantParameters(q0=(0.0, 1.0)), "plant.q0 must have 3 elements, got 2"),
    (lambda: PlantParameters(dq0=(0.0, math.nan, 0.0)), "plant.dq0[2] must be finite, got nan"),
    (lambda: PlantParameters(i0=(0.0, 0.0, math.inf)), "plant.i0[3] must be finite, got inf"),
    # Trajectory.
    (lambda: TrajectoryParameters(l=(1.0, 0.0, 1.0)), "trajectory.l[2] must be > 0, got 0.0"),
    (
        lambda: TrajectoryParameters(omega=(1.0, math.nan, 1.0)),
        "trajectory.omega[2] must be finite, got nan",
    ),
    (
        lambda: TrajectoryParameters(phase=(0.0, 0.0)),
        "trajectory.phase must have 3 elements, got 2",
    ),
    # NN controller.
    (lambda: NNParameters(alpha=-5.0), "nn.alpha must be >= 0, got -5.0"),
    (lambda: NNParameters(alpha1=-1.0), "nn.alpha1 must be >= 0, got -1.0"),
    (lambda: NNParameters(alpha2=math.nan), "nn.alpha2 must be >= 0, got nan"),
    (lambda: NNParameters(k1=-50.0), "nn.k1 must be >= 0, got -50.0"),
    (lambda: NNParameters(k2=-0.8), "nn.k2 must be >= 0, got -0.8"),
    (lambda: NNParameters(hidden=0), "nn.hidden must be an integer >= 1, got 0"),
    (lambda: NNParameters(hidden=2.5), "nn.hidden must be an integer >= 1, got 2.5"),
    (lambda: NNParameters(seed=-7), "nn.seed must be an integer >= 0, got -7"),
    (
        lambda: NNParameters(u_max=-1.0),
        "nn.u_max must be >= 0 (0 disables the limit), got -1.0",
    ),
    (
        lambda: NNParameters(motor=MotorParameters(Km=(1.0, 0.0, 1.0))),
        "nn.model.Km[2] must be > 0, got 0.0",
    ),
    # PD controller.
    (lambda: PDParameters(lambda1=math.inf), "pd.lambda1 must be finite, got inf"),
    (lambda: PDParameters(lambda2=math.nan), "pd.lambda2 must be finite, got nan"),
    (
        lambda: PDParameters(u_max=-5.0),
        "pd.u_max must be >= 0 (0 disables the limit), got -5.0",
    ),
    (
        lambda: PDParameters(u_max=math.nan),
        "pd.u_max must be >= 0 (0 disables the limit), got nan",
    ),
]


@pytest.mark.parametrize(("make", "message"), INVALID, ids=[m for _, m in INVALID])
def test_invalid_parameter_is_refused_with_its_name(make, message):
    with pytest.raises(ValueError) as info:
        make()
    assert str(info.value) == message


def test_boundary_values_are_accepted():
    # The closed ends of the valid ranges are valid.
    ArmParameters(b=(0.0, 0.0, 0.0), rho=0.0, Ca=0.0, Cd=0.0, gravity=0.0, strips=1)
    MotorParameters(R=(0.0, 0.0, 0.0), K=(0.0, 0.0, 0.0), Km=(0.0, 0.0, 0.0))
    DisturbanceParameters(w_min=50.0, w_max=50.0, pulse_start=1.0, pulse_stop=1.0)
    # A zero force needs no direction.
    DisturbanceParameters(pulse_force=0.0, pulse_dir=(0.0, 0.0, 0.0))
    NNParameters(alpha=0.0, k1=0.0, k2=0.0, hidden=1, seed=0, u_max=0.0)
    PDParameters(lambda1=-1.0, u_max=0.0)


def test_defaults_are_the_documented_values():
    arm, motor, dist = ArmParameters(), MotorParameters(), DisturbanceParameters()
    assert arm.l == (1.0, 1.0, 1.0) and arm.m == (1.0, 1.0, 2.0)
    assert arm.r == (0.015, 0.015, 0.015) and arm.b == (0.0, 0.0, 0.0)
    assert arm.hydrodynamics is True
    assert (arm.rho, arm.Ca, arm.Cd, arm.gravity) == (1025.0, 1.0, 1.1, 9.81)
    assert motor.L == (0.1,) * 3 and motor.R == (1.0,) * 3
    assert motor.K == (0.5,) * 3 and motor.Km == (1.0,) * 3
    assert (dist.w_min, dist.w_max, dist.w_period) == (0.0, 200.0, 1e-3)
    assert (dist.pulse_start, dist.pulse_stop, dist.pulse_force) == (1.5, 1.7, 200.0)
    assert dist.pulse_dir == (0.0, 0.0, -1.0)
    nn = NNParameters()
    assert (nn.alpha, nn.alpha1, nn.alpha2, nn.k1, nn.k2, nn.hidden) == (
        5.0, 200.0, 200.0, 50.0, 0.8, 20,
    )
    assert nn.u_max == 0.0 and nn.arm == arm and nn.motor == motor
    pd = PDParameters()
    assert (pd.lambda1, pd.lambda2, pd.u_max) == (300.0, 300.0, 0.0)
    # The plant starts on the reference q_d(0) = (sin 0, cos 0, sin 0), at rest.
    plant = PlantParameters()
    assert plant.q0 == (0.0, 1.0, 0.0) and plant.dq0 == (0.0,) * 3 and plant.i0 == (0.0,) * 3
    assert plant.max_step == 1e-3
    traj = TrajectoryParameters()
    assert traj.phase == (0.0, math.pi / 2, 0.0) and traj.amplitude == (1.0, 1.0, 1.0)


def test_list_values_become_hashable_tuples():
    arm = ArmParameters(m=[1, 2, 3])
    assert arm.m == (1.0, 2.0, 3.0)
    assert hash(arm) == hash(ArmParameters(m=(1.0, 2.0, 3.0)))
    with pytest.raises(AttributeError):
        arm.m = (1.0, 1.0, 1.0)  # frozen
