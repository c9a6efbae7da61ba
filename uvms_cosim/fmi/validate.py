"""``uvms-cosim validate``: check FMUs against FMI 2.0 and against this project's contract.

Each FMU is checked in a child process (``python -m uvms_cosim.fmi.validate --child FMU``),
so that an FMU that crashes its host is reported as a problem instead of ending the
validation. The child reports each check as one JSON line on stdout, announcing a
check before running it, so the parent knows which check a crash interrupted. After a
check in which the FMU returned fmi2Fatal (fmi3Fatal), which the standard says leaves
every instance of the FMU unusable, the child stops and a fresh one goes on with the
next check: no check runs in a process that such an FMU has corrupted.

The checks of one FMU, each passed, failed (one problem or more) or skipped. First
what FMI 2.0 requires of every FMU:

- ``fmpy validate``: every problem of ``fmpy.validation.validate_fmu``;
- ``state: get/set`` and ``state: serialize``: when the FMU claims the capability, a
  state saved at t and restored (into the same instance, or serialized into a fresh
  one) gives the same outputs bit for bit as the run that went on from t;
- ``reset``: fmi2Reset and a re-run give the run of a fresh instance, bit for bit.

Then the ``contract`` checks, this project's own rules beyond the standard, which its
FMUs keep (FMI 2.0 forbids the calls below to the host, but does not oblige an FMU to
detect them, nor says what it logs):

- ``declarations``: the model description's variables are those of
  ``declarations.COMPONENTS`` (built-in FMUs only);
- ``bad call: ...``: each call the standard forbids must not return fmi2OK, and
  must log a message that names the variable or what was allowed (a wrong GUID, a
  bad step, a set on an output or a fixed parameter, NaN and inf values, ...);
- ``invalid parameter ...``: a physically invalid parameter (built-in FMUs only)
  must make fmi2ExitInitializationMode fail with a message naming it.

A failed contract check is a problem of a uvms-cosim FMU; of any other FMU it is a
``contract`` finding, reported but not counted in the exit code.

An FMI 3.0 FMU (:class:`Fmu3UnderTest`) goes through the same checks with fmpy's
``FMU3Slave`` behind :class:`Slave3`, which offers the calls the checks make (a set of
one value per array fills the array); its declarations are checked against
``arrays.fmi3_variables``, the wrong GUID becomes a wrong instantiation token, and
``several instances`` checks that two instances stepped in turn run as each alone.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import subprocess
import sys
import tempfile
import traceback
from collections.abc import Callable, Iterator, Sequence
from ctypes import byref
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

OK, WARNING, DISCARD, ERROR, FATAL, PENDING = range(6)
STATUS_NAMES = ("fmi2OK", "fmi2Warning", "fmi2Discard", "fmi2Error", "fmi2Fatal", "fmi2Pending")
MAX_EXIT_CODE = 125
"""The exit code is the number of problems, capped here: 126 and above mean other
things to a shell."""
CHILD_TIMEOUT = 600.0
"""Seconds one FMU's checks may take."""
_MARK = "@@uvms-validate "
"""Prefix of the child's report lines; anything else on its stdout is the FMU's."""

PASSED, FAILED, SKIPPED = "passed", "failed", "skipped"
FINDING = "finding"
"""How a failed contract check of an FMU of another tool is shown."""
_OUTPUT_TYPES = ("Real", "Integer", "Enumeration", "Boolean")
"""The output types the state and reset checks compare, in the order they are read."""
STANDARD, CONTRACT = "standard", "contract"
"""The kinds of check: what FMI 2.0 requires, and this project's stricter contract."""

EXERCISE_PARAMETERS: dict[str, dict[str, float | int]] = {
    "UvmsArm": {"pulse_start": 0.03, "pulse_stop": 0.05, "w_period": 0.002, "seed": 11},
    "JointTrajectory": {"omega[1]": 3.0},
    "NNController": {"seed": 5, "hidden": 8},
    "PDController": {"lambda1": 250.0},
    "Vehicle": {"mass": 1500.0, "current[1]": 0.3, "rpy0[1]": 0.1, "mount_position[1]": 0.5},
    "VehicleController": {"kp[1]": 900.0, "tau_max[3]": 100.0},
}
"""Parameters of the built-in FMUs that make a run of some 60 ms exercise their whole
state: the plant's pulse falls inside it and its interaction torque changes often; the
vehicle moves in a current from a tilted start, the controller saturates in heave."""

INVALID_PARAMETERS: dict[str, list[dict[str, float | int]]] = {
    "UvmsArm": [{"m[1]": 0.0}, {"l[1]": 0.0}, {"w_min": 10.0, "w_max": 5.0}, {"strips": 0},
                {"w_period": -1e-3}],
    "NNController": [{"hidden": 0}, {"u_max": -1.0}],
    "PDController": [{"u_max": -1.0}],
    "JointTrajectory": [{"l[1]": 0.0}],
    "Vehicle": [{"mass": 0.0}, {"inertia[2]": -1.0}, {"max_step": 0.0}],
    "VehicleController": [{"tau_max[1]": -1.0}],
}
"""Physically invalid parameter values of the built-in FMUs; the message must name the
first variable of each set."""

SAVE_AFTER = 25
"""Steps before the FMU state is saved."""
COMPARE_STEPS = 35
"""Steps compared after the state is restored, and in each run of the reset check."""


# --------------------------------------------------------------------------- results
@dataclass
class Check:
    """The result of one named check.

    Attributes
    ----------
    name : what was checked, e.g. "bad call: zero step".
    result : "passed", "failed" or "skipped".
    detail : one line: why it failed or was skipped, or what was seen.
    problems : one line per problem; empty unless failed.
    kind : "standard" (FMI 2.0 requires it) or "contract" (this project's rules).
    fatal : the FMU returned fmi2Fatal (fmi3Fatal) during the check: the process must
        not use it again.
    """

    name: str
    result: str
    detail: str = ""
    problems: list[str] = field(default_factory=list)
    kind: str = STANDARD
    fatal: bool = False


def passed(name: str, detail: str = "") -> Check:
    """A passed check."""
    return Check(name, PASSED, detail)


def failed(name: str, problems: str | Sequence[str]) -> Check:
    """A failed check; its detail is the first problem (and how many there are)."""
    problems = [problems] if isinstance(problems, str) else list(problems)
    detail = problems[0] if len(problems) == 1 else f"{len(problems)} problems: {problems[0]}"
    return Check(name, FAILED, detail, problems)


def skipped(name: str, why: str) -> Check:
    """A check that does not apply."""
    return Check(name, SKIPPED, why)


