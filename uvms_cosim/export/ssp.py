"""Export a scenario's system as an SSP 1.0 archive or an OSP system structure.

``uvms-cosim export-ssp SCENARIO --out FILE.ssp`` writes what the master would run
(the scenario checked against its FMUs by :mod:`uvms_cosim.cosim.scenario`, with the same
``--set`` overrides) for other co-simulation tools:

``FILE.ssp`` (SSP 1.0, a zip)
    ``SystemStructure.ssd`` and the FMUs under ``resources/``. Every component is an
    ``ssd:Component`` whose ``ssd:Connectors`` declare its connected inputs and
    outputs, its recorded outputs and the variables the scenario gives values to;
    those values are an inline ``ssv:ParameterSet`` in ``ssd:ParameterBindings``.
    Every scalar connection is an ``ssd:Connection`` (a whole FMI 3.0 array one);
    ``ssd:DefaultExperiment`` carries start and stop time and the communication step as an OSP
    ``osp:FixedStepAlgorithm`` annotation, so that OSP libcosim runs the archive
    without further arguments.

``--osp DIR`` (OSP)
    ``DIR/OspSystemStructure.xml`` and the FMUs next to it, libcosim's own format
    (the same files zipped when DIR ends in ``.zip``).

An Enumeration variable is an ``ssc:Enumeration`` connector naming its type, which
``ssd:Enumerations`` defines with the FMU's items; its value in a parameter set is an
``ssv:Enumeration`` holding the item's name. (OspSystemStructure.xml has no
enumeration type: there the value is an Integer.)

FMI 3.0 components: in ``FILE.ssp``, each FMI 3.0 array is one connector and a
connection between two whole arrays one ``ssd:Connection`` (what SSP 1.0 cannot say
of arrays is refused, see :mod:`uvms_cosim.export.ssp_arrays`); :func:`export` then
notes in one line that OSP libcosim does not run the archive. ``--osp`` refuses them
in one line before anything is written: OspSystemStructure.xml is libcosim's own
format, and libcosim runs FMI 1.0 and 2.0 FMUs only.

What SSP cannot say is left out: the scenario's ``record`` list (only as connectors)
and its communication algorithm. libcosim's fixed-step algorithm exchanges values
like the master's ``jacobi`` algorithm, whatever the scenario says (see
``docs/libcosim.md``).

The XML is written with lxml and explicit prefixes ``ssd:``, ``ssc:``, ``ssv:`` and
``osp:``, all declared on the root element: libcosim's SSP parser matches element
names with their prefix literally and treats a namespace declaration on an inner
element as an extra child.
"""

from __future__ import annotations

import zipfile
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

from lxml import etree

from .. import __version__
from ..cosim.output import ZIP_COMMENT
from ..cosim.scenario import (
    ModelInfo,
    ScenarioError,
    System,
    Value,
    VariableInfo,
    load_models,
    load_scenario,
    resolve,
    with_experiment,
)
from ..cosim.service import DEFAULT_FMU_DIR
from .ssp_arrays import fmi3_variables, ssd_connections, ssd_values

NS = {
    "ssd": "http://ssp-standard.org/SSP1/SystemStructureDescription",
    "ssc": "http://ssp-standard.org/SSP1/SystemStructureCommon",
    "ssv": "http://ssp-standard.org/SSP1/SystemStructureParameterValues",
    "osp": "http://opensimulationplatform.com/SSP/OSPAnnotations",
}
"""The namespaces of an SSD, under the prefixes libcosim requires."""

OSP_SYSTEM_NS = "http://opensimulationplatform.com/MSMI/OSPSystemStructure"
"""Namespace of OspSystemStructure.xml (written as the default namespace)."""

OSP_ANNOTATION_TYPE = "com.opensimulationplatform"
"""``ssc:Annotation type`` under which libcosim looks for its algorithm."""

SSD_NAME = "SystemStructure.ssd"
OSP_NAME = "OspSystemStructure.xml"

__all__ = ["NS", "Connector", "connectors", "enumerations", "export", "fmpy_parameter_set",
           "fmi3_components", "fmi3_note", "load_system", "osp_system_structure",
           "refuse_fmi3", "resource_names",
           "system_structure",
           "unit_definitions", "value_text", "write_osp", "write_ssp"]

