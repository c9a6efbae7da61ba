"""Scenario files: what to simulate, read from TOML and checked against the FMUs.

A scenario names its components (an FMU and an instance name, with parameter
values), the connections between them, the experiment and what to record::

    description = "The paper's NN run"

    [experiment]
    start = 0.0                  # s
    stop = 5.0                   # s, > start
    step = 1e-3                  # s, the communication step; must divide stop - start
    algorithm = "gauss-seidel"   # or "jacobi"
    strict = false               # true: an unconnected input is an error

    [components.plant]
    fmu = "UvmsArm"              # a built-in FMU, or a path to an .fmu (relative to this file)
    parameters = { seed = 1, "m[3]" = 2.0, l = [1.0, 1.0, 1.0] }

    [components.ctrl]
    fmu = "NNController"

    connections = [["plant.q", "ctrl.q"], "ctrl.u_e -> plant.u_e"]
    record = ["plant.q", "ctrl"]          # default: every output of every component

    [metrics]                             # optional: which signal plays which role
    q = "plant.q"

Names are ``instance.variable`` with the FMU's own (structured) variable names. A
vector name such as ``plant.q`` stands for all its elements ``q[1]``, ``q[2]``, ...;
a list value of a parameter sets the elements in order. ``parameters`` may set
parameters and the start values of inputs. ``record`` takes outputs only; a bare
instance name records all its outputs. Connections and recording take Real, Integer,
Boolean and Enumeration variables (String outputs are left out of a bare or default
record). An Enumeration is its own type: it connects only to an Enumeration with the
same items, and its values are its items' names or numbers.
The top-level ``connections``, ``record`` and ``description`` keys must come before
the first table, as TOML requires.

Loading is in two stages: :func:`load_scenario` reads the file and checks its
shape; :func:`resolve` checks it against the model descriptions of the FMUs
(variables exist, connections go from an output to an input of the same type, unit
and length, no input is fed twice, values have the declared type) and applies the
``--set`` overrides. Every problem raises :class:`ScenarioError`, whose text names
the file, the entry and what was expected.

An input that no connection feeds and that the scenario gives no value stays at its
start value: :attr:`System.unconnected` lists such inputs, and the instances without
any connection; with ``strict`` they are an error.
"""

from __future__ import annotations

import dataclasses
import difflib
import math
import re
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path

try:
    import tomllib
except ModuleNotFoundError:  # Python 3.10
    import tomli as tomllib

Value = float | int | bool | str

ALGORITHMS = ("gauss-seidel", "jacobi")
"""Communication algorithms of the master (see :mod:`uvms_cosim.cosim.master`)."""

ROLES = ("q", "q_d", "ee", "ee_d", "u", "i", "W1_norm", "W2_norm", "V1", "dq", "ee_world",
         "vehicle_position", "vehicle_quaternion", "vehicle_nu")
"""Signal roles that the metrics and figures look for."""

# Which built-in model provides which role, used when a scenario has no [metrics].
_ROLE_SOURCES = {
    "q": ("UvmsArm", "q"), "ee": ("UvmsArm", "ee"), "i": ("UvmsArm", "i"),
    "q_d": ("JointTrajectory", "q_d"), "ee_d": ("JointTrajectory", "ee_d"),
    "u": (("NNController", "PDController"), "u_e"),
    "W1_norm": ("NNController", "W1_norm"), "W2_norm": ("NNController", "W2_norm"),
    "V1": ("NNController", "V1"),
    "dq": ("UvmsArm", "dq"), "ee_world": ("UvmsArm", "ee_world"),
    "vehicle_position": ("Vehicle", "position"), "vehicle_quaternion": ("Vehicle", "quaternion"),
    "vehicle_nu": ("Vehicle", "nu"),
}

_INSTANCE = re.compile(r"^[A-Za-z_][A-Za-z0-9_\-]*$")
EXCHANGED_TYPES = ("Real", "Integer", "Boolean", "Enumeration")
"""The variable types that the master connects and records."""

_TOP_KEYS = ("name", "description", "experiment", "components", "connections", "record",
             "metrics")
_EXPERIMENT_KEYS = ("start", "stop", "step", "algorithm", "strict")
_COMPONENT_KEYS = ("fmu", "parameters", "description")


class ScenarioError(ValueError):
    """A problem with a scenario, its FMUs or an override.

    ``str(error)`` is ``"<file>: <entry>: <message>"`` (or ``"<file>: <message>"``).

    Attributes
    ----------
    file : the scenario file as the user named it.
    entry : the entry at fault ("experiment.step", "connections #2 (...)", ...).
    message : what is wrong and what was expected.
    """

    def __init__(self, file: str | Path, entry: str | None, message: str) -> None:
        self.file = str(file)
        self.entry = entry
        self.message = message
        text = f"{self.file}: {entry}: {message}" if entry else f"{self.file}: {message}"
        super().__init__(text)


def builtin_names() -> tuple[str, ...]:
    """Model names of the FMUs built from this package (``declarations.COMPONENTS``)."""
    from ..fmi.declarations import COMPONENTS  # variable table only, no physics

    return tuple(sorted(COMPONENTS))


