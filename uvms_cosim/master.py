"""A fixed-step co-simulation master for FMI 2.0 co-simulation FMUs, on fmpy.

It runs any FMI 2.0 CS FMUs that a :class:`~uvms_cosim.scenario.System` names, not
only this project's: it knows nothing of the physics.

Time grid
    t_k = start + k h for k = 0..n (never accumulated), with n + 1 recorded rows;
    the last row is t = stop.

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

Per step the master makes one get and one set call per connection group (all
connections of one type from FMU A to FMU B, value references resolved once into
ctypes arrays that double as the exchange buffer), one get per FMU and type for
recording (into consecutive slices of one ctypes array per type, copied once per
step into a preallocated numpy array), and one doStep per FMU.
"""

from __future__ import annotations

import atexit
import ctypes
import shutil
import tempfile
import time as _time
from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .scenario import Connection, ModelInfo, System

_STATUS = ("OK", "Warning", "Discard", "Error", "Fatal", "Pending")

# pythonfmu follows the slave's own error message with this generic line.
_GENERIC_PREFIX = "Fatal py exception encountered"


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
    """

    time: np.ndarray
    columns: list[str]
    data: np.ndarray
    steps: int
    wall_time: float
    partial: dict | None = None
    log: list[LogMessage] = field(default_factory=list)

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


def _callbacks():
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


class _Instance:
    """One loaded FMU, instantiated with the process's logger."""

    def __init__(self, name: str, model: ModelInfo, unzip_dir: str) -> None:
        from fmpy.fmi2 import FMU2Slave

        self.name = name
        self.model = model
        self.instantiated = False
        self.callbacks = _callbacks()
        self.fmu = FMU2Slave(guid=model.guid, unzipDirectory=unzip_dir,
                             modelIdentifier=model.identifier, instanceName=name)

    def instantiate(self) -> None:
        # loggingOn: pythonfmu forwards even error messages only with logging on.
        self.fmu.instantiate(callbacks=self.callbacks, loggingOn=True)
        self.instantiated = True

    def set_values(self, values: Mapping[str, object]) -> None:
        by_type: dict[str, tuple[list[int], list]] = {}
        for name, value in values.items():
            v = self.model.variables[name]
            vrs, vals = by_type.setdefault(v.type, ([], []))
            vrs.append(v.vr)
            vals.append(value)
        setters = {"Real": self.fmu.setReal, "Integer": self.fmu.setInteger,
                   "Boolean": self.fmu.setBoolean, "String": self.fmu.setString}
        for kind, (vrs, vals) in by_type.items():
            setters[kind](vrs, vals)

    def getter(self, kind: str):
        return {"Real": self.fmu.fmi2GetReal, "Integer": self.fmu.fmi2GetInteger,
                "Boolean": self.fmu.fmi2GetBoolean}[kind]

    def setter(self, kind: str):
        return {"Real": self.fmu.fmi2SetReal, "Integer": self.fmu.fmi2SetInteger,
                "Boolean": self.fmu.fmi2SetBoolean}[kind]

    def free(self, terminate: bool) -> None:
        if not self.instantiated:
            return
        self.instantiated = False
        try:
            if terminate:
                self.fmu.terminate()
        except Exception:  # the run's outcome is already decided; free regardless
            pass
        try:
            self.fmu.freeInstance()
        except Exception:
            pass


def fmu_messages(log: Iterable[LogMessage], instance: str) -> str:
    """The first error an instance logged (else its first warning), for a report.

    The first error is the cause; what follows is the echo of wrappers (pythonfmu's
    generic "Fatal py exception" line, a guard layer's note). The instance name that
    a slave may put in front of its message is dropped.
    """
    mine = [m for m in log if m.instance == instance and m.status not in ("OK", "Pending")]
    for statuses in (("Error", "Fatal", "Discard"), ("Warning",)):
        for m in mine:
            text = m.message.strip()
            if m.status in statuses and not text.startswith(_GENERIC_PREFIX):
                return text[len(instance) + 2:] if text.startswith(f"{instance}: ") else text
    return ""


