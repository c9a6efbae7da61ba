"""The pythonfmu slaves of the FMI 2.0 FMUs.

Each FMU's slave module (``fmus/<Name>/<name>_slave.py``) only names one of the
classes below. Each joins the component's logic of ``slave_logic.py`` (values, core
object, stepping, FMU state) to pythonfmu's ``Fmi2Slave``: the variables are
registered in table order, so the value reference of a variable is its index in the
table, which is the index of its value in the logic's value list.
"""

from __future__ import annotations

import itertools
from typing import Any

from pythonfmu import (
    Boolean,
    DefaultExperiment,
    Fmi2Causality,
    Fmi2Slave,
    Fmi2Variability,
    Integer,
    Real,
)
from pythonfmu.enums import Fmi2Status

from .. import __version__
from .slave_logic import (
    STATE_FORMAT,
    ComponentLogic,
    NNControllerLogic,
    PDControllerLogic,
    PlantLogic,
    TrajectoryLogic,
    VehicleControllerLogic,
    VehicleLogic,
    failure_cause,
)

__all__ = ["STATE_FORMAT", "ComponentSlave", "NNControllerSlave", "PDControllerSlave",
           "PlantSlave", "TrajectorySlave", "VehicleControllerSlave", "VehicleSlave",
           "failure_cause"]

_PYTHONFMU_TYPES = {"Real": Real, "Integer": Integer, "Boolean": Boolean}


class ComponentSlave(ComponentLogic, Fmi2Slave):
    """An FMI 2.0 FMU over one core component of ``declarations.COMPONENTS``."""

    author = "uvms-cosim"
    version = __version__

    def __init__(self, **kwargs: Any) -> None:
        super().__init__(**kwargs)
        # With logging on, pythonfmu's C++ layer calls _get_log_queue after every FMI
        # call. A C-level callable that returns the same list (pythonfmu only appends
        # to it and empties it, never rebinds it) spares a Python frame per call.
        self._get_log_queue = itertools.repeat(self.log_queue).__next__
        self.modelName = self.decl.name
        self.description = self.decl.description
        self.default_experiment = DefaultExperiment(start_time=0.0, stop_time=5.0,
                                                    step_size=1e-3)
        for vr, v in enumerate(self.decl.variables):
            self.register_variable(self._pythonfmu_variable(vr, v), nested=False)

    def _pythonfmu_variable(self, vr: int, v) -> Any:
        causality = Fmi2Causality[v.causality]
        variability = Fmi2Variability[v.variability]
        return _PYTHONFMU_TYPES[v.type](
            v.name, start=v.start, causality=causality, variability=variability,
            description=v.description,
            getter=lambda: self._values[vr], setter=None,
        )

    def _log_error(self, message: str) -> None:
        self.log(message, Fmi2Status.error)


class PlantSlave(PlantLogic, ComponentSlave):
    """The UvmsArm FMU (FMI 2.0)."""


class TrajectorySlave(TrajectoryLogic, ComponentSlave):
    """The JointTrajectory FMU (FMI 2.0)."""


class NNControllerSlave(NNControllerLogic, ComponentSlave):
    """The NNController FMU (FMI 2.0)."""


class PDControllerSlave(PDControllerLogic, ComponentSlave):
    """The PDController FMU (FMI 2.0)."""


class VehicleSlave(VehicleLogic, ComponentSlave):
    """The Vehicle FMU (FMI 2.0)."""


class VehicleControllerSlave(VehicleControllerLogic, ComponentSlave):
    """The VehicleController FMU (FMI 2.0)."""