_ZIP_DATE = (1980, 1, 1, 0, 0, 0)
_SSP_TYPES = ("Real", "Integer", "Boolean", "String")
"""The connector types of FMI 3.0 variables (Float64, Int32 and Boolean read as the
first three, see ``uvms_cosim.cosim.scenario.FMI3_TYPES``)."""
_BASE_UNITS = ("kg", "m", "s", "A", "K", "mol", "cd", "rad")


def _q(prefix: str, tag: str) -> str:
    return f"{{{NS[prefix]}}}{tag}"


def value_text(kind: str, value: Value) -> str:
    """A typed value as SSP/OSP writes it ("true", "3", shortest round-trip Real; an
    Enumeration's number, which an SSP parameter set writes as its item's name instead).

    Raises
    ------
    ValueError
        For a type that neither SSP parameter sets nor libcosim handle here.
    """
    if kind == "Boolean":
        return "true" if value else "false"
    if kind in ("Integer", "Enumeration"):
        return str(int(value))
    if kind == "Real":
        return repr(float(value))
    if kind == "String":
        return str(value)
    raise ValueError(f"cannot write a value of type {kind}")


def _float_text(x: float) -> str:
    return repr(float(x))


# --------------------------------------------------------------------------- content
@dataclass(frozen=True)
class Connector:
    """One ``ssd:Connector``: a variable of a component that the SSD names.

    ``enumeration`` is an Enumeration's name in ``ssd:Enumerations``, else None.
    """

    name: str
    kind: str
    type: str
    unit: str | None
    enumeration: str | None = None


def connectors(system: System) -> dict[str, list[Connector]]:
    """The connectors of each component, in the FMU's variable order.

    A variable gets a connector when it is connected, recorded or given a value by
    the scenario; its kind is its FMI causality.
    """
    named: dict[str, set[str]] = {inst: set(values) for inst, values in system.values.items()}
    for c in system.connections:
        named[c.src].add(c.src_var)
        named[c.dst].add(c.dst_var)
    for inst, var in system.record:
        named[inst].add(var)
    names = _enumeration_names(system, named)[0]
    out: dict[str, list[Connector]] = {}
    for inst, model in system.models.items():
        if model.fmi_version == "3.0":
            out[inst] = _fmi3_connectors(system, inst, named[inst])
            continue
        out[inst] = [Connector(v.name, v.causality, v.type, v.unit, names.get((inst, v.name)))
                     for v in model.variables.values() if v.name in named[inst]]
    return out


def _fmi3_connectors(system: System, inst: str, named: set[str]) -> list[Connector]:
    """One connector per FMI 3.0 variable with a named element: an array is one
    connector, typed and with the unit of its elements (one unit in FMI 3.0)."""
    model = system.models[inst]
    out: dict[str, Connector] = {}
    for name, array in fmi3_variables(model).items():
        if name in named and array.name not in out:
            v = model.variables[name]
            if v.type not in _SSP_TYPES:
                raise ScenarioError(system.scenario.file, f"components.{inst}",
                                    f"'{inst}.{array.name}' is an FMI 3.0 {v.type}; an SSP "
                                    f"connector here is one of {', '.join(_SSP_TYPES)}")
            out[array.name] = Connector(array.name, v.causality, v.type, v.unit)
    return list(out.values())


def enumerations(system: System) -> dict[str, tuple[tuple[str, int], ...]]:
    """The ``ssd:Enumerations`` of the exported connectors: name -> (item, value) pairs.

    An Enumeration keeps its declared type's name; another type of the same name with
    other items (from another FMU) gets a numbered suffix.
    """
    named: dict[str, set[str]] = {inst: set() for inst in system.models}
    for inst, cs in connectors(system).items():
        named[inst].update(c.name for c in cs)
    return _enumeration_names(system, named)[1]


def _enumeration_names(system: System, named: Mapping[str, set[str]]
                       ) -> tuple[dict[tuple[str, str], str], dict[str, tuple]]:
    """((instance, variable) -> SSD enumeration name, SSD name -> items) of the
    Enumeration variables in ``named``."""
    names: dict[tuple[str, str], str] = {}
    types: dict[str, tuple[tuple[str, int], ...]] = {}
    for inst, model in system.models.items():
        for v in model.variables.values():
            if v.type != "Enumeration" or v.name not in named[inst]:
                continue
            base = v.declared_type or "Enumeration"
            name, k = base, 2
            while name in types and types[name] != v.items:
                name, k = f"{base}-{k}", k + 1
            types[name] = v.items
            names[(inst, v.name)] = name
    return names, types


