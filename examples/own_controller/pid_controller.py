"""A PID joint controller as an FMI 2.0 co-simulation FMU, written with plain pythonfmu.

    u_e[k] = Kd (dq_d[k] - dq[k]) + Kp (q_d[k] - q[k]) + Ki integral of (q_d[k] - q[k])

It offers what the UvmsArm plant and the JointTrajectory reference connect to
(docs/own-fmu.md): inputs q, dq (rad, rad/s) from the plant and q_d, dq_d from the
reference, output u_e (V) to the plant. The output is computed from the inputs of the
same communication point (direct feedthrough); the integral advances in ``do_step``
with the error held. With Ki = 0 it is the paper's PD controller (eq. 22).

Build it with ``python -m pythonfmu build -f pid_controller.py`` (gives
``PIDController.fmu``).
"""

from pythonfmu import Fmi2Causality, Fmi2Slave, Fmi2Variability, Real

JOINTS = (1, 2, 3)


class PIDController(Fmi2Slave):
    author = "uvms-cosim example"
    description = "PID joint controller for the UvmsArm plant"

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.Kp = 300.0
        self.Ki = 0.0
        self.Kd = 300.0
        self.inputs = {name: [0.0, 0.0, 0.0] for name in ("q", "dq", "q_d", "dq_d")}
        self.integral = [0.0, 0.0, 0.0]
        for gain in ("Kp", "Ki", "Kd"):
            self.register_variable(Real(gain, causality=Fmi2Causality.parameter,
                                        variability=Fmi2Variability.tunable))
        for name, values in self.inputs.items():
            for k in JOINTS:
                self.register_variable(Real(
                    f"{name}[{k}]", causality=Fmi2Causality.input,
                    variability=Fmi2Variability.continuous,
                    getter=lambda v=values, j=k - 1: v[j],
                    setter=lambda x, v=values, j=k - 1: v.__setitem__(j, x)))
        for k in JOINTS:
            self.register_variable(Real(f"u_e[{k}]", causality=Fmi2Causality.output,
                                        variability=Fmi2Variability.continuous,
                                        getter=lambda j=k - 1: self.voltage(j)))

    def error(self, j: int) -> float:
        return self.inputs["q_d"][j] - self.inputs["q"][j]

    def voltage(self, j: int) -> float:
        de = self.inputs["dq_d"][j] - self.inputs["dq"][j]
        return self.Kd * de + self.Kp * self.error(j) + self.Ki * self.integral[j]

    def do_step(self, current_time, step_size):
        for j in range(3):
            self.integral[j] += self.error(j) * step_size
        return True
