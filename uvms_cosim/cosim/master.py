"""A fixed-step co-simulation master for FMI 2.0 and 3.0 co-simulation FMUs, on fmpy.

It runs any FMI 2.0 or 3.0 CS FMUs that a :class:`~uvms_cosim.cosim.scenario.System`
names, not only this project's, in one system: it knows nothing of the physics.

FMI 3.0 arrays
    The system sees each element of an array variable ``q`` of an FMI 3.0 FMU as a
    scalar ``q[k]`` (see ``scenario.read_model_info``). A get of elements reads their
    whole arrays with one fmi3GetFloat64 (Int32, Boolean) and picks the elements; a set
    writes whole arrays, keeping the last value of each element the master set (or
    its start value), so that one element can be connected on its own. When the
    elements are whole arrays in order, the values go straight into the exchange
    buffer.

Time grid
    t_k = start + k h for k = 0..n (never accumulated), with n + 1 recorded rows;
    the last row is t = stop, unless an FMU ends its model earlier (see :func:`run`).

Gauss-Seidel (default)
    At each communication point the components are visited in a topological order
    of the direct-feedthrough graph (:func:`exchange_order`): the outputs of a
    component are read and set into the inputs they feed only after all inputs that
    those outputs depend on have been set. So a controller whose u_e depends directly
    on its inputs computes u_e(t_k) from the plant's outputs at t_k: no artificial
    delay. Then the recorded outputs are read and every component steps to t_k + h.

Jacobi (``algorithm = "jacobi"``)
    The scheme of masters such as OSP libcosim: at each communication point all
    outputs are read first, then all inputs are set, then all components step. A
    direct-feedthrough output read at t_k still reflects the inputs set at t_{k-1}.
    For the controllers this means u_e(t_k) = f(q(t_{k-1}), q_d(t_{k-1}), ...) with
    the controller's own state at t_k: the command held over [t_k, t_k + h) is one
    communication step (1 ms in the paper runs) late, a pure delay of h in the loop.
    The recorded u_e is the value that was sent to the plant.

Initialization
    Instantiate, set the parameter and start values (one call per FMU and type),
    setupExperiment and enterInitializationMode for all; then, in the exchange
    order, each component leaves initialization mode and its outputs are set into
    the inputs they feed, while those components are still in initialization mode
    (FMI 2.0 allows setting inputs there). So every component leaves initialization
    with consistent inputs, and an FMU that builds its model from the parameters on
    leaving initialization reports a bad parameter there, with its own message.
    Finally all values are exchanged once more at t_0. Both algorithms start from
    these consistent values.

Per step (:func:`step_plan`) the master makes one get per FMU and type, which
reads both what the FMU sends and what is recorded of it; one set per connection
group (all connections of one type from FMU A to FMU B), which takes its run of the
values just read; and one doStep per FMU. Value references are resolved once into
ctypes arrays; the values of one type live in one ctypes array, the exchange buffer
of every call, copied once per step into a preallocated numpy array.
"""

from __future__ import annotations

import atexit
import ctypes
import math
import re
import shutil
import tempfile
import time as _time
from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .scenario import Connection, ModelInfo, System

_STATUS = ("OK", "Warning", "Discard", "Error", "Fatal", "Pending")

# pythonfmu reports a Python exception with this line: the exception's text only,
# after whatever the slave logged itself.
_GENERIC_PREFIX = "Fatal py exception encountered"
_GENERIC = re.compile(r"Fatal py exception encountered: \[(\w+)\][^\n]*\n?(.*)", re.DOTALL)
# A wrapper layer's note that points back at the messages before it.
_POINTER = "see the messages before this one"
_ERROR, _FATAL = 3, 4


class AlgebraicLoopError(ValueError):
    """The connections close a loop of direct feedthrough."""


class InitializationError(RuntimeError):
    """An FMU could not be loaded, instantiated or initialized (no step was taken)."""


@dataclass(frozen=True)
class LogMessage:
    """One message from an FMU's logger callback."""

    instance: str
    status: str
    category: str
    message: str


@dataclass
class RunResult:
    """What a run recorded.

    Attributes
    ----------
    time : (rows,) s, the communication points reached.
    columns : recorded "instance.variable" names.
    data : (rows, len(columns)) values (Integer and Boolean as floats).
    steps : communication steps completed.
    wall_time : s, initialization and stepping.
    partial : None for a complete run, else {"time": t, "reason": text} of the failure.
    log : the FMUs' log messages.
    stopped_early : None, or {"time": t, "instance": name, "reason": text} when an FMU
        ended the simulation before the stop time (see :func:`run`); the last row is
        then recorded at t, the FMU's fmi2LastSuccessfulTime.
    """

    time: np.ndarray
    columns: list[str]
    data: np.ndarray
    steps: int
    wall_time: float
    partial: dict | None = None
    log: list[LogMessage] = field(default_factory=list)
    stopped_early: dict | None = None

    def signal(self, name: str) -> np.ndarray:
        """The recorded column ``name`` ("instance.variable")."""
        return self.data[:, self.columns.index(name)]

    def signals(self) -> dict[str, np.ndarray]:
        """Every recorded column by name."""
        return {c: self.data[:, j] for j, c in enumerate(self.columns)}


