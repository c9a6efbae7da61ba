"""The FMI-independent part of the FMU slaves, written once over the declaration table.

The pythonfmu slaves of FMI 2.0 (``slave_base.py``) and of FMI 3.0 (``slave3.py``)
combine a class of this module with their binding, which only registers the
variables and maps the binding's calls onto the scalar ones below. Everything an FMU
exposes comes from ``declarations.COMPONENTS``: the values live in one list indexed
by the position of the scalar variable in the table (the value reference of the FMI
2.0 FMUs).

Stepping semantics (the same as ``closed_loop.simulate``):

- the core object is built by ``components.build`` from the parameter values when
  initialization ends (or earlier, if an output is read in initialization mode);
- outputs are computed lazily from the core state at the current time and, for the
  controllers (direct feedthrough), from the current inputs; any change of an input
  or of the time marks them stale;
- ``do_step(t, h)`` advances the core from t to t + h with the inputs held.

The FMU state (``fmi2GetFMUstate``, ``fmi3GetFMUState`` and their serialization)
holds everything that determines the future of an instance: time, every variable
value (inputs, parameters, cached outputs), the mode, and the core state (plant
state, NN weights and held errors). It is a dict of JSON types only, because
pythonfmu serializes it with ``json`` (floats round-trip exactly through their repr).
"""

from __future__ import annotations

import os
import traceback
from operator import itemgetter
from typing import Any, ClassVar

from ..model.antiwindup import SaturationAwareNNController
from ..model.divergence import DivergenceError
from ..model.moving_base_plant import MovingBasePlant
from .components import build
from .declarations import COMPONENTS, Component

STATE_FORMAT = 1
"""Version of the FMU state layout; a state of another layout is rejected."""

TYPES = ("Real", "Integer", "Boolean")
"""The declared types of the scalar variables."""
_ZERO3 = (0.0, 0.0, 0.0)
_PLANS_KEPT = 64
"""Most lists of value references whose checked plan a slave keeps, per call kind."""



_PACKAGE_DIR = os.path.dirname(os.path.dirname(os.path.realpath(__file__)))
"""The uvms_cosim package folder this module runs from (in an FMU, under resources)."""


def failure_cause(exc: BaseException) -> str:
    """Why a call failed, in one line, for the FMU's log.

    A divergence is the physics stopping (its message says what is not finite);
    any other exception is a defect, given with its type, text, and the file and
    line in this package where it was raised.
    """
    if isinstance(exc, DivergenceError):
        return str(exc)
    text = f"{type(exc).__name__}: {exc}" if str(exc) else type(exc).__name__
    inside = [frame for frame in traceback.extract_tb(exc.__traceback__)
              if os.path.realpath(frame.filename).startswith(_PACKAGE_DIR + os.sep)]
    if not inside:
        return text
    frame = inside[-1]
    # Named as in the source tree: the FMU's copy of the package has another folder name.
    where = os.path.relpath(os.path.realpath(frame.filename), _PACKAGE_DIR)
    return f"{text} (uvms_cosim/{where.replace(os.sep, '/')}, line {frame.lineno})"


def _as_slice(vrs: list[int]) -> slice | None:
    """slice(a, b) if ``vrs`` is a, a + 1, ..., b - 1 (and not empty), else None."""
    if vrs and list(vrs) == list(range(vrs[0], vrs[0] + len(vrs))):
        return slice(vrs[0], vrs[0] + len(vrs))
    return None


def _block(index: dict[str, int], names: list[str], what: str) -> slice:
    """The slice of the value table that holds ``names``, which must be consecutive.

    The slaves read and write their inputs and outputs as list slices (one C-level
    copy each); the declaration table keeps every such block consecutive.
    """
    where = _as_slice([index[name] for name in names])
    if where is None:
        raise RuntimeError(f"{what} ({', '.join(names)}) are not consecutive in the "
                           "declaration table")
    return where