# --------------------------------------------------------------------------- model info
@dataclass(frozen=True)
class VariableInfo:
    """One scalar variable of an FMU, as its model description declares it.

    Attributes
    ----------
    name : FMI name ("q[1]", "model.m[2]").
    type : "Real", "Integer", "Boolean", "Enumeration" or "String".
    causality : "parameter", "calculatedParameter", "input", "output", "local", ...
    variability : "constant", "fixed", "tunable", "discrete" or "continuous".
    vr : value reference.
    unit : declared unit (own or through the declared type); None when none.
    start : declared start value, if any.
    declared_type : the name of its declared type (an Enumeration's type), if any.
    items : an Enumeration's items as (name, value) pairs, in declared order.
    element : in an FMI 3.0 FMU, the position (from 0) of this scalar in the array
        variable ``vr`` it belongs to; 0 for a scalar variable.
    size : in an FMI 3.0 FMU, the number of scalars of that array; 1 for a scalar.
    """

    name: str
    type: str
    causality: str
    variability: str
    vr: int
    unit: str | None = None
    start: Value | None = None
    declared_type: str | None = None
    items: tuple[tuple[str, int], ...] = ()
    element: int = 0
    size: int = 1

    def items_text(self) -> str:
        """An Enumeration's type and items for messages: "Valve (closed = 1, open = 2)"."""
        listed = ", ".join(f"{name} = {value}" for name, value in self.items)
        return f"{self.declared_type} ({listed})"


@dataclass(frozen=True)
class ModelInfo:
    """What the master needs from a model description.

    Attributes
    ----------
    model_name : modelName (for built-ins, the ``COMPONENTS`` key).
    identifier : the co-simulation modelIdentifier (name of the shared library).
    guid : the FMU's GUID.
    variables : name -> variable, in declaration order.
    dependencies : output name -> the inputs it depends on directly; None when the
        model description gives no ``dependencies`` attribute, which FMI 2.0 says
        means "depends on every input".
    path : the .fmu file, when the info was read from one.
    fmi_version : "2.0", or "3.0" (then ``guid`` is the instantiation token, and each
        element of an array variable ``q`` is a scalar ``q[1]``, ``q[2]``, ... here).
    enabled_by : input name -> the Boolean parameter without which a built-in FMU
        ignores that input (its declaration's ``enabled_by``).
    """

    model_name: str
    identifier: str
    guid: str
    variables: dict[str, VariableInfo]
    dependencies: dict[str, frozenset[str] | None] = field(default_factory=dict)
    path: Path | None = None
    fmi_version: str = "2.0"
    enabled_by: dict[str, str] = field(default_factory=dict)

    def inputs_of(self, output: str) -> frozenset[str]:
        """The inputs that output ``output`` depends on at the same instant."""
        deps = self.dependencies.get(output)
        if deps is None:
            return frozenset(n for n, v in self.variables.items() if v.causality == "input")
        return deps

    def names(self, causality: str) -> list[str]:
        """Variable names of the given causality, in declaration order."""
        return [n for n, v in self.variables.items() if v.causality == causality]

    def expand(self, name: str) -> list[str] | None:
        """``[name]`` for a scalar, ``[name[1], ..., name[n]]`` for a vector, else None."""
        if name in self.variables:
            return [name]
        out = []
        while f"{name}[{len(out) + 1}]" in self.variables:
            out.append(f"{name}[{len(out) + 1}]")
        return out or None


def in_use(model: ModelInfo, values: Mapping[str, Value], name: str) -> bool:
    """False for an input that the FMU ignores, or an output that carries nothing of
    its own, because its ``enabled_by`` parameter is off (as set in ``values``, else
    its start value)."""
    switch = model.enabled_by.get(name)
    if switch is None:
        return True
    value = values.get(switch, model.variables[switch].start)
    # A start value read from a model description is its text.
    return value.strip() == "true" if isinstance(value, str) else bool(value)


def _unit_of(variable) -> str | None:
    unit = getattr(variable, "unit", None)
    if not unit and getattr(variable, "declaredType", None) is not None:
        unit = getattr(variable.declaredType, "unit", None)
    return unit or None


def read_model_info(path: Path) -> ModelInfo:
    """Read the model description of an FMI 2.0 or 3.0 co-simulation FMU.

    Raises
    ------
    ValueError
        If the file is not a readable FMI 2.0 or 3.0 FMU with a co-simulation interface.
    """
    from fmpy import read_model_description

    try:
        md = read_model_description(str(path))
    except Exception as exc:  # fmpy raises plain Exceptions for malformed files
        raise ValueError(f"cannot read the model description of '{path}': {exc}") from None
    if md.fmiVersion not in ("2.0", "3.0"):
        raise ValueError(f"'{path}' is an FMI {md.fmiVersion} FMU, expected FMI 2.0 or 3.0")
    if md.coSimulation is None:
        raise ValueError(f"'{path}' has no co-simulation interface, expected an FMI "
                         f"{md.fmiVersion} co-simulation FMU")
    if md.fmiVersion == "3.0":
        return _model_info3(md, Path(path))
    variables = {}
    for v in md.modelVariables:
        declared = getattr(v, "declaredType", None)
        items: tuple[tuple[str, int], ...] = ()
        if v.type == "Enumeration" and declared is not None:
            items = tuple((item.name, int(item.value)) for item in declared.items)
        variables[v.name] = VariableInfo(v.name, v.type, v.causality, v.variability,
                                         int(v.valueReference), _unit_of(v), v.start,
                                         declared.name if declared is not None else None,
                                         items)
    dependencies: dict[str, frozenset[str] | None] = {}
    for unknown in md.outputs:
        deps = unknown.dependencies
        dependencies[unknown.variable.name] = (
            None if deps is None
            else frozenset(d.name for d in deps if d.causality == "input")
        )
    return ModelInfo(md.modelName, md.coSimulation.modelIdentifier, md.guid, variables,
                     dependencies, Path(path),
                     enabled_by=_enabled_by(md.modelName, md.generationTool or "", variables))