@dataclass
class FmuReport:
    """Every check of one FMU.

    Attributes
    ----------
    fmu : the path given.
    model : the model name, or the file stem when the FMU could not be read.
    checks : in the order they ran.
    ours : a uvms-cosim FMU, bound by the contract checks too.
    """

    fmu: str
    model: str
    checks: list[Check] = field(default_factory=list)
    ours: bool = True

    def counts(self, check: Check) -> bool:
        """Whether the problems of ``check`` count: always for a standard check, for a
        contract check only in a uvms-cosim FMU."""
        return check.kind == STANDARD or self.ours

    def shown(self, check: Check) -> str:
        """The result column of ``check``: a failed contract check of another tool's
        FMU is a "finding"."""
        return check.result if self.counts(check) or check.result != FAILED else FINDING

    @property
    def problems(self) -> int:
        """Number of problems over the checks that count."""
        return sum(len(c.problems) for c in self.checks if self.counts(c))

    @property
    def findings(self) -> int:
        """Number of contract findings: problems of contract checks that do not count."""
        return sum(len(c.problems) for c in self.checks if not self.counts(c))


# --------------------------------------------------------------------------- FMI calls
class Log:
    """fmi2CallbackFunctions whose logger records (instance, status, category, text)."""

    def __init__(self) -> None:
        from fmpy.fmi2 import (
            fmi2CallbackFreeMemoryTYPE,
            fmi2CallbackFunctions,
            fmi2CallbackLoggerTYPE,
        )
        from fmpy.logging import addLoggerProxy

        self.messages: list[tuple[str, int, str, str]] = []
        self.callbacks = fmi2CallbackFunctions()
        self.callbacks.logger = fmi2CallbackLoggerTYPE(self._log)
        self.callbacks.freeMemory = fmi2CallbackFreeMemoryTYPE(lambda p: None)
        addLoggerProxy(byref(self.callbacks))  # formats the variadic message

    def _log(self, env, name, status, category, message) -> None:
        def text(raw: bytes | None) -> str:
            return (raw or b"").decode("utf-8", errors="replace")

        self.messages.append((text(name), status, text(category), text(message)))

    @property
    def texts(self) -> list[str]:
        """The message texts, in order."""
        return [m[3] for m in self.messages]


def call_status(call: Callable, *args: Any) -> int:
    """The status of an fmpy call, which raises on anything worse than fmi2Warning."""
    from fmpy.fmi1 import FMICallException

    try:
        call(*args)
    except FMICallException as exc:
        return exc.status
    return OK


def status_name(status: int, names: Sequence[str] = STATUS_NAMES) -> str:
    """"fmi2Error" for 3 (``names`` of FMI 3.0: "fmi3Error"); the number itself for an
    illegal status."""
    return names[status] if 0 <= status < len(names) else f"status {status}"


class FmuUnderTest:
    """An extracted FMU, its model description and how to drive it with fmpy.

    Parameters
    ----------
    path : an .fmu file or an extracted FMU folder.
    unzip_dir : where to extract an .fmu file.
    """

    REAL = "Real"
    """The model description's name of the type that setReal sets."""
    STATUS_NAMES = STATUS_NAMES
    RESET = "fmi2Reset"
    SET_STATE = "fmi2SetFMUstate"
    """The names of the calls that the reports of the reset and state checks name."""

    def __init__(self, path: Path, unzip_dir: Path) -> None:
        from fmpy import extract, read_model_description

        path = Path(path)
        self.folder = path if path.is_dir() else Path(extract(str(path), unzipdir=str(unzip_dir)))
        self.md = read_model_description(str(self.folder))
        if self.md.coSimulation is None:
            raise ValueError("the FMU has no CoSimulation interface")
        self.model = self.md.modelName
        self.identifier = self.md.coSimulation.modelIdentifier
        self.variables = list(self.md.modelVariables)
        self.by_name = {v.name: v for v in self.variables}

        def where(causality: str, types: tuple[str, ...] = ("Real",)) -> list:
            return [v for v in self.variables if v.causality == causality and v.type in types]

        self.real_inputs = where("input")
        self.real_outputs = where("output")
        self.outputs = where("output", _OUTPUT_TYPES)
        experiment = self.md.defaultExperiment
        step = experiment.stepSize if experiment is not None else None
        self.step = float(step) if step else 1e-3
        self.component = _builtin_component(self.md)
        self._input_table = None
        if self.component is not None:
            from .reference import input_table

            names, rows = input_table(self.component.name)
            self._input_table = (names, rows) if names else None

    # ---------------------------------------------------------------- instances
    def instantiate(self, name: str = "validate", guid: str | None = None) -> tuple[Any, Log]:
        """A new instance through fmpy's FMU2Slave, with a recording logger."""
        from fmpy.fmi2 import FMU2Slave

        log = Log()
        slave = FMU2Slave(guid=guid or self.md.guid, unzipDirectory=str(self.folder),
                          modelIdentifier=self.identifier, instanceName=name)
        try:
            slave.instantiate(callbacks=log.callbacks)
        except Exception:
            slave.freeLibrary()
            raise
        slave.validate_log = log  # keeps the callbacks alive as long as the instance
        return slave, log

    def set_values(self, slave: Any, values: dict[str, float | int | bool]) -> None:
        """Set variables by name with the setter of their type."""
        for name, value in values.items():
            v = self.by_name[name]
            setter = {"Real": slave.setReal, "Integer": slave.setInteger,
                      "Enumeration": slave.setInteger, "Boolean": slave.setBoolean}[v.type]
            setter([v.valueReference], [value])

    def start(self, stage: str = "step", name: str = "validate",
              parameters: dict | None = None) -> tuple[Any, Log]:
        """An instance brought to ``stage``: instantiated, setup, initialization or step."""
        slave, log = self.instantiate(name)
        if stage != "instantiated":
            slave.setupExperiment(startTime=0.0)
        if stage in ("initialization", "step"):
            slave.enterInitializationMode()
            self.set_values(slave, parameters or {})
        if stage == "step":
            slave.exitInitializationMode()
        return slave, log

    def initialize(self, slave: Any, parameters: dict | None = None) -> None:
        """setupExperiment at 0, parameters in initialization mode, ready to step."""
        slave.setupExperiment(startTime=0.0)
        slave.enterInitializationMode()
        self.set_values(slave, parameters or {})
        slave.exitInitializationMode()

    @staticmethod
    def free(slave: Any) -> None:
        """fmi2FreeInstance and release the library handle."""
        slave.freeInstance()

    # ---------------------------------------------------------------- runs
    @property
    def exercise_parameters(self) -> dict:
        """Parameters for the state and reset runs (none for a foreign FMU)."""
        if self.component is None:
            return {}
        return dict(EXERCISE_PARAMETERS.get(self.component.name, {}))

    def inputs_at(self, t: float) -> list[float]:
        """Real input values at t: the reference inputs of a built-in FMU, otherwise
        constants 0.1, 0.2, ... (the start values are often zero, which hides state)."""
        if self._input_table is not None:
            from .reference import inputs_at

            names, rows = self._input_table
            values = dict(zip(names, inputs_at(rows, t)))
            return [values[v.name] for v in self.real_inputs]
        return [0.1 * (k + 1) for k in range(len(self.real_inputs))]

    def read_outputs(self, slave: Any) -> list[float]:
        """Every Real, Integer, Enumeration and Boolean output, as floats."""
        row: list[float] = []
        for type_, getter in (("Real", slave.getReal), ("Integer", slave.getInteger),
                              ("Enumeration", slave.getInteger),
                              ("Boolean", slave.getBoolean)):
            vrs = [v.valueReference for v in self.outputs if v.type == type_]
            if vrs:
                row += [float(x) for x in getter(vrs)]
        return row

    @property
    def output_names(self) -> list[str]:
        """Names in the order of :meth:`read_outputs`."""
        return [v.name for t in _OUTPUT_TYPES for v in self.outputs if v.type == t]

    def run(self, slave: Any, k0: int, k1: int) -> list[list[float]]:
        """Steps k0..k1-1: at t_k set the inputs, read the outputs, step by h."""
        h = self.step
        vrs = [v.valueReference for v in self.real_inputs]
        rows = []
        for k in range(k0, k1):
            t = k * h
            if vrs:
                slave.setReal(vrs, self.inputs_at(t))
            rows.append(self.read_outputs(slave))
            slave.doStep(currentCommunicationPoint=t, communicationStepSize=h)
        rows.append(self.read_outputs(slave))
        return rows


