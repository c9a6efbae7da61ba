"""The FMI 3.0 FMUs: arrays from the declaration table, their modelDescription, fmpy."""

from __future__ import annotations

import xml.etree.ElementTree as ET
import zipfile
from pathlib import Path

import numpy as np
import pytest

from uvms_cosim.fmi.arrays import array_variables, fmi3_variables
from uvms_cosim.fmi.declarations import COMPONENTS, Component, Variable
from uvms_cosim.fmi.model_description import base_units

pytestmark = pytest.mark.fmi

def _model_description(fmu: Path) -> ET.Element:
    with zipfile.ZipFile(fmu) as zf:
        return ET.fromstring(zf.read("modelDescription.xml"))


# ------------------------------------------------------------------ arrays of the table
def test_vectors_become_arrays_in_table_order():
    arrays = {a.name: a for a in array_variables(COMPONENTS["UvmsArm"])}
    q = arrays["q"]
    assert (q.fmi3_type, q.causality, q.unit, q.dimension) == ("Float64", "output", "rad", 3)
    index = COMPONENTS["UvmsArm"].by_name()
    names = [v.name for v in COMPONENTS["UvmsArm"].variables]
    assert [names[k] for k in q.elements] == ["q[1]", "q[2]", "q[3]"]
    assert arrays["m"].start == tuple(index[f"m[{k}]"].start for k in (1, 2, 3))
    assert arrays["q"].description == "Joint angle"
    assert arrays["seed"].dimension is None and arrays["seed"].fmi3_type == "Int32"
    assert arrays["hydrodynamics"].fmi3_type == "Boolean"
    nn = {a.name: a for a in array_variables(COMPONENTS["NNController"])}
    assert nn["model.l"].dimension == 3 and nn["V1"].dimension is None


@pytest.mark.parametrize("name", list(COMPONENTS))
def test_every_scalar_is_exactly_one_element(name):
    elements = [k for a in array_variables(COMPONENTS[name]) for k in a.elements]
    assert elements == list(range(len(COMPONENTS[name].variables)))


def _component(*variables: Variable) -> Component:
    return Component("Bad", "a test component", variables)


def test_vector_elements_must_be_consecutive_and_alike():
    a1 = Variable("a[1]", "Real", "input", "m", "A, joint/axis 1", 0.0)
    a2 = Variable("a[2]", "Real", "input", "m", "A, joint/axis 2", 0.0)
    b = Variable("b", "Real", "input", "m", "B", 0.0)
    with pytest.raises(ValueError, match="variable a is declared twice or its elements "
                                         "are not consecutive"):
        array_variables(_component(a1, a2, b, a1))
    with pytest.raises(ValueError, match=r"a: element a\[2\] where a\[1\] was expected"):
        array_variables(_component(a1, b, a2))
    other_type = Variable("a[2]", "Integer", "input", "m", "A, joint/axis 2", 0)
    with pytest.raises(ValueError, match=r"a: a\[2\] has type 'Integer', a\[1\] has 'Real'"):
        array_variables(_component(a1, other_type))
    # One unit per FMI 3.0 array: mixed units (a twist) leave it out and say them.
    other_unit = Variable("a[2]", "Real", "input", "rad/s", "A, joint/axis 2", 0.0)
    (mixed,) = array_variables(_component(a1, other_unit))
    assert mixed.unit == ""
    assert mixed.description.endswith("(element units: m, rad/s)")


# ------------------------------------------------------------------ the built FMUs
@pytest.mark.parametrize("name", list(COMPONENTS))
def test_fmpy_validate_finds_no_problem(fmus3, name):
    from fmpy.validation import validate_fmu

    assert validate_fmu(str(fmus3[name])) == []


@pytest.mark.parametrize("name", list(COMPONENTS))
def test_model_description_follows_the_table(fmus3, name):
    root = _model_description(fmus3[name])
    assert root.get("fmiVersion") == "3.0"
    variables = list(root.find("ModelVariables"))
    declared = fmi3_variables(COMPONENTS[name])
    assert [n.get("name") for n in variables] == [a.name for a in declared]
    assert [n.get("valueReference") for n in variables] == [
        str(k) for k in range(len(declared))]
    scalars = COMPONENTS[name].variables
    units = {u.get("name"): {k: int(e) for k, e in u.find("BaseUnit").attrib.items()}
             for u in root.find("UnitDefinitions")}
    for node, a in zip(variables, declared):
        assert node.tag == a.fmi3_type
        assert node.get("causality") == a.causality
        dims = [d.get("start") for d in node.findall("Dimension")]
        assert dims == ([] if a.dimension is None else [str(a.dimension)])
        if a.elements:
            assert node.get("variability") == scalars[a.elements[0]].variability
        if a.causality == "parameter":
            assert node.get("variability") == "fixed"
        if node.get("unit"):
            assert units[node.get("unit")] == base_units(node.get("unit"))
        if a.causality in ("input", "parameter"):
            # Every start value reads back to the declared value, bit for bit.
            text = node.get("start").split()
            starts = [scalars[k].start for k in a.elements]
            if a.type == "Real":
                assert [float(s) for s in text] == [float(s) for s in starts]
            elif a.type == "Integer":
                assert [int(s) for s in text] == starts
            else:
                assert text == ["true" if s else "false" for s in starts]
        else:
            assert node.get("start") is None


