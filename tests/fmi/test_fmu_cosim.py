"""The built FMUs against FMI 2.0, the declaration table and the in-process core.

The FMUs are built once per session into a temporary folder and loaded through
fmpy, in this process (as a Python host would) and, in the slow test, in a fresh
virtual environment that has numpy and fmpy but not uvms_cosim.
"""

from __future__ import annotations

import json
import math
import os
import shutil
import subprocess
import sys
import textwrap
import xml.etree.ElementTree as ET
import zipfile
from pathlib import Path

import numpy as np
import pytest
from fmpy import extract, read_model_description, simulate_fmu
from fmpy.fmi2 import FMU2Slave
from fmpy.validation import validate_fmu

from uvms_cosim import __version__
from uvms_cosim.fmi import build as build_module
from uvms_cosim.fmi import components, model_description, readme, reference
from uvms_cosim.fmi.build import embedded_modules
from uvms_cosim.fmi.declarations import COMPONENTS
from uvms_cosim.fmi.folders import FMUS_DIR
from uvms_cosim.fmi.validate import EXERCISE_PARAMETERS
from uvms_cosim.model import closed_loop

pytestmark = pytest.mark.fmi

NAMES = list(COMPONENTS)
GUARD = os.environ.get("UVMS_COSIM_NO_GUARD") != "1"
"""As in conftest.py, which builds the session's ``fmus`` with it."""
H = 1e-3


@pytest.fixture(scope="session")
def unzipped(fmus, tmp_path_factory) -> dict[str, Path]:
    """Every FMU extracted once; the folders live as long as the session's instances."""
    root = tmp_path_factory.mktemp("unzipped")
    return {name: Path(extract(str(path), unzipdir=str(root / name)))
            for name, path in fmus.items()}


class Instance:
    """One FMU instance through fmpy's FMU2Slave, addressed by variable name."""

    def __init__(self, name: str, folder: Path, instance_name: str | None = None) -> None:
        self.md = read_model_description(str(folder))
        self.vr = {v.name: v.valueReference for v in self.md.modelVariables}
        self.type = {v.name: v.type for v in self.md.modelVariables}
        self.fmu = FMU2Slave(guid=self.md.guid, unzipDirectory=str(folder),
                             modelIdentifier=name, instanceName=instance_name or name)
        self.fmu.instantiate()

    def set(self, values: dict) -> None:
        for name, value in values.items():
            setter = {"Real": self.fmu.setReal, "Integer": self.fmu.setInteger,
                      "Boolean": self.fmu.setBoolean}[self.type[name]]
            setter([self.vr[name]], [value])

    def init(self, parameters: dict | None = None, start: float = 0.0) -> None:
        self.fmu.setupExperiment(startTime=start)
        self.fmu.enterInitializationMode()
        self.set(parameters or {})
        self.fmu.exitInitializationMode()

    def get(self, names: list[str]) -> list[float]:
        return self.fmu.getReal([self.vr[n] for n in names])

    def step(self, t: float, h: float = H) -> None:
        self.fmu.doStep(currentCommunicationPoint=t, communicationStepSize=h)

    def free(self) -> None:
        self.fmu.terminate()
        self.fmu.freeInstance()


def _outputs(name: str) -> list[str]:
    return COMPONENTS[name].names("output")


def _run(inst: Instance, name: str, k0: int, k1: int) -> np.ndarray:
    """Steps k0..k1-1 with the reference inputs; outputs at t_k before each step."""
    in_names, table = reference.input_table(name)
    rows = []
    for k in range(k0, k1):
        t = k * H
        if in_names:
            inst.set(dict(zip(in_names, reference.inputs_at(table, t))))
        rows.append(inst.get(_outputs(name)))
        inst.step(t)
    return np.array(rows)


# Parameters that make the short runs below exercise every part of the state: the
# pulse of the plant falls inside the window, the interaction torque changes often.
TEST_PARAMETERS = EXERCISE_PARAMETERS


