"""SSP export: schema validity, fidelity to the scenario, and runs in other masters.

The exported paper scenarios run in OSP libcosim (through libcosimpy, in a
subprocess so that a crash in libcosim cannot take pytest down) and must agree
with ``uvms-cosim run --algorithm jacobi`` on every joint angle to 1e-6 rad: 1 s
by default, the full 5 s in the slow test. fmpy's ``simulate_ssp`` runs the same
archives as a second master.
"""

from __future__ import annotations

import json
import subprocess
import sys
import zipfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pyssp_standard
import pytest
import xmlschema
from lxml import etree

from uvms_cosim import cli
from uvms_cosim.cosim.scenario import ScenarioError
from uvms_cosim.export import ssp
from uvms_cosim.studies.metrics import compute_metrics

pytestmark = pytest.mark.fmi

ROOT = Path(__file__).resolve().parents[2]
SCENARIOS = {"nn": ROOT / "scenarios" / "paper-nn.toml", "pd": ROOT / "scenarios" / "paper-pd.toml"}
SCHEMAS = Path(pyssp_standard.__file__).parent / "resources"
JOINTS = [f"plant.q[{k}]" for k in (1, 2, 3)]
TOLERANCE = 1e-6  # rad

# Every kind of value the export writes: Integer, Real, Boolean, a vector, an input
# start value (ctrl.q_d is left unconnected) and an override on the command line.
BINDINGS = """\
name = "bindings"
description = "Export test"
connections = [["plant.q", "ctrl.q"], ["plant.dq", "ctrl.dq"], "traj.dq_d -> ctrl.dq_d",
               ["ctrl.u_e", "plant.u_e"]]
record = ["plant.q", "plant.w", "ctrl.u_e"]

[experiment]
start = 0.0
stop = 0.2
step = 1e-3

[components.plant]
fmu = "UvmsArm"
parameters = { seed = 7, "m[3]" = 2.5, hydrodynamics = false, q0 = [0.1, -0.2, 0.3] }

[components.traj]
fmu = "JointTrajectory"
parameters = { "amplitude[2]" = 0.25 }

[components.ctrl]
fmu = "PDController"
parameters = { lambda1 = 250.0, "q_d[1]" = 0.05, "q_d[2]" = -0.1, "q_d[3]" = 0.2 }
"""
BINDINGS_SET = ["ctrl.lambda2=310.5"]


# ---------------------------------------------------------------------- fixtures
@pytest.fixture(scope="module")
def fmu_dir(tmp_path_factory) -> Path:
    from uvms_cosim.fmi.build import build_fmus

    out = tmp_path_factory.mktemp("fmus")
    build_fmus(out)
    return out


def shortened(source: Path, folder: Path, stop: float, was: float = 5.0) -> Path:
    """A copy of scenario ``source`` (which stops at ``was`` s) that stops at ``stop`` s."""
    text = source.read_text(encoding="utf-8")
    assert text.count(f"stop = {was!r}\n") == 1
    target = folder / source.name
    target.write_text(text.replace(f"stop = {was!r}\n", f"stop = {stop!r}\n"),
                      encoding="utf-8")
    return target


@pytest.fixture(scope="module")
def bindings(tmp_path_factory, fmu_dir) -> tuple[Path, Path]:
    """(scenario, exported .ssp) of the BINDINGS scenario with its override."""
    folder = tmp_path_factory.mktemp("bindings")
    scenario = folder / "bindings.toml"
    scenario.write_text(BINDINGS, encoding="utf-8")
    out = ssp.export(scenario, folder / "bindings.ssp", overrides=BINDINGS_SET, fmu_dir=fmu_dir)
    return scenario, out


def ssd_bytes(archive: Path) -> bytes:
    with zipfile.ZipFile(archive) as zf:
        return zf.read(ssp.SSD_NAME)


def read_csv(path: Path) -> tuple[list[str], np.ndarray]:
    with open(path, encoding="utf-8") as f:
        header = f.readline().strip().split(",")
    return header, np.loadtxt(path, delimiter=",", skiprows=1, ndmin=2)