# --------------------------------------------------------------------------- ordering
def feedthrough_edges(models: Mapping[str, ModelInfo],
                      connections: Iterable[Connection]) -> dict[str, set[str]]:
    """A -> {B}: B must be visited after A at a communication point.

    There is an edge when a connection from A ends at an input of B that one of B's
    connected outputs depends on directly (an output without a ``dependencies``
    attribute depends on every input, as FMI 2.0 specifies).
    """
    connections = list(connections)
    used: dict[str, set[str]] = {inst: set() for inst in models}
    for c in connections:
        used[c.src].add(c.src_var)
    direct: dict[str, set[str]] = {}
    for inst, outputs in used.items():
        model = models[inst]
        direct[inst] = set().union(*(model.inputs_of(o) for o in outputs)) if outputs else set()
    edges: dict[str, set[str]] = {inst: set() for inst in models}
    for c in connections:
        if c.dst_var in direct[c.dst]:
            edges[c.src].add(c.dst)
    return edges


def exchange_order(models: Mapping[str, ModelInfo],
                   connections: Iterable[Connection]) -> list[str]:
    """Instances in an order that respects direct feedthrough (Kahn's algorithm).

    Ties keep the order of ``models``, so the order is deterministic.

    Raises
    ------
    AlgebraicLoopError
        If the direct-feedthrough connections form a loop; the message names it.
    """
    edges = feedthrough_edges(models, connections)
    indegree = {inst: 0 for inst in models}
    for targets in edges.values():
        for b in targets:
            indegree[b] += 1
    order: list[str] = []
    ready = [inst for inst in models if indegree[inst] == 0]
    while ready:
        inst = ready.pop(0)
        order.append(inst)
        for b in sorted(edges[inst], key=list(models).index):
            indegree[b] -= 1
            if indegree[b] == 0:
                ready.append(b)
                ready.sort(key=list(models).index)
    if len(order) < len(models):
        cycle = _find_cycle(edges, [i for i in models if i not in order])
        raise AlgebraicLoopError(
            "algebraic loop of direct feedthrough: " + " -> ".join([*cycle, cycle[0]])
            + "; the outputs of each of " + ", ".join(cycle) + " depend directly on inputs "
            "fed by the next, so no exchange order exists (break the loop with a component "
            "whose connected outputs do not depend on its inputs)"
        )
    return order


def _find_cycle(edges: Mapping[str, set[str]], candidates: list[str]) -> list[str]:
    rest = set(candidates)
    for start in candidates:
        path, seen = [start], {start: 0}
        node = start
        while True:
            nxt = next((b for b in sorted(edges[node], key=candidates.index) if b in rest),
                       None) if node in rest else None
            if nxt is None:
                break
            if nxt in seen:
                return path[seen[nxt]:]
            seen[nxt] = len(path)
            path.append(nxt)
            node = nxt
    return candidates


# --------------------------------------------------------------------------- running
_C_TYPES = {"Real": ctypes.c_double, "Integer": ctypes.c_int, "Boolean": ctypes.c_int}


def _call_type(kind: str) -> str:
    """The FMI calls that get and set a variable type: an Enumeration's are Integer's."""
    return "Integer" if kind == "Enumeration" else kind


def _vr_array(vrs: list[int]):
    return (ctypes.c_uint * len(vrs))(*vrs)


def fmi_calls(fmu) -> dict[str, Callable]:
    """The FMI functions of a loaded fmpy ``FMU2Slave`` that the loop calls per step.

    Keys "getReal", "setReal", "doStep"; each takes the C arguments (component,
    ctypes arrays, counts) and raises fmpy's ``FMICallException`` on a status above
    fmi2Warning.
    """
    return {"getReal": fmu.fmi2GetReal, "setReal": fmu.fmi2SetReal, "doStep": fmu.fmi2DoStep}


_LOG_SINK: list[list[LogMessage]] = [[]]
_CALLBACKS = None


def host_callbacks():
    """The one callbacks struct of this process, created on first use.

    fmpy's variadic-formatting logger proxy keeps a single Python logger for the
    whole process, so a per-run logger could be called after it was freed. One
    logger lives for the process and appends to the current run's list; the
    instance is taken from each message.
    """
    global _CALLBACKS
    if _CALLBACKS is None:
        from fmpy import calloc, free
        from fmpy.fmi2 import (
            fmi2CallbackAllocateMemoryTYPE,
            fmi2CallbackFreeMemoryTYPE,
            fmi2CallbackFunctions,
            fmi2CallbackLoggerTYPE,
        )
        from fmpy.logging import addLoggerProxy

        def logger(_env, instance, status, category, message) -> None:
            label = _STATUS[status] if 0 <= status < len(_STATUS) else str(status)
            _LOG_SINK[0].append(LogMessage(
                (instance or b"").decode("utf-8", "replace"), label,
                (category or b"").decode("utf-8", "replace"),
                (message or b"").decode("utf-8", "replace")))

        callbacks = fmi2CallbackFunctions()
        callbacks.logger = fmi2CallbackLoggerTYPE(logger)
        callbacks.allocateMemory = fmi2CallbackAllocateMemoryTYPE(calloc)
        callbacks.freeMemory = fmi2CallbackFreeMemoryTYPE(free)
        addLoggerProxy(ctypes.byref(callbacks))
        _CALLBACKS = callbacks
    return _CALLBACKS