# ---------------------------------------------------------------- model description
@pytest.mark.parametrize("name", NAMES)
def test_fmpy_validate_reports_no_problem(fmus, name):
    assert validate_fmu(str(fmus[name])) == []


@pytest.mark.parametrize("name", NAMES)
def test_model_description_matches_declaration_table(fmus, name):
    md = read_model_description(str(fmus[name]))
    decl = COMPONENTS[name]
    assert md.generationTool == f"uvms-cosim {__version__}"
    assert md.coSimulation.modelIdentifier == name
    assert md.coSimulation.canGetAndSetFMUstate and md.coSimulation.canSerializeFMUstate
    assert (md.defaultExperiment.startTime, md.defaultExperiment.stopTime,
            md.defaultExperiment.stepSize) == ("0.0", "5.0", "0.001")
    assert [v.name for v in md.modelVariables] == [v.name for v in decl.variables]
    units = {u.name: u for u in md.unitDefinitions}
    with zipfile.ZipFile(fmus[name]) as zf:
        raw = ET.fromstring(zf.read("modelDescription.xml")).findall(
            "ModelVariables/ScalarVariable")
    for k, (got, want) in enumerate(zip(md.modelVariables, decl.variables)):
        assert got.valueReference == k
        assert (got.type, got.causality, got.variability) == (
            want.type, want.causality, want.variability), want.name
        assert got.description == want.description
        assert got.unit == (want.unit or None), want.name
        if want.unit:
            exponents = {b: getattr(units[want.unit].baseUnit, b) for b in ("kg", "m", "s", "A",
                                                                              "rad")}
            assert {b: e for b, e in exponents.items() if e} == model_description.base_units(
                want.unit)
        if want.causality == "output":
            assert got.start is None and got.initial == "calculated"
        else:
            # fmpy keeps the start as text: compare the exact value it denotes.
            typed = {"Real": float, "Integer": int,
                     "Boolean": lambda s: {"true": True, "false": False}[s]}[want.type]
            assert typed(got.start) == want.start, want.name
            assert type(typed(got.start)) is type(want.start), want.name
            # fmpy fills in the default; the file must carry no initial on inputs.
            assert raw[k].get("initial") == ("exact" if want.causality == "parameter" else None)


@pytest.mark.parametrize("name", NAMES)
def test_model_structure_states_the_direct_feedthrough(fmus, name):
    md = read_model_description(str(fmus[name]))
    decl = COMPONENTS[name]
    params = {v.name for v in decl.variables if v.causality == "parameter"}
    declared = decl.by_name()
    assert [u.variable.name for u in md.outputs] == decl.names("output")
    assert [u.variable.name for u in md.initialUnknowns] == decl.names("output")
    for unknown in md.outputs:
        assert {d.name for d in unknown.dependencies} == set(
            declared[unknown.variable.name].depends)
    for unknown in md.initialUnknowns:
        v = declared[unknown.variable.name]
        assert {d.name for d in unknown.dependencies} == (
            params | set(v.depends) | set(v.initial_depends))
    # The controllers' outputs depend on every input; the states' on none.
    every = set(decl.names("input"))
    if name in ("NNController", "PDController"):
        assert all(set(declared[o].depends) == every for o in decl.names("output"))
    if name in ("JointTrajectory", "VehicleController"):
        assert not decl.direct_feedthrough
    if name == "Vehicle":
        # nu through the momentum exchange, nu_dot through the load too; the pose is state.
        momentum = {n for n in decl.names("input")
                    if n.startswith(("mount_locked_inertia", "mount_momentum",
                                     "arm_external_impulse"))}
        assert len(momentum) == 33
        assert {o for o in decl.names("output") if declared[o].depends} == {
            *(f"nu[{k}]" for k in range(1, 7)), *(f"nu_dot[{k}]" for k in range(1, 7))}
        assert all(set(declared[f"nu[{k}]"].depends) == momentum for k in range(1, 7))
        assert all(set(declared[f"nu_dot[{k}]"].depends) == every for k in range(1, 7))


