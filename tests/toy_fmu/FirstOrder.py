"""A first-order lag for testing the co-simulation master with a non-UVMS FMU.

    tau dy/dt = gain * u - y,  y(0) = y0

The step is integrated exactly with u held (zero-order hold), so the response at
the communication points is known in closed form. An Integer counts the steps and
a Boolean flags a positive output. ``fail_at`` (Integer, 0 = never) makes the step
that would reach step number ``fail_at`` fail (a negative ``fail_at``: raise a Python
exception at step number ``-fail_at``), and a negative ``tau`` is rejected at
initialization, to test how the master reports FMU failures.
"""

import math

from pythonfmu import Boolean, Fmi2Causality, Fmi2Slave, Fmi2Variability, Integer, Real
from pythonfmu.enums import Fmi2Status


class FirstOrder(Fmi2Slave):
    author = "uvms-cosim tests"
    description = "First-order lag tau dy/dt = gain u - y"

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.u = 0.0
        self.y = 0.0
        self.steps = 0
        self.positive = False
        self.tau = 1.0
        self.gain = 1.0
        self.y0 = 0.0
        self.fail_at = 0
        self.invert = False
        self.register_variable(Real("u", causality=Fmi2Causality.input,
                                    variability=Fmi2Variability.continuous))
        self.register_variable(Real("y", causality=Fmi2Causality.output,
                                    variability=Fmi2Variability.continuous))
        self.register_variable(Integer("steps", causality=Fmi2Causality.output,
                                       variability=Fmi2Variability.discrete))
        self.register_variable(Boolean("positive", causality=Fmi2Causality.output,
                                       variability=Fmi2Variability.discrete))
        for name in ("tau", "gain", "y0"):
            self.register_variable(Real(name, causality=Fmi2Causality.parameter,
                                        variability=Fmi2Variability.fixed))
        self.register_variable(Integer("fail_at", causality=Fmi2Causality.parameter,
                                       variability=Fmi2Variability.fixed))
        self.register_variable(Boolean("invert", causality=Fmi2Causality.parameter,
                                       variability=Fmi2Variability.fixed))

    def exit_initialization_mode(self):
        if not self.tau > 0.0:
            message = f"tau must be > 0 s, got {self.tau}"
            self.log(message, Fmi2Status.error)
            raise ValueError(message)
        self.y = self.y0
        self.positive = self.y > 0.0

    def do_step(self, current_time, step_size):
        if self.fail_at < 0 and self.steps + 1 >= -self.fail_at:
            raise RuntimeError(f"step {self.steps + 1} raises on purpose")
        if self.fail_at > 0 and self.steps + 1 >= self.fail_at:
            self.log(f"step {self.steps + 1} at t={current_time} s refused on purpose",
                     Fmi2Status.error)
            return False
        k = -self.gain if self.invert else self.gain
        decay = math.exp(-step_size / self.tau)
        self.y = k * self.u + (self.y - k * self.u) * decay
        self.steps += 1
        self.positive = self.y > 0.0
        return True