@pytest.mark.parametrize("name", list(COMPONENTS))
def test_model_structure_has_outputs_initial_unknowns_and_dependencies(fmus3, name):
    component = COMPONENTS[name]
    declared = fmi3_variables(component)
    vr = {a.name: k for k, a in enumerate(declared)}
    base = {v.name: v.name.split("[")[0] for v in component.variables}
    structure = _model_description(fmus3[name]).find("ModelStructure")
    outputs = [a for a in declared if a.causality == "output"]
    params = [vr[a.name] for a in declared if a.causality == "parameter"]

    def arrays_of(names) -> list[int]:
        return sorted({vr[base[n]] for n in names})

    out_nodes = structure.findall("Output")
    assert [int(n.get("valueReference")) for n in out_nodes] == [vr[a.name] for a in outputs]
    initial = structure.findall("InitialUnknown")
    assert [int(n.get("valueReference")) for n in initial] == [vr[a.name] for a in outputs]
    for a, node, init in zip(outputs, out_nodes, initial):
        elements = [component.variables[k] for k in a.elements]
        depends = arrays_of(n for v in elements for n in v.depends)
        assert [int(d) for d in node.get("dependencies").split()] == depends, a.name
        knowns = sorted({*arrays_of(n for v in elements
                                    for n in (*v.depends, *v.initial_depends)), *params})
        assert [int(d) for d in init.get("dependencies").split()] == knowns, a.name


def test_dependencies_of_the_plant_and_a_controller():
    """What the 3.0 model structure says, for the outputs whose feedthrough matters."""
    def depends(component: str, output: str) -> set[str]:
        scalars = COMPONENTS[component].variables
        (a,) = [a for a in fmi3_variables(COMPONENTS[component]) if a.name == output]
        return {n.split("[")[0] for k in a.elements for n in scalars[k].depends}

    assert depends("UvmsArm", "q") == set()  # the paper's loop needs no iteration
    assert depends("UvmsArm", "mount_wrench") == {"base_quaternion", "base_nu",
                                                  "base_nu_dot"}
    assert depends("NNController", "u_e") == {
        a.name for a in fmi3_variables(COMPONENTS["NNController"]) if a.causality == "input"}


def test_fmpy_runs_the_plant_with_array_inputs_and_parameters(fmus3):
    """fmpy's FMU3Slave through simulate_fmu: array start values go through our setter
    (pythonfmu3's own fails with numpy >= 2.4), and the result equals the 2.0 core."""
    import fmpy

    from uvms_cosim.fmi.components import build

    result = fmpy.simulate_fmu(str(fmus3["UvmsArm"]), stop_time=0.05, step_size=1e-3,
                               output_interval=1e-3,
                               start_values={"u_e": [0.0, 1.0, 0.0], "m": [1.0, 1.0, 2.5]})
    overrides = {"m[1]": 1.0, "m[2]": 1.0, "m[3]": 2.5}
    plant = build("UvmsArm", overrides)
    plant.reset(0.0)
    for k in range(50):  # fmpy's communication points: start + k * interval
        plant.step(k * 1e-3, (k + 1) * 1e-3 - k * 1e-3, [0.0, 1.0, 0.0])
    assert np.array_equal(result["q"][-1], np.asarray(plant.x[:3]))


def test_fmi3_build_digest_covers_the_shared_guard_sources():
    """The FMI 3.0 guard compiles the FMI 2.0 guard's interpreter start-up: a change
    there makes the FMI 3.0 FMUs stale too."""
    from uvms_cosim.fmi.build import PACKAGE_DIR, guard_sources

    names = {p.relative_to(PACKAGE_DIR).as_posix() for p in guard_sources(3)}
    assert {"fmi/guard3/guard3.c", "fmi/guard3/build.py", "fmi/guard/embedded_python.c",
            "fmi/guard/embedded_python.h", "fmi/guard/build.py"} <= names
    assert all(p.is_file() for p in guard_sources(3))
    assert "fmi/guard3/guard3.c" not in {p.relative_to(PACKAGE_DIR).as_posix()
                                         for p in guard_sources(2)}