def test_base_units_of_fmi_unit_strings():
    assert model_description.base_units("N.m") == {"kg": 1, "m": 2, "s": -2}
    assert model_description.base_units("kg/m3") == {"kg": 1, "m": -3}
    assert model_description.base_units("1/s") == {"s": -1}
    assert model_description.base_units("V.s/rad") == {"kg": 1, "m": 2, "s": -2, "A": -1,
                                                       "rad": -1}
    assert model_description.base_units("N.m/A") == model_description.base_units("V.s")
    assert model_description.base_units("Ohm") == {"kg": 1, "m": 2, "s": -3, "A": -2}
    assert model_description.base_units("rad/s2") == {"s": -2, "rad": 1}
    with pytest.raises(ValueError, match="unknown unit symbol 'furlong'"):
        model_description.base_units("furlong/s")


# ---------------------------------------------------------------- packaging
def test_fmus_embed_only_what_the_slave_needs(fmus):
    modules = embedded_modules()
    assert "fmi/slave_base.py" in modules and "fmi/components.py" in modules
    assert {m.split("/")[0] for m in modules} == {"__init__.py", "fmi", "model"}
    for unwanted in ("model/closed_loop.py", "fmi/build.py", "fmi/readme.py",
                     "fmi/reference.py", "fmi/model_description.py", "fmi/validate.py"):
        assert unwanted not in modules
    with zipfile.ZipFile(fmus["NNController"]) as zf:
        files = zf.namelist()
    assert "resources/nncontroller_slave.py" in files
    assert "resources/uvms_cosim_embedded/fmi/slave_base.py" in files
    assert not [f for f in files if "__pycache__" in f or f.endswith(".pyc")]
    assert "resources/uvms_cosim_embedded/model/closed_loop.py" not in files



def test_the_embedded_modules_follow_an_edit_made_in_the_same_process(tmp_path, monkeypatch):
    # The imports of each module are kept between calls (every command checks its FMUs
    # against the sources); an edit that adds an import must still be seen.
    package = tmp_path / "uvms_cosim"
    shutil.copytree(Path(build_module.__file__).parents[1], package,
                    ignore=shutil.ignore_patterns("__pycache__"))
    monkeypatch.setattr(build_module, "PACKAGE_DIR", package)
    before = embedded_modules()
    assert "model/closed_loop.py" not in before
    trajectory = package / "model" / "trajectory.py"
    trajectory.write_text(trajectory.read_text(encoding="utf-8")
                          + "\nfrom . import closed_loop  # noqa\n", encoding="utf-8")
    after = embedded_modules()
    assert "model/closed_loop.py" in after and set(before) < set(after)



def test_an_fmu_whose_zipping_is_interrupted_leaves_the_previous_one_and_no_part_file(
        tmp_path, monkeypatch):
    folder = tmp_path / "unzipped"
    for name in ("a.txt", "b.txt", "c.txt"):
        (folder / "resources").mkdir(parents=True, exist_ok=True)
        (folder / "resources" / name).write_text(name, encoding="utf-8")
    out = tmp_path / "fmus"
    out.mkdir()
    target = out / "Model.fmu"
    target.write_bytes(b"the previous build")
    real = zipfile.ZipFile.writestr
    written = []

    def interrupted(self, info, data, *args, **kwargs):
        if len(written) == 2:
            raise KeyboardInterrupt
        written.append(info)
        return real(self, info, data, *args, **kwargs)

    monkeypatch.setattr(zipfile.ZipFile, "writestr", interrupted)
    with pytest.raises(KeyboardInterrupt):
        build_module._zip_dir(folder, target)
    assert written and sorted(p.name for p in out.iterdir()) == ["Model.fmu"]
    assert target.read_bytes() == b"the previous build"
    monkeypatch.setattr(zipfile.ZipFile, "writestr", real)
    build_module._zip_dir(folder, target)
    with zipfile.ZipFile(target) as zf:
        assert zf.namelist() == ["resources/a.txt", "resources/b.txt", "resources/c.txt"]