def _enabled_by(model_name: str, tool: str, variables: Mapping[str, VariableInfo]
                ) -> dict[str, str]:
    """The declared ``enabled_by`` of the inputs of a built-in FMU (none for others)."""
    from ..fmi.declarations import COMPONENTS  # variable table only, no physics

    decl = COMPONENTS.get(model_name)
    if decl is None or not tool.startswith("uvms-cosim"):
        return {}
    return {v.name: v.enabled_by for v in decl.variables
            if v.enabled_by and v.name in variables and v.enabled_by in variables}


FMI3_TYPES = {"Float64": "Real", "Int32": "Integer", "Boolean": "Boolean"}
"""The FMI 3.0 types that connect and record, as the FMI 2.0 type they match."""


def _model_info3(md, path: Path) -> ModelInfo:
    """The model info of an FMI 3.0 FMU: its arrays as scalars ``name[k]``, so that
    scenarios connect, set and record them as they do the vectors of FMI 2.0 FMUs."""
    variables: dict[str, VariableInfo] = {}
    elements_of: dict[str, list[str]] = {}
    for v in md.modelVariables:
        sizes = [d.start for d in v.dimensions]
        if any(s is None for s in sizes):
            raise ValueError(f"'{path}': {v.name} is an array whose size is a variable; "
                             "only arrays of fixed size are supported")
        size = math.prod(int(s) for s in sizes)
        kind = FMI3_TYPES.get(v.type, v.type)
        starts = v.start.split() if isinstance(v.start, str) and sizes else [v.start] * size
        if len(sizes) > 1:  # row-major, as FMI 3.0 serializes arrays
            names = [f"{v.name}[{','.join(map(str, idx))}]" for idx in _indices(sizes)]
        elif sizes:
            names = [f"{v.name}[{k}]" for k in range(1, size + 1)]
        else:
            names = [v.name]
        if len(starts) != size:
            starts = [None] * size
        for k, (name, start) in enumerate(zip(names, starts)):
            variables[name] = VariableInfo(name, kind, v.causality, v.variability,
                                           int(v.valueReference), _unit_of(v), start,
                                           element=k, size=size)
        elements_of[v.name] = names
    dependencies: dict[str, frozenset[str] | None] = {}
    for unknown in md.outputs:
        deps = unknown.dependencies
        inputs = (None if deps is None else frozenset(
            e for d in deps if d.causality == "input" for e in elements_of[d.name]))
        for name in elements_of[unknown.variable.name]:
            dependencies[name] = inputs
    return ModelInfo(md.modelName, md.coSimulation.modelIdentifier, md.guid, variables,
                     dependencies, path, "3.0",
                     _enabled_by(md.modelName, md.generationTool or "", variables))


def _indices(sizes: list[int]) -> list[tuple[int, ...]]:
    if not sizes:
        return [()]
    return [(k, *rest) for k in range(1, int(sizes[0]) + 1) for rest in _indices(sizes[1:])]


def builtin_model_info(name: str) -> ModelInfo:
    """The model info of a built-in FMU from ``declarations``, without the FMU file.

    Value references are the declaration order, as the FMUs number them.
    """
    from ..fmi.declarations import COMPONENTS

    decl = COMPONENTS[name]
    variables = {}
    for vr, v in enumerate(decl.variables):
        variables[v.name] = VariableInfo(v.name, v.type, v.causality, v.variability, vr,
                                         v.unit or None, v.start)
    deps = {v.name: frozenset(v.depends) for v in decl.variables if v.causality == "output"}
    enabled = {v.name: v.enabled_by for v in decl.variables if v.enabled_by}
    return ModelInfo(name, name, "", variables, deps, enabled_by=enabled)


# --------------------------------------------------------------------------- the file
@dataclass(frozen=True)
class Experiment:
    """Start and stop time (s), communication step (s), algorithm, and whether an
    unconnected input is an error (``strict``)."""

    start: float
    stop: float
    step: float
    algorithm: str = "gauss-seidel"
    strict: bool = False

    @property
    def steps(self) -> int:
        """Number of communication steps n; there are n + 1 communication points."""
        return round((self.stop - self.start) / self.step)

    def time(self, k: int) -> float:
        """Communication point t_k = start + k step (no accumulated rounding)."""
        return self.start + k * self.step


@dataclass(frozen=True)
class ComponentSpec:
    """One component of a scenario.

    Attributes
    ----------
    instance : instance name, unique in the scenario.
    fmu : the ``fmu`` entry as written.
    builtin : the built-in model name, or None for a file.
    path : the resolved .fmu path for a file, None for a built-in.
    parameters : variable name -> value as written in the file.
    """

    instance: str
    fmu: str
    builtin: str | None
    path: Path | None
    parameters: dict[str, object]


@dataclass(frozen=True)
class Scenario:
    """A scenario file as read, before it is checked against the FMUs.

    Attributes
    ----------
    file : the file as the user named it.
    name : the ``name`` entry, by default the file's stem.
    description : free text.
    experiment : the time grid and algorithm.
    components : instance -> component, in file order.
    connections : (from, to) endpoint names as written, in file order.
    record : entries of ``record`` as written; None records every output.
    metrics : role -> "instance.variable" from the ``[metrics]`` table.
    """

    file: Path
    name: str
    description: str
    experiment: Experiment
    components: dict[str, ComponentSpec]
    connections: tuple[tuple[str, str], ...]
    record: tuple[str, ...] | None
    metrics: dict[str, str]


def _is_number(value: object) -> bool:
    return isinstance(value, int | float) and not isinstance(value, bool)


