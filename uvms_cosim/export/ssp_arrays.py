"""How the variables of FMI 3.0 components appear in an SSP 1.0 system structure.

A scenario names an element of an FMI 3.0 array as it names an element of an FMI 2.0
vector (``plant.q[2]``, see :mod:`uvms_cosim.cosim.scenario`), but SSP 1.0 knows
only the FMU's own variables: an ``ssd:Connector`` of an FMU component names one of
its variables, and an ``ssd:Connection`` joins two connectors as a whole. The
variable ``q`` of an FMI 3.0 FMU is one array, with no variable ``q[2]``. So:

- an FMI 3.0 array is one connector named by the FMU's variable (``q``);
- connections that join every element k of one FMI 3.0 array to element k of
  another are one connection between the two array connectors; any other
  connection that involves an element of an FMI 3.0 array (some elements only,
  permuted elements, or an FMI 3.0 array and scalars of an FMI 2.0 vector) has no
  SSP 1.0 form and is refused;
- an ``ssv:Parameter`` of SSP 1.0 holds one scalar value, so an FMI 3.0 array
  parameter can only be left at the FMU's start values; a scenario value that
  differs from them is refused.

FMI 2.0 components keep their scalar variables (``q[1]``, ``q[2]``, ...) as connectors.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path

from ..cosim.scenario import (
    ModelInfo,
    ScenarioError,
    System,
    Value,
    coerce_value,
)

__all__ = ["Fmi3Variable", "fmi3_variables", "ssd_connections", "ssd_name", "ssd_values"]


@dataclass(frozen=True)
class Fmi3Variable:
    """One variable of an FMI 3.0 FMU as the scenario sees it.

    Attributes
    ----------
    name : the FMU's variable name ("q").
    elements : the scenario's names of its scalars, in element order ("q[1]", ...);
        the name itself for a scalar variable.
    is_array : whether the FMU declares it with dimensions.
    """

    name: str
    elements: tuple[str, ...]
    is_array: bool


@lru_cache(maxsize=64)
def _declared(path: str, mtime_ns: int) -> dict[int, tuple[str, bool]]:
    """Value reference -> (name, has dimensions) of every variable of an FMI 3.0 FMU."""
    from fmpy import read_model_description

    md = read_model_description(path, validate=False)
    return {int(v.valueReference): (v.name, bool(v.dimensions)) for v in md.modelVariables}


def fmi3_variables(model: ModelInfo) -> dict[str, Fmi3Variable]:
    """Scalar name ("q[2]") -> the FMI 3.0 variable it belongs to, for an FMI 3.0 model
    read from its FMU."""
    path = Path(model.path)
    declared = _declared(str(path.resolve()), path.stat().st_mtime_ns)
    scalars: dict[int, list[str]] = {}
    for name, v in model.variables.items():
        scalars.setdefault(v.vr, []).append(name)
    out: dict[str, Fmi3Variable] = {}
    for vr, names in scalars.items():
        name, is_array = declared[vr]
        variable = Fmi3Variable(name, tuple(names), is_array)
        out.update(dict.fromkeys(names, variable))
    return out


def _variables(system: System) -> dict[str, dict[str, Fmi3Variable]]:
    """Instance -> :func:`fmi3_variables` of each FMI 3.0 component."""
    return {inst: fmi3_variables(m) for inst, m in system.models.items()
            if m.fmi_version == "3.0"}


def ssd_name(system: System, instance: str, scalar: str,
             variables: Mapping[str, Mapping[str, Fmi3Variable]] | None = None) -> str:
    """The connector name of the scenario's scalar ``scalar`` of ``instance``: itself for
    an FMI 2.0 component, the FMU's variable name for an FMI 3.0 one."""
    if system.models[instance].fmi_version != "3.0":
        return scalar
    variables = _variables(system) if variables is None else variables
    return variables[instance][scalar].name


def _entries(system: System) -> dict[tuple[str, str, str, str], str]:
    """(src, src scalar, dst, dst scalar) -> the scenario's connection entry it comes from."""
    out: dict[tuple[str, str, str, str], str] = {}
    for k, (a, b) in enumerate(system.scenario.connections, 1):
        sa, _, va = a.partition(".")
        sb, _, vb = b.partition(".")
        entry = f"connections #{k} (\"{a}\" -> \"{b}\")"
        for xa, xb in zip(system.models[sa].expand(va), system.models[sb].expand(vb)):
            out.setdefault((sa, xa, sb, xb), entry)
    return out