def _builtin_component(md: Any):
    """The declaration of a built-in FMU, or None for a foreign one."""
    from .declarations import COMPONENTS

    tool = md.generationTool or ""
    if md.modelName in COMPONENTS and tool.startswith("uvms-cosim"):
        return COMPONENTS[md.modelName]
    return None


def first_difference(names: Sequence[str], got: Sequence[Sequence[float]],
                     expected: Sequence[Sequence[float]], k0: int = 0) -> str | None:
    """Where two runs differ in any bit, as one line, or None when they are identical."""
    if len(got) != len(expected):
        return f"{len(got)} rows against {len(expected)}"
    for k, (a, b) in enumerate(zip(got, expected)):
        for name, x, y in zip(names, a, b):
            if math.copysign(1.0, x) != math.copysign(1.0, y) or (
                    x != y and not (math.isnan(x) and math.isnan(y))):
                return f"{name} at step {k0 + k}: {x!r} against {y!r}"
    return None


# --------------------------------------------------------------------------- checks
def check_fmpy(path: Path) -> Check:
    """fmpy's validator; each of its problems is one problem."""
    from fmpy.validation import validate_fmu

    problems = validate_fmu(str(path))
    if problems:
        return failed("fmpy validate", [" ".join(p.split()) for p in problems])
    return passed("fmpy validate", "no problem")


def check_declarations(fmu: FmuUnderTest) -> Check:
    """The model description's variables against ``declarations.COMPONENTS``."""
    name = "declarations"
    if fmu.component is None:
        return skipped(name, f"not a uvms-cosim FMU (generationTool "
                             f"{fmu.md.generationTool!r}): no declaration table")
    problems = declaration_mismatches(fmu.md, fmu.component)
    if problems:
        return failed(name, problems)
    return passed(name, f"{len(fmu.component.variables)} variables as declared")


def declaration_mismatches(md: Any, component: Any) -> list[str]:
    """Differences between fmpy's model description ``md`` and a declared Component:
    order, value reference (= index), type, causality, variability, unit, description
    and start value of every variable; one line each."""
    problems = []
    got, want = list(md.modelVariables), list(component.variables)
    if [v.name for v in got] != [v.name for v in want]:
        extra = sorted({v.name for v in got} - {v.name for v in want})
        missing = sorted({v.name for v in want} - {v.name for v in got})
        problems.append(f"variables are not the declared ones in order: missing {missing}, "
                        f"undeclared {extra}")
        return problems
    typed = {"Real": float, "Integer": int,
             "Boolean": lambda s: {"true": True, "false": False}[s]}
    for k, (g, w) in enumerate(zip(got, want)):
        found = {"valueReference": g.valueReference, "type": g.type,
                 "causality": g.causality, "variability": g.variability,
                 "unit": g.unit or "", "description": g.description or ""}
        declared = {"valueReference": k, "type": w.type, "causality": w.causality,
                    "variability": w.variability, "unit": w.unit,
                    "description": w.description}
        for key in found:
            if found[key] != declared[key]:
                problems.append(f"{w.name}: {key} is {found[key]!r}, declared {declared[key]!r}")
        if w.causality == "output":
            if g.start is not None:
                problems.append(f"{w.name}: an output with start {g.start!r}")
        else:
            try:
                start = typed[w.type](g.start)
            except (KeyError, TypeError, ValueError):
                start = g.start
            if start != w.start or type(start) is not type(w.start):
                problems.append(f"{w.name}: start is {g.start!r}, declared {w.start!r}")
    return problems


def _capabilities(fmu: FmuUnderTest) -> tuple[bool, bool]:
    cs = fmu.md.coSimulation
    return bool(cs.canGetAndSetFMUstate), bool(cs.canSerializeFMUstate)


def check_state(fmu: FmuUnderTest) -> Check:
    """Save at t, run on, restore, run again: the same outputs bit for bit."""
    name = "state: get/set"
    if not _capabilities(fmu)[0]:
        return skipped(name, "canGetAndSetFMUstate is false")
    slave, _ = fmu.start("initialization")
    try:
        fmu.set_values(slave, fmu.exercise_parameters)
        slave.exitInitializationMode()
        fmu.run(slave, 0, SAVE_AFTER)
        state = slave.getFMUstate()
        first = fmu.run(slave, SAVE_AFTER, SAVE_AFTER + COMPARE_STEPS)
        slave.setFMUstate(state)
        second = fmu.run(slave, SAVE_AFTER, SAVE_AFTER + COMPARE_STEPS)
        slave.freeFMUstate(state)
        slave.terminate()
    finally:
        fmu.free(slave)
    difference = first_difference(fmu.output_names, second, first, SAVE_AFTER)
    if difference:
        return failed(name, f"after {fmu.SET_STATE} the outputs differ: {difference}")
    return passed(name, f"saved at step {SAVE_AFTER}, {COMPARE_STEPS} steps identical")