SHADOW_CHILD = textwrap.dedent("""
    import multiprocessing, sys
    from fmpy import extract
    from fmpy.fmi2 import FMU2Slave
    from fmpy import read_model_description

    def where(queue):
        import uvms_cosim.studies.sweep
        queue.put(uvms_cosim.__file__)

    if __name__ == "__main__":
        path = sys.argv[1]
        md = read_model_description(path)
        # Instantiated and left loaded, as a master that keeps its FMUs does: pythonfmu
        # has put the FMU's resources folder on sys.path.
        fmu = FMU2Slave(guid=md.guid, unzipDirectory=extract(path),
                        modelIdentifier=md.coSimulation.modelIdentifier, instanceName="a")
        fmu.instantiate()
        queue = multiprocessing.get_context("spawn").Queue()
        child = multiprocessing.get_context("spawn").Process(target=where, args=(queue,))
        child.start()
        print(queue.get(timeout=60))
        child.join()
        import uvms_cosim.studies.sweep
        print(uvms_cosim.__file__)
""")


def test_a_loaded_fmu_never_shadows_the_installed_package(fmus, tmp_path):
    script = tmp_path / "shadow.py"
    script.write_text(SHADOW_CHILD, encoding="utf-8")
    done = subprocess.run([sys.executable, str(script), str(fmus["PDController"])],
                          capture_output=True, text=True, timeout=300, cwd=tmp_path)
    assert done.returncode == 0, done.stderr
    installed = str(Path(components.__file__).resolve().parents[1] / "__init__.py")
    assert done.stdout.splitlines() == [installed, installed]


def test_rebuild_is_byte_identical_except_model_description(fmus, tmp_path):
    # In a child, for the reason given in conftest.build_in_child.
    subprocess.run([sys.executable, "-c", "import sys; from pathlib import Path; "
                    "from uvms_cosim.fmi.build import build_fmu; "
                    "build_fmu('PDController', Path(sys.argv[1]), guard=sys.argv[2] == '1')",
                    str(tmp_path), "1" if GUARD else "0"], check=True, capture_output=True,
                   timeout=600)
    again = tmp_path / "PDController.fmu"
    guids = [read_model_description(str(p)).guid.encode() for p in (fmus["PDController"], again)]
    assert guids[0] != guids[1]  # pythonfmu draws a new GUID per build
    with zipfile.ZipFile(fmus["PDController"]) as a, zipfile.ZipFile(again) as b:
        assert a.namelist() == b.namelist() == sorted(a.namelist())
        for info in b.infolist():
            assert info.date_time == (1980, 1, 1, 0, 0, 0)
            if info.filename == "modelDescription.xml":
                continue
            old, new = a.read(info.filename), b.read(info.filename)
            if info.filename == build_module.BUILD_RECORD:
                # The same sources and options; the members' digest follows the GUID.
                old, new = json.loads(old), json.loads(new)
                members = [(i.filename, i.CRC, i.file_size) for i in b.infolist()]
                assert new.pop("content") == build_module.content_digest(members)
                assert old.pop("content") != build_module.content_digest(members)
                assert old == new
            elif guids[0] in old:
                # Compiled with the GUID (the FMI guard layer): its build id follows.
                assert guids[1] in new, info.filename
            else:
                assert old == new, info.filename


@pytest.mark.parametrize("name", NAMES)
def test_committed_readme_is_the_generated_one(name):
    committed = (FMUS_DIR / name / "readme.md").read_text(encoding="utf-8")
    assert committed == readme.readme_text(name)
    for v in COMPONENTS[name].variables:
        assert f"`{v.name}`" in committed


def test_slave_runs_the_embedded_package_not_the_installed_one(unzipped):
    inst = Instance("PDController", unzipped["PDController"])
    inst.init()
    slave_module = sys.modules["pdcontroller_slave"]
    embedded = Path(slave_module._slaves.__file__)
    assert embedded.name == "slave_base.py"
    assert embedded.parts[-4:-2] == ("resources", "uvms_cosim_embedded")
    assert slave_module._slaves.__name__.startswith("_uvms_cosim_")
    inst.free()