class SimulationEnded(Exception):  # noqa: N818 (a request of the FMU, not an error)
    """An FMI 3.0 FMU's doStep set terminateSimulation: it ends the simulation at ``time``."""

    def __init__(self, time: float) -> None:
        super().__init__(time)
        self.time = time


_C_TYPES3 = {"Real": ctypes.c_double, "Integer": ctypes.c_int32, "Boolean": ctypes.c_bool}


def _start_value(kind: str, text: object):
    if kind == "Boolean":
        return str(text).strip().lower() in ("true", "1")
    if kind == "Integer":
        return int(text)
    return float(text)


class _Instance:
    """One loaded FMU, instantiated with the process's logger."""

    def __init__(self, name: str, model: ModelInfo, unzip_dir: str) -> None:
        from fmpy.fmi2 import FMU2Slave
        from fmpy.fmi3 import FMU3Slave

        self.name = name
        self.model = model
        self.fmi3 = model.fmi_version == "3.0"
        self.instantiated = False
        self.status = 0
        """The worst status a call returned: after an error only freeInstance is made,
        after a fatal status no call at all."""
        self.callbacks = None if self.fmi3 else host_callbacks()
        slave = FMU3Slave if self.fmi3 else FMU2Slave
        self.fmu = slave(guid=model.guid, unzipDirectory=unzip_dir,
                         modelIdentifier=model.identifier, instanceName=name)
        # FMI 3.0: the current values of the settable arrays, by value reference.
        self._current: dict[int, list] = {}

    def instantiate(self) -> None:
        # loggingOn: pythonfmu forwards even error messages only with logging on.
        if self.fmi3:
            self.fmu.instantiate(loggingOn=True, logMessage=self._log3)
        else:
            self.fmu.instantiate(callbacks=self.callbacks, loggingOn=True)
        self.instantiated = True

    def _log3(self, _env, status, category, message) -> None:
        label = _STATUS[status] if 0 <= status < len(_STATUS) else str(status)
        _LOG_SINK[0].append(LogMessage(self.name, label,
                                       (category or b"").decode("utf-8", "replace"),
                                       (message or b"").decode("utf-8", "replace")))

    def enter_initialization(self, start: float, stop: float) -> None:
        if self.fmi3:
            self.fmu.enterInitializationMode(startTime=start, stopTime=stop)
        else:
            self.fmu.setupExperiment(startTime=start, stopTime=stop)
            self.fmu.enterInitializationMode()

    def stepper(self) -> Callable:
        """doStep(component, t, h, noSetFMUStatePriorToCurrentPoint) of this FMU; for
        FMI 3.0 it raises :class:`SimulationEnded` when the FMU ends the simulation."""
        if not self.fmi3:
            return self.fmu.fmi2DoStep
        from fmpy.fmi3 import fmi3Boolean, fmi3Float64

        flags = [fmi3Boolean(), fmi3Boolean(), fmi3Boolean()]
        last = fmi3Float64()
        refs = [ctypes.byref(f) for f in flags] + [ctypes.byref(last)]
        do_step, terminate = self.fmu.fmi3DoStep, flags[1]

        def step(c, t: float, h: float, no_set: int) -> None:
            do_step(c, t, h, no_set, *refs)
            if terminate.value:
                raise SimulationEnded(last.value)

        return step

    def current(self, vr: int) -> list:
        """FMI 3.0: the values of array (or scalar) ``vr`` as last set, or its starts."""
        if vr not in self._current:
            elements = sorted((v for v in self.model.variables.values() if v.vr == vr),
                              key=lambda v: v.element)
            self._current[vr] = [_start_value(_call_type(v.type), v.start)
                                 if v.start is not None else 0 for v in elements]
        return self._current[vr]

    def _layout(self, names) -> tuple[list[int], list[tuple[int, int]], list[int], int]:
        """FMI 3.0: the arrays that hold ``names`` (in order of first use), each
        name's (array, element), its position in those arrays' values, their count."""
        variables = self.model.variables
        arrays: list[int] = []
        offsets: dict[int, int] = {}
        total = 0
        for name in names:
            v = variables[name]
            if v.vr not in offsets:
                arrays.append(v.vr)
                offsets[v.vr] = total
                total += v.size
        elements = [(variables[n].vr, variables[n].element) for n in names]
        return arrays, elements, [offsets[a] + e for a, e in elements], total

    def reader(self, kind: str, names) -> tuple[Callable, object, int]:
        """(get, vrs, nvr): ``get(component, vrs, nvr, buffer)`` puts the values of the
        scalars ``names`` into ``buffer``, in order."""
        if not self.fmi3:
            return (self.getter(kind), _vr_array([self.model.variables[v].vr for v in names]),
                    len(names))
        arrays, _elements, positions, total = self._layout(names)
        get = {"Real": self.fmu.fmi3GetFloat64, "Integer": self.fmu.fmi3GetInt32,
               "Boolean": self.fmu.fmi3GetBoolean}[kind]
        if positions == list(range(total)) and kind != "Boolean":
            def read(c, vrs, nvr, buffer) -> None:
                get(c, vrs, nvr, buffer, total)
        else:
            values = (_C_TYPES3[kind] * total)()

            def read(c, vrs, nvr, buffer) -> None:
                get(c, vrs, nvr, values, total)
                for j, k in enumerate(positions):
                    buffer[j] = values[k]
        return read, _vr_array(arrays), len(arrays)

    def writer(self, kind: str, names) -> tuple[Callable, object, int]:
        """(set, vrs, nvr): ``set(component, vrs, nvr, buffer)`` sets the scalars
        ``names`` to the values of ``buffer``, in order."""
        if not self.fmi3:
            return (self.setter(kind), _vr_array([self.model.variables[v].vr for v in names]),
                    len(names))
        arrays, elements, positions, total = self._layout(names)
        set_ = {"Real": self.fmu.fmi3SetFloat64, "Integer": self.fmu.fmi3SetInt32,
                "Boolean": self.fmu.fmi3SetBoolean}[kind]
        if positions == list(range(total)) and kind != "Boolean":
            def write(c, vrs, nvr, buffer) -> None:
                set_(c, vrs, nvr, buffer, total)
        else:
            values = (_C_TYPES3[kind] * total)()
            current = [(self.current(a), e) for a, e in elements]
            whole = [self.current(a) for a in arrays]

            def write(c, vrs, nvr, buffer) -> None:
                for (now, e), x in zip(current, buffer):
                    now[e] = x
                values[:] = [x for now in whole for x in now]
                set_(c, vrs, nvr, values, total)
        return write, _vr_array(arrays), len(arrays)

    def set_values(self, values: Mapping[str, object]) -> None:
        if self.fmi3:
            self._set_values3(values)
            return
        by_type: dict[str, tuple[list[int], list]] = {}
        for name, value in values.items():
            v = self.model.variables[name]
            vrs, vals = by_type.setdefault(_call_type(v.type), ([], []))
            vrs.append(v.vr)
            vals.append(value)
        setters = {"Real": self.fmu.setReal, "Integer": self.fmu.setInteger,
                   "Boolean": self.fmu.setBoolean, "String": self.fmu.setString}
        for kind, (vrs, vals) in by_type.items():
            setters[kind](vrs, vals)

    def _set_values3(self, values: Mapping[str, object]) -> None:
        """FMI 3.0: one set per type of every array with an element in ``values``,
        its other elements at their start values."""
        by_type: dict[str, list[int]] = {}
        for name, value in values.items():
            v = self.model.variables[name]
            kind = _call_type(v.type)
            self.current(v.vr)[v.element] = value
            if v.vr not in by_type.setdefault(kind, []):
                by_type[kind].append(v.vr)
        setters = {"Real": self.fmu.setFloat64, "Integer": self.fmu.setInt32,
                   "Boolean": self.fmu.setBoolean, "String": self.fmu.setString}
        for kind, vrs in by_type.items():
            setters[kind](vrs, [x for vr in vrs for x in self.current(vr)])

    def getter(self, kind: str):
        return {"Real": self.fmu.fmi2GetReal, "Integer": self.fmu.fmi2GetInteger,
                "Boolean": self.fmu.fmi2GetBoolean}[kind]

    def setter(self, kind: str):
        return {"Real": self.fmu.fmi2SetReal, "Integer": self.fmu.fmi2SetInteger,
                "Boolean": self.fmu.fmi2SetBoolean}[kind]

    def free(self) -> None:
        """Terminate and free the instance, as far as FMI 2.0 allows in its state.

        After fmi2Error the instance may only be reset or freed; after fmi2Fatal it
        may not be called at all (pythonfmu, for one, has then already released the
        instance's Python objects, and freeing it again corrupts the host's heap), so
        it is left allocated.
        """
        if not self.instantiated or self.status >= _FATAL:
            return
        self.instantiated = False
        if self.status < _ERROR:
            try:
                self.fmu.terminate()
            except Exception:  # the run's outcome is already decided; free regardless
                pass
        try:
            self.fmu.freeInstance()
        except Exception:
            pass