def check_serialized_state(fmu: FmuUnderTest) -> Check:
    """A serialized state restored into a fresh instance runs on bit for bit."""
    name = "state: serialize"
    can_get, can_serialize = _capabilities(fmu)
    if not (can_get and can_serialize):
        return skipped(name, "canSerializeFMUstate is false")
    slave, _ = fmu.start("initialization", name="original")
    try:
        fmu.set_values(slave, fmu.exercise_parameters)
        slave.exitInitializationMode()
        fmu.run(slave, 0, SAVE_AFTER)
        state = slave.getFMUstate()
        blob = slave.serializeFMUstate(state)
        slave.freeFMUstate(state)
        expected = fmu.run(slave, SAVE_AFTER, SAVE_AFTER + COMPARE_STEPS)
        slave.terminate()
    finally:
        fmu.free(slave)
    fresh, _ = fmu.start("step", name="fresh")  # default parameters, never stepped
    try:
        restored = fresh.deSerializeFMUstate(blob)
        fresh.setFMUstate(restored)
        fresh.freeFMUstate(restored)
        got = fmu.run(fresh, SAVE_AFTER, SAVE_AFTER + COMPARE_STEPS)
        fresh.terminate()
    finally:
        fmu.free(fresh)
    difference = first_difference(fmu.output_names, got, expected, SAVE_AFTER)
    if difference:
        return failed(name, f"the fresh instance's outputs differ: {difference}")
    return passed(name, f"{len(blob)} bytes into a fresh instance, {COMPARE_STEPS} steps "
                        "identical")


def _fresh_run(fmu: FmuUnderTest, instance: str) -> list:
    """The outputs of a new instance over steps 0..COMPARE_STEPS with the exercise
    parameters: the reference the reset and several-instances checks compare with."""
    slave, _ = fmu.instantiate(instance)
    try:
        fmu.initialize(slave, fmu.exercise_parameters)
        rows = fmu.run(slave, 0, COMPARE_STEPS)
        slave.terminate()
    finally:
        fmu.free(slave)
    return rows


def check_reset(fmu: FmuUnderTest) -> Check:
    """A run after a reset equals a fresh instance's run, bit for bit."""
    name = "reset"
    parameters = fmu.exercise_parameters
    slave, _ = fmu.instantiate("reset")
    try:
        fmu.initialize(slave, parameters)
        first = fmu.run(slave, 0, COMPARE_STEPS)
        slave.reset()
        fmu.initialize(slave, parameters)
        again = fmu.run(slave, 0, COMPARE_STEPS)
        slave.terminate()
    finally:
        fmu.free(slave)
    fresh = _fresh_run(fmu, "fresh")
    problems = []
    difference = first_difference(fmu.output_names, again, fresh)
    if difference:
        problems.append(f"the run after {fmu.RESET} differs from a fresh instance's: "
                        f"{difference}")
    difference = first_difference(fmu.output_names, first, fresh)
    if difference:
        problems.append(f"two fresh instances' runs differ: {difference}")
    if problems:
        return failed(name, problems)
    return passed(name, f"{COMPARE_STEPS} steps after {fmu.RESET} identical to a fresh "
                        "instance")


@dataclass(frozen=True)
class BadCall:
    """A call the standard forbids, and what the FMU must answer.

    Attributes
    ----------
    name : the check's name.
    stage : where the instance is brought first (see :meth:`FmuUnderTest.start`).
    call : the forbidden call (fmpy raises at the first status worse than fmi2Warning).
    mentions : an error message must contain one of these (case-insensitive).
    accepted : the statuses that pass.
    """

    name: str
    stage: str
    call: Callable[[Any], Any]
    mentions: tuple[str, ...]
    accepted: frozenset[int] = frozenset({ERROR, FATAL})


def bad_calls(fmu: FmuUnderTest) -> list[BadCall | Check]:
    """The bad-call matrix of one FMU; a case that does not apply is a skipped Check."""
    h = fmu.step
    step_statuses = frozenset({DISCARD, ERROR, FATAL})  # fmi2DoStep may also discard
    cases: list[BadCall | Check] = [
        BadCall("bad call: doStep before initialization", "setup",
                lambda s: s.doStep(0.0, h), ("stepComplete", "initializ"), step_statuses),
        BadCall("bad call: zero step", "step", lambda s: s.doStep(0.0, 0.0),
                ("communicationStepSize", "step size"), step_statuses),
        BadCall("bad call: negative step", "step", lambda s: s.doStep(0.0, -h),
                ("communicationStepSize", "step size"), step_statuses),
        BadCall("bad call: communication point ahead of time", "step",
                lambda s: s.doStep(10 * h, h),
                ("currentCommunicationPoint", "communication point", "current time"),
                step_statuses),
    ]
    if fmu.real_outputs:
        out = fmu.real_outputs[0]
        cases.append(BadCall(f"bad call: setReal on output {out.name}", "step",
                             lambda s: s.setReal([out.valueReference], [1.0]), (out.name,)))
    else:
        cases.append(skipped("bad call: setReal on an output", "no Real output"))
    fixed = [v for v in fmu.variables
             if v.causality == "parameter" and v.variability == "fixed" and v.type == fmu.REAL]
    if fixed:
        par = fixed[0]
        cases.append(BadCall(f"bad call: setReal on fixed parameter {par.name} after "
                             "initialization", "step",
                             lambda s: s.setReal([par.valueReference], [1.0]), (par.name,)))
        cases.append(BadCall(f"bad call: NaN parameter {par.name}", "initialization",
                             lambda s: s.setReal([par.valueReference], [math.nan]),
                             (par.name,)))
    else:
        cases += [skipped(f"bad call: {what}", "no fixed Real parameter")
                  for what in ("setReal on a fixed parameter after initialization",
                               "NaN parameter")]
    unknown = max((v.valueReference for v in fmu.variables), default=-1) + 1
    cases.append(BadCall(f"bad call: unknown value reference {unknown}", "step",
                         lambda s: s.setReal([unknown], [1.0]), (str(unknown),)))
    if fmu.real_inputs:
        inp = fmu.real_inputs[0]
        for label, value in (("NaN", math.nan), ("inf", math.inf)):
            cases.append(BadCall(f"bad call: {label} input {inp.name}", "step",
                                 lambda s, x=value: s.setReal([inp.valueReference], [x]),
                                 (inp.name,)))
    else:
        cases += [skipped(f"bad call: {label} input", "no Real input") for label in ("NaN", "inf")]
    if fmu.component is None:
        cases.append(skipped("invalid parameters", "not a uvms-cosim FMU: its physical "
                                                    "limits are unknown"))
    else:
        for values in INVALID_PARAMETERS.get(fmu.component.name, []):
            label = " and ".join(f"{k} = {v:g}" for k, v in values.items())
            # Set and initialize in one call: the FMU may refuse the value when it is
            # set or when initialization ends; either is right.
            cases.append(BadCall(
                f"invalid parameter {label}", "initialization",
                lambda s, v=values: (fmu.set_values(s, v), s.exitInitializationMode()),
                (next(iter(values)),)))
    return cases