# ---------------------------------------------------------------- behaviour
@pytest.mark.parametrize("name", NAMES)
def test_fmu_reproduces_the_committed_reference(unzipped, name):
    # Read as the cross-check importers read an FMU (see fmi/reference.py): the inputs
    # of t_k set, the step from t_k done, the outputs read at t_(k+1).
    in_names, table = reference.input_table(name)

    def inputs(t: float) -> dict:
        return dict(zip(in_names, reference.inputs_at(table, t))) if in_names else {}

    inst = Instance(name, unzipped[name])
    inst.init(inputs(reference.START_TIME))
    rows = [inst.get(_outputs(name))]
    for k in range(reference.ROWS - 1):
        t = reference.START_TIME + k * reference.STEP_SIZE
        inst.set(inputs(t))
        inst.step(t, reference.STEP_SIZE)
        rows.append(inst.get(_outputs(name)))
    inst.free()
    rows = np.array(rows)
    ref_names, ref_rows = reference.read_csv(FMUS_DIR / name / f"{name}_ref.csv")
    assert ref_names == _outputs(name)
    # RelTol: the committed file may come from another machine, whose libm and SIMD
    # code can differ in the last bit; the core's own recomputation must match exactly.
    assert reference.deviation(np.column_stack([ref_rows[:, 0], rows]), ref_rows).max() <= (
        reference.REL_TOL)
    _, fresh = reference.reference_result(name)
    if name == "JointTrajectory":
        # The FMU is at t_(k-1) + h where the reference evaluates k h: a few ulps of time.
        np.testing.assert_allclose(rows, fresh[:, 1:], rtol=1e-13, atol=1e-15)
    else:
        np.testing.assert_array_equal(rows, fresh[:, 1:])


@pytest.mark.parametrize("controller", ["NNController", "PDController"])
def test_closed_loop_of_fmus_equals_in_process_loop(unzipped, controller):
    plant = Instance("UvmsArm", unzipped["UvmsArm"], "plant")
    traj = Instance("JointTrajectory", unzipped["JointTrajectory"], "traj")
    ctrl = Instance(controller, unzipped[controller], "ctrl")
    for inst in (plant, traj, ctrl):
        inst.init()
    # The fixed-base plant's outputs that the in-process loop records.
    p_out, t_out = closed_loop.PLANT_OUTPUTS, _outputs("JointTrajectory")
    c_in = COMPONENTS[controller].names("input")
    c_out = closed_loop.NN_OUTPUTS if controller == "NNController" else closed_loop.PD_OUTPUTS
    n = 200
    rows = []
    for k in range(n + 1):
        t = k * H
        signals = dict(zip(p_out, plant.get(p_out))) | dict(zip(t_out, traj.get(t_out)))
        ctrl.set({name: signals[name] for name in c_in})
        u = ctrl.get(c_out)
        rows.append([t, *(signals[x] for x in p_out + t_out), *u])
        if k == n:
            break
        plant.set(dict(zip(closed_loop.PD_OUTPUTS, u[:3])))
        for inst in (plant, traj, ctrl):
            inst.step(t)
    for inst in (plant, traj, ctrl):
        inst.free()
    res = closed_loop.simulate(components.build("UvmsArm"), components.build("JointTrajectory"),
                               components.build(controller), 0.0, n * H, H)
    expected = np.column_stack([res.time, *res.signals.values()])
    # Not bit for bit only because the reference FMU is at t_(k-1) + h where the
    # in-process loop evaluates at k h; the NN's gains turn those ulps into 1e-16 relative.
    np.testing.assert_allclose(np.array(rows), expected, rtol=1e-12, atol=1e-12)