class ComponentLogic:
    """The values, the core object and the FMU state of one component's FMU.

    Subclasses set ``component_name`` and ``OUTPUTS`` (the output names in the order
    :meth:`_compute_outputs` returns them) and implement the core-specific hooks; the
    FMI binding that comes after this class in the bases provides ``instance_name``
    and :meth:`_log_error`.
    """

    component_name: ClassVar[str] = ""
    OUTPUTS: ClassVar[tuple[str, ...]] = ()
    FMI_CALLS: ClassVar[dict[str, str]] = {
        "DoStep": "fmi2DoStep", "Real": "fmi2GetReal", "Integer": "fmi2GetInteger",
        "Boolean": "fmi2GetBoolean"}
    """The binding's names of the calls that can fail, for the log."""

    def __init__(self, **kwargs: Any) -> None:
        super().__init__(**kwargs)
        decl: Component = COMPONENTS[self.component_name]
        self.decl = decl
        variables = decl.variables
        self.index = {v.name: vr for vr, v in enumerate(variables)}
        if sorted(self.OUTPUTS) != sorted(decl.names("output")):
            raise RuntimeError(f"{type(self).__name__}.OUTPUTS does not match the "
                               f"outputs declared for {decl.name}")
        self._values: list[Any] = [v.start for v in variables]

        def vrs_where(test) -> frozenset[int]:
            return frozenset(vr for vr, v in enumerate(variables) if test(v))

        # Sets of value references, so that a whole get/set call is checked by one
        # C-level subset test instead of a dict lookup per value.
        self._of_type = {t: vrs_where(lambda v, t=t: v.type == t) for t in TYPES}
        self._inputs = vrs_where(lambda v: v.causality == "input")
        self._outputs = vrs_where(lambda v: v.causality == "output")
        self._settable = {t: vrs & (self._inputs | vrs_where(lambda v: v.causality == "parameter"))
                          for t, vrs in self._of_type.items()}
        self._param_vrs = [vr for vr, v in enumerate(variables) if v.causality == "parameter"]
        self._output_vrs = [self.index[name] for name in self.OUTPUTS]
        self._real_vrs = self._of_type["Real"]
        self._real_inputs = self._inputs & self._real_vrs
        self._output_slice = _block(self.index, list(self.OUTPUTS), f"outputs of {decl.name}")
        # Checked plans of the Real get/set calls, by their list of value references
        # (see get_real, set_real).
        self._real_get_plans: dict[tuple[int, ...], tuple[slice | list[int], bool]] = {}
        self._real_set_plans: dict[tuple[int, ...], slice | list[int]] = {}
        self._feedthrough = decl.direct_feedthrough

        self._start_time = 0.0
        self._time = 0.0
        self._initialized = False
        self._stale = True
        self._core: Any = None
        self._core_params: list[Any] | None = None

    # ------------------------------------------------------------------ hooks
    def _log_error(self, message: str) -> None:
        """Send ``message`` to the FMU's log with the error status (the binding's)."""
        raise NotImplementedError

    def _compute_outputs(self, core: Any) -> list[float]:
        """Output values in ``OUTPUTS`` order at the current time and inputs."""
        raise NotImplementedError

    def _advance(self, core: Any, t: float, h: float) -> None:
        """Advance the core from t to t + h (s) with the inputs held."""
        raise NotImplementedError

    def _restart_core(self, core: Any) -> None:
        """Put a freshly built core in its initial state at the start time."""

    def _core_state(self, core: Any) -> list[float]:
        """The core's state as a list of floats."""
        return []

    def _set_core_state(self, core: Any, state: list[float]) -> None:
        if state:
            raise ValueError(f"{self.decl.name} has no core state, got {len(state)} values")

    # ------------------------------------------------------------------ core
    def _build_core(self) -> Any:
        values = self._values
        params = [values[vr] for vr in self._param_vrs]
        names = [self.decl.variables[vr].name for vr in self._param_vrs]
        try:
            core = build(self.decl.name, dict(zip(names, params)))
        except ValueError as err:
            # The FMI guard layer turns the exception into an error status; the log says why.
            self._log_error(f"{self.instance_name}: invalid parameter value: {err}")
            raise
        self._restart_core(core)
        self._core = core
        self._core_params = params
        return core

    def _ensure_core(self) -> Any:
        core = self._core
        return core if core is not None else self._build_core()

    def _refresh(self) -> None:
        core = self._core
        if core is None:
            core = self._build_core()
        # One C-level copy; _compute_outputs returns exactly len(OUTPUTS) values.
        self._values[self._output_slice] = self._compute_outputs(core)
        self._stale = False

    # ------------------------------------------------------------------ FMI calls
    def setup_experiment(self, start_time: float, stop_time: float | None = None,
                         tolerance: float | None = None) -> None:
        self._start_time = float(start_time)
        self._time = self._start_time
        self._stale = True
        if self._core is not None:
            self._restart_core(self._core)

    def exit_initialization_mode(self) -> None:
        core = self._ensure_core()
        # An output read in initialization mode may have touched held values.
        self._restart_core(core)
        self._time = self._start_time
        self._initialized = True
        self._stale = True

    def do_step(self, current_time: float, step_size: float) -> bool:
        if not self._initialized:
            raise RuntimeError(f"{self.instance_name}: do_step before initialization")
        try:
            self._advance(self._core, current_time, step_size)
        except Exception as exc:
            self._log_failure(self.FMI_CALLS["DoStep"], current_time, exc)
            raise  # fatal from pythonfmu's binary, error from the guard
        self._time = current_time + step_size
        self._stale = True
        return True

    def _log_failure(self, call: str, time: float, exc: BaseException) -> None:
        self._log_error(f"{self.instance_name}: {call} at t = {time:.6g} s: "
                        f"{failure_cause(exc)}")

    def _check(self, vrs: list[int], allowed: frozenset[int], what: str) -> None:
        if not allowed.issuperset(vrs):
            bad = sorted(set(vrs) - allowed)
            names = [self.decl.variables[vr].name if 0 <= vr < len(self.decl.variables)
                     else f"#{vr}" for vr in bad]
            raise TypeError(f"{self.instance_name}: cannot {what}: {', '.join(names)}")

    def _get(self, vrs: list[int], type_: str) -> list[Any]:
        self._check(vrs, self._of_type[type_], f"get as {type_}")
        if self._stale and not self._outputs.isdisjoint(vrs):
            try:
                self._refresh()
            except Exception as exc:
                if self._core is not None:  # a failed build has logged its own message
                    self._log_failure(self.FMI_CALLS[type_], self._time, exc)
                raise
        values = self._values
        return [values[vr] for vr in vrs]

    def _set(self, vrs: list[int], new: list[Any], type_: str) -> None:
        self._check(vrs, self._settable[type_], f"set as {type_}")
        only_inputs = self._inputs.issuperset(vrs)
        if not only_inputs:
            if self._initialized:
                self._check(vrs, self._inputs, "set a fixed parameter after initialization")
            self._core = None  # rebuilt from the new parameter values when needed
            self._stale = True
        elif self._feedthrough:
            self._stale = True
        values = self._values
        for vr, value in zip(vrs, new):
            values[vr] = value

    def get_real(self, vrs: list[int]) -> list[float]:
        # Called several times per step with the same few lists: each list is checked
        # once, then answered from its plan (a slice where the references are
        # consecutive, as they are for the per-step reads of the master).
        plan = self._real_get_plans.get(tuple(vrs)) or self._plan_real_get(vrs)
        where, reads_outputs = plan
        if reads_outputs and self._stale:
            try:
                self._refresh()
            except Exception as exc:
                if self._core is not None:  # a failed build has logged its own message
                    self._log_failure(self.FMI_CALLS["Real"], self._time, exc)
                raise
        values = self._values
        if where.__class__ is slice:
            return values[where]
        return [values[vr] for vr in where]

    def _plan_real_get(self, vrs: list[int]) -> tuple[slice | list[int], bool]:
        self._check(vrs, self._real_vrs, "get as Real")
        plan = (_as_slice(vrs) or list(vrs), not self._outputs.isdisjoint(vrs))
        if len(self._real_get_plans) < _PLANS_KEPT:
            self._real_get_plans[tuple(vrs)] = plan
        return plan

    def get_integer(self, vrs: list[int]) -> list[int]:
        return self._get(vrs, "Integer")

    def get_boolean(self, vrs: list[int]) -> list[bool]:
        return self._get(vrs, "Boolean")

    def get_string(self, vrs: list[int]) -> list[str]:
        self._check(vrs, frozenset(), "get as String")
        return []

    def set_real(self, vrs: list[int], values: list[float]) -> None:
        where = self._real_set_plans.get(tuple(vrs))
        if where is None:
            where = self._plan_real_set(vrs)
            if where is None:  # not inputs only: parameters, or an error
                self._set(vrs, [float(v) for v in values], "Real")
                return
        # Inputs only, the per-step case: what _set does for them, without the
        # parameter handling.
        if self._feedthrough:
            self._stale = True
        store = self._values
        if where.__class__ is slice:
            if len(values) != len(vrs):  # a slice assignment would resize the table
                raise ValueError(f"{self.instance_name}: {len(vrs)} value references "
                                 f"but {len(values)} values")
            store[where] = map(float, values)
        else:
            for vr, value in zip(where, values):
                store[vr] = float(value)

    def _plan_real_set(self, vrs: list[int]) -> slice | list[int] | None:
        """Where to store a set of Real inputs only; None for any other references."""
        if not self._real_inputs.issuperset(vrs):
            return None
        where = _as_slice(vrs) or list(vrs)
        if len(self._real_set_plans) < _PLANS_KEPT:
            self._real_set_plans[tuple(vrs)] = where
        return where

    def set_integer(self, vrs: list[int], values: list[int]) -> None:
        self._set(vrs, [int(v) for v in values], "Integer")

    def set_boolean(self, vrs: list[int], values: list[bool]) -> None:
        self._set(vrs, [bool(v) for v in values], "Boolean")

    def set_string(self, vrs: list[int], values: list[str]) -> None:
        self._check(vrs, frozenset(), "set as String")

    # ------------------------------------------------------------------ FMU state
    def _get_fmu_state(self) -> dict[str, Any]:
        core = self._core
        return {
            "model": self.decl.name,
            "format": STATE_FORMAT,
            "start_time": self._start_time,
            "time": self._time,
            "initialized": self._initialized,
            "stale": self._stale,
            "values": list(self._values),
            "core": None if core is None else list(self._core_state(core)),
        }

    def _set_fmu_state(self, state: dict[str, Any]) -> None:
        if not isinstance(state, dict) or state.get("model") != self.decl.name:
            found = state.get("model") if isinstance(state, dict) else type(state).__name__
            raise ValueError(f"{self.instance_name}: not a {self.decl.name} FMU state "
                             f"(found {found!r})")
        if state.get("format") != STATE_FORMAT:
            raise ValueError(f"{self.instance_name}: FMU state format {state.get('format')!r}, "
                             f"expected {STATE_FORMAT}")
        values = state["values"]
        if len(values) != len(self._values):
            raise ValueError(f"{self.instance_name}: FMU state has {len(values)} values, "
                             f"expected {len(self._values)}")
        self._values[:] = values
        self._start_time = float(state["start_time"])
        self._time = float(state["time"])
        self._initialized = bool(state["initialized"])
        self._stale = bool(state["stale"])
        core_state = state["core"]
        if core_state is None:
            self._core = None
            return
        params = [self._values[vr] for vr in self._param_vrs]
        if self._core is None or params != self._core_params:
            self._build_core()
        self._set_core_state(self._core, core_state)