def check_bad_call(fmu: FmuUnderTest, case: BadCall) -> Check:
    """One case of the matrix, in its own instance."""
    slave, log = fmu.start(case.stage)
    try:
        before = len(log.messages)
        status = call_status(case.call, slave)
        messages = [m[3] for m in log.messages[before:] if m[1] >= WARNING]
    finally:
        fmu.free(slave)
    check = judge(case.name, status, case.accepted, messages, case.mentions,
                  fmu.STATUS_NAMES)
    check.fatal = status == FATAL
    return check


def judge(name: str, status: int, accepted: frozenset[int], messages: list[str],
          mentions: Sequence[str], names: Sequence[str] = STATUS_NAMES) -> Check:
    """Pass when the status is accepted and a message mentions one of ``mentions``."""
    wanted = " or ".join(repr(m) for m in mentions)
    if status not in accepted:
        why = f"returned {status_name(status, names)}"
        if messages:
            why += f" (logged: {messages[-1]})"
        return failed(name, why)
    naming = [m for m in messages if any(w.lower() in m.lower() for w in mentions)]
    if not naming:
        if messages:
            return failed(name, f"returned {status_name(status, names)} but no message names "
                                f"{wanted}; logged: {messages[-1]}")
        return failed(name, f"returned {status_name(status, names)} but logged no message")
    return passed(name, f"{status_name(status, names)}: {naming[-1]}")


def check_wrong_guid(fmu: FmuUnderTest) -> Check:
    """fmi2Instantiate with a GUID that is not the FMU's must return NULL and say so."""
    from fmpy.fmi2 import FMU2Slave, fmi2CoSimulation

    name = "bad call: wrong GUID"
    wrong = "00000000-0000-0000-0000-000000000000"
    log = Log()
    slave = FMU2Slave(guid=wrong, unzipDirectory=str(fmu.folder),
                      modelIdentifier=fmu.identifier, instanceName="validate")
    component = slave.fmi2Instantiate(b"validate", fmi2CoSimulation, wrong.encode(),
                                      (fmu.folder / "resources").as_uri().encode(),
                                      byref(log.callbacks), 0, 0)
    messages = [m[3] for m in log.messages if m[1] >= WARNING]
    if component is not None:
        slave.fmi2FreeInstance(component)
        slave.freeLibrary()
        return failed(name, "fmi2Instantiate returned an instance for a wrong GUID")
    slave.freeLibrary()
    naming = [m for m in messages if "guid" in m.lower()]
    if not naming:
        return failed(name, "fmi2Instantiate returned NULL but logged no message naming the "
                            "GUID" + (f"; logged: {messages[-1]}" if messages else ""))
    return passed(name, f"NULL: {naming[-1]}")


def plan(fmu: FmuUnderTest) -> list[tuple[str, str, Callable[[], Check]]]:
    """The checks of one readable FMU after fmpy's validator, in order, not yet run:
    (name, kind, check). The standard checks come first, so that an FMU that crashes
    on a call the standard forbids has had its standard checks all the same."""
    steps: list[tuple[str, str, Callable[[], Check]]] = [
        ("state: get/set", STANDARD, lambda: check_state(fmu)),
        ("state: serialize", STANDARD, lambda: check_serialized_state(fmu)),
        ("reset", STANDARD, lambda: check_reset(fmu)),
    ]
    if isinstance(fmu, Fmu3UnderTest):
        steps += [
            ("several instances", STANDARD, lambda: check_instances(fmu)),
            ("declarations", CONTRACT, lambda: check_declarations3(fmu)),
            ("bad call: wrong instantiation token", CONTRACT, lambda: check_wrong_token(fmu)),
        ]
    else:
        steps += [
            ("declarations", CONTRACT, lambda: check_declarations(fmu)),
            ("bad call: wrong GUID", CONTRACT, lambda: check_wrong_guid(fmu)),
        ]
    for case in bad_calls(fmu):
        if isinstance(case, Check):
            steps.append((case.name, CONTRACT, lambda c=case: c))
        else:
            steps.append((case.name, CONTRACT, lambda c=case: check_bad_call(fmu, c)))
    return steps


def _guarded(name: str, run: Callable[[], Check]) -> Check:
    """Run a check; an exception is its failure (fmpy raises on a failing FMI call)."""
    try:
        return run()
    except Exception as exc:  # noqa: BLE001 - any failure of the FMU is a problem
        text = " ".join(str(exc).split()) or type(exc).__name__
        return failed(name, f"{type(exc).__name__}: {text}")


def iter_checks(path: Path, on_start: Callable[[str, str], None] = lambda name, kind: None,
                resume: int = 0) -> Iterator[Check | tuple[str, bool]]:
    """Run the checks of one FMU in this process; yields fmpy's check, then the model
    name and whether it is a uvms-cosim FMU, then the other Checks.

    ``on_start(name, kind)`` is called before each check runs. ``resume``: the number
    of checks of the FMU's plan already run elsewhere; they and fmpy's are left out.
    """
    if not resume:
        on_start("fmpy validate", STANDARD)
        yield _guarded("fmpy validate", lambda: check_fmpy(path))
    with tempfile.TemporaryDirectory(prefix="uvms_validate_") as tmp:
        on_start("load", STANDARD)
        try:
            fmu = open_fmu(path, Path(tmp))
        except Exception as exc:  # noqa: BLE001 - an unreadable FMU is one problem
            yield failed("load", f"cannot load the FMU: {' '.join(str(exc).split())}")
            return
        yield fmu.model, fmu.component is not None
        for name, kind, run in plan(fmu)[resume:]:
            on_start(name, kind)
            check = _guarded(name, run)
            check.kind = kind
            yield check