@pytest.mark.parametrize("name", NAMES)
def test_state_restore_reproduces_outputs_bit_for_bit(unzipped, name):
    inst = Instance(name, unzipped[name])
    inst.init(TEST_PARAMETERS[name])
    _run(inst, name, 0, 25)
    state = inst.fmu.getFMUstate()
    first = _run(inst, name, 25, 60)
    inst.fmu.setFMUstate(state)
    second = _run(inst, name, 25, 60)
    inst.fmu.freeFMUstate(state)
    inst.free()
    np.testing.assert_array_equal(first, second)
    outputs = _outputs(name)
    if name == "UvmsArm":
        w = first[:, outputs.index("w[1]")]
        assert len(set(w)) > 5  # the disturbance changed inside the window
        assert np.any(first[:, outputs.index("w[3]")] != 0.0)  # the pulse is in the window
    if name == "NNController":
        w1 = first[:, outputs.index("W1_norm")]
        assert w1[0] > 0.0 and len(set(w1)) == len(w1)  # the weights learn in the window


@pytest.mark.parametrize("name", NAMES)
def test_serialized_state_restores_into_a_fresh_instance(unzipped, name):
    inst = Instance(name, unzipped[name], "original")
    inst.init(TEST_PARAMETERS[name])
    _run(inst, name, 0, 25)
    state = inst.fmu.getFMUstate()
    blob = inst.fmu.serializeFMUstate(state)
    inst.fmu.freeFMUstate(state)
    expected = _run(inst, name, 25, 60)
    inst.free()

    fresh = Instance(name, unzipped[name], "fresh")  # default parameters, never stepped
    fresh.init()
    restored = fresh.fmu.deSerializeFMUstate(blob)
    fresh.fmu.setFMUstate(restored)
    fresh.fmu.freeFMUstate(restored)
    got = _run(fresh, name, 25, 60)
    fresh.free()
    np.testing.assert_array_equal(got, expected)


@pytest.mark.parametrize("name", NAMES)
def test_reset_reproduces_a_fresh_run(unzipped, name):
    inst = Instance(name, unzipped[name])
    inst.init(TEST_PARAMETERS[name])
    first = _run(inst, name, 0, 40)
    inst.fmu.reset()
    inst.init(TEST_PARAMETERS[name])
    again = _run(inst, name, 0, 40)
    inst.free()
    other = Instance(name, unzipped[name], "other")
    other.init(TEST_PARAMETERS[name])
    fresh = _run(other, name, 0, 40)
    other.free()
    np.testing.assert_array_equal(again, first)
    np.testing.assert_array_equal(fresh, first)


def test_two_plants_with_different_seeds_evolve_independently(unzipped):
    a = Instance("UvmsArm", unzipped["UvmsArm"], "a")
    b = Instance("UvmsArm", unzipped["UvmsArm"], "b")
    a.init({"seed": 1})
    b.init({"seed": 2})
    rows_a, rows_b = [], []
    for k in range(30):  # interleaved, so any shared state would mix them
        rows_a.append(_run(a, "UvmsArm", k, k + 1)[0])
        rows_b.append(_run(b, "UvmsArm", k, k + 1)[0])
    a.free()
    b.free()
    w = _outputs("UvmsArm").index("w[1]")
    rows_a, rows_b = np.array(rows_a), np.array(rows_b)
    assert np.all(rows_a[:, w] != rows_b[:, w])
    alone = Instance("UvmsArm", unzipped["UvmsArm"], "alone")
    alone.init({"seed": 2})
    np.testing.assert_array_equal(_run(alone, "UvmsArm", 0, 30), rows_b)
    alone.free()


def test_simulate_fmu_twice_in_one_process(fmus):
    # fmpy extracts to a temporary folder and deletes it after each run, while
    # pythonfmu keeps the slave module imported from the first folder.
    first = simulate_fmu(str(fmus["JointTrajectory"]), stop_time=0.05, output_interval=0.01)
    second = simulate_fmu(str(fmus["JointTrajectory"]), stop_time=0.05, output_interval=0.01,
                          start_values={"amplitude[1]": 2.0})
    np.testing.assert_allclose(second["q_d[1]"], 2.0 * first["q_d[1]"], rtol=1e-15)