class StatefulCoreLogic(ComponentLogic):
    """A component whose core keeps a state of floats (``get_state``/``set_state``)."""

    def _core_state(self, core: Any) -> list[float]:
        return list(core.get_state())

    def _set_core_state(self, core: Any, state: list[float]) -> None:
        core.set_state(state)


class PlantLogic(StatefulCoreLogic):
    """UvmsArm: outputs from the plant state at the current time.

    On the paper's fixed base no output depends on the inputs and the mount outputs
    are zero. On a moving base the mount interface comes from the plant's state (its
    copy of the base motion), the interaction wrench and the world end effector from
    the vehicle's inputs at the same instant.
    """

    component_name = "UvmsArm"
    OUTPUTS = (*(f"{s}[{k}]" for s in ("q", "dq", "i", "ee", "w") for k in (1, 2, 3)),
               *(f"mount_inertia[{k}]" for k in range(1, 22)),
               *(f"{s}[{k}]" for s in ("mount_bias", "mount_wrench") for k in range(1, 7)),
               *(f"ee_world[{k}]" for k in (1, 2, 3)),
               *(f"mount_locked_inertia[{k}]" for k in range(1, 22)),
               *(f"{s}[{k}]" for s in ("mount_momentum", "external_impulse")
                 for k in range(1, 7)))
    _FIXED_MOUNT = (0.0,) * 33
    _FIXED_MOMENTUM = (0.0,) * 33

    def __init__(self, **kwargs: Any) -> None:
        super().__init__(**kwargs)
        self._u_slice = _block(self.index, [f"u_e[{k}]" for k in (1, 2, 3)], "u_e")
        self._base_slices = tuple(
            _block(self.index, [f"{name}[{k}]" for k in range(1, n + 1)], name)
            for name, n in (("base_position", 3), ("base_quaternion", 4), ("base_nu", 6),
                            ("base_nu_dot", 6)))

    def _compute_outputs(self, plant) -> list[float]:
        if isinstance(plant, MovingBasePlant):
            values = self._values
            position, quat, nu, nu_dot = (values[s] for s in self._base_slices)
            return [*plant.x, *plant.end_effector(), 0.0, 0.0, 0.0,
                    *plant.mount_interface(quat, nu),
                    *plant.interaction_wrench(quat, nu, nu_dot),
                    *plant.end_effector_world(position, quat),
                    *plant.momentum_interface()]
        ee = plant.end_effector()
        return [*plant.x, *ee, *plant.external_torque(), *self._FIXED_MOUNT, *ee,
                *self._FIXED_MOMENTUM]

    def _advance(self, plant, t: float, h: float) -> None:
        if isinstance(plant, MovingBasePlant):
            values = self._values
            position, quat, nu, nu_dot = (values[s] for s in self._base_slices)
            plant.step(t, h, values[self._u_slice], quat, nu, nu_dot, position)
        else:
            plant.step(t, h, self._values[self._u_slice])

    def _restart_core(self, plant) -> None:
        # Only on a moving base do outputs depend on the inputs at the same instant.
        self._feedthrough = isinstance(plant, MovingBasePlant)
        plant.reset(self._start_time)


