"""The pythonfmu3 slaves of the FMI 3.0 FMUs, over the same logic as the FMI 2.0 ones.

Each FMU's 3.0 slave module (``fmus/<Name>/<name>_fmi3_slave.py``) only names one of
the classes below. A class joins the component's logic of ``slave_logic.py`` to
pythonfmu3's ``Fmi3Slave``: its variables are the arrays of ``arrays.py`` (value
reference k is the k-th of them), and every get and set call is turned into the
logic's scalar call on the elements of the variables it names. pythonfmu3's own
value accessors are never used, so neither are its array setters (which call
``numpy.reshape(newshape=...)``, a keyword numpy 2.4 removed).
"""

from __future__ import annotations

from typing import Any

from pythonfmu3 import (
    Boolean,
    DefaultExperiment,
    Dimension,
    Float64,
    Fmi3Causality,
    Fmi3Slave,
    Fmi3Variability,
    Int32,
)
from pythonfmu3.enums import Fmi3Status

from .. import __version__
from .arrays import ArrayVariable, fmi3_variables
from .slave_logic import (
    ComponentLogic,
    NNControllerLogic,
    PDControllerLogic,
    PlantLogic,
    TrajectoryLogic,
    VehicleControllerLogic,
    VehicleLogic,
)

__all__ = ["ComponentSlave3", "Fmi3Slave", "NNControllerSlave3", "PDControllerSlave3",
           "PlantSlave3", "TrajectorySlave3", "VehicleControllerSlave3", "VehicleSlave3"]

_PYTHONFMU3_TYPES = {"Float64": Float64, "Int32": Int32, "Boolean": Boolean}
_PLANS_KEPT = 64


class ComponentSlave3(ComponentLogic, Fmi3Slave):
    """An FMI 3.0 FMU over one core component of ``declarations.COMPONENTS``."""

    FMI_CALLS = {"DoStep": "fmi3DoStep", "Real": "fmi3GetFloat64", "Integer": "fmi3GetInt32",
                 "Boolean": "fmi3GetBoolean"}

    def __init__(self, **kwargs: Any) -> None:
        super().__init__(**kwargs)
        self.author = "uvms-cosim"
        self.version = __version__
        self.modelName = self.decl.name
        self.description = self.decl.description
        self.default_experiment = DefaultExperiment(start_time=0.0, stop_time=5.0,
                                                    step_size=1e-3)
        self.arrays = fmi3_variables(self.decl)
        self._elements = [a.elements for a in self.arrays]
        self._time_vr = len(self.arrays) - 1  # the last one (see arrays.fmi3_variables)
        self._all_vrs = frozenset(range(self._time_vr))
        # The scalar references of each list of 3.0 references seen, checked once.
        self._scalar_plans: dict[tuple[int, ...], list[int]] = {}
        for vr, a in enumerate(self.arrays):
            self.register_variable(self._pythonfmu3_variable(vr, a), nested=False)

    def _pythonfmu3_variable(self, vr: int, a: ArrayVariable) -> Any:
        # Only the builder reads these (for pythonfmu3's modelDescription, which the
        # build replaces with the one of model_description3.py).
        kwargs: dict[str, Any] = {}
        if a.dimension is not None:
            kwargs["dimensions"] = [Dimension(start=str(a.dimension))]
        if a.type == "Real":
            kwargs["unit"] = a.unit or None
        elements = a.elements

        def getter() -> Any:
            if vr == self._time_vr:
                return self._time
            values = [self._values[k] for k in elements]
            return values if a.dimension is not None else values[0]

        return _PYTHONFMU3_TYPES[a.fmi3_type](
            a.name, start=a.start, causality=Fmi3Causality[a.causality],
            variability=Fmi3Variability[a.variability], description=a.description,
            getter=getter, setter=None, **kwargs)

    def _log_error(self, message: str) -> None:
        self.log(message, Fmi3Status.error)

    def _scalars(self, vrs: list[int]) -> list[int]:
        """The scalar references of the elements of the 3.0 variables ``vrs``."""
        key = tuple(vrs)
        plan = self._scalar_plans.get(key)
        if plan is None:
            if not self._all_vrs.issuperset(key):
                bad = ", ".join(str(vr) for vr in sorted(set(key) - self._all_vrs))
                raise TypeError(f"{self.instance_name}: no variable with value reference {bad}")
            elements = self._elements
            plan = [k for vr in key for k in elements[vr]]
            if len(self._scalar_plans) < _PLANS_KEPT:
                self._scalar_plans[key] = plan
        return plan

    def _values_for(self, scalars: list[int], values: list[Any]) -> list[Any]:
        if len(values) != len(scalars):
            raise ValueError(f"{self.instance_name}: {len(scalars)} values expected for "
                             f"these variables, got {len(values)}")
        return values

    def get_float64(self, vrs: list[int]) -> list[float]:
        if self._time_vr in vrs:
            return [x for vr in vrs for x in (
                [self._time] if vr == self._time_vr else self.get_real(self._scalars([vr])))]
        return self.get_real(self._scalars(vrs))

    def set_float64(self, vrs: list[int], values: list[float]) -> None:
        if self._time_vr in vrs:
            if list(vrs) == [self._time_vr] and len(values) == 1 and not self._initialized:
                # The start time, from the C layer's fmi3EnterInitializationMode
                # (pythonfmu3 does not pass it on).
                self.setup_experiment(float(values[0]))
                return
            raise TypeError(f"{self.instance_name}: cannot set the independent variable time")
        scalars = self._scalars(vrs)
        self.set_real(scalars, self._values_for(scalars, values))

    def get_int32(self, vrs: list[int]) -> list[int]:
        return self._get(self._scalars(vrs), "Integer")

    def set_int32(self, vrs: list[int], values: list[int]) -> None:
        scalars = self._scalars(vrs)
        self._set(scalars, [int(v) for v in self._values_for(scalars, values)], "Integer")

    def get_boolean(self, vrs: list[int]) -> list[bool]:
        return self._get(self._scalars(vrs), "Boolean")

    def set_boolean(self, vrs: list[int], values: list[bool]) -> None:
        scalars = self._scalars(vrs)
        self._set(scalars, [bool(v) for v in self._values_for(scalars, values)], "Boolean")

    def get_string(self, vrs: list[int]) -> list[str]:
        self._check(self._scalars(vrs), frozenset(), "get as String")
        return []

    def set_string(self, vrs: list[int], values: list[str]) -> None:
        self._check(self._scalars(vrs), frozenset(), "set as String")


class PlantSlave3(PlantLogic, ComponentSlave3):
    """The UvmsArm FMU (FMI 3.0)."""


class TrajectorySlave3(TrajectoryLogic, ComponentSlave3):
    """The JointTrajectory FMU (FMI 3.0)."""


class NNControllerSlave3(NNControllerLogic, ComponentSlave3):
    """The NNController FMU (FMI 3.0)."""


class PDControllerSlave3(PDControllerLogic, ComponentSlave3):
    """The PDController FMU (FMI 3.0)."""


class VehicleSlave3(VehicleLogic, ComponentSlave3):
    """The Vehicle FMU (FMI 3.0)."""


class VehicleControllerSlave3(VehicleControllerLogic, ComponentSlave3):
    """The VehicleController FMU (FMI 3.0)."""