def check_keys(file, entry: str, table: Mapping, allowed: Sequence[str],
               error: type[ValueError] | None = None) -> None:
    """Raise ``error(file, entry.key, ...)`` for a key of ``table`` not in ``allowed``.

    The message suggests the closest allowed key. ``error`` defaults to
    :class:`ScenarioError`; other TOML readers (sweep files) pass their own.
    """
    for key in table:
        if key not in allowed:
            hint = difflib.get_close_matches(str(key), allowed, n=1)
            extra = f" (did you mean '{hint[0]}'?)" if hint else ""
            where = f"{entry}.{key}" if entry else str(key)
            raise (error or ScenarioError)(
                file, where, f"unknown entry{extra}; expected one of " + ", ".join(allowed))


def _experiment(file, table: object) -> Experiment:
    if not isinstance(table, dict):
        raise ScenarioError(file, "experiment", "expected a table with start, stop and step")
    check_keys(file, "experiment", table, _EXPERIMENT_KEYS)
    start = table.get("start", 0.0)
    if not _is_number(start) or not math.isfinite(start):
        raise ScenarioError(file, "experiment.start", f"expected a number (s), got {start!r}")
    for key in ("stop", "step"):
        if key not in table:
            raise ScenarioError(file, f"experiment.{key}", "missing; expected a number (s)")
    stop, step = table["stop"], table["step"]
    if not _is_number(step) or not math.isfinite(step) or not step > 0:
        raise ScenarioError(file, "experiment.step", f"expected a number > 0 (s), got {step!r}")
    if not _is_number(stop) or not math.isfinite(stop) or not stop > start:
        raise ScenarioError(file, "experiment.stop",
                            f"expected a number > start ({float(start)} s), got {stop!r}")
    n = round((stop - start) / step)
    if n < 1 or not math.isclose(n * step, stop - start, rel_tol=1e-9, abs_tol=1e-12):
        raise ScenarioError(file, "experiment.step",
                            f"{step} s does not divide the interval [{float(start)}, "
                            f"{float(stop)}] s into whole steps")
    algorithm = table.get("algorithm", "gauss-seidel")
    if algorithm not in ALGORITHMS:
        raise ScenarioError(file, "experiment.algorithm",
                            f"expected one of {', '.join(ALGORITHMS)}, got {algorithm!r}")
    strict = table.get("strict", False)
    if not isinstance(strict, bool):
        raise ScenarioError(file, "experiment.strict", f"expected true or false, got {strict!r}")
    return Experiment(float(start), float(stop), float(step), algorithm, strict)


def with_experiment(scenario: Scenario, stop: float | None = None,
                    step: float | None = None) -> Scenario:
    """The scenario with its stop time and communication step replaced where given
    (``--stop``, ``--step``), checked like the file's own ``[experiment]``.

    Raises
    ------
    ScenarioError
        With the entry ``--stop`` or ``--step`` for a value that is not a number > 0,
        a stop not after the start, or a step that does not divide the interval.
    """
    if stop is None and step is None:
        return scenario
    exp = scenario.experiment
    table = {"start": exp.start, "stop": exp.stop if stop is None else stop,
             "step": exp.step if step is None else step, "algorithm": exp.algorithm,
             "strict": exp.strict}
    try:
        changed = _experiment(scenario.file, table)
    except ScenarioError as exc:
        option = {"experiment.stop": "--stop", "experiment.step": "--step"}[exc.entry]
        if option == "--step" and step is None:
            option = "--stop"
        raise ScenarioError(scenario.file, option, exc.message) from None
    return dataclasses.replace(scenario, experiment=changed)


def _component(file, path: Path, instance: str, table: object) -> ComponentSpec:
    entry = f"components.{instance}"
    if not _INSTANCE.match(instance):
        raise ScenarioError(file, entry, "an instance name is a letter or '_' followed by "
                            "letters, digits, '_' or '-' (no '.')")
    if not isinstance(table, dict):
        raise ScenarioError(file, entry, "expected a table with an 'fmu' entry")
    check_keys(file, entry, table, _COMPONENT_KEYS)
    fmu = table.get("fmu")
    if not isinstance(fmu, str) or not fmu:
        raise ScenarioError(file, f"{entry}.fmu", "missing; expected a built-in FMU name ("
                            + ", ".join(builtin_names()) + ") or a path to an .fmu file")
    parameters = table.get("parameters", {})
    if not isinstance(parameters, dict):
        raise ScenarioError(file, f"{entry}.parameters",
                            "expected a table of variable = value")
    if fmu in builtin_names():
        return ComponentSpec(instance, fmu, fmu, None, dict(parameters))
    if not fmu.endswith(".fmu"):
        raise ScenarioError(file, f"{entry}.fmu", f"unknown FMU '{fmu}'; expected a built-in "
                            "name (" + ", ".join(builtin_names()) + ") or a path to an "
                            ".fmu file")
    fmu_path = (path.parent / fmu).resolve()
    if not fmu_path.is_file():
        raise ScenarioError(file, f"{entry}.fmu", f"no FMU file '{fmu}' (looked for {fmu_path})")
    return ComponentSpec(instance, fmu, None, fmu_path, dict(parameters))


def _endpoint_pair(file, index: int, item: object) -> tuple[str, str]:
    entry = f"connections #{index}"
    if isinstance(item, str) and "->" in item:
        parts = [p.strip() for p in item.split("->")]
    elif isinstance(item, list):
        parts = item
    else:
        parts = []
    if len(parts) != 2 or not all(isinstance(p, str) and p for p in parts):
        raise ScenarioError(file, entry, "expected [\"instance.output\", \"instance.input\"] "
                            f"or \"instance.output -> instance.input\", got {item!r}")
    return parts[0], parts[1]