def fmu_messages(log: Iterable[LogMessage], instance: str) -> str:
    """The cause of an instance's failure, from what it logged, for a one-line report.

    The first error the FMU itself logged is the cause; after it come the echoes of
    wrappers: pythonfmu's "Fatal py exception" line, which holds only the text of a
    Python exception, and a guard layer's note that refers back to the messages
    before it. Those are used, in that order, only when the FMU said nothing else;
    then the first warning. The instance name that a slave may put in front of its
    message is dropped.
    """
    mine = [m for m in log if m.instance == instance and m.status not in ("OK", "Pending")]
    errors = [m.message.strip() for m in mine if m.status in ("Error", "Fatal", "Discard")]
    own = [t for t in errors if not t.startswith(_GENERIC_PREFIX) and _POINTER not in t]
    python = [_GENERIC.match(t) for t in errors if t.startswith(_GENERIC_PREFIX)]
    if own:
        text = own[0]
    elif python and python[0]:
        call, said = python[0].group(1), " ".join(python[0].group(2).split())
        text = f"the Python model raised {said or 'an exception'} in {call}"
    elif errors:
        text = errors[0]
    else:
        text = next((m.message.strip() for m in mine if m.status == "Warning"), "")
    return text[len(instance) + 2:] if text.startswith(f"{instance}: ") else text