def ssd_connections(system: System) -> list[tuple[str, str, str, str]]:
    """The ``ssd:Connection`` list of ``system``: (startElement, startConnector,
    endElement, endConnector), in the order of the scalar connections.

    Raises
    ------
    ScenarioError
        For a connection that involves an element of an FMI 3.0 array and is not
        part of a whole-array connection (see the module's text), naming its entry.
    """
    variables = _variables(system)

    def variable(inst: str, scalar: str) -> Fmi3Variable | None:
        found = variables.get(inst, {}).get(scalar)
        return found if found is not None and found.is_array else None

    groups: dict[tuple[str, str, str, str], list[tuple[str, str]]] = {}
    order: list[tuple[str, str, str, str]] = []
    for c in system.connections:
        key = (c.src, ssd_name(system, c.src, c.src_var, variables),
               c.dst, ssd_name(system, c.dst, c.dst_var, variables))
        if variable(c.src, c.src_var) is None and variable(c.dst, c.dst_var) is None:
            order.append(key)  # scalar to scalar: as it is
            continue
        if key not in groups:
            order.append(key)
        groups.setdefault(key, []).append((c.src_var, c.dst_var))
    entries = _entries(system)
    for (src, a, dst, b), pairs in groups.items():
        va, vb = variable(src, pairs[0][0]), variable(dst, pairs[0][1])
        entry = entries[(src, pairs[0][0], dst, pairs[0][1])]
        if va is None or vb is None:
            array, scalar = (f"{src}.{a}", f"{dst}.{pairs[0][1]}") if vb is None \
                else (f"{dst}.{b}", f"{src}.{pairs[0][0]}")
            raise ScenarioError(system.scenario.file, entry,
                                f"'{array}' is an FMI 3.0 array and '{scalar}' is not; an "
                                "SSP 1.0 connection joins two whole variables, so an FMI "
                                "3.0 array connects only to an FMI 3.0 array of the same size")
        whole = set(zip(va.elements, vb.elements))
        if len(va.elements) != len(vb.elements) or set(pairs) != whole:
            joined = ", ".join(f"{x} -> {y}" for x, y in pairs)
            raise ScenarioError(system.scenario.file, entry,
                                f"connects the FMI 3.0 arrays '{src}.{a}' ({len(va.elements)} "
                                f"elements) and '{dst}.{b}' ({len(vb.elements)}) by elements "
                                f"{joined}; SSP 1.0 connects whole arrays only, every element "
                                "k to element k")
    return order


def ssd_values(system: System, instance: str) -> dict[str, Value]:
    """The values an SSP 1.0 parameter set gives ``instance``: the scenario's values, but
    for an FMI 3.0 array parameter left at its start values, which needs none.

    Raises
    ------
    ScenarioError
        For an FMI 3.0 array whose scenario values differ from the FMU's start values.
    """
    values = system.values[instance]
    model = system.models[instance]
    if model.fmi_version != "3.0":
        return dict(values)
    variables = fmi3_variables(model)
    out: dict[str, Value] = {}
    for name, value in values.items():
        array = variables[name]
        if not array.is_array:
            out[name] = value
            continue
        starts = [_start(model, n) for n in array.elements]
        given = [values.get(n, start) for n, start in zip(array.elements, starts)]
        if given != starts:
            spec = system.scenario.components[instance].parameters
            written = any(key == array.name or key in array.elements for key in spec)
            entry = f"components.{instance}.parameters" if written else "--set"
            raise ScenarioError(system.scenario.file, entry,
                                f"'{instance}.{array.name}' is an FMI 3.0 array, and an "
                                "SSP 1.0 parameter set holds scalar values only: "
                                f"leave it at the FMU's start values [{_list(starts)}] or "
                                "use the FMI 2.0 build")
    return out


def _start(model: ModelInfo, name: str) -> Value | None:
    variable = model.variables[name]
    return None if variable.start is None else coerce_value(variable, variable.start, text=True)


def _list(values: list[Value]) -> str:
    return ", ".join(str(v).lower() if isinstance(v, bool) else repr(v) for v in values)