# --------------------------------------------------------------------------- FMI 3.0
class Log3:
    """The logMessage callback of an FMI 3.0 instance; records like :class:`Log`."""

    def __init__(self, name: str = "") -> None:
        self.name = name
        self.messages: list[tuple[str, int, str, str]] = []

    def callback(self, _env, status, category, message) -> None:
        def text(raw: bytes | None) -> str:
            return (raw or b"").decode("utf-8", errors="replace")

        self.messages.append((self.name, status, text(category), text(message)))

    @property
    def texts(self) -> list[str]:
        return [m[3] for m in self.messages]


class Slave3:
    """An fmpy ``FMU3Slave`` with the calls of ``FMU2Slave`` that the checks make.

    ``setReal(vrs, values)`` and the other setters take either every scalar value of
    the variables ``vrs`` (the elements of their arrays in order) or one value per
    variable, which fills its whole array; the getters return every scalar value.
    fmi3EnterInitializationMode takes the start time ``setupExperiment`` was given.
    """

    def __init__(self, slave: Any, sizes: dict[int, int]) -> None:
        self.slave = slave
        self.sizes = sizes
        self.start_time = 0.0

    def _values(self, vrs: Sequence[int], values: Sequence) -> list:
        sizes = [self.sizes.get(vr, 1) for vr in vrs]
        if len(values) == len(vrs) and len(values) != sum(sizes):
            return [x for x, n in zip(values, sizes) for _ in range(n)]
        return list(values)

    def _count(self, vrs: Sequence[int]) -> int:
        return sum(self.sizes.get(vr, 1) for vr in vrs)

    def setupExperiment(self, startTime: float = 0.0) -> None:
        self.start_time = startTime

    def enterInitializationMode(self) -> None:
        self.slave.enterInitializationMode(startTime=self.start_time)

    def exitInitializationMode(self) -> None:
        self.slave.exitInitializationMode()

    def doStep(self, currentCommunicationPoint: float, communicationStepSize: float) -> None:
        self.slave.doStep(currentCommunicationPoint, communicationStepSize)

    def setReal(self, vrs, values) -> None:
        self.slave.setFloat64(list(vrs), self._values(vrs, values))

    def setInteger(self, vrs, values) -> None:
        self.slave.setInt32(list(vrs), self._values(vrs, values))

    def setBoolean(self, vrs, values) -> None:
        self.slave.setBoolean(list(vrs), self._values(vrs, values))

    def getReal(self, vrs) -> list[float]:
        return self.slave.getFloat64(list(vrs), nValues=self._count(vrs))

    def getInteger(self, vrs) -> list[int]:
        return self.slave.getInt32(list(vrs), nValues=self._count(vrs))

    def getBoolean(self, vrs) -> list[bool]:
        return self.slave.getBoolean(list(vrs), nValues=self._count(vrs))

    def getFMUstate(self):
        return self.slave.getFMUState()

    def setFMUstate(self, state) -> None:
        self.slave.setFMUState(state)

    def freeFMUstate(self, state) -> None:
        self.slave.freeFMUState(state)

    def serializeFMUstate(self, state) -> bytes:
        return self.slave.serializeFMUState(state)

    def deSerializeFMUstate(self, blob: bytes):
        return self.slave.deserializeFMUState(blob)

    def reset(self) -> None:
        self.slave.reset()

    def terminate(self) -> None:
        self.slave.terminate()

    def freeInstance(self) -> None:
        self.slave.freeInstance()


_TYPES3 = {"Float64": "Real", "Int32": "Integer", "Boolean": "Boolean"}
"""The FMI 3.0 types the checks drive, as the FMI 2.0 type of their calls."""


class Fmu3UnderTest(FmuUnderTest):
    """An extracted FMI 3.0 FMU, driven through :class:`Slave3` by the same checks.

    Its variables are fmpy's (of types Float64, Int32 and Boolean); ``elements`` names
    every scalar of an array ``q`` as ``q[k]``.
    """

    REAL = "Float64"
    STATUS_NAMES = tuple(s.replace("fmi2", "fmi3") for s in STATUS_NAMES)
    RESET = "fmi3Reset"
    SET_STATE = "fmi3SetFMUState"

    def __init__(self, path: Path, unzip_dir: Path) -> None:
        super().__init__(path, unzip_dir)
        self.sizes: dict[int, int] = {}
        self.elements: dict[str, tuple[Any, int]] = {}
        for v in self.variables:
            size = math.prod(int(d.start) for d in v.dimensions) if v.dimensions else 1
            self.sizes[v.valueReference] = size
            names = [f"{v.name}[{k}]" for k in range(1, size + 1)] if v.dimensions else [v.name]
            for k, element in enumerate(names):
                self.elements[element] = (v, k)

        def where(causality: str, types: tuple[str, ...]) -> list:
            return [v for v in self.variables if v.causality == causality and v.type in types]

        self.real_inputs = where("input", ("Float64",))
        self.real_outputs = where("output", ("Float64",))
        self.outputs = where("output", tuple(_TYPES3))

    def instantiate(self, name: str = "validate", guid: str | None = None) -> tuple[Any, Log]:
        """A new instance through fmpy's FMU3Slave, with a recording logger."""
        from fmpy.fmi3 import FMU3Slave

        log = Log3(name)
        slave = FMU3Slave(guid=guid or self.md.guid, unzipDirectory=str(self.folder),
                          modelIdentifier=self.identifier, instanceName=name)
        try:
            slave.instantiate(loggingOn=True, logMessage=log.callback)
        except Exception:
            slave.freeLibrary()
            raise
        slave.validate_log = log  # keeps the callback alive as long as the instance
        return Slave3(slave, self.sizes), log

    def set_values(self, slave: Any, values: dict[str, float | int | bool]) -> None:
        """Set scalars by name (``q[2]`` is element 2 of array ``q``): one set of each
        array touched, its other elements at their start values."""
        arrays: dict[int, tuple[Any, list]] = {}
        for name, value in values.items():
            v, k = self.elements[name]
            if v.valueReference not in arrays:
                arrays[v.valueReference] = (v, _starts(v, self.sizes[v.valueReference]))
            arrays[v.valueReference][1][k] = value
        for vr, (v, current) in arrays.items():
            setter = {"Float64": slave.setReal, "Int32": slave.setInteger,
                      "Boolean": slave.setBoolean}[v.type]
            setter([vr], current)

    def inputs_at(self, t: float) -> list[float]:
        """Every scalar of the Float64 inputs at t, as for FMI 2.0 (reference inputs of
        a built-in FMU by element name, otherwise 0.1, 0.2, ...)."""
        names = [e for v in self.real_inputs for e in self._element_names(v)]
        if self._input_table is not None:
            from .reference import inputs_at

            table_names, rows = self._input_table
            values = dict(zip(table_names, inputs_at(rows, t)))
            return [values[n] for n in names]
        return [0.1 * (k + 1) for k in range(len(names))]

    def _element_names(self, v: Any) -> list[str]:
        return [n for n, (w, _) in self.elements.items() if w is v]

    def read_outputs(self, slave: Any) -> list[float]:
        row: list[float] = []
        for type_, getter in (("Float64", slave.getReal), ("Int32", slave.getInteger),
                              ("Boolean", slave.getBoolean)):
            vrs = [v.valueReference for v in self.outputs if v.type == type_]
            if vrs:
                row += [float(x) for x in getter(vrs)]
        return row

    @property
    def output_names(self) -> list[str]:
        return [e for t in _TYPES3 for v in self.outputs if v.type == t
                for e in self._element_names(v)]