def _item_name(variable: VariableInfo, value: Value) -> str:
    """The name of an Enumeration's item of number ``value``."""
    return next(name for name, number in variable.items if number == value)


def resource_names(system: System) -> dict[str, str]:
    """Instance -> file name of its FMU under ``resources/`` (one file per FMU).

    Built-in FMUs keep their ``<Name>.fmu``; two different files with the same name
    get a numbered suffix.
    """
    by_path: dict[Path, str] = {}
    taken: set[str] = set()
    names = {}
    for inst, model in system.models.items():
        path = Path(model.path).resolve()
        if path not in by_path:
            name, k = path.name, 2
            while name in taken:
                name, k = f"{path.stem}-{k}{path.suffix}", k + 1
            by_path[path] = name
            taken.add(name)
        names[inst] = by_path[path]
    return names


def unit_definitions(system: System) -> dict[str, dict[str, float]]:
    """Unit name -> BaseUnit attributes (non-default only), from the FMUs' own definitions.

    Only the units of the exported connectors are returned.
    """
    from fmpy import read_model_description

    used = {c.unit for cs in connectors(system).values() for c in cs if c.unit}
    found: dict[str, dict[str, float]] = {}
    for path in sorted({Path(m.path) for m in system.models.values()}):
        for unit in read_model_description(str(path), validate=False).unitDefinitions:
            if unit.name not in used or unit.name in found:
                continue
            base = unit.baseUnit
            attrs: dict[str, float] = {}
            if base is not None:
                attrs = {k: getattr(base, k) for k in _BASE_UNITS if getattr(base, k)}
                if base.factor != 1.0:
                    attrs["factor"] = base.factor
                if base.offset != 0.0:
                    attrs["offset"] = base.offset
            found[unit.name] = attrs
    return dict(sorted(found.items()))