def format_log(log: Iterable[LogMessage]) -> str:
    """The FMUs' messages as text, one per line: instance, status, category, message.

    A message of several lines continues on lines indented by two spaces.
    """
    lines = []
    for m in log:
        first, *rest = m.message.rstrip("\n").split("\n")
        lines.append(f"{m.instance} [{m.status}] {m.category}: {first}")
        lines += [f"  {line}" for line in rest]
    return "\n".join(lines) + "\n" if lines else ""


def _failure(instances: Mapping[str, _Instance], instance: str, exc: BaseException,
             log: list[LogMessage], what: str) -> str:
    model = instances[instance].model.model_name if instance in instances else "?"
    said = fmu_messages(log, instance)
    status = getattr(exc, "status", None)
    function = getattr(exc, "function", None)
    if function and status is not None and 0 <= status < len(_STATUS):
        detail = f"{function} returned {_STATUS[status].lower()}"
    else:
        detail = str(exc) or type(exc).__name__
    if said and function and said.startswith(f"{function} "):
        return f"{instance} ({model}): {said} ({detail})"  # the FMU named call and time
    return f"{instance} ({model}): {what}: " + (f"{said} ({detail})" if said else detail)


def _note_status(instances: Mapping[str, _Instance], instance: str,
                 exc: BaseException | None) -> None:
    """Remember the status of the failed call (fmpy's exception holds it)."""
    status = getattr(exc, "status", None)
    if instance in instances and isinstance(status, int):
        instances[instance].status = max(instances[instance].status, status)


def run(system: System, progress: Callable[[int, int], None] | None = None,
        algorithm: str | None = None) -> RunResult:
    """Co-simulate ``system`` from start to stop at its fixed communication step.

    Parameters
    ----------
    system : a resolved scenario whose model infos were read from .fmu files.
    progress : ``progress(k, n)`` after step k of n, about 200 times a run.
    algorithm : "gauss-seidel" or "jacobi"; None takes the scenario's.

    An FMU that returns fmi2Discard from doStep with fmi2GetBooleanStatus(
    fmi2Terminated) true asks to end the simulation (FMI 2.0): the other FMUs finish
    that step, the outputs are exchanged and recorded once more, at the FMU's
    fmi2LastSuccessfulTime, and the run ends normally with ``stopped_early`` set.

    Returns
    -------
    RunResult
        Complete, or with ``partial`` set when an FMU failed after initialization;
        the rows recorded before the failure are kept.

    Raises
    ------
    InitializationError
        If an FMU fails to load, instantiate or initialize; the message quotes what
        the FMU logged.
    AlgebraicLoopError
        If the connections form a loop of direct feedthrough.
    """
    exp = system.experiment
    algorithm = algorithm or exp.algorithm
    plan = step_plan(system, algorithm)
    order = list(plan.steps)
    n = exp.steps
    h = exp.step
    log: list[LogMessage] = []
    _LOG_SINK[0] = log
    instances: dict[str, _Instance] = {}
    wall0 = _time.perf_counter()
    current = ""
    try:
        for inst in order:
            model = system.models[inst]
            current = inst
            if model.path is None:
                raise InitializationError(f"{inst} ({model.model_name}): no FMU file")
            instances[inst] = _Instance(inst, model, _extracted(model.path))
        stage = "instantiation failed"
        try:
            for inst in order:
                current = inst
                instances[inst].instantiate()
            stage = "setting the parameter and start values failed"
            for inst in order:
                current = inst
                instances[inst].set_values(system.values[inst])
            stage = "initialization failed"
            for inst in order:
                current = inst
                instances[inst].enter_initialization(exp.start, exp.stop)
            reads, late, copies, arrays = _resolve(plan, system, instances, n + 1)
            # Leave initialization in the exchange order, handing each component's
            # outputs on to the components it feeds while they are still initializing,
            # so that every component leaves initialization with consistent inputs.
            for inst in order:
                current = inst
                instances[inst].fmu.exitInitializationMode()
                current = _propagate([r for r in reads if r[5] == inst])
            stage = "exchanging the start values failed"
            current = _propagate(reads)
        except _ExchangeError as exc:
            _note_status(instances, exc.instance, exc.__cause__)
            raise InitializationError(_failure(instances, exc.instance, exc.__cause__, log,
                                               stage)) from None
        except Exception as exc:
            _note_status(instances, current, exc)
            raise InitializationError(_failure(instances, current, exc, log, stage)) from None

        steppers = [(instances[i].stepper(), instances[i].fmu.component, i) for i in order]
        rows, done, partial, stopped = _loop(reads, late, copies, steppers, exp.start, h, n,
                                             plan.jacobi, progress, instances, log)
        wall = _time.perf_counter() - wall0
        data = np.empty((rows, len(system.record)))
        for cols, arr in arrays:
            data[:, cols] = arr[:rows]
        times = exp.start + np.arange(rows) * h
        if stopped is not None and rows > done:  # the row recorded after the last step
            times[-1] = stopped["time"]
        return RunResult(times, system.columns(), data, done, wall, partial, log, stopped)
    except InitializationError:
        raise
    except Exception as exc:  # loading failed: a broken FMU file is bad input too
        raise InitializationError(_failure(instances, current, exc, log,
                                           "loading the FMU failed")) from None
    finally:
        for m in log:  # an instance that logged fmi2Fatal is past any call
            if m.status == "Fatal" and m.instance in instances:
                instances[m.instance].status = _FATAL
        for inst in reversed(order):
            if inst in instances:
                instances[inst].free()


