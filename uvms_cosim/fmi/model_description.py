"""Complete pythonfmu's modelDescription.xml from the declaration table.

pythonfmu 0.7.0 writes the variables and the GUID but no units, no InitialUnknowns,
no output dependencies, and gives Integer and Boolean inputs/outputs continuous
variability, which FMI 2.0 forbids. :func:`finalize` rewrites every variable's
attributes from the table (so the table stays the single source), adds the unit
definitions and the model structure, and leaves the GUID untouched: pythonfmu
remains its only writer.
"""

from __future__ import annotations

import re
import xml.etree.ElementTree as ET

from .. import __version__
from .declarations import Component, Variable

BASE_UNITS = ("kg", "m", "s", "A", "K", "mol", "cd", "rad")
"""The SI base units of an FMI 2.0 BaseUnit element, in schema order."""

_ATOMS: dict[str, dict[str, int]] = {
    "kg": {"kg": 1},
    "m": {"m": 1},
    "s": {"s": 1},
    "A": {"A": 1},
    "K": {"K": 1},
    "mol": {"mol": 1},
    "cd": {"cd": 1},
    "rad": {"rad": 1},
    "N": {"kg": 1, "m": 1, "s": -2},
    "V": {"kg": 1, "m": 2, "s": -3, "A": -1},
    "H": {"kg": 1, "m": 2, "s": -2, "A": -2},
    "Ohm": {"kg": 1, "m": 2, "s": -3, "A": -2},
}
_TOKEN = re.compile(r"([A-Za-z]+)(-?\d+)?")


def base_units(unit: str) -> dict[str, int]:
    """SI base-unit exponents of an FMI-style unit such as "N.m.s/rad" or "kg/m3".

    Products are written with ".", one "/" divides, a trailing integer is a power,
    and "1" is the unit one ("1/s").

    Raises
    ------
    ValueError
        For a unit or a unit symbol this function does not know.
    """
    parts = unit.split("/")
    if not unit or len(parts) > 2:
        raise ValueError(f"cannot parse unit '{unit}'")
    exponents: dict[str, int] = {}
    for sign, part in zip((1, -1), parts):
        for token in part.split("."):
            if token == "1" and part == "1":
                continue
            match = _TOKEN.fullmatch(token)
            if match is None or match.group(1) not in _ATOMS:
                raise ValueError(f"unknown unit symbol '{token}' in '{unit}'")
            power = sign * int(match.group(2) or 1)
            for base, e in _ATOMS[match.group(1)].items():
                exponents[base] = exponents.get(base, 0) + power * e
    return {b: exponents[b] for b in BASE_UNITS if exponents.get(b, 0) != 0}


def _initial(v: Variable) -> str | None:
    # FMI 2.0 table of causality x variability: parameters are exact, outputs are
    # computed by the FMU, inputs must not carry the attribute.
    return {"parameter": "exact", "output": "calculated"}.get(v.causality)


def _start_text(v: Variable) -> str:
    if v.type == "Boolean":
        return "true" if v.start else "false"
    if v.type == "Integer":
        return str(int(v.start))
    return repr(float(v.start))  # shortest string that reads back to the same double


def _rewrite_variable(node: ET.Element, v: Variable) -> None:
    for key in ("description", "causality", "variability", "initial"):
        node.attrib.pop(key, None)
    node.set("description", v.description)
    node.set("causality", v.causality)
    node.set("variability", v.variability)
    initial = _initial(v)
    if initial is not None:
        node.set("initial", initial)
    for child in list(node):
        node.remove(child)
    type_node = ET.SubElement(node, v.type)
    if v.type == "Real" and v.unit:
        type_node.set("unit", v.unit)
    if v.causality in ("input", "parameter"):
        type_node.set("start", _start_text(v))


def _unit_definitions(component: Component) -> ET.Element:
    node = ET.Element("UnitDefinitions")
    for unit in sorted({v.unit for v in component.variables if v.type == "Real" and v.unit}):
        unit_node = ET.SubElement(node, "Unit", name=unit)
        ET.SubElement(unit_node, "BaseUnit", {k: str(e) for k, e in base_units(unit).items()})
    return node


def _model_structure(component: Component) -> ET.Element:
    index = {v.name: k for k, v in enumerate(component.variables, start=1)}
    params = [index[n] for n in component.names("parameter")]
    outputs = [v for v in component.variables if v.causality == "output"]
    node = ET.Element("ModelStructure")
    outputs_node = ET.SubElement(node, "Outputs")
    for v in outputs:
        # dependencies="" states that the output depends on no input at all.
        ET.SubElement(outputs_node, "Unknown", index=str(index[v.name]),
                      dependencies=" ".join(str(index[n]) for n in v.depends))
    # In co-simulation the initial unknowns are the outputs with initial="calculated";
    # their knowns are the parameters and the inputs they depend on (at the same
    # instant, or in initialization mode only).
    initial_node = ET.SubElement(node, "InitialUnknowns")
    for v in outputs:
        knowns = {index[n] for n in (*v.depends, *v.initial_depends)} | set(params)
        ET.SubElement(initial_node, "Unknown", index=str(index[v.name]),
                      dependencies=" ".join(map(str, sorted(knowns))))
    return node


COSIMULATION_OPTIONS = {
    # It runs in a Python interpreter with numpy that the host process provides.
    "needsExecutionTool": "true",
    "canHandleVariableCommunicationStepSize": "true",
    "canInterpolateInputs": "false",
    "canBeInstantiatedOnlyOncePerProcess": "false",
    "canNotUseMemoryManagementFunctions": "true",
    "canGetAndSetFMUstate": "true",
    "canSerializeFMUstate": "true",
    "providesDirectionalDerivative": "false",
}
"""CoSimulation capability flags of every FMU of the project."""


def finalize(xml: bytes, component: Component) -> bytes:
    """The complete modelDescription.xml for ``component`` from pythonfmu's ``xml``.

    Parameters
    ----------
    xml : modelDescription.xml as written by pythonfmu.
    component : the component's declaration.

    Raises
    ------
    ValueError
        If pythonfmu's variables are not the declared ones in the declared order.
    """
    root = ET.fromstring(xml)
    if root.get("modelName") != component.name:
        raise ValueError(f"modelDescription is for '{root.get('modelName')}', "
                         f"not {component.name}")
    root.set("generationTool", f"uvms-cosim {__version__}")
    root.set("description", component.description)
    root.set("variableNamingConvention", "structured")

    cosim = root.find("CoSimulation")
    for key, value in COSIMULATION_OPTIONS.items():
        cosim.set(key, value)

    for tag in ("UnitDefinitions", "ModelStructure"):
        for old in root.findall(tag):
            root.remove(old)
    root.insert(list(root).index(cosim) + 1, _unit_definitions(component))

    variables = root.find("ModelVariables")
    nodes = variables.findall("ScalarVariable")
    found = [n.get("name") for n in nodes]
    declared = [v.name for v in component.variables]
    if found != declared:
        raise ValueError(f"{component.name}: pythonfmu wrote variables {found}, "
                         f"declared {declared}")
    for k, (node, v) in enumerate(zip(nodes, component.variables)):
        if node.get("valueReference") != str(k):
            raise ValueError(f"{component.name}.{v.name}: valueReference "
                             f"{node.get('valueReference')}, expected {k}")
        _rewrite_variable(node, v)
    root.append(_model_structure(component))

    ET.indent(root, space="  ")
    return b'<?xml version="1.0" encoding="UTF-8"?>\n' + ET.tostring(root, encoding="utf-8") + b"\n"