def _starts(v: Any, size: int) -> list:
    """The start values of an FMI 3.0 variable, typed, one per element."""
    texts = str(v.start).split() if v.start is not None else ["0"] * size
    typed = {"Float64": float, "Int32": int,
             "Boolean": lambda s: s.lower() in ("true", "1")}[v.type]
    return [typed(s) for s in texts]


def open_fmu(path: Path, unzip_dir: Path) -> FmuUnderTest:
    """The FMU under test: :class:`Fmu3UnderTest` for an FMI 3.0 FMU."""
    from fmpy import read_model_description

    version = read_model_description(str(path)).fmiVersion
    return (Fmu3UnderTest if version == "3.0" else FmuUnderTest)(path, unzip_dir)


def declaration_mismatches3(md: Any, component: Any) -> list[str]:
    """Differences between an FMI 3.0 model description and ``arrays.fmi3_variables``
    of a declared Component: order, value reference, type, causality, variability,
    unit, description, dimension and start values; one line each."""
    from .arrays import fmi3_variables

    got, want = list(md.modelVariables), list(fmi3_variables(component))
    if [v.name for v in got] != [a.name for a in want]:
        return [f"variables are not the declared ones in order: found "
                f"{[v.name for v in got]}, declared {[a.name for a in want]}"]
    problems = []
    for k, (g, a) in enumerate(zip(got, want)):
        dims = [int(d.start) for d in g.dimensions]
        found = {"valueReference": g.valueReference, "type": g.type,
                 "causality": g.causality, "variability": g.variability,
                 "unit": g.unit or "", "description": g.description or "",
                 "dimensions": dims}
        declared = {"valueReference": k, "type": a.fmi3_type, "causality": a.causality,
                    "variability": a.variability, "unit": a.unit,
                    "description": a.description,
                    "dimensions": [] if a.dimension is None else [a.dimension]}
        for key in found:
            if found[key] != declared[key]:
                problems.append(f"{a.name}: {key} is {found[key]!r}, declared {declared[key]!r}")
        if a.start is None:
            if g.start is not None:
                problems.append(f"{a.name}: start {g.start!r}, declared none")
            continue
        starts = list(a.start) if a.dimension is not None else [a.start]
        try:
            values = _starts(g, len(starts))
        except (KeyError, ValueError):
            values = None
        if values != starts or [type(x) for x in values] != [type(x) for x in starts]:
            problems.append(f"{a.name}: start is {g.start!r}, declared {a.start!r}")
    return problems


def check_declarations3(fmu: Fmu3UnderTest) -> Check:
    """The FMI 3.0 model description's variables against the declared arrays."""
    name = "declarations"
    if fmu.component is None:
        return skipped(name, f"not a uvms-cosim FMU (generationTool "
                             f"{fmu.md.generationTool!r}): no declaration table")
    problems = declaration_mismatches3(fmu.md, fmu.component)
    if problems:
        return failed(name, problems)
    return passed(name, f"{len(fmu.variables)} variables as declared")


def check_wrong_token(fmu: Fmu3UnderTest) -> Check:
    """fmi3InstantiateCoSimulation with a token that is not the FMU's must return NULL
    and say so."""
    from fmpy.fmi3 import FMU3Slave

    name = "bad call: wrong instantiation token"
    wrong = "00000000-0000-0000-0000-000000000000"
    log = Log3("validate")
    slave = FMU3Slave(guid=wrong, unzipDirectory=str(fmu.folder),
                      modelIdentifier=fmu.identifier, instanceName="validate")
    try:
        slave.instantiate(loggingOn=True, logMessage=log.callback)
    except Exception:  # noqa: BLE001 - fmpy raises a plain Exception for NULL
        slave.freeLibrary()
        messages = [m[3] for m in log.messages if m[1] >= WARNING]
        naming = [m for m in messages if "instantiationtoken" in m.lower()]
        if not naming:
            return failed(name, "fmi3InstantiateCoSimulation returned NULL but logged no "
                                "message naming the instantiationToken"
                                + (f"; logged: {messages[-1]}" if messages else ""))
        return passed(name, f"NULL: {naming[-1]}")
    slave.freeInstance()
    slave.freeLibrary()
    return failed(name, "fmi3InstantiateCoSimulation returned an instance for a wrong "
                        "instantiation token")


def check_instances(fmu: FmuUnderTest) -> Check:
    """Two instances stepped in turn in one process run as each alone, bit for bit."""
    name = "several instances"
    parameters = fmu.exercise_parameters
    expected = _fresh_run(fmu, "alone")
    first, _ = fmu.instantiate("first")
    second, _ = fmu.instantiate("second")
    try:
        fmu.initialize(first, parameters)
        fmu.initialize(second, {})
        got = []
        for k in range(COMPARE_STEPS):
            got += fmu.run(first, k, k + 1)[:1]
            fmu.run(second, k, k + 1)
        got.append(fmu.read_outputs(first))
    finally:
        fmu.free(first)
        fmu.free(second)
    difference = first_difference(fmu.output_names, got, expected)
    if difference:
        return failed(name, f"beside a second instance the outputs differ: {difference}")
    return passed(name, f"{COMPARE_STEPS} steps beside a second instance identical")


# --------------------------------------------------------------------------- processes
def _child_main(path: Path, resume: int = 0) -> None:
    """Run the checks of ``path`` from plan entry ``resume`` on, one report line per
    event on stdout, then exit; after a check in which the FMU returned fmiFatal, a
    ``resume`` line names where a fresh process goes on, and this one stops."""
    out = sys.stdout

    def emit(**item: Any) -> None:
        out.write(_MARK + json.dumps(item) + "\n")
        out.flush()

    planned = resume
    for item in iter_checks(path, lambda name, kind: emit(start=name, kind=kind), resume):
        if isinstance(item, tuple):
            emit(model=item[0], ours=item[1])
            continue
        emit(check=asdict(item))
        if item.name != "fmpy validate":
            planned += 1
        if item.fatal:
            emit(resume=planned)
            break
    else:
        emit(done=True)
    # No interpreter shutdown: an FMU whose Python finalization misbehaves would turn
    # a finished validation into a crash.
    os._exit(0)