class VehicleLogic(StatefulCoreLogic):
    """Vehicle: pose and velocity from the state; the acceleration from the state and
    the inputs at the same instant (thrust and the arm's mount interface)."""

    component_name = "Vehicle"
    OUTPUTS = (*(f"position[{k}]" for k in (1, 2, 3)),
               *(f"quaternion[{k}]" for k in (1, 2, 3, 4)),
               *(f"{s}[{k}]" for s in ("nu", "nu_dot") for k in range(1, 7)))

    def __init__(self, **kwargs: Any) -> None:
        super().__init__(**kwargs)
        self._load_slices = tuple(
            _block(self.index, [f"{name}[{k}]" for k in range(1, n + 1)], name)
            for name, n in (("tau", 6), ("mount_inertia", 21), ("mount_bias", 6),
                            ("mount_locked_inertia", 21), ("mount_momentum", 6),
                            ("arm_external_impulse", 6)))

    def _compute_outputs(self, vehicle) -> list[float]:
        values = self._values
        tau, inertia, bias, *arm_momentum = (values[s] for s in self._load_slices)
        x = vehicle.exchanged_state(*arm_momentum)
        return [*(float(v) for v in x),
                *(float(v) for v in vehicle.acceleration(tau, inertia, bias, state=x))]

    def _advance(self, vehicle, t: float, h: float) -> None:
        values = self._values
        vehicle.step(t, h, *(values[s] for s in self._load_slices))

    def _restart_core(self, vehicle) -> None:
        vehicle.reset(self._start_time)