def load_scenario(path: str | Path) -> Scenario:
    """Read a scenario file and check its structure (not yet against the FMUs).

    Parameters
    ----------
    path : the TOML file; relative FMU paths in it are relative to its folder.

    Raises
    ------
    ScenarioError
        For a missing file, invalid TOML (with its line) or a malformed entry.
    """
    file = str(path)
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise ScenarioError(file, None, "no such scenario file") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise ScenarioError(file, None, f"cannot read the file: {exc}") from None
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ScenarioError(file, None, f"invalid TOML: {exc}") from None
    check_keys(file, "", data, _TOP_KEYS)
    name = data.get("name", path.stem)
    description = data.get("description", "")
    if not isinstance(name, str) or not name:
        raise ScenarioError(file, "name", f"expected a non-empty string, got {name!r}")
    if not isinstance(description, str):
        raise ScenarioError(file, "description", f"expected a string, got {description!r}")
    if "experiment" not in data:
        raise ScenarioError(file, "experiment", "missing; expected a table with start, "
                            "stop and step")
    experiment = _experiment(file, data["experiment"])
    table = data.get("components")
    if not isinstance(table, dict) or not table:
        raise ScenarioError(file, "components", "expected at least one [components.NAME] "
                            "table with an 'fmu' entry")
    components = {inst: _component(file, path, inst, spec) for inst, spec in table.items()}
    raw = data.get("connections", [])
    if not isinstance(raw, list):
        raise ScenarioError(file, "connections", "expected a list of connections")
    connections = tuple(_endpoint_pair(file, k, item) for k, item in enumerate(raw, 1))
    record = data.get("record")
    if record is not None:
        if not isinstance(record, list) or not all(isinstance(r, str) for r in record):
            raise ScenarioError(file, "record", "expected a list of \"instance.variable\" "
                                "or \"instance\" names")
        record = tuple(record)
    metrics = data.get("metrics", {})
    if not isinstance(metrics, dict):
        raise ScenarioError(file, "metrics", "expected a table of role = \"instance.variable\"")
    check_keys(file, "metrics", metrics, ROLES)
    for role, target in metrics.items():
        if not isinstance(target, str):
            raise ScenarioError(file, f"metrics.{role}",
                                f"expected \"instance.variable\", got {target!r}")
    return Scenario(path, name, description, experiment, components, connections, record,
                    dict(metrics))


# --------------------------------------------------------------------------- resolution
@dataclass(frozen=True)
class Connection:
    """One scalar connection from an output to an input.

    ``type`` is the variables' type; Enumeration values travel through the FMI
    Integer calls.
    """

    src: str
    src_var: str
    dst: str
    dst_var: str
    type: str


@dataclass(frozen=True)
class System:
    """A scenario checked against its FMUs: everything the master needs.

    Attributes
    ----------
    scenario : the scenario as read.
    models : instance -> model info.
    values : instance -> {variable: value} to set before initialization, typed.
    connections : scalar connections, vectors expanded, in file order.
    record : (instance, output) pairs to record, in order, without duplicates.
    roles : role -> (instance, vector or scalar base name) for the metrics.
    """

    scenario: Scenario
    models: dict[str, ModelInfo]
    values: dict[str, dict[str, Value]]
    connections: tuple[Connection, ...]
    record: tuple[tuple[str, str], ...]
    roles: dict[str, tuple[str, str]]

    @property
    def experiment(self) -> Experiment:
        return self.scenario.experiment

    @property
    def unconnected(self) -> dict[str, tuple[str, ...]]:
        """Instance -> its inputs that no connection feeds and the scenario gives no
        value (they stay at their start values), in declaration order; only instances
        that have such inputs. An input that the FMU ignores unless a Boolean
        parameter is set (``ModelInfo.enabled_by``) counts only when it is set."""
        fed = {(c.dst, c.dst_var) for c in self.connections}
        out = {}
        for inst, model in self.models.items():
            values = self.values[inst]
            names = tuple(n for n in model.names("input")
                          if (inst, n) not in fed and n not in values
                          and in_use(model, values, n))
            if names:
                out[inst] = names
        return out

    @property
    def isolated(self) -> tuple[str, ...]:
        """Instances that no connection starts or ends at, in a system of several."""
        if len(self.models) < 2:
            return ()
        linked = {c.src for c in self.connections} | {c.dst for c in self.connections}
        return tuple(inst for inst in self.models if inst not in linked)

    def unconnected_text(self) -> str:
        """:attr:`unconnected` and :attr:`isolated` in one line; "" when there are none."""
        parts = []
        if self.unconnected:
            names = ", ".join(f"{inst}.{n}" for inst, inputs in self.unconnected.items()
                              for n in _ranges(inputs))
            parts.append(f"unconnected inputs left at their start values: {names}")
        if self.isolated:
            parts.append("instances without any connection: " + ", ".join(self.isolated))
        return "; ".join(parts)

    def columns(self) -> list[str]:
        """Recorded column names "instance.variable" in order."""
        return [f"{i}.{v}" for i, v in self.record]


def _ranges(names: Sequence[str]) -> list[str]:
    """Names with each run of a vector's consecutive elements written once: ``i[1..3]``."""
    out: list[str] = []
    run: tuple[str, int, int] | None = None  # base, first and last index
    for name in [*names, ""]:
        m = re.fullmatch(r"(.+)\[(\d+)\]", name)
        if run is not None and m and m.group(1) == run[0] and int(m.group(2)) == run[2] + 1:
            run = (run[0], run[1], run[2] + 1)
            continue
        if run is not None:
            base, first, last = run
            out.append(f"{base}[{first}]" if first == last else f"{base}[{first}..{last}]")
            run = None
        if m:
            run = (m.group(1), int(m.group(2)), int(m.group(2)))
        elif name:
            out.append(name)
    return out