_EXTRACTED: dict[tuple[str, int, int], str] = {}
_EXTRACT_ROOT: list[Path] = []


def _extracted(path: Path) -> str:
    """The folder of FMU ``path`` unzipped, once per process and version of the file.

    Later runs in the same process (a sweep's worker, ``compare``) reuse it: a
    pythonfmu FMU imports its Python modules once per process from the folder it was
    first loaded from, so a fresh folder per run would only cost the unzipping and a
    re-import of the FMU's embedded package. The folders go when the process exits.
    """
    from fmpy import extract

    stat = path.stat()
    key = (str(path.resolve()), stat.st_size, stat.st_mtime_ns)
    if key not in _EXTRACTED:
        if not _EXTRACT_ROOT:
            root = Path(tempfile.mkdtemp(prefix="uvms-cosim-fmus-"))
            atexit.register(shutil.rmtree, root, True)
            _EXTRACT_ROOT.append(root)
        target = _EXTRACT_ROOT[0] / f"{len(_EXTRACTED)}-{path.stem}"
        _EXTRACTED[key] = extract(str(path), unzipdir=str(target))
    return _EXTRACTED[key]


@dataclass(frozen=True)
class Send:
    """A set call: the values at ``start`` of a :class:`Read` into inputs of ``dst``."""

    dst: str
    start: int
    inputs: tuple[str, ...]


@dataclass(frozen=True)
class Read:
    """A get call: values of one type of one FMU, and the set calls they feed.

    ``offset`` is where the values go in the concatenation of all reads of the type,
    in plan order (``reads``, then ``late``): the row that a step records.
    """

    instance: str
    type: str
    variables: tuple[str, ...]
    offset: int
    sends: tuple[Send, ...] = ()


@dataclass(frozen=True)
class StepPlan:
    """The FMI calls of one communication point.

    reads : in the exchange order. Gauss-Seidel makes each read's set calls right
        after it; Jacobi makes all reads, then all set calls.
    late : recorded outputs that depend on an input set after their FMU's read (an
        unconnected feedthrough output); read after all set calls.
    steps : the doStep order.
    record : (type, offset) of each recorded variable, in ``System.record`` order.
    """

    reads: tuple[Read, ...]
    late: tuple[Read, ...]
    steps: tuple[str, ...]
    record: tuple[tuple[str, int], ...]
    jacobi: bool