class VehicleControllerLogic(StatefulCoreLogic):
    """VehicleController: the thrust of the last sample; each step samples the inputs."""

    component_name = "VehicleController"
    OUTPUTS = tuple(f"tau[{k}]" for k in range(1, 7))

    def __init__(self, **kwargs: Any) -> None:
        super().__init__(**kwargs)
        self._measured = tuple(
            _block(self.index, [f"{name}[{k}]" for k in range(1, n + 1)], name)
            for name, n in (("position", 3), ("quaternion", 4), ("nu", 6)))

    def _compute_outputs(self, controller) -> list[float]:
        return controller.output()

    def _advance(self, controller, t: float, h: float) -> None:
        values = self._values
        controller.step(h, *(values[s] for s in self._measured))

    def _restart_core(self, controller) -> None:
        controller.reset()


class TrajectoryLogic(ComponentLogic):
    """JointTrajectory: the reference evaluated at the current time."""

    component_name = "JointTrajectory"
    OUTPUTS = tuple(f"{s}[{k}]" for s in ("q_d", "dq_d", "ddq_d", "ee_d") for k in (1, 2, 3))

    def _compute_outputs(self, trajectory) -> list[float]:
        q_d, dq_d, ddq_d = trajectory.evaluate(self._time)
        return [*q_d, *dq_d, *ddq_d, *trajectory.end_effector(q_d)]

    def _advance(self, trajectory, t: float, h: float) -> None:
        pass  # stateless: the outputs follow the time