def _split(file, entry: str, endpoint: str, models: Mapping[str, ModelInfo]):
    """(instance, variable) of "instance.variable"; the instance must exist."""
    instance, dot, var = endpoint.partition(".")
    if instance not in models:
        raise ScenarioError(file, entry, f"unknown instance '{instance}' in '{endpoint}'; "
                            "the instances are " + ", ".join(models))
    if not dot or not var:
        raise ScenarioError(file, entry, f"'{endpoint}' names no variable; expected "
                            "\"instance.variable\"")
    return instance, var


def _unknown_variable(model: ModelInfo, instance: str, var: str, kinds: str) -> str:
    bases = {re.sub(r"\[\d+\]$", "", n) for n in model.variables}
    hint = difflib.get_close_matches(var, sorted(bases | set(model.variables)), n=1)
    extra = f" (did you mean '{hint[0]}'?)" if hint else ""
    return f"{instance} ({model.model_name}) has no {kinds} '{var}'{extra}"


def _expand(file, entry, models, instance: str, var: str, kinds: str = "variable"):
    model = models[instance]
    names = model.expand(var)
    if names is None:
        raise ScenarioError(file, entry, _unknown_variable(model, instance, var, kinds))
    return names


def coerce_value(variable: VariableInfo, value: object, text: bool = False) -> Value:
    """``value`` as the declared type of ``variable``.

    Parameters
    ----------
    variable : the target variable.
    value : a TOML value, or a string from the command line when ``text``.
    text : parse ``value`` from its text form ("2.5", "3", "true").

    Raises
    ------
    ValueError
        With a message saying what was expected.
    """
    kind = variable.type
    if kind == "Enumeration":
        return _enumeration_value(variable, value.strip() if text else value)
    if text:
        assert isinstance(value, str)
        s = value.strip()
        if kind == "Real":
            try:
                number = float(s)
            except ValueError:
                raise ValueError(f"expected a Real number, got '{value}'") from None
            if not math.isfinite(number):
                raise ValueError(f"expected a finite Real number, got '{value}'")
            return number
        if kind == "Integer":
            try:
                return int(s)
            except ValueError:
                raise ValueError(f"expected an Integer, got '{value}'") from None
        if kind == "Boolean":
            if s.lower() in ("true", "1"):
                return True
            if s.lower() in ("false", "0"):
                return False
            raise ValueError(f"expected a Boolean (true or false), got '{value}'")
        return value
    if kind == "Real":
        if not _is_number(value) or not math.isfinite(value):
            raise ValueError(f"expected a Real number, got {_toml(value)}")
        return float(value)
    if kind == "Integer":
        if not isinstance(value, int) or isinstance(value, bool):
            raise ValueError(f"expected an Integer, got {_toml(value)}")
        return value
    if kind == "Boolean":
        if not isinstance(value, bool):
            raise ValueError(f"expected a Boolean (true or false), got {_toml(value)}")
        return value
    if not isinstance(value, str):
        raise ValueError(f"expected a String, got {_toml(value)}")
    return value


def _enumeration_value(variable: VariableInfo, value: object) -> int:
    """An item of ``variable``'s Enumeration, given by its name or its value."""
    by_name = dict(variable.items)
    if isinstance(value, str) and value in by_name:
        return by_name[value]
    number = value
    if isinstance(value, str):
        try:
            number = int(value)
        except ValueError:
            number = None
    if isinstance(number, int) and not isinstance(number, bool) and \
            number in by_name.values():
        return number
    shown = f"'{value}'" if isinstance(value, str) else _toml(value)
    raise ValueError(f"expected an item of {variable.items_text()} by name or value, "
                     f"got {shown}")