def step_plan(system: System, algorithm: str = "gauss-seidel") -> StepPlan:
    """The FMI calls that :func:`run` makes at each communication point.

    One get per FMU and type holds both what the FMU sends and what is recorded of
    it, and one set per connected pair of FMUs and type takes a run of those values;
    so a step costs at most one get per FMU and type, one set per connection group
    and one doStep per FMU (plus a late get for outputs that must be read after the
    exchange, which the paper scenarios have none of).
    """
    order = exchange_order(system.models, system.connections)
    jacobi = algorithm == "jacobi"
    position = {inst: k for k, inst in enumerate(order)}
    groups: dict[tuple[str, str, str], list[Connection]] = {}
    for c in system.connections:
        groups.setdefault((c.src, c.dst, _call_type(c.type)), []).append(c)
    # Gauss-Seidel reads an FMU before the sets from FMUs later in the order (or from
    # itself): those inputs are not yet set when it is read.
    unset: dict[str, set[str]] = {inst: set() for inst in order}
    if not jacobi:
        for (src, dst, _), conns in groups.items():
            if position[src] >= position[dst]:
                unset[dst].update(c.dst_var for c in conns)
    recorded: dict[tuple[str, str], list[str]] = {}
    for inst, var in system.record:
        kind = _call_type(system.models[inst].variables[var].type)
        recorded.setdefault((inst, kind), []).append(var)

    by_destination = sorted(groups.items(), key=lambda item: position[item[0][1]])

    offsets = dict.fromkeys(_C_TYPES, 0)
    where: dict[tuple[str, str], tuple[str, int]] = {}
    reads: list[Read] = []
    deferred: list[tuple[str, str, list[str]]] = []
    for inst in order:
        model = system.models[inst]
        for kind in _C_TYPES:
            variables: list[str] = []
            sends = []
            for (src, dst, k), conns in by_destination:
                if src == inst and k == kind:
                    sends.append(Send(dst, len(variables), tuple(c.dst_var for c in conns)))
                    variables += [c.src_var for c in conns]
            for j, var in enumerate(variables):
                where.setdefault((inst, var), (kind, offsets[kind] + j))
            late = []
            for var in recorded.get((inst, kind), []):
                if (inst, var) in where:
                    continue
                if model.inputs_of(var) & unset[inst]:
                    late.append(var)
                    continue
                where[(inst, var)] = (kind, offsets[kind] + len(variables))
                variables.append(var)
            if variables:
                reads.append(Read(inst, kind, tuple(variables), offsets[kind], tuple(sends)))
                offsets[kind] += len(variables)
            if late:
                deferred.append((inst, kind, late))
    late_reads = []
    for inst, kind, variables in deferred:
        for j, var in enumerate(variables):
            where[(inst, var)] = (kind, offsets[kind] + j)
        late_reads.append(Read(inst, kind, tuple(variables), offsets[kind]))
        offsets[kind] += len(variables)
    missing = [f"{i}.{v}" for i, v in system.record if (i, v) not in where]
    if missing:
        raise ValueError(f"cannot record {', '.join(missing)}: only Real, Integer and "
                         "Boolean variables are recorded")
    return StepPlan(tuple(reads), tuple(late_reads), tuple(order),
                    tuple(where[key] for key in system.record), jacobi)


def _resolve(plan: StepPlan, system: System, instances: Mapping[str, _Instance], rows: int):
    """The plan in ctypes: ``(reads, late, copies, arrays)``.

    reads, late : (get, component, vrs, n, buffer, instance, sends) per read, with
        sends a list of (set, component, vrs, n, buffer, instance). The buffers of one
        type are consecutive slices of one ctypes array, and a set's buffer is the run
        of its read's buffer that it sends: no value is copied between the calls.
    copies : (view, positions, array): after the reads, row k of ``array`` takes the
        recorded ``positions`` of ``view`` (all of it, in one copy, when everything
        read is recorded).
    arrays : (columns of the result, array) for assembling the result.
    """
    totals = dict.fromkeys(_C_TYPES, 0)
    for r in (*plan.reads, *plan.late):
        totals[r.type] = max(totals[r.type], r.offset + len(r.variables))
    wholes = {kind: (ctype * totals[kind])() for kind, ctype in _C_TYPES.items()
              if totals[kind]}

    def view(kind: str, start: int, n: int):
        ctype = _C_TYPES[kind]
        return (ctype * n).from_buffer(wholes[kind], start * ctypes.sizeof(ctype))

    def resolve(r: Read) -> tuple:
        src = instances[r.instance]
        sends = []
        for s in r.sends:
            dst = instances[s.dst]
            sends.append((*_on(dst, dst.writer(r.type, s.inputs)),
                          view(r.type, r.offset + s.start, len(s.inputs)), s.dst))
        return (*_on(src, src.reader(r.type, r.variables)),
                view(r.type, r.offset, len(r.variables)), r.instance, sends)

    copies, arrays = [], []
    for kind, whole in wholes.items():
        picked = sorted((offset, j) for j, (k, offset) in enumerate(plan.record) if k == kind)
        if not picked:
            continue
        positions = np.array([offset for offset, _ in picked])
        arr = np.zeros((rows, len(picked)))
        every = len(picked) == totals[kind]  # sorted and unique: then 0, 1, ..., total - 1
        copies.append((np.ctypeslib.as_array(whole), None if every else positions, arr))
        arrays.append((np.array([j for _, j in picked]), arr))
    return ([resolve(r) for r in plan.reads], [resolve(r) for r in plan.late], copies,
            arrays)


def _on(instance: _Instance, call: tuple[Callable, object, int]) -> tuple:
    """(function, component, vrs, nvr) of a reader or writer of ``instance``."""
    function, vrs, nvr = call
    return function, instance.fmu.component, vrs, nvr


class _ExchangeError(Exception):
    def __init__(self, instance: str) -> None:
        super().__init__(instance)
        self.instance = instance


def _propagate(reads: list[tuple]) -> str:
    """Make each read and its set calls, in order; returns "" (for the caller's bookkeeping)."""
    for get, sc, svr, nv, buf, src, sends in reads:
        try:
            get(sc, svr, nv, buf)
        except Exception as exc:
            raise _ExchangeError(src) from exc
        for set_, dc, dvr, dn, dbuf, dst in sends:
            try:
                set_(dc, dvr, dn, dbuf)
            except Exception as exc:
                raise _ExchangeError(dst) from exc
    return ""