class ControllerLogic(StatefulCoreLogic):
    """A joint controller: u_e from the inputs at the same instant (direct feedthrough).

    Subclasses set ``SIGNALS``, the input vectors their :meth:`_compute_outputs`
    reads, in the order :meth:`_read_signals` returns them.
    """

    SIGNALS: ClassVar[tuple[str, ...]] = ()

    def __init__(self, **kwargs: Any) -> None:
        super().__init__(**kwargs)
        # One C-level call returns every signal as a list slice of the value table.
        self._read_signals = itemgetter(*(
            _block(self.index, [f"{s}[{k}]" for k in (1, 2, 3)], s) for s in self.SIGNALS))

    def _advance(self, controller, t: float, h: float) -> None:
        # The step integrates with the errors held from the output at t, which must
        # therefore be the one for the current inputs.
        if self._stale:
            self._refresh()
        controller.step(h)

    def _restart_core(self, controller) -> None:
        controller.reset()


class NNControllerLogic(ControllerLogic):
    """NNController: u_e plus the errors, V1 and the weight norms at the same instant."""

    component_name = "NNController"
    OUTPUTS = (
        *(f"{s}[{k}]" for s in ("u_e", "xi", "eta") for k in (1, 2, 3)),
        "V1", "W1_norm", "W2_norm",
        *(f"{s}[{k}]" for s in ("du", "chi") for k in (1, 2, 3)),
    )
    SIGNALS = ("q", "dq", "i", "q_d", "dq_d", "ddq_d")

    def _compute_outputs(self, nn) -> list[float]:
        u = nn.output(*self._read_signals(self._values))
        du, chi = (nn.du, nn.chi) if isinstance(nn, SaturationAwareNNController) else (
            _ZERO3, _ZERO3)
        return [*u, *nn.xi, *nn.eta, nn.V1_value, nn.W1_norm, nn.W2_norm, *du, *chi]


class PDControllerLogic(ControllerLogic):
    """PDController: u_e = lambda1 de + lambda2 e."""

    component_name = "PDController"
    OUTPUTS = tuple(f"u_e[{k}]" for k in (1, 2, 3))
    SIGNALS = ("q", "dq", "q_d", "dq_d")

    def _compute_outputs(self, pd) -> list[float]:
        q, dq, q_d, dq_d = self._read_signals(self._values)
        return pd.output(q, dq, _ZERO3, q_d, dq_d, _ZERO3)  # PD reads neither i nor ddq_d