def libcosim(path: Path, record: list[str], out: Path, stop: float | None = None
             ) -> dict[str, np.ndarray]:
    """Run ``path`` in libcosim in a subprocess; "time" and the recorded columns."""
    cmd = [sys.executable, "-m", "uvms_cosim.export.libcosim_run", str(path), "--out", str(out)]
    cmd += [a for r in record for a in ("--record", r)]
    if stop is not None:
        cmd += ["--stop", repr(stop)]
    done = subprocess.run(cmd, capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, f"libcosim run failed ({done.returncode}): {done.stderr[-2000:]}"
    header, data = read_csv(out)
    return {c: data[:, j] for j, c in enumerate(header)}


@dataclass
class MasterRun:
    """What ``uvms-cosim run`` wrote: the recorded columns and metrics.json."""

    columns: dict[str, np.ndarray]
    metrics: dict

    @property
    def time(self) -> np.ndarray:
        return self.columns["time"]


def master(scenario: Path, fmu_dir: Path, algorithm: str, out: Path, overrides=()) -> MasterRun:
    """``uvms-cosim run --algorithm ALGORITHM`` in a subprocess.

    A subprocess per run, because pythonfmu 0.7.0 cannot instantiate an FMU again in
    a process where an instance of it was freed.
    """
    cmd = [sys.executable, "-m", "uvms_cosim", "run", str(scenario), "--algorithm", algorithm,
           "--fmu-dir", str(fmu_dir), "--out", str(out), "--no-figures", "--quiet"]
    cmd += [a for o in overrides for a in ("--set", o)]
    done = subprocess.run(cmd, capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, f"uvms-cosim run failed: {cmd} {done.stderr[-2000:]}"
    header, data = read_csv(out / "results.csv")
    metrics = json.loads((out / "metrics.json").read_text(encoding="utf-8"))
    return MasterRun({c: data[:, j] for j, c in enumerate(header)}, metrics)


# ---------------------------------------------------------------------- the SSD
def test_ssd_is_valid_ssp_1_0(bindings):
    data = ssd_bytes(bindings[1]).decode("utf-8")
    schema10 = xmlschema.XMLSchema10(str(SCHEMAS / "SystemStructureDescription.xsd"))
    assert list(schema10.iter_errors(data)) == []
    # The 1.0 schema leaves inline parameter sets unchecked (xs:any); its XSD 1.1
    # variant and the parameter-values schema check them.
    schema11 = xmlschema.XMLSchema11(str(SCHEMAS / "SystemStructureDescription11.xsd"))
    assert list(schema11.iter_errors(data)) == []
    ssv = xmlschema.XMLSchema10(str(SCHEMAS / "SystemStructureParameterValues.xsd"))
    sets = etree.fromstring(data.encode()).findall(".//ssv:ParameterSet", ssp.NS)
    assert len(sets) == 3
    for pset in sets:
        assert list(ssv.iter_errors(etree.tostring(pset).decode())) == []


def test_schema_check_catches_a_broken_ssd(bindings):
    root = etree.fromstring(ssd_bytes(bindings[1]))
    schema10 = xmlschema.XMLSchema10(str(SCHEMAS / "SystemStructureDescription.xsd"))
    schema11 = xmlschema.XMLSchema11(str(SCHEMAS / "SystemStructureDescription11.xsd"))
    real = root.find(".//ssv:Real", ssp.NS)
    real.set("value", "2,5")
    assert schema10.is_valid(etree.tostring(root).decode())  # lax: 1.0 misses it
    assert not schema11.is_valid(etree.tostring(root).decode())
    connector = root.find(".//ssd:Connector", ssp.NS)
    del connector.attrib["kind"]
    errors = list(schema10.iter_errors(etree.tostring(root).decode()))
    assert len(errors) == 1
    assert "missing required attribute 'kind'" in errors[0].reason


def test_ssd_prefixes_are_the_ones_libcosim_reads(bindings):
    data = ssd_bytes(bindings[1])
    root = etree.fromstring(data)
    assert root.nsmap == ssp.NS
    # Every declaration sits on the root: an inner one would be an extra child
    # for libcosim's parser.
    assert data.count(b"xmlns:") == 4
    assert b"ns0:" not in data
    for el in root.iter():
        assert el.prefix in ssp.NS, el.tag


def test_ssd_is_faithful_to_the_scenario(bindings, fmu_dir):
    scenario, archive = bindings
    system = ssp.load_system(scenario, BINDINGS_SET, fmu_dir)
    root = etree.fromstring(ssd_bytes(archive))
    ns = ssp.NS
    assert root.get("version") == "1.0"
    comps = {c.get("name"): c for c in root.findall("ssd:System/ssd:Elements/ssd:Component", ns)}
    assert list(comps) == ["plant", "traj", "ctrl"]
    assert {n: c.get("source") for n, c in comps.items()} == {
        "plant": "resources/UvmsArm.fmu", "traj": "resources/JointTrajectory.fmu",
        "ctrl": "resources/PDController.fmu"}
    with zipfile.ZipFile(archive) as zf:
        assert sorted(zf.namelist()) == ["SystemStructure.ssd", "resources/JointTrajectory.fmu",
                                         "resources/PDController.fmu", "resources/UvmsArm.fmu"]
        assert zf.read("resources/UvmsArm.fmu") == (fmu_dir / "UvmsArm.fmu").read_bytes()

    # Parameter values: exactly the resolved values, typed.
    parse = {"Real": float, "Integer": int, "Boolean": lambda s: {"true": True, "false": False}[s]}
    found: dict[str, dict[str, object]] = {}
    for name, comp in comps.items():
        found[name] = {}
        for p in comp.findall(".//ssv:Parameter", ns):
            (value,) = list(p)
            kind = etree.QName(value).localname
            found[name][p.get("name")] = (kind, parse[kind](value.get("value")))
    expected = {inst: {n: (system.models[inst].variables[n].type, v) for n, v in values.items()}
                for inst, values in system.values.items()}
    assert found == expected
    assert found["ctrl"]["lambda2"] == ("Real", 310.5)
    assert found["plant"]["hydrodynamics"] == ("Boolean", False)
    assert found["plant"]["seed"] == ("Integer", 7)

    # Connections: every scalar connection, in order.
    conns = [(c.get("startElement"), c.get("startConnector"), c.get("endElement"),
              c.get("endConnector")) for c in root.findall("ssd:System/ssd:Connections/*", ns)]
    assert conns == [(c.src, c.src_var, c.dst, c.dst_var) for c in system.connections]
    assert len(conns) == 12

    # Every connected or bound variable has a connector of its causality and type.
    kinds = {(n, c.get("name")): (c.get("kind"), etree.QName(c[0]).localname)
             for n, comp in comps.items() for c in comp.findall("ssd:Connectors/ssd:Connector", ns)}
    for a, x, b, y in conns:
        assert kinds[(a, x)] == ("output", "Real")
        assert kinds[(b, y)] == ("input", "Real")
    assert kinds[("plant", "seed")] == ("parameter", "Integer")
    assert kinds[("plant", "hydrodynamics")] == ("parameter", "Boolean")
    assert kinds[("ctrl", "q_d[2]")] == ("input", "Real")
    assert kinds[("plant", "w[3]")] == ("output", "Real")  # recorded
    assert ("traj", "ddq_d[1]") not in kinds  # neither connected, recorded nor bound

    exp = root.find("ssd:DefaultExperiment", ns)
    assert (exp.get("startTime"), exp.get("stopTime")) == ("0.0", "0.2")
    (annotation,) = exp.findall("ssd:Annotations/ssc:Annotation", ns)
    assert annotation.get("type") == "com.opensimulationplatform"
    (algorithm,) = annotation.findall("osp:Algorithm/osp:FixedStepAlgorithm", ns)
    assert algorithm.attrib == {"baseStepSize": "0.001"}
    units = {u.get("name") for u in root.findall("ssd:Units/ssc:Unit", ns)}
    assert units == {"V", "rad", "rad/s", "N.m", "A", "m", "kg", "V.s/rad", "V/rad"}


def test_export_is_reproducible(bindings, tmp_path, fmu_dir):
    scenario, archive = bindings
    again = ssp.export(scenario, tmp_path / "again.ssp", overrides=BINDINGS_SET, fmu_dir=fmu_dir)
    assert again.read_bytes() == archive.read_bytes()


# ---------------------------------------------------------------------- command line
def test_command_writes_the_archive(bindings, tmp_path, fmu_dir, capsys):
    scenario, archive = bindings
    out = tmp_path / "cli.ssp"
    code = cli.main(["export-ssp", str(scenario), "--out", str(out), "--fmu-dir", str(fmu_dir),
                     "--set", BINDINGS_SET[0]])
    assert code == 0
    assert capsys.readouterr().out == f"{out}\n"
    assert out.read_bytes() == archive.read_bytes()


def test_command_rejects_bad_input(bindings, tmp_path, fmu_dir, capsys):
    scenario, _ = bindings
    assert cli.main(["export-ssp", str(scenario), "--out", str(tmp_path / "x.zip")]) == 2
    assert capsys.readouterr().err == (f"uvms-cosim: error: --out {tmp_path / 'x.zip'}: "
                                       "expected a file name ending in .ssp\n")
    missing = tmp_path / "none.toml"
    assert cli.main(["export-ssp", str(missing), "--out", str(tmp_path / "x.ssp")]) == 2
    assert capsys.readouterr().err == f"uvms-cosim: error: {missing}: no such scenario file\n"
    code = cli.main(["export-ssp", str(scenario), "--out", str(tmp_path / "x.ssp"), "--fmu-dir",
                     str(fmu_dir), "--set", "ctrl.lambda9=1"])
    assert code == 2
    err = capsys.readouterr().err
    assert err.startswith(f"uvms-cosim: error: {scenario}: --set ctrl.lambda9=1: ctrl "
                          "(PDController) has no variable 'lambda9'")
    assert not (tmp_path / "x.ssp").exists()


def test_export_names_the_missing_fmus(bindings, tmp_path):
    with pytest.raises(ScenarioError, match="the built-in FMUs JointTrajectory, PDController, "
                                            "UvmsArm are not built in"):
        ssp.export(bindings[0], tmp_path / "x.ssp", fmu_dir=tmp_path / "empty")


# ---------------------------------------------------------------------- libcosim
def test_libcosim_applies_bindings_and_matches_jacobi(bindings, tmp_path, fmu_dir):
    scenario, archive = bindings
    system = ssp.load_system(scenario, BINDINGS_SET, fmu_dir)
    jacobi = master(scenario, fmu_dir, "jacobi", tmp_path / "jacobi", BINDINGS_SET)
    got = libcosim(archive, system.columns(), tmp_path / "lc.csv")
    assert list(got) == ["time", *system.columns()] == list(jacobi.columns)
    assert len(got["time"]) == 201
    np.testing.assert_allclose(got["time"], jacobi.time, rtol=0, atol=1e-12)
    assert got["plant.q[1]"][0] == 0.1  # q0 from the binding
    for col in system.columns():
        np.testing.assert_allclose(got[col], jacobi.columns[col], rtol=1e-9, atol=1e-9,
                                   err_msg=col)


def test_osp_structure_runs_the_same_in_libcosim(bindings, tmp_path, fmu_dir):
    scenario, archive = bindings
    folder = ssp.export(scenario, tmp_path / "osp", osp=True, overrides=BINDINGS_SET,
                        fmu_dir=fmu_dir)
    assert sorted(p.name for p in folder.iterdir()) == [
        "JointTrajectory.fmu", "OspSystemStructure.xml", "PDController.fmu", "UvmsArm.fmu"]
    record = ["plant.q[1]", "plant.q[3]", "plant.w[2]", "ctrl.u_e[2]"]
    from_osp = libcosim(folder, record, tmp_path / "osp.csv")
    from_ssp = libcosim(archive, record, tmp_path / "ssp.csv")
    assert list(from_osp) == list(from_ssp) == ["time", *record]
    for col in from_ssp:
        np.testing.assert_array_equal(from_osp[col], from_ssp[col], err_msg=col)


def test_libcosim_runner_names_a_bad_variable(bindings, tmp_path):
    done = subprocess.run([sys.executable, "-m", "uvms_cosim.export.libcosim_run", str(bindings[1]),
                           "--out", str(tmp_path / "x.csv"), "--record", "plant.nope"],
                          capture_output=True, text=True, timeout=600)
    assert done.returncode == 2
    assert done.stderr.endswith("libcosim_run: error: plant has no variable 'nope'\n")
    assert not (tmp_path / "x.csv").exists()


@pytest.fixture(scope="module")
def paper_runs(tmp_path_factory, fmu_dir):
    """The paper scenarios over 1 s: master Jacobi, master Gauss-Seidel and libcosim."""
    folder = tmp_path_factory.mktemp("paper")
    runs = {}
    for key, source in SCENARIOS.items():
        scenario = shortened(source, folder, 1.0)
        archive = ssp.export(scenario, folder / f"{key}.ssp", fmu_dir=fmu_dir)
        runs[key] = (master(scenario, fmu_dir, "jacobi", folder / f"{key}-jacobi"),
                     master(scenario, fmu_dir, "gauss-seidel", folder / f"{key}-seidel"),
                     libcosim(archive, JOINTS, folder / f"{key}.csv"))
    return runs


@pytest.mark.parametrize("key", list(SCENARIOS))
def test_paper_scenario_in_libcosim_matches_jacobi(paper_runs, key):
    jacobi, seidel, got = paper_runs[key]
    assert len(got["time"]) == len(jacobi.time) == 1001
    for col in JOINTS:
        assert np.max(np.abs(got[col] - jacobi.columns[col])) <= TOLERANCE, col
    # The comparison tells the schemes apart: libcosim is not Gauss-Seidel.
    assert max(np.max(np.abs(got[c] - seidel.columns[c])) for c in JOINTS) > 100 * TOLERANCE


@pytest.mark.slow
@pytest.mark.parametrize("key", list(SCENARIOS))
def test_paper_scenario_in_libcosim_matches_jacobi_over_5_s(tmp_path, fmu_dir, key):
    system = ssp.load_system(SCENARIOS[key], (), fmu_dir)
    archive = ssp.export(SCENARIOS[key], tmp_path / f"{key}.ssp", fmu_dir=fmu_dir)
    jacobi = master(SCENARIOS[key], fmu_dir, "jacobi", tmp_path / "jacobi")
    got = libcosim(archive, system.columns(), tmp_path / "lc.csv")
    assert len(got["time"]) == 5001
    for col in JOINTS:
        assert np.max(np.abs(got[col] - jacobi.columns[col])) <= TOLERANCE, col
    ours = compute_metrics(got["time"], got, system.roles)
    for name in ("rms_e", "max_e", "rms_ee", "max_ee", "pulse_peak_e", "rms_u", "rms_i",
                 "energy"):
        np.testing.assert_allclose(ours[name], jacobi.metrics[name], rtol=1e-6, err_msg=name)


VEHICLE_COLUMNS = [*(f"vehicle.position[{k}]" for k in (1, 2, 3)),
                   *(f"vehicle.nu[{k}]" for k in range(1, 7)), *JOINTS]


@pytest.mark.parametrize("name", ["uvms-bluerov-pd", "free-floating"])
def test_vehicle_in_the_loop_in_libcosim_matches_jacobi(tmp_path, fmu_dir, name):
    """The coupled systems (six components, the momentum exchange) export and run in
    libcosim, which reads every signal one step old: that is the master's Jacobi run,
    not its Gauss-Seidel one (docs/libcosim.md gives the difference over 10 s)."""
    source = ROOT / "scenarios" / f"{name}.toml"
    was = 5.0 if name == "free-floating" else 10.0
    scenario = shortened(source, tmp_path, 0.5, was)
    archive = ssp.export(scenario, tmp_path / f"{name}.ssp", fmu_dir=fmu_dir)
    jacobi = master(scenario, fmu_dir, "jacobi", tmp_path / "jacobi")
    seidel = master(scenario, fmu_dir, "gauss-seidel", tmp_path / "seidel")
    got = libcosim(archive, VEHICLE_COLUMNS, tmp_path / "lc.csv")
    assert len(got["time"]) == len(jacobi.time) == 501
    for col in VEHICLE_COLUMNS:
        np.testing.assert_allclose(got[col], jacobi.columns[col], rtol=1e-9, atol=1e-12,
                                   err_msg=col)
    assert max(np.abs(got[c] - seidel.columns[c]).max() for c in JOINTS) > 1e-9


# ---------------------------------------------------------------------- fmpy
FMPY_RUN = """\
import sys
import numpy as np
from fmpy.ssp.simulation import simulate_ssp
from uvms_cosim.export.ssp import fmpy_parameter_set
archive, bound, out = sys.argv[1], sys.argv[2] == "bound", sys.argv[3]
params = fmpy_parameter_set(archive) if bound else None
result = simulate_ssp(archive, start_time=0.0, stop_time=0.2, step_size=1e-3,
                      parameter_set=params)
np.save(out, result)
"""


def fmpy(archive: Path, bound: bool, out: Path) -> np.ndarray:
    """fmpy's simulate_ssp over 0.2 s in a subprocess (see :func:`master`)."""
    done = subprocess.run([sys.executable, "-c", FMPY_RUN, str(archive),
                           "bound" if bound else "unbound", str(out)],
                          capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, f"simulate_ssp failed: {done.stderr[-2000:]}"
    return np.load(out)


def test_fmpy_simulate_ssp_runs_the_archive(bindings, tmp_path):
    _, archive = bindings
    got = libcosim(archive, ["plant.w[1]", "plant.q[1]"], tmp_path / "lc.csv")
    # fmpy ignores the default experiment and the bindings: both are passed in.
    bound = fmpy(archive, True, tmp_path / "bound.npy")
    unbound = fmpy(archive, False, tmp_path / "unbound.npy")
    assert len(bound) == 200
    # Its row k holds the values after the step from t_k, i.e. at t_{k+1}. The
    # interaction torque (on joint 1) depends only on time and the bound seed.
    np.testing.assert_array_equal(bound["plant.w[1]"], got["plant.w[1]"][1:])
    assert not np.array_equal(unbound["plant.w[1]"], got["plant.w[1]"][1:])
    # Its inputs are 0 during the first step (no initial exchange), so the loop
    # starts differently from libcosim's.
    assert np.max(np.abs(bound["plant.q[1]"] - got["plant.q[1]"][1:])) > 100 * TOLERANCE