def _loop(reads, late, copies, steppers, start: float, h: float, n: int, jacobi: bool,
          progress, instances, log) -> tuple[int, int, dict | None, dict | None]:
    """The communication loop.

    Returns (rows recorded, steps done, partial or None, stopped early or None). After
    an FMU ended the simulation, one more row is recorded, unless that FMU made no
    progress in its last step (then the row before it is already its last state).
    """
    from fmpy.fmi1 import FMICallException

    stride = max(1, n // 200)
    rows = done = 0
    stopped: dict | None = None
    phase = ""
    src = dst = inst = ""
    t = start
    try:
        for k in range(n + 1):
            t = start + k * h
            phase = "exchange"
            if jacobi:
                for get, sc, svr, nv, buf, src, _sends in reads:  # noqa: B007
                    get(sc, svr, nv, buf)
            else:
                for get, sc, svr, nv, buf, src, sends in reads:  # noqa: B007
                    get(sc, svr, nv, buf)
                    for set_, dc, dvr, dn, dbuf, dst in sends:  # noqa: B007
                        set_(dc, dvr, dn, dbuf)
            phase = "record"
            for get, c, vr, nv, buf, inst, _sends in late:  # noqa: B007
                get(c, vr, nv, buf)
            for whole, positions, arr in copies:
                if positions is None:
                    arr[k] = whole
                else:
                    arr[k] = whole[positions]
            if jacobi:
                phase = "set"
                for _get, _sc, _svr, _nv, _buf, src, sends in reads:  # noqa: B007
                    for set_, dc, dvr, dn, dbuf, dst in sends:  # noqa: B007
                        set_(dc, dvr, dn, dbuf)
            rows = k + 1
            if k == n or stopped is not None:
                break
            phase = "step"
            mark = len(log)
            for do_step, c, inst in steppers:  # noqa: B007
                try:
                    do_step(c, t, h, 1)
                except SimulationEnded as exc:
                    end = max(exc.time, t) if math.isfinite(exc.time) else t
                    if stopped is None or end < stopped["time"]:
                        stopped = _stop_record(instances[inst], end, t, log,
                                               "terminateSimulation")
                except FMICallException as exc:
                    end = _terminated_at(instances[inst], exc, t, log[mark:])
                    if end is None:
                        raise
                    if stopped is None or end < stopped["time"]:
                        stopped = _stop_record(instances[inst], end, t, log)
            done = k + 1
            if stopped is not None and stopped["time"] <= t:
                done = k  # the FMU did not get past t: the row at t is the last
                break
            if progress is not None and done % stride == 0:
                progress(done, n)
    except Exception as exc:
        # The loop variables src, dst and inst still name the component that failed.
        function = getattr(exc, "function", "") or ""
        if phase in ("exchange", "set"):
            setting = function.startswith(("fmi2Set", "fmi3Set"))
            inst = dst if phase == "set" or setting else src
            what = "exchanging values failed"
        elif phase == "record":
            what = "reading the recorded outputs failed"
        else:
            what = "doStep failed"
        _note_status(instances, inst, exc)
        reason = _failure(instances, inst, exc, log, f"{what} at t = {t:.6g} s")
        return rows, done, {"time": t, "instance": inst, "reason": reason}, None
    return rows, done, None, stopped


def _terminated_at(instance: _Instance, exc: Exception, t: float,
                   step_log: list[LogMessage]) -> float | None:
    """When a doStep from t that raised ``exc`` is the FMU asking to end the simulation
    (fmi2Discard, then fmi2GetBooleanStatus(fmi2Terminated) true), the time it reached:
    its fmi2LastSuccessfulTime, not before t (t when it cannot say). Otherwise None: a
    failure.

    A step for which the FMU logged an error is a failure even so: pythonfmu, for one,
    answers fmi2Terminated true after every step its model refused.
    """
    from fmpy.fmi2 import fmi2LastSuccessfulTime, fmi2Terminated

    if getattr(exc, "status", None) != 2:  # fmi2Discard
        return None
    if any(m.instance == instance.name and m.status in ("Error", "Fatal") for m in step_log):
        return None
    try:
        if not instance.fmu.getBooleanStatus(fmi2Terminated):
            return None
    except Exception:  # an FMU that cannot tell has not asked to terminate
        return None
    try:
        end = float(instance.fmu.getRealStatus(fmi2LastSuccessfulTime))
    except Exception:
        return t
    return max(end, t) if math.isfinite(end) else t


def _stop_record(instance: _Instance, end: float, t: float, log: list[LogMessage],
                 flag: str = "fmi2Terminated") -> dict:
    """The ``stopped_early`` entry of an FMU that ended the simulation at ``end``."""
    said = fmu_messages(log, instance.name)
    reason = (f"{instance.name} ({instance.model.model_name}) ended the simulation at "
              f"t = {end:.6g} s ({flag} in the step from {t:.6g} s)")
    return {"time": end, "instance": instance.name,
            "reason": reason + (f": {said}" if said else "")}