def _toml(value: object) -> str:
    """A value as TOML would write it, for messages."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, str):
        return f'"{value}"'
    return repr(value)


_SETTABLE = ("parameter", "input")


def _settable(file, entry, model: ModelInfo, instance: str, name: str) -> VariableInfo:
    variable = model.variables[name]
    if variable.causality not in _SETTABLE or variable.variability == "constant":
        raise ScenarioError(file, entry, f"'{instance}.{name}' is {_article(variable)}; "
                            "only parameters and input start values can be set")
    return variable


def _article(variable: VariableInfo) -> str:
    if variable.variability == "constant":
        return "a constant"
    c = variable.causality
    return ("an " if c[0] in "aeiou" else "a ") + c


def parse_override(text: str) -> tuple[str, str, str]:
    """Split ``INSTANCE.VAR=VALUE`` into its three parts.

    Raises
    ------
    ValueError
        If the text has no ``=`` or no ``INSTANCE.`` part.
    """
    target, eq, value = text.partition("=")
    instance, dot, var = target.strip().partition(".")
    if not eq or not dot or not instance or not var:
        raise ValueError("expected INSTANCE.VARIABLE=VALUE")
    return instance, var.strip(), value


def override_value(text: str) -> bool | int | float:
    """The scalar an override's value text stands for: a Boolean, an integer or a float.

    Raises
    ------
    ValueError
        If the text is none of them.
    """
    if text in ("true", "false"):
        return text == "true"
    try:
        return int(text)
    except ValueError:
        return float(text)


def resolve(scenario: Scenario, models: Mapping[str, ModelInfo],
            overrides: Iterable[str] = (), strict: bool = False) -> System:
    """Check a scenario against the model infos of its components.

    Parameters
    ----------
    scenario : from :func:`load_scenario`.
    models : instance -> model info for every component of the scenario.
    overrides : ``INSTANCE.VAR=VALUE`` texts (``--set``), applied after the file.
    strict : refuse unconnected inputs and instances without any connection (as
        ``strict = true`` in the scenario's ``[experiment]`` does).

    Raises
    ------
    ScenarioError
        For any unknown name, wrong type, bad connection or bad override, and in
        strict mode for an unconnected input.
    """
    file = scenario.file
    models = dict(models)
    values: dict[str, dict[str, Value]] = {inst: {} for inst in models}

    for inst, spec in scenario.components.items():
        model = models[inst]
        for name, raw in spec.parameters.items():
            entry = f"components.{inst}.parameters.{_key(name)}"
            names = _expand(file, entry, models, inst, name, "parameter")
            items = raw if isinstance(raw, list) else [raw]
            if isinstance(raw, list) and len(names) == 1 and names[0] == name:
                raise ScenarioError(file, entry, f"'{name}' is a scalar, got a list")
            if len(items) != len(names):
                if not isinstance(raw, list):
                    raise ScenarioError(file, entry, f"'{name}' is a vector of {len(names)}; "
                                        f"expected a list of {len(names)} values or "
                                        f"\"{name}[k]\" = value")
                raise ScenarioError(file, entry, f"expected {len(names)} values for "
                                    f"{name}[1..{len(names)}], got {len(items)}")
            for n, v in zip(names, items):
                variable = _settable(file, entry, model, inst, n)
                try:
                    values[inst][n] = coerce_value(variable, v)
                except ValueError as exc:
                    raise ScenarioError(file, entry, f"'{inst}.{n}' is {variable.type}: "
                                        f"{exc}") from None

    for text in overrides:
        entry = f"--set {text}"
        try:
            inst, var, raw = parse_override(text)
        except ValueError as exc:
            raise ScenarioError(file, entry, str(exc)) from None
        if inst not in models:
            raise ScenarioError(file, entry, f"unknown instance '{inst}'; the instances are "
                                + ", ".join(models))
        model = models[inst]
        text_value = raw.strip()
        is_list = text_value.startswith("[") and text_value.endswith("]")
        if var not in model.variables:
            names = model.expand(var)
            if not names:
                raise ScenarioError(file, entry, _unknown_variable(model, inst, var,
                                                                   "variable"))
            if not is_list:
                raise ScenarioError(file, entry, f"'{inst}.{var}' is a vector "
                                    f"({var}[1..{len(names)}]); expected a list of "
                                    f"{len(names)} values, e.g. {inst}.{var}=[" +
                                    ", ".join(["..."] * len(names)) + f"], or one element, "
                                    f"e.g. {inst}.{var}[1]=...")
            items = [s.strip() for s in text_value[1:-1].split(",")] \
                if text_value[1:-1].strip() else []
            if len(items) != len(names):
                raise ScenarioError(file, entry, f"expected {len(names)} values for "
                                    f"{var}[1..{len(names)}], got {len(items)}")
        elif is_list:
            raise ScenarioError(file, entry, f"'{inst}.{var}' is a scalar, got a list")
        else:
            names, items = [var], [raw]
        for name, item in zip(names, items):
            variable = _settable(file, entry, model, inst, name)
            try:
                values[inst][name] = coerce_value(variable, item, text=True)
            except ValueError as exc:
                raise ScenarioError(file, entry, f"'{inst}.{name}' is {variable.type}: "
                                    f"{exc}") from None

    connections: list[Connection] = []
    fed_by: dict[tuple[str, str], tuple[str, int]] = {}
    for k, (a, b) in enumerate(scenario.connections, 1):
        entry = f"connections #{k} (\"{a}\" -> \"{b}\")"
        sa, va = _split(file, entry, a, models)
        sb, vb = _split(file, entry, b, models)
        na = _expand(file, entry, models, sa, va)
        nb = _expand(file, entry, models, sb, vb)
        ca = models[sa].variables[na[0]]
        cb = models[sb].variables[nb[0]]
        if ca.causality == "output" and cb.causality == "output":
            raise ScenarioError(file, entry, "connects two outputs; expected an output of one "
                                "component followed by an input of another")
        if ca.causality != "output":
            raise ScenarioError(file, entry, f"'{a}' is {_article(ca)}; a connection starts at "
                                "an output")
        if cb.causality != "input":
            raise ScenarioError(file, entry, f"'{b}' is {_article(cb)}; a connection ends at "
                                "an input")
        if len(na) != len(nb):
            raise ScenarioError(file, entry, f"vector lengths differ: '{a}' has {len(na)} "
                                f"elements, '{b}' has {len(nb)}")
        for xa, xb in zip(na, nb):
            ua, ub = models[sa].variables[xa], models[sb].variables[xb]
            if ua.type != ub.type:
                raise ScenarioError(file, entry, f"types differ: '{sa}.{xa}' is {ua.type}, "
                                    f"'{sb}.{xb}' is {ub.type}")
            if ua.type == "Enumeration" and set(ua.items) != set(ub.items):
                raise ScenarioError(file, entry, f"enumerations differ: '{sa}.{xa}' is "
                                    f"{ua.items_text()}, '{sb}.{xb}' is {ub.items_text()}")
            if ua.type not in EXCHANGED_TYPES:
                raise ScenarioError(file, entry, f"'{sa}.{xa}' is a {ua.type}; the master "
                                    f"exchanges {', '.join(EXCHANGED_TYPES)} values only")
            if ua.unit and ub.unit and ua.unit != ub.unit:
                raise ScenarioError(file, entry, f"units differ: '{sa}.{xa}' is in {ua.unit}, "
                                    f"'{sb}.{xb}' in {ub.unit}")
            if (sb, xb) in fed_by:
                src, first = fed_by[(sb, xb)]
                raise ScenarioError(file, entry, f"input '{sb}.{xb}' is already fed by "
                                    f"'{src}' (connections #{first}); an input takes one "
                                    "connection")
            fed_by[(sb, xb)] = (f"{sa}.{xa}", k)
            connections.append(Connection(sa, xa, sb, xb, ua.type))
        for inst, names in ((sb, nb),):
            clash = [n for n in names if n in values[inst]]
            if clash:
                raise ScenarioError(file, entry, f"input '{inst}.{clash[0]}' is connected; it "
                                    "cannot also be given a value")

    def recorded_outputs(inst: str) -> list[tuple[str, str]]:
        # All the outputs of an instance, but those its parameters switch off.
        model = models[inst]
        return [(inst, n) for n in model.names("output")
                if model.variables[n].type in EXCHANGED_TYPES
                and in_use(model, values[inst], n)]

    record: list[tuple[str, str]] = []
    if scenario.record is None:
        for inst in models:
            record += recorded_outputs(inst)
    else:
        for k, item in enumerate(scenario.record, 1):
            entry = f"record #{k} (\"{item}\")"
            if item in models:
                record += recorded_outputs(item)
                continue
            inst, var = _split(file, entry, item, models)
            for n in _expand(file, entry, models, inst, var, "output"):
                variable = models[inst].variables[n]
                if variable.causality != "output":
                    raise ScenarioError(file, entry, f"'{inst}.{n}' is {_article(variable)}; "
                                        "only outputs can be recorded")
                if variable.type not in EXCHANGED_TYPES:
                    raise ScenarioError(file, entry, f"'{inst}.{n}' is a {variable.type} "
                                        f"output; only {', '.join(EXCHANGED_TYPES)} outputs "
                                        "can be recorded")
                record.append((inst, n))

    roles = _roles(scenario, models)
    for inst, base in roles.values():
        record += [(inst, n) for n in models[inst].expand(base)
                   if in_use(models[inst], values[inst], n)]
    record = list(dict.fromkeys(record))
    system = System(scenario, models, values, tuple(connections), tuple(record), roles)
    if (strict or scenario.experiment.strict) and system.unconnected_text():
        raise ScenarioError(file, "connections", f"{system.unconnected_text()}; strict mode "
                            "wants every input connected or given a value")
    return system


def _key(name: str) -> str:
    return name if re.match(r"^[A-Za-z0-9_\-]+$", name) else f'"{name}"'


def _roles(scenario: Scenario, models: Mapping[str, ModelInfo]) -> dict[str, tuple[str, str]]:
    """The signal of each metric role: from ``[metrics]``, else from the built-in types."""
    file = scenario.file
    roles: dict[str, tuple[str, str]] = {}
    for role, target in scenario.metrics.items():
        entry = f"metrics.{role}"
        inst, var = _split(file, entry, target, models)
        names = _expand(file, entry, models, inst, var, "output")
        variable = models[inst].variables[names[0]]
        if variable.causality != "output":
            raise ScenarioError(file, entry, f"'{target}' is {_article(variable)}; expected "
                                "an output")
        roles[role] = (inst, var)
    for role, (model_names, var) in _ROLE_SOURCES.items():
        if role in roles:
            continue
        if isinstance(model_names, str):
            model_names = (model_names,)
        found = [inst for inst, m in models.items() if m.model_name in model_names]
        if len(found) == 1 and models[found[0]].expand(var):
            roles[role] = (found[0], var)
    vectors = {r: len(models[i].expand(v)) for r, (i, v) in roles.items()}
    for a, b in (("q", "q_d"), ("ee", "ee_d"), ("u", "i")):
        if a in vectors and b in vectors and vectors[a] != vectors[b]:
            raise ScenarioError(file, "metrics", f"the signals of roles '{a}' and '{b}' have "
                                f"{vectors[a]} and {vectors[b]} elements; expected the same")
    return roles


def fmu_path(spec: ComponentSpec, fmu_dir: Path) -> Path:
    """The .fmu file of a component: its own path, or ``fmu_dir/<Name>.fmu`` for a built-in."""
    return spec.path if spec.path is not None else Path(fmu_dir) / f"{spec.builtin}.fmu"


def load_models(scenario: Scenario, fmu_dir: str | Path) -> dict[str, ModelInfo]:
    """Read the model description of every component's FMU.

    Parameters
    ----------
    scenario : from :func:`load_scenario`.
    fmu_dir : folder of the built-in FMUs (``<Name>.fmu``); a missing built-in FMU is
        an error (:func:`uvms_cosim.cosim.service.ready_fmus` builds them).

    Raises
    ------
    ScenarioError
        If an FMU is missing or is not a readable FMI 2.0 co-simulation FMU.
    """
    fmu_dir = Path(fmu_dir)
    missing = sorted({s.builtin for s in scenario.components.values()
                      if s.builtin is not None and not fmu_path(s, fmu_dir).is_file()})
    if missing:
        raise ScenarioError(scenario.file, None, "the built-in FMUs " + ", ".join(missing)
                            + f" are not built in {fmu_dir}; run 'uvms-cosim build'")
    cache: dict[Path, ModelInfo] = {}
    models = {}
    for inst, spec in scenario.components.items():
        path = fmu_path(spec, fmu_dir)
        if path not in cache:
            try:
                cache[path] = read_model_info(path)
            except ValueError as exc:
                raise ScenarioError(scenario.file, f"components.{inst}.fmu", str(exc)) from None
        models[inst] = cache[path]
    return models