@pytest.mark.parametrize("name", NAMES)
def test_python_state_survives_its_json_serialization(unzipped, name):
    inst = Instance(name, unzipped[name])  # loads the slave module
    slave_class = getattr(sys.modules[f"{name.lower()}_slave"], name)
    inst.fmu.freeInstance()
    slave = slave_class(instance_name="s")
    slave.setup_experiment(0.0)
    slave.exit_initialization_mode()
    inputs = [slave.index[n] for n in COMPONENTS[name].names("input")]
    for k in range(20):
        slave.set_real(inputs, [0.1 * k + 0.3 * j for j in range(len(inputs))])
        slave.get_real(slave._output_vrs)
        slave.do_step(k * H, H)
    state = slave._get_fmu_state()
    blob = slave_class._fmu_state_to_bytes(state)
    assert slave_class._fmu_state_from_bytes(blob) == state  # every float exactly
    assert len(state["values"]) == len(COMPONENTS[name].variables)
    if name in ("UvmsArm", "NNController"):
        assert len(state["core"]) > 9  # plant state; NN weights and held errors
    state["model"] = "Other"
    with pytest.raises(ValueError, match="not a .* FMU state"):
        slave._set_fmu_state(state)


def test_invalid_parameter_is_logged_as_an_error_and_raised(unzipped):
    # Through the slave class itself: pythonfmu turns any exception into fmi2Fatal
    # (the FMI guard layer makes it fmi2Error), so the message is what matters here.
    inst = Instance("UvmsArm", unzipped["UvmsArm"])  # loads the slave module
    slave_class = sys.modules["uvmsarm_slave"].UvmsArm
    inst.fmu.freeInstance()
    slave = slave_class(instance_name="arm")
    slave.setup_experiment(0.0)
    slave.enter_initialization_mode()
    slave.set_real([slave.index["m[2]"]], [-1.0])
    with pytest.raises(ValueError, match=r"m\[2\] must be > 0, got -1.0"):
        slave.exit_initialization_mode()
    (message,) = slave._get_log_queue()
    assert int(message.status) == 3  # fmi2Error
    assert message.msg.startswith("arm: invalid parameter value: ")
    assert "m[2]" in message.msg


def test_fixed_parameter_cannot_be_set_after_initialization(unzipped):
    inst = Instance("PDController", unzipped["PDController"])
    slave_class = sys.modules["pdcontroller_slave"].PDController
    inst.fmu.freeInstance()
    slave = slave_class(instance_name="pd")
    slave.setup_experiment(0.0)
    slave.exit_initialization_mode()
    with pytest.raises(TypeError, match="fixed parameter after initialization: lambda1"):
        slave.set_real([slave.index["lambda1"]], [1.0])
    with pytest.raises(TypeError, match=r"cannot set as Real: u_e\[1\]"):
        slave.set_real([slave.index["u_e[1]"]], [1.0])


# ---------------------------------------------------------------- fresh environment
FRESH_SCRIPT = textwrap.dedent("""
    import importlib.util, sys
    from fmpy import simulate_fmu
    assert importlib.util.find_spec("uvms_cosim") is None, "uvms_cosim is installed"
    for path in sys.argv[1:]:
        result = simulate_fmu(path, stop_time=0.1, output_interval=1e-3)
        assert len(result) == 101 and abs(result["time"][-1] - 0.1) < 1e-12, path
        print(path, "ok", result.dtype.names[1], result[result.dtype.names[1]][-1])
""")


@pytest.mark.slow
def test_fmus_run_in_a_fresh_environment_with_only_numpy_and_fmpy(fmus, tmp_path):
    venv = tmp_path / "venv"
    subprocess.run([sys.executable, "-m", "venv", str(venv)], check=True)
    python = venv / "bin" / "python"
    subprocess.run([str(python), "-m", "pip", "install", "--quiet", "numpy", "fmpy"],
                   check=True, timeout=600)
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "PYTHONHOME")}
    done = subprocess.run([str(python), "-c", FRESH_SCRIPT, *map(str, fmus.values())],
                          capture_output=True, text=True, timeout=300, env=env,
                          cwd=tmp_path)
    assert done.returncode == 0, done.stderr
    assert done.stdout.count(" ok ") == len(NAMES), done.stdout