# --------------------------------------------------------------------------- SSD
def system_structure(system: System, sources: Mapping[str, str] | None = None
                     ) -> etree._ElementTree:
    """The ``SystemStructure.ssd`` document of ``system``.

    Parameters
    ----------
    system : a scenario resolved against FMU files.
    sources : instance -> ``source`` URI of its component; default
        ``resources/<file name>`` from :func:`resource_names`.
    """
    if sources is None:
        sources = {i: f"resources/{n}" for i, n in resource_names(system).items()}
    scenario = system.scenario
    exp = system.experiment
    units = unit_definitions(system)
    root = etree.Element(_q("ssd", "SystemStructureDescription"), nsmap=NS,
                         version="1.0", name=scenario.name,
                         generationTool=f"uvms-cosim {__version__}")
    sys_el = etree.SubElement(root, _q("ssd", "System"), name=scenario.name)
    if scenario.description:
        sys_el.set("description", scenario.description)
    elements = etree.SubElement(sys_el, _q("ssd", "Elements"))
    exported = connectors(system)
    enumeration_of = {(inst, c.name): c.enumeration for inst, cs in exported.items()
                      for c in cs if c.enumeration is not None}
    for inst, conns in exported.items():
        comp = etree.SubElement(elements, _q("ssd", "Component"), name=inst,
                                type="application/x-fmu-sharedlibrary", source=sources[inst])
        if conns:
            holder = etree.SubElement(comp, _q("ssd", "Connectors"))
            for c in conns:
                el = etree.SubElement(holder, _q("ssd", "Connector"), name=c.name, kind=c.kind)
                type_el = etree.SubElement(el, _q("ssc", c.type))
                if c.type == "Real" and c.unit in units:
                    type_el.set("unit", c.unit)
                if c.enumeration is not None:
                    type_el.set("name", c.enumeration)
        values = ssd_values(system, inst)
        if values:
            model = system.models[inst]
            bindings = etree.SubElement(comp, _q("ssd", "ParameterBindings"))
            binding = etree.SubElement(bindings, _q("ssd", "ParameterBinding"))
            holder = etree.SubElement(binding, _q("ssd", "ParameterValues"))
            pset = etree.SubElement(holder, _q("ssv", "ParameterSet"), version="1.0",
                                    name=inst)
            params = etree.SubElement(pset, _q("ssv", "Parameters"))
            for name in sorted(values, key=lambda n: model.variables[n].vr):
                v = model.variables[name]
                p = etree.SubElement(params, _q("ssv", "Parameter"), name=name)
                if v.type == "Enumeration":
                    etree.SubElement(p, _q("ssv", "Enumeration"),
                                     value=_item_name(v, values[name]),
                                     name=enumeration_of[(inst, name)])
                    continue
                value = etree.SubElement(p, _q("ssv", v.type),
                                         value=value_text(v.type, values[name]))
                if v.type == "Real" and v.unit in units:
                    value.set("unit", v.unit)
    joined = ssd_connections(system)
    if joined:
        holder = etree.SubElement(sys_el, _q("ssd", "Connections"))
        for src, src_var, dst, dst_var in joined:
            etree.SubElement(holder, _q("ssd", "Connection"), startElement=src,
                             startConnector=src_var, endElement=dst, endConnector=dst_var)
    types = enumerations(system)
    if types:
        holder = etree.SubElement(root, _q("ssd", "Enumerations"))
        for name, items in types.items():
            enumeration = etree.SubElement(holder, _q("ssc", "Enumeration"), name=name)
            for item, number in items:
                etree.SubElement(enumeration, _q("ssc", "Item"), name=item, value=str(number))
    if units:
        holder = etree.SubElement(root, _q("ssd", "Units"))
        for name, attrs in units.items():
            unit = etree.SubElement(holder, _q("ssc", "Unit"), name=name)
            etree.SubElement(unit, _q("ssc", "BaseUnit"),
                             {k: (str(v) if k in _BASE_UNITS else _float_text(v))
                              for k, v in attrs.items()})
    experiment = etree.SubElement(root, _q("ssd", "DefaultExperiment"),
                                  startTime=_float_text(exp.start),
                                  stopTime=_float_text(exp.stop))
    annotations = etree.SubElement(experiment, _q("ssd", "Annotations"))
    annotation = etree.SubElement(annotations, _q("ssc", "Annotation"), type=OSP_ANNOTATION_TYPE)
    algorithm = etree.SubElement(annotation, _q("osp", "Algorithm"))
    etree.SubElement(algorithm, _q("osp", "FixedStepAlgorithm"),
                     baseStepSize=_float_text(exp.step))
    return etree.ElementTree(root)


# --------------------------------------------------------------------------- OSP
def osp_system_structure(system: System, sources: Mapping[str, str] | None = None
                         ) -> etree._ElementTree:
    """The ``OspSystemStructure.xml`` document of ``system`` (libcosim's format).

    Parameters
    ----------
    system : a scenario resolved against FMU files.
    sources : instance -> ``source`` of its simulator, relative to the XML file;
        default the file name from :func:`resource_names`.
    """
    if sources is None:
        sources = resource_names(system)
    exp = system.experiment

    def sub(parent, tag: str, text: str | None = None, **attrs: str):
        el = etree.SubElement(parent, f"{{{OSP_SYSTEM_NS}}}{tag}", **attrs)
        if text is not None:
            el.text = text
        return el

    root = etree.Element(f"{{{OSP_SYSTEM_NS}}}OspSystemStructure", nsmap={None: OSP_SYSTEM_NS},
                         version="0.1")
    sub(root, "StartTime", _float_text(exp.start))
    sub(root, "EndTime", _float_text(exp.stop))
    sub(root, "BaseStepSize", _float_text(exp.step))
    sub(root, "Algorithm", "fixedStep")
    simulators = sub(root, "Simulators")
    for inst, model in system.models.items():
        sim = sub(simulators, "Simulator", name=inst, source=sources[inst])
        values = system.values[inst]
        if values:
            holder = sub(sim, "InitialValues")
            for name in sorted(values, key=lambda n: model.variables[n].vr):
                kind = model.variables[name].type
                iv = sub(holder, "InitialValue", variable=name)
                sub(iv, "Integer" if kind == "Enumeration" else kind,
                    value=value_text(kind, values[name]))
    if system.connections:
        holder = sub(root, "Connections")
        for c in system.connections:
            vc = sub(holder, "VariableConnection")
            sub(vc, "Variable", simulator=c.src, name=c.src_var)
            sub(vc, "Variable", simulator=c.dst, name=c.dst_var)
    return etree.ElementTree(root)