def validate_fmu_file(path: Path, timeout: float = CHILD_TIMEOUT) -> FmuReport:
    """Every check of one FMU, run in a child process; a crash is one more problem (a
    contract finding when a contract check of another tool's FMU crashed)."""
    path = Path(path)
    report = FmuReport(str(path), path.stem)
    resume: int | None = 0
    while resume is not None:
        cmd = [sys.executable, "-m", "uvms_cosim.fmi.validate", "--child", str(path),
               "--resume", str(resume)]
        try:
            done = subprocess.run(cmd, capture_output=True, text=True, timeout=timeout)
            stdout, stderr, code = done.stdout, done.stderr, done.returncode
        except subprocess.TimeoutExpired as exc:
            stdout = exc.stdout.decode() if isinstance(exc.stdout, bytes) else exc.stdout or ""
            stderr, code = "", None
        current, kind, finished, resume = "start", STANDARD, False, None
        for line in stdout.splitlines():
            if not line.startswith(_MARK):
                continue
            item = json.loads(line[len(_MARK):])
            if "start" in item:
                current, kind = item["start"], item["kind"]
            elif "model" in item:
                report.model, report.ours = item["model"], item["ours"]
            elif "check" in item:
                report.checks.append(Check(**item["check"]))
            elif "resume" in item:
                resume = item["resume"]
            elif "done" in item:
                finished = True
        if code != 0:
            break
    if finished and code == 0:
        return report
    if code is None:
        why = f"timed out after {timeout:g} s during check '{current}'"
    elif code < 0:
        why = f"crashed with signal {-code} during check '{current}'"
    else:
        last = stderr.strip().splitlines()[-1] if stderr.strip() else "no message"
        why = f"exited with code {code} during check '{current}': {last}"
    crash = failed("process", why)
    crash.kind = kind
    report.checks.append(crash)
    return report


def validate_fmus(paths: Sequence[Path], progress: Callable[[str], None] | None = None
                  ) -> list[FmuReport]:
    """:func:`validate_fmu_file` for each path, in order."""
    reports = []
    for path in paths:
        if progress is not None:
            progress(f"validating {path}")
        reports.append(validate_fmu_file(path))
    return reports


def exit_code(reports: Sequence[FmuReport]) -> int:
    """The number of problems, capped at :data:`MAX_EXIT_CODE`."""
    return min(sum(r.problems for r in reports), MAX_EXIT_CODE)


# --------------------------------------------------------------------------- output
CONTRACT_HEADING = ("contract: this project's rules beyond the FMI standard (problems for "
                    "uvms-cosim FMUs, findings for other FMUs)")
"""The line that opens the contract checks in a report's table."""


def format_report(report: FmuReport) -> str:
    """A table of one FMU's checks: check, result, detail (further problems below); the
    contract checks follow under :data:`CONTRACT_HEADING`."""
    name_w = max([len("check"), *(len(c.name) for c in report.checks)])
    head = f"{report.model} ({report.fmu}): {report.problems} problem(s)"
    if not report.ours:
        head += f", {report.findings} contract finding(s)"
    lines = [head, f"  {'check':<{name_w}}  {'result':<7}  detail",
             f"  {'-' * name_w}  {'-' * 7}  {'-' * 6}"]
    kind = STANDARD
    for c in report.checks:
        if c.kind != kind:
            kind = c.kind
            lines.append(f"  {CONTRACT_HEADING}" if kind == CONTRACT else "")
        lines.append(f"  {c.name:<{name_w}}  {report.shown(c):<7}  {c.detail}")
        if len(c.problems) > 1:
            lines += [f"  {'':<{name_w}}  {'':<7}  - {p}" for p in c.problems]
    return "\n".join(lines)


def summary_line(reports: Sequence[FmuReport]) -> str:
    """One line over every FMU."""
    counts = {r: sum(rep.shown(c) == r for rep in reports for c in rep.checks)
              for r in (PASSED, FAILED, FINDING, SKIPPED)}
    total = sum(r.problems for r in reports)
    bad = sum(1 for r in reports if r.problems)
    return (f"{len(reports)} FMU(s): {counts[PASSED]} checks passed, {counts[FAILED]} failed, "
            f"{counts[FINDING]} contract findings, {counts[SKIPPED]} skipped; {total} "
            f"problem(s) in {bad} FMU(s)")


def resolve_fmus(items: Sequence[str], fmu_dir: Path) -> list[Path]:
    """FMU paths from built-in names and .fmu paths (default: every built-in FMU).

    The built-in FMUs must be in ``fmu_dir`` (:func:`uvms_cosim.cosim.service.ready_fmus`
    builds them).

    Raises
    ------
    FileNotFoundError
        For an argument that is neither a built-in name nor an existing FMU.
    """
    from .declarations import COMPONENTS

    items = list(items) or list(COMPONENTS)
    paths, missing = [], []
    for item in items:
        if item in COMPONENTS and not Path(item).exists():
            path = Path(fmu_dir) / f"{item}.fmu"
            if not path.is_file():
                missing.append(item)
        else:
            path = Path(item)
            if not path.exists():
                raise FileNotFoundError(f"{item}: no such FMU, and not a built-in one "
                                        f"({', '.join(COMPONENTS)})")
        paths.append(path)
    if missing:
        raise FileNotFoundError(f"{', '.join(missing)} not built in {fmu_dir}")
    return paths


def main(argv: Sequence[str] | None = None) -> int:
    """``python -m uvms_cosim.fmi.validate``: ``--child FMU`` runs one FMU's checks here."""
    parser = argparse.ArgumentParser(prog="python -m uvms_cosim.fmi.validate",
                                     description="The per-FMU worker of uvms-cosim validate.")
    parser.add_argument("--child", type=Path, required=True, metavar="FMU",
                        help="run the checks of FMU in this process, reporting JSON lines")
    parser.add_argument("--resume", type=int, default=0, metavar="N",
                        help="leave out the first N checks of the FMU's plan (run before)")
    args = parser.parse_args(argv)
    try:
        _child_main(args.child, args.resume)
    except Exception:
        traceback.print_exc()
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