def _failure(instances: Mapping[str, _Instance], instance: str, exc: BaseException,
             log: list[LogMessage], what: str) -> str:
    model = instances[instance].model.model_name if instance in instances else "?"
    said = fmu_messages(log, instance)
    status = getattr(exc, "status", None)
    if getattr(exc, "function", None) and status is not None and 0 <= status < len(_STATUS):
        detail = f"{exc.function} returned {_STATUS[status].lower()}"
    else:
        detail = str(exc) or type(exc).__name__
    return f"{instance} ({model}): {what}: " + (f"{said} ({detail})" if said else detail)


def run(system: System, progress: Callable[[int, int], None] | None = None,
        algorithm: str | None = None) -> RunResult:
    """Co-simulate ``system`` from start to stop at its fixed communication step.

    Parameters
    ----------
    system : a resolved scenario whose model infos were read from .fmu files.
    progress : ``progress(k, n)`` after step k of n, about 200 times a run.
    algorithm : "gauss-seidel" or "jacobi"; None takes the scenario's.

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
    order = exchange_order(system.models, system.connections)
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
                f = instances[inst].fmu
                f.setupExperiment(startTime=exp.start, stopTime=exp.stop)
                f.enterInitializationMode()
            groups = _connection_groups(system, instances, order)
            # Leave initialization in the exchange order, handing each component's
            # outputs on to the components it feeds while they are still initializing,
            # so that every component leaves initialization with consistent inputs.
            for inst in order:
                current = inst
                instances[inst].fmu.exitInitializationMode()
                current = _propagate([g for g in groups if g[8] == inst])
            stage = "exchanging the start values failed"
            current = _propagate(groups)
        except _ExchangeError as exc:
            raise InitializationError(_failure(instances, exc.instance, exc.__cause__, log,
                                               stage)) from None
        except Exception as exc:
            raise InitializationError(_failure(instances, current, exc, log, stage)) from None

        recorders, copies, arrays = _recorders(system, instances, n + 1)
        steppers = [(instances[i].fmu.fmi2DoStep, instances[i].fmu.component, i)
                    for i in order]
        rows, done, partial = _loop(groups, recorders, copies, steppers, exp.start, h, n,
                                    algorithm == "jacobi", progress, instances, log)
        wall = _time.perf_counter() - wall0
        data = np.empty((rows, len(system.record)))
        for cols, arr in arrays:
            data[:, cols] = arr[:rows]
        times = exp.start + np.arange(rows) * h
        return RunResult(times, system.columns(), data, done, wall, partial, log)
    except InitializationError:
        raise
    except Exception as exc:  # loading failed: a broken FMU file is bad input too
        raise InitializationError(_failure(instances, current, exc, log,
                                           "loading the FMU failed")) from None
    finally:
        # FMI 2.0 allows no further call to an instance that returned fmi2Fatal, not
        # even fmi2FreeInstance (pythonfmu, for one, has then already released the
        # instance's Python objects, and freeing it again corrupts the host's heap):
        # such an instance is left allocated.
        fatal = {m.instance for m in log if m.status == "Fatal"}
        for inst in reversed(order):
            if inst in instances and inst not in fatal:
                instances[inst].free(terminate=True)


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


def _connection_groups(system: System, instances: Mapping[str, _Instance],
                       order: list[str]) -> list[tuple]:
    """(get, src, src_vrs, n, buffer, set, dst, dst_vrs, src name, dst name) per group.

    Sorted by the position of the source in the exchange order; the buffer that the
    get fills is the one the set reads.
    """
    grouped: dict[tuple[str, str, str], tuple[list[int], list[int]]] = {}
    for c in system.connections:
        a, b = system.models[c.src], system.models[c.dst]
        svrs, dvrs = grouped.setdefault((c.src, c.dst, c.type), ([], []))
        svrs.append(a.variables[c.src_var].vr)
        dvrs.append(b.variables[c.dst_var].vr)
    groups = []
    for (src, dst, kind), (svrs, dvrs) in sorted(
            grouped.items(), key=lambda item: (order.index(item[0][0]),
                                               order.index(item[0][1]))):
        buf = (_C_TYPES[kind] * len(svrs))()
        groups.append((instances[src].getter(kind), instances[src].fmu.component,
                       _vr_array(svrs), len(svrs), buf, instances[dst].setter(kind),
                       instances[dst].fmu.component, _vr_array(dvrs), src, dst))
    return groups


class _ExchangeError(Exception):
    def __init__(self, instance: str) -> None:
        super().__init__(instance)
        self.instance = instance


def _propagate(groups: list[tuple]) -> str:
    """Exchange every group in order; returns "" (for the caller's bookkeeping)."""
    for get, sc, svr, nv, buf, set_, dc, dvr, src, dst in groups:
        try:
            get(sc, svr, nv, buf)
        except Exception as exc:
            raise _ExchangeError(src) from exc
        try:
            set_(dc, dvr, nv, buf)
        except Exception as exc:
            raise _ExchangeError(dst) from exc
    return ""


def _recorders(system: System, instances: Mapping[str, _Instance], rows: int):
    """The recording plan: ``(recorders, copies, arrays)``.

    recorders : one (get, component, vrs, n, buffer, instance) per FMU and type.
    copies : (view, array) pairs; after the gets, ``array[k] = view`` for each. The
        buffers of one type are consecutive slices of one ctypes array, so a step
        costs one copy per type, not one per FMU.
    arrays : (columns of the result, array) for assembling the result.
    """
    by_key: dict[tuple[str, str], tuple[list[int], list[int]]] = {}
    for j, (inst, var) in enumerate(system.record):
        v = system.models[inst].variables[var]
        vrs, cols = by_key.setdefault((inst, v.type), ([], []))
        vrs.append(v.vr)
        cols.append(j)
    recorders, copies, arrays = [], [], []
    for kind, ctype in _C_TYPES.items():
        keys = [key for key in by_key if key[1] == kind]
        if not keys:
            continue
        total = sum(len(by_key[key][0]) for key in keys)
        whole = (ctype * total)()
        arr = np.zeros((rows, total))
        offset = 0
        for inst, _ in keys:
            vrs, _cols = by_key[(inst, kind)]
            buf = (ctype * len(vrs)).from_buffer(whole, offset * ctypes.sizeof(ctype))
            recorders.append((instances[inst].getter(kind), instances[inst].fmu.component,
                              _vr_array(vrs), len(vrs), buf, inst))
            offset += len(vrs)
        copies.append((np.ctypeslib.as_array(whole), arr))
        arrays.append((np.array([j for key in keys for j in by_key[key][1]]), arr))
    return recorders, copies, arrays


def _loop(groups, recorders, copies, steppers, start: float, h: float, n: int, jacobi: bool,
          progress, instances, log) -> tuple[int, int, dict | None]:
    """The communication loop. Returns (rows recorded, steps done, partial or None)."""
    stride = max(1, n // 200)
    rows = done = 0
    phase = ""
    src = dst = inst = ""
    t = start
    try:
        for k in range(n + 1):
            t = start + k * h
            if jacobi:
                phase = "get"
                for get, sc, svr, nv, buf, _set, _dc, _dvr, src, _dst in groups:  # noqa: B007
                    get(sc, svr, nv, buf)
                phase = "record"
                for get, c, vr, nv, buf, inst in recorders:  # noqa: B007
                    get(c, vr, nv, buf)
                for view, arr in copies:
                    arr[k] = view
                phase = "set"
                for _get, _sc, _svr, nv, buf, set_, dc, dvr, _src, dst in groups:  # noqa: B007
                    set_(dc, dvr, nv, buf)
            else:
                phase = "exchange"
                for get, sc, svr, nv, buf, set_, dc, dvr, src, dst in groups:  # noqa: B007
                    get(sc, svr, nv, buf)
                    set_(dc, dvr, nv, buf)
                phase = "record"
                for get, c, vr, nv, buf, inst in recorders:  # noqa: B007
                    get(c, vr, nv, buf)
                for view, arr in copies:
                    arr[k] = view
            rows = k + 1
            if k == n:
                break
            phase = "step"
            for do_step, c, inst in steppers:  # noqa: B007
                do_step(c, t, h, 1)
            done = k + 1
            if progress is not None and done % stride == 0:
                progress(done, n)
    except Exception as exc:
        # The loop variables src, dst and inst still name the component that failed.
        function = getattr(exc, "function", "")
        if phase in ("get", "set", "exchange"):
            inst = dst if phase == "set" or function.startswith("fmi2Set") else src
            what = "exchanging values failed"
        elif phase == "record":
            what = "reading the recorded outputs failed"
        else:
            what = "doStep failed"
        reason = _failure(instances, inst, exc, log, f"{what} at t = {t:.6g} s")
        return rows, done, {"time": t, "instance": inst, "reason": reason}
    return rows, done, None