# --------------------------------------------------------------------------- files
def _xml_bytes(tree: etree._ElementTree) -> bytes:
    return etree.tostring(tree, xml_declaration=True, encoding="UTF-8", pretty_print=True)


def _write_zip(target: Path, files: Mapping[str, bytes]) -> None:
    """Zip ``files`` (archive name -> content) into ``target``, byte for byte reproducibly."""
    target.parent.mkdir(parents=True, exist_ok=True)
    tmp = target.with_name(target.name + ".part")
    with zipfile.ZipFile(tmp, "w", compression=zipfile.ZIP_DEFLATED) as zf:
        zf.comment = ZIP_COMMENT  # how a later export knows it may replace the file
        for name, data in files.items():
            info = zipfile.ZipInfo(name, date_time=_ZIP_DATE)
            info.compress_type = zipfile.ZIP_DEFLATED
            info.external_attr = (0o100000 | 0o644) << 16
            zf.writestr(info, data)
    tmp.replace(target)


def _fmu_files(system: System, folder: str) -> dict[str, bytes]:
    files = {}
    for inst, name in resource_names(system).items():
        files.setdefault(f"{folder}{name}", Path(system.models[inst].path).read_bytes())
    return files


def write_ssp(system: System, out: str | Path) -> Path:
    """Write ``system`` as an SSP 1.0 archive ``out`` and return its path."""
    out = Path(out)
    files = {SSD_NAME: _xml_bytes(system_structure(system))}
    files.update(_fmu_files(system, "resources/"))
    _write_zip(out, files)
    return out


def write_osp(system: System, out: str | Path) -> Path:
    """Write ``system`` as ``out/OspSystemStructure.xml`` plus the FMUs next to it.

    An ``out`` ending in ``.zip`` gets the same files zipped instead of a folder.
    libcosim loads the folder (or the XML file in it), not the zip.
    """
    out = Path(out)
    files = {OSP_NAME: _xml_bytes(osp_system_structure(system))}
    files.update(_fmu_files(system, ""))
    if out.suffix == ".zip":
        _write_zip(out, files)
        return out
    if out.exists() and not out.is_dir():
        raise FileExistsError(f"{out} exists and is not a folder")
    out.mkdir(parents=True, exist_ok=True)
    for name, data in files.items():
        (out / name).write_bytes(data)
    return out


def load_system(scenario_file: str | Path, overrides: Sequence[str] = (),
                fmu_dir: str | Path = DEFAULT_FMU_DIR,
                stop: float | None = None, step: float | None = None) -> System:
    """Read and check a scenario against its FMU files, as ``uvms-cosim run`` does.

    ``stop`` and ``step`` replace the scenario's where given.

    Parameters
    ----------
    scenario_file : the scenario (.toml).
    overrides : ``INSTANCE.VAR=VALUE`` texts, as ``--set``.
    fmu_dir : folder of the built-in FMUs.

    Raises
    ------
    ScenarioError
        For any problem with the scenario, its FMUs (a missing built-in FMU included)
        or an override.
    """
    scenario = with_experiment(load_scenario(scenario_file), stop, step)
    models: dict[str, ModelInfo] = load_models(scenario, fmu_dir)
    return resolve(scenario, models, overrides)


def export(scenario_file: str | Path, out: str | Path, *, osp: bool = False,
           overrides: Iterable[str] = (), fmu_dir: str | Path = DEFAULT_FMU_DIR,
           stop: float | None = None, step: float | None = None,
           note: Callable[[str], None] | None = None) -> Path:
    """Export a scenario as an SSP archive (or, with ``osp``, an OSP system structure).

    ``stop`` and ``step`` replace the scenario's default experiment where given.

    Parameters
    ----------
    scenario_file : the scenario (.toml).
    out : the .ssp file to write; with ``osp``, a folder (or a .zip).
    osp : write OspSystemStructure.xml instead of SystemStructure.ssd.
    overrides : ``INSTANCE.VAR=VALUE`` texts, as ``--set``.
    fmu_dir : folder of the built-in FMUs.
    note : called with :func:`fmi3_note` once the archive is written, when the
        system has FMI 3.0 components.

    Returns
    -------
    The path written.

    Raises
    ------
    ScenarioError
        For any problem with the scenario, its FMUs or an override, an FMI 3.0
        component with ``osp``, and what SSP 1.0 cannot say of an FMI 3.0 array
        (see :mod:`uvms_cosim.export.ssp_arrays`); nothing is written then.
    """
    system = load_system(scenario_file, list(overrides), fmu_dir, stop, step)
    if osp:
        refuse_fmi3(system)
        return write_osp(system, out)
    written = write_ssp(system, out)
    text = fmi3_note(system)
    if text and note is not None:
        note(text)
    return written