def test_committed_interface_page_holds_the_generated_variables():
    from uvms_cosim.fmi import interface_doc

    page = interface_doc.PAGE.read_text(encoding="utf-8")
    assert page == interface_doc.generated_page(page)
    for name, component in COMPONENTS.items():
        assert f"### {name}\n" in page
        assert all(f"| `{v.name}` |" in page for v in component.variables)


def test_each_fmu_carries_its_documentation(fmus):
    from uvms_cosim.fmi.documentation import documentation_text

    for name, path in fmus.items():
        with zipfile.ZipFile(path) as zf:
            text = zf.read("documentation/readme.md").decode("utf-8")
            page = zf.read("documentation/index.html").decode("utf-8")
        assert text == documentation_text(name, standalone=False)
        assert text.startswith(readme.readme_text(name).rstrip("\n"))
        assert "## Host requirements" in text
        assert f"must run Python {sys.version_info.major}.{sys.version_info.minor}" in text
        assert page.startswith("<!DOCTYPE html>") and "## Host requirements" in page


def _base_inputs(k: int) -> dict:
    """A vehicle that pitches, rolls and surges: the moving base's inputs at step k."""
    t = k * H
    half = 0.5 * 0.2 * math.sin(3.0 * t)
    values = {"base_position[1]": 0.1 * t, "base_quaternion[1]": math.cos(half),
              "base_quaternion[2]": math.sin(half)}
    for j in range(1, 7):
        values[f"base_nu[{j}]"] = 0.05 * j * math.cos(2.0 * t + j)
        values[f"base_nu_dot[{j}]"] = -0.1 * j * math.sin(2.0 * t + j)
    values["u_e[1]"] = 50.0
    return values


def test_moving_base_plant_state_restore_and_feedthrough(unzipped):
    inst = Instance("UvmsArm", unzipped["UvmsArm"])
    inst.init({"moving_base": True, "mount_position[1]": 0.5, "mount_rpy[2]": 0.2,
               "current[1]": 0.3})
    outputs = _outputs("UvmsArm")

    def run(k0: int, k1: int) -> np.ndarray:
        rows = []
        for k in range(k0, k1):
            inst.set(_base_inputs(k))
            rows.append(inst.get(outputs))
            inst.step(k * H)
        return np.array(rows)

    run(0, 20)
    state = inst.fmu.getFMUstate()
    first = run(20, 40)
    inst.fmu.setFMUstate(state)
    second = run(20, 40)
    inst.fmu.freeFMUstate(state)
    np.testing.assert_array_equal(first, second)
    col = {name: outputs.index(name) for name in outputs}
    assert np.all(first[:, col["mount_inertia[1]"]] > 0.0)  # the arm's mass along x
    assert np.all(first[:, col["mount_bias[3]"]] != 0.0)
    # The world end effector and the wrench follow the inputs at the same instant, the
    # mount interface does not.
    before = inst.get(outputs)
    inst.set({"base_position[1]": 10.0, "base_nu_dot[3]": 5.0})
    after = inst.get(outputs)
    assert after[col["ee_world[1]"]] != before[col["ee_world[1]"]]
    assert after[col["mount_wrench[3]"]] != before[col["mount_wrench[3]"]]
    assert after[col["mount_inertia[1]"]] == before[col["mount_inertia[1]"]]
    assert after[col["mount_bias[3]"]] == before[col["mount_bias[3]"]]
    inst.free()


def test_fixed_base_plant_has_no_mount_interface(unzipped):
    inst = Instance("UvmsArm", unzipped["UvmsArm"])
    inst.init()
    rows = _run(inst, "UvmsArm", 0, 5)
    inst.free()
    outputs = _outputs("UvmsArm")
    mount = [outputs.index(n) for n in outputs if n.startswith("mount_")]
    assert np.all(rows[:, mount] == 0.0)
    ee = [outputs.index(f"ee[{k}]") for k in (1, 2, 3)]
    world = [outputs.index(f"ee_world[{k}]") for k in (1, 2, 3)]
    np.testing.assert_array_equal(rows[:, world], rows[:, ee])
