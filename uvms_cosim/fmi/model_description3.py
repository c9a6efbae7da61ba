"""The FMI 3.0 modelDescription.xml of an FMU, written from the declaration table.

pythonfmu3 0.3.4 writes a modelDescription without dependencies in its
ModelStructure, Float64 start values with 16 significant digits (not always the
double they stand for), and the build time. :func:`model_description` writes the
whole file from the table instead, through ``arrays.fmi3_variables``: one variable
per scalar or vector, the independent variable time, the units with their SI base
units, and outputs and initial unknowns with their dependencies. Only the
instantiation token is pythonfmu3's (it names the build), and
:func:`model_description` checks that pythonfmu3's variables are the ones written
here.
"""

from __future__ import annotations

import xml.etree.ElementTree as ET

from .. import __version__
from .arrays import ArrayVariable, fmi3_variables
from .declarations import Component
from .model_description import base_units

COSIMULATION_OPTIONS3 = {
    # It runs in a Python interpreter with numpy that the host process provides.
    "needsExecutionTool": "true",
    "canBeInstantiatedOnlyOncePerProcess": "false",
    "canGetAndSetFMUState": "true",
    "canSerializeFMUState": "true",
    "canHandleVariableCommunicationStepSize": "true",
}
"""CoSimulation capability flags of every FMI 3.0 FMU of the project."""

LOG_CATEGORIES3 = ("logStatusWarning", "logStatusDiscard", "logStatusError",
                   "logStatusFatal", "logAll")
"""The log categories of pythonfmu3's binary, in its order."""


def _text(type_: str, value) -> str:
    if type_ == "Boolean":
        return "true" if value else "false"
    if type_ == "Integer":
        return str(int(value))
    return repr(float(value))  # shortest string that reads back to the same double


def _start(a: ArrayVariable) -> str:
    values = a.start if a.dimension is not None else (a.start,)
    return " ".join(_text(a.type, v) for v in values)


def _variable(vr: int, a: ArrayVariable) -> ET.Element:
    node = ET.Element(a.fmi3_type, name=a.name, valueReference=str(vr),
                      description=a.description, causality=a.causality,
                      variability=a.variability)
    initial = {"parameter": "exact", "output": "calculated"}.get(a.causality)
    if initial is not None:
        node.set("initial", initial)
    if a.type == "Real" and a.unit:
        node.set("unit", a.unit)
    if a.causality in ("input", "parameter"):
        node.set("start", _start(a))
    if a.dimension is not None:
        ET.SubElement(node, "Dimension", start=str(a.dimension))
    return node


def _unit_definitions(arrays: tuple[ArrayVariable, ...]) -> ET.Element:
    node = ET.Element("UnitDefinitions")
    for unit in sorted({a.unit for a in arrays if a.type == "Real" and a.unit}):
        unit_node = ET.SubElement(node, "Unit", name=unit)
        ET.SubElement(unit_node, "BaseUnit", {k: str(e) for k, e in base_units(unit).items()})
    return node


def _model_structure(component: Component, arrays: tuple[ArrayVariable, ...]) -> ET.Element:
    scalars = component.variables
    array_of = {scalars[k].name: vr for vr, a in enumerate(arrays) for k in a.elements}
    params = {vr for vr, a in enumerate(arrays) if a.causality == "parameter"}
    outputs = [(vr, a) for vr, a in enumerate(arrays) if a.causality == "output"]

    def inputs_of(a: ArrayVariable, initial: bool) -> set[int]:
        # An array depends on the arrays of the inputs any of its elements depends on.
        names = {n for k in a.elements
                 for n in (*scalars[k].depends, *(scalars[k].initial_depends if initial
                                                 else ()))}
        return {array_of[n] for n in names}

    node = ET.Element("ModelStructure")
    for vr, a in outputs:
        # dependencies="" states that the output depends on no input at all.
        ET.SubElement(node, "Output", valueReference=str(vr),
                      dependencies=" ".join(map(str, sorted(inputs_of(a, False)))))
    # In co-simulation the initial unknowns are the outputs with initial="calculated";
    # their knowns are the parameters and the inputs they depend on (at the same
    # instant, or in initialization mode only).
    for vr, a in outputs:
        ET.SubElement(node, "InitialUnknown", valueReference=str(vr),
                      dependencies=" ".join(map(str, sorted(inputs_of(a, True) | params))))
    return node


def _check_pythonfmu3(root: ET.Element, component: Component,
                      arrays: tuple[ArrayVariable, ...]) -> None:
    found = [(n.tag, n.get("name"), n.get("valueReference"))
             for n in root.find("ModelVariables")]
    declared = [(a.fmi3_type, a.name, str(vr)) for vr, a in enumerate(arrays)]
    if found != declared:
        raise ValueError(f"{component.name}: pythonfmu3 wrote variables {found}, "
                         f"declared {declared}")


def model_description(component: Component, pythonfmu3_xml: bytes) -> bytes:
    """modelDescription.xml (FMI 3.0) of ``component``.

    Parameters
    ----------
    component : the component's declaration.
    pythonfmu3_xml : the modelDescription.xml pythonfmu3 wrote for it (for its
        instantiation token and model identifier).

    Raises
    ------
    ValueError
        If pythonfmu3's variables are not the declared ones in the declared order.
    """
    theirs = ET.fromstring(pythonfmu3_xml)
    arrays = fmi3_variables(component)
    _check_pythonfmu3(theirs, component, arrays)
    identifier = theirs.find("CoSimulation").get("modelIdentifier")
    root = ET.Element("fmiModelDescription", {
        "fmiVersion": "3.0", "modelName": component.name,
        "instantiationToken": theirs.get("instantiationToken"),
        "description": component.description, "author": "uvms-cosim",
        "version": __version__, "generationTool": f"uvms-cosim {__version__}",
        "variableNamingConvention": "structured"})
    ET.SubElement(root, "CoSimulation", {"modelIdentifier": identifier,
                                          **COSIMULATION_OPTIONS3})
    root.append(_unit_definitions(arrays))
    categories = ET.SubElement(root, "LogCategories")
    for name in LOG_CATEGORIES3:
        ET.SubElement(categories, "Category", name=name)
    ET.SubElement(root, "DefaultExperiment", startTime="0.0", stopTime="5.0", stepSize="0.001")
    variables = ET.SubElement(root, "ModelVariables")
    for vr, a in enumerate(arrays):
        variables.append(_variable(vr, a))
    root.append(_model_structure(component, arrays))
    ET.indent(root, space="  ")
    return b'<?xml version="1.0" encoding="UTF-8"?>\n' + ET.tostring(root, encoding="utf-8") + b"\n"