def fmi3_components(system: System) -> list[str]:
    """The instances whose FMU is an FMI 3.0 FMU, in order."""
    return [inst for inst, model in system.models.items() if model.fmi_version == "3.0"]


def refuse_fmi3(system: System) -> None:
    """Refuse an OSP export of a system with an FMI 3.0 component: OspSystemStructure.xml
    is libcosim's own format, and libcosim does not run FMI 3.0.

    Raises
    ------
    ScenarioError
        Naming the first FMI 3.0 component.
    """
    for inst in fmi3_components(system):
        raise ScenarioError(system.scenario.file, f"components.{inst}.fmu",
                            f"{system.models[inst].path} is an FMI 3.0 FMU, and --osp writes "
                            "for OSP libcosim, which does not run FMI 3.0 (FMI 1.0 and 2.0 "
                            "only); leave out --osp for an SSP archive, or use the FMI 2.0 "
                            "build ('uvms-cosim build')")


def fmi3_note(system: System) -> str | None:
    """The line that says an SSP archive with FMI 3.0 components does not run in OSP
    libcosim; None without FMI 3.0 components."""
    insts = fmi3_components(system)
    if not insts:
        return None
    which = (f"component {insts[0]} is an FMI 3.0 FMU" if len(insts) == 1
             else f"components {', '.join(insts)} are FMI 3.0 FMUs")
    return (f"note: {which}: OSP libcosim does not run this archive (it runs FMI 1.0 and "
            "2.0 FMUs only); run it in an SSP host that supports FMI 3.0")


def fmpy_parameter_set(ssp_file: str | Path):
    """The components' parameter bindings of an SSP archive as one fmpy ParameterSet.

    fmpy's ``simulate_ssp`` reads the bindings but applies only the ParameterSet it
    is given, with names ``instance.variable``; pass this one to make it apply them.
    Booleans become 1.0 / 0.0 because fmpy sets a Boolean to ``value != 0.0``, and an
    Enumeration's item name its number (from the SSD's ``ssd:Enumerations``).

    Parameters
    ----------
    ssp_file : an .ssp archive (inline or .ssv parameter sets, no prefixes).

    Returns
    -------
    fmpy.ssp.ssd.ParameterSet
    """
    from fmpy.ssp.ssd import Parameter, ParameterSet, find_components, read_ssd

    with zipfile.ZipFile(ssp_file) as z:
        root = etree.fromstring(z.read(SSD_NAME))
    numbers = {(e.get("name"), item.get("name")): item.get("value")
               for e in root.iterfind("ssd:Enumerations/ssc:Enumeration", NS)
               for item in e.iterfind("ssc:Item", NS)}
    out = ParameterSet(name="bindings", parameters=[])
    for component in find_components(read_ssd(str(ssp_file)).system):
        for binding in component.parameterBindings:
            for pset in binding.parameterValues:
                for p in pset.parameters:
                    value = p.value
                    if p.type == "Boolean":
                        value = 1.0 if value.strip() in ("true", "1") else 0.0
                    if p.type == "Enumeration":
                        value = numbers[(_enumeration_type(root, component.name, p.name),
                                         value)]
                    out.parameters.append(Parameter(name=f"{component.name}.{p.name}",
                                                    type=p.type, value=value, unit=p.unit))
    return out


def _enumeration_type(root, component: str, variable: str) -> str:
    """The ``ssd:Enumerations`` name of a component's Enumeration connector."""
    for el in root.iterfind("ssd:System/ssd:Elements/ssd:Component", NS):
        if el.get("name") == component:
            for c in el.iterfind("ssd:Connectors/ssd:Connector", NS):
                if c.get("name") == variable:
                    return c.find("ssc:Enumeration", NS).get("name")
    raise ValueError(f"no Enumeration connector {component}.{variable} in the SSD")
