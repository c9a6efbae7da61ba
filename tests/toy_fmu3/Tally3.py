"""An FMI 3.0 toy FMU with Int32 and Boolean arrays, for the master's array paths.

At each step, element j of the Int32 output ``total`` adds input ``k[j]`` (as held
over the step) and ``offset[j]``; the Boolean output ``negated`` becomes the negation
of input ``flags``; ``steps`` counts the steps. ``level`` (Float64[2], unit m)
is ``total`` as a Float64, so that a unit check has something to refuse.
"""

from pythonfmu3 import (
    Boolean,
    Dimension,
    Float64,
    Fmi3Causality,
    Fmi3Slave,
    Fmi3Variability,
    Int32,
)


def _array(n: int) -> list:
    return [Dimension(start=str(n))]


class Tally3(Fmi3Slave):
    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.author = "uvms-cosim tests"
        self.description = "Int32 and Boolean arrays"
        self.time = 0.0
        self.k = [0, 0]
        self.flags = [False, False]
        self.offset = [0, 0]
        self.total = [0, 0]
        self.negated = [True, True]
        self.steps = 0
        # Explicit getters and setters: pythonfmu3's own array setter needs numpy
        # arrays (and a numpy.reshape keyword that numpy 2.4 removed).
        def attribute(name, convert):
            return dict(getter=lambda: list(getattr(self, name)),
                        setter=lambda v: setattr(self, name, [convert(x) for x in v]))

        self.register_variable(Float64("time", causality=Fmi3Causality.independent,
                                       variability=Fmi3Variability.continuous,
                                       getter=lambda: self.time))
        self.register_variable(Int32("k", causality=Fmi3Causality.input,
                                     variability=Fmi3Variability.discrete, start=[0, 0],
                                     dimensions=_array(2), **attribute("k", int)))
        self.register_variable(Boolean("flags", causality=Fmi3Causality.input,
                                       variability=Fmi3Variability.discrete,
                                       start=[False, False], dimensions=_array(2),
                                       **attribute("flags", bool)))
        self.register_variable(Int32("offset", causality=Fmi3Causality.parameter,
                                     variability=Fmi3Variability.fixed, start=[0, 0],
                                     dimensions=_array(2), **attribute("offset", int)))
        self.register_variable(Int32("total", causality=Fmi3Causality.output,
                                     variability=Fmi3Variability.discrete,
                                     dimensions=_array(2), getter=lambda: list(self.total)))
        self.register_variable(Boolean("negated", causality=Fmi3Causality.output,
                                       variability=Fmi3Variability.discrete,
                                       dimensions=_array(2),
                                       getter=lambda: list(self.negated)))
        self.register_variable(Float64("level", causality=Fmi3Causality.output,
                                       variability=Fmi3Variability.discrete,
                                       dimensions=_array(2), unit="m",
                                       getter=lambda: [float(x) for x in self.total]))
        self.register_variable(Int32("steps", causality=Fmi3Causality.output,
                                     variability=Fmi3Variability.discrete,
                                     getter=lambda: self.steps))

    def exit_initialization_mode(self):
        self.negated = [not f for f in self.flags]

    def do_step(self, current_time, step_size):
        self.total = [t + k + o for t, k, o in zip(self.total, self.k, self.offset)]
        self.negated = [not f for f in self.flags]
        self.steps += 1
        self.time = current_time + step_size
        return True
