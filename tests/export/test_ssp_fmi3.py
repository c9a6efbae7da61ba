"""export-ssp with FMI 3.0 components: whole-array connectors and connections in the SSD,
what SSP 1.0 cannot say refused in one line (nothing written), and libcosim, which
does not run FMI 3.0, named as such."""

from __future__ import annotations

import subprocess
import sys
import xml.etree.ElementTree as ET
import zipfile
from pathlib import Path

import pyssp_standard
import pytest
import xmlschema

from uvms_cosim import cli
from uvms_cosim.export import ssp

REPO = Path(__file__).resolve().parents[2]
SCHEMAS = Path(pyssp_standard.__file__).parent / "resources"
NS = ssp.NS

pytestmark = pytest.mark.fmi

LOOP = [["plant.q", "ctrl.q"], ["plant.dq", "ctrl.dq"], ["traj.q_d", "ctrl.q_d"],
        ["traj.dq_d", "ctrl.dq_d"], ["ctrl.u_e", "plant.u_e"]]


def scenario(folder: Path, fmu3: Path, fmu2: Path | None = None, connections=LOOP,
             plant: str = "seed = 7, hydrodynamics = false", name: str = "s") -> Path:
    """A PD loop of FMI 3.0 components (plant, traj, ctrl); with ``fmu2``, the same loop
    of FMI 2.0 components (plant2, traj2, ctrl2) next to it."""
    lines = [f'name = "{name}"', "connections = ["]
    lines += [f'  ["{a}", "{b}"],' for a, b in connections]
    if fmu2 is not None:
        lines += [f'  ["{a.replace(".", "2.", 1)}", "{b.replace(".", "2.", 1)}"],'
                  for a, b in LOOP]
    lines += ["]", "[experiment]", "stop = 0.1", "step = 1e-3"]
    for suffix, folder_of in (("", fmu3), ("2", fmu2)):
        if folder_of is None:
            continue
        lines += [f"[components.plant{suffix}]", f'fmu = "{folder_of / "UvmsArm.fmu"}"',
                  f"parameters = {{ {plant} }}",
                  f"[components.traj{suffix}]", f'fmu = "{folder_of / "JointTrajectory.fmu"}"',
                  f"[components.ctrl{suffix}]", f'fmu = "{folder_of / "PDController.fmu"}"',
                  "parameters = { lambda1 = 250.0 }"]
    path = folder / f"{name}.toml"
    path.write_text("\n".join(lines) + "\n", encoding="utf-8")
    return path


def ssd(archive: Path) -> ET.Element:
    with zipfile.ZipFile(archive) as zf:
        return ET.fromstring(zf.read(ssp.SSD_NAME))


def connectors(root: ET.Element, component: str) -> list[tuple[str, str, str, str | None]]:
    """(name, kind, type, unit) of each connector of ``component``."""
    (comp,) = [c for c in root.findall("ssd:System/ssd:Elements/ssd:Component", NS)
               if c.get("name") == component]
    out = []
    for c in comp.findall("ssd:Connectors/ssd:Connector", NS):
        (kind,) = list(c)
        out.append((c.get("name"), c.get("kind"), kind.tag.split("}")[1], kind.get("unit")))
    return out


def connections(root: ET.Element) -> list[tuple[str, str, str, str]]:
    return [(c.get("startElement"), c.get("startConnector"), c.get("endElement"),
             c.get("endConnector"))
            for c in root.findall("ssd:System/ssd:Connections/ssd:Connection", NS)]


def parameters(root: ET.Element, component: str) -> dict[str, tuple[str, str]]:
    """name -> (type, value text) of the parameter set of ``component``."""
    (comp,) = [c for c in root.findall("ssd:System/ssd:Elements/ssd:Component", NS)
               if c.get("name") == component]
    out = {}
    for p in comp.findall(".//ssv:Parameter", NS):
        (value,) = list(p)
        out[p.get("name")] = (value.tag.split("}")[1], value.get("value"))
    return out


def assert_valid_ssp_1_0(archive: Path) -> None:
    with zipfile.ZipFile(archive) as zf:
        text = zf.read(ssp.SSD_NAME).decode("utf-8")
    assert list(xmlschema.XMLSchema10(str(SCHEMAS / "SystemStructureDescription.xsd"))
                .iter_errors(text)) == []
    assert list(xmlschema.XMLSchema11(str(SCHEMAS / "SystemStructureDescription11.xsd"))
                .iter_errors(text)) == []


WHOLE = [("plant", "q", "ctrl", "q"), ("plant", "dq", "ctrl", "dq"),
         ("traj", "q_d", "ctrl", "q_d"), ("traj", "dq_d", "ctrl", "dq_d"),
         ("ctrl", "u_e", "plant", "u_e")]


# ---------------------------------------------------------------------- written
def test_fmi3_arrays_are_one_connector_and_one_connection(fmus3, tmp_path, capsys):
    fmu3 = next(iter(fmus3.values())).parent
    source = scenario(tmp_path, fmu3)
    out = tmp_path / "s.ssp"
    assert cli.main(["export-ssp", str(source), "--out", str(out)]) == 0
    assert capsys.readouterr() == (
        f"{out}\n",
        "uvms-cosim export-ssp: note: components plant, traj, ctrl are FMI 3.0 FMUs: OSP "
        "libcosim does not run this archive (it runs FMI 1.0 and 2.0 FMUs only); run it in "
        "an SSP host that supports FMI 3.0\n")
    assert_valid_ssp_1_0(out)
    root = ssd(out)
    assert connections(root) == WHOLE
    assert connectors(root, "ctrl") == [
        ("q", "input", "Real", "rad"), ("dq", "input", "Real", "rad/s"),
        ("q_d", "input", "Real", "rad"), ("dq_d", "input", "Real", "rad/s"),
        ("u_e", "output", "Real", "V"), ("lambda1", "parameter", "Real", "V.s/rad")]
    # Recorded (every output, by default) and bound scalars have connectors too.
    plant = connectors(root, "plant")
    assert ("seed", "parameter", "Integer", None) in plant
    assert ("hydrodynamics", "parameter", "Boolean", None) in plant
    assert not [c for c in plant if "[" in c[0]]
    assert parameters(root, "plant") == {"hydrodynamics": ("Boolean", "false"),
                                         "seed": ("Integer", "7")}
    assert parameters(root, "ctrl") == {"lambda1": ("Real", "250.0")}
    assert ssp.export(source, tmp_path / "again.ssp").read_bytes() == out.read_bytes()


def test_element_connections_of_whole_arrays_are_one_connection(fmus3, tmp_path):
    fmu3 = next(iter(fmus3.values())).parent
    # In any order: the connection is whole when every element k meets element k.
    by_element = [[f"plant.q[{k}]", f"ctrl.q[{k}]"] for k in (3, 1, 2)] + LOOP[1:]
    notes: list[str] = []
    out = ssp.export(scenario(tmp_path, fmu3, connections=by_element), tmp_path / "e.ssp",
                     note=notes.append)
    assert connections(ssd(out)) == WHOLE
    assert len(notes) == 1


def test_mixed_system_keeps_the_fmi2_element_connectors(fmus3, fmus, tmp_path):
    fmu3 = next(iter(fmus3.values())).parent
    fmu2 = next(iter(fmus.values())).parent
    starts = ssp.load_system(scenario(tmp_path, fmu3, name="starts"))
    q0 = [starts.models["plant"].variables[f"q0[{k}]"].start for k in (1, 2, 3)]
    # q0 given its start values: nothing to write for the FMI 3.0 array, the FMI 2.0
    # elements are written as usual.
    source = scenario(tmp_path, fmu3, fmu2, plant=f"seed = 7, q0 = [{', '.join(q0)}]")
    notes: list[str] = []
    out = ssp.export(source, tmp_path / "mixed.ssp", note=notes.append)
    assert notes == ["note: components plant, traj, ctrl are FMI 3.0 FMUs: OSP libcosim does "
                     "not run this archive (it runs FMI 1.0 and 2.0 FMUs only); run it in an "
                     "SSP host that supports FMI 3.0"]
    assert_valid_ssp_1_0(out)
    root = ssd(out)
    scalar = [(a + "2", f"{x}[{k}]", b + "2", f"{y}[{k}]")
              for a, x, b, y in WHOLE for k in (1, 2, 3)]
    assert connections(root) == WHOLE + scalar
    assert connectors(root, "ctrl2")[:3] == [("q[1]", "input", "Real", "rad"),
                                             ("q[2]", "input", "Real", "rad"),
                                             ("q[3]", "input", "Real", "rad")]
    assert ("q0", "parameter", "Real", "rad") in connectors(root, "plant")
    assert parameters(root, "plant") == {"seed": ("Integer", "7")}
    assert parameters(root, "plant2") == {
        "seed": ("Integer", "7"),
        **{f"q0[{k}]": ("Real", repr(float(q0[k - 1]))) for k in (1, 2, 3)}}
    with zipfile.ZipFile(out) as zf:
        assert sorted(zf.namelist()) == [
            "SystemStructure.ssd", "resources/JointTrajectory-2.fmu",
            "resources/JointTrajectory.fmu", "resources/PDController-2.fmu",
            "resources/PDController.fmu", "resources/UvmsArm-2.fmu", "resources/UvmsArm.fmu"]


# ---------------------------------------------------------------------- refused
def refused(tmp_path: Path, source: Path, capsys, *options: str) -> str:
    """The error line of an export-ssp that must fail with nothing written."""
    out = tmp_path / "out" / "x.ssp"
    assert cli.main(["export-ssp", str(source), "--out", str(out), *options]) == 2
    captured = capsys.readouterr()
    assert captured.out == ""
    assert not (tmp_path / "out").exists() or list((tmp_path / "out").iterdir()) == []
    return captured.err


def test_partial_and_permuted_array_connections_are_refused(fmus3, tmp_path, capsys):
    fmu3 = next(iter(fmus3.values())).parent
    partial = scenario(tmp_path, fmu3, connections=[["plant.q[1]", "ctrl.q[1]"], *LOOP[1:]],
                       name="p")
    assert refused(tmp_path, partial, capsys) == (
        f"uvms-cosim: error: {partial}: connections #1 (\"plant.q[1]\" -> \"ctrl.q[1]\"): "
        "connects the FMI 3.0 arrays 'plant.q' (3 elements) and 'ctrl.q' (3) by elements "
        "q[1] -> q[1]; SSP 1.0 connects whole arrays only, every element k to element k\n")
    permuted = [["plant.q[1]", "ctrl.q[2]"], ["plant.q[2]", "ctrl.q[1]"],
                ["plant.q[3]", "ctrl.q[3]"], *LOOP[1:]]
    source = scenario(tmp_path, fmu3, connections=permuted, name="perm")
    assert refused(tmp_path, source, capsys) == (
        f"uvms-cosim: error: {source}: connections #1 (\"plant.q[1]\" -> \"ctrl.q[2]\"): "
        "connects the FMI 3.0 arrays 'plant.q' (3 elements) and 'ctrl.q' (3) by elements "
        "q[1] -> q[2], q[2] -> q[1], q[3] -> q[3]; SSP 1.0 connects whole arrays only, every "
        "element k to element k\n")


def test_fmi2_vector_to_fmi3_array_is_refused(fmus3, fmus, tmp_path, capsys):
    fmu3 = next(iter(fmus3.values())).parent
    fmu2 = next(iter(fmus.values())).parent
    across = [["plant2.q", "ctrl.q"], *LOOP[1:]]
    source = scenario(tmp_path, fmu3, fmu2, connections=across)
    assert refused(tmp_path, source, capsys) == (
        f"uvms-cosim: error: {source}: connections #1 (\"plant2.q\" -> \"ctrl.q\"): "
        "'ctrl.q' is an FMI 3.0 array and 'plant2.q[1]' is not; an SSP 1.0 connection joins "
        "two whole variables, so an FMI 3.0 array connects only to an FMI 3.0 array of the "
        "same size\n")


def test_array_values_other_than_the_start_are_refused(fmus3, tmp_path, capsys):
    fmu3 = next(iter(fmus3.values())).parent
    starts = ssp.load_system(scenario(tmp_path, fmu3, name="starts"))
    q0 = [starts.models["plant"].variables[f"q0[{k}]"].start for k in (1, 2, 3)]
    source = scenario(tmp_path, fmu3, plant="q0 = [0.1, -0.2, 0.3]", name="q0")
    expected = ("'plant.q0' is an FMI 3.0 array, and an SSP 1.0 parameter set holds scalar "
                f"values only: leave it at the FMU's start values [{', '.join(q0)}] or use "
                "the FMI 2.0 build\n")
    assert refused(tmp_path, source, capsys) == (
        f"uvms-cosim: error: {source}: components.plant.parameters: {expected}")
    plain = scenario(tmp_path, fmu3, name="plain")
    assert refused(tmp_path, plain, capsys, "--set", "plant.q0[2]=0.5") == (
        f"uvms-cosim: error: {plain}: --set: {expected}")


@pytest.mark.parametrize("osp", [False, True])
def test_osp_export_of_fmi3_fmus_is_refused_before_writing(fmus3, tmp_path, osp):
    fmu_dir = next(iter(fmus3.values())).parent
    out = tmp_path / ("osp" if osp else "osp.zip")
    source = REPO / "scenarios" / "paper-nn.toml"
    done = subprocess.run([sys.executable, "-m", "uvms_cosim", "export-ssp", str(source),
                           "--out", str(out), "--fmu-dir", str(fmu_dir), "--osp"],
                          capture_output=True, text=True, timeout=300)
    assert done.returncode == 2
    assert done.stderr == (
        f"uvms-cosim: error: {source}: components.plant.fmu: {fmu_dir / 'UvmsArm.fmu'} is "
        "an FMI 3.0 FMU, and --osp writes for OSP libcosim, which does not run FMI 3.0 (FMI "
        "1.0 and 2.0 only); leave out --osp for an SSP archive, or use the FMI 2.0 build "
        "('uvms-cosim build')\n")
    assert list(tmp_path.iterdir()) == []


def test_libcosim_runner_names_the_fmi3_components(fmus3, tmp_path):
    fmu3 = next(iter(fmus3.values())).parent
    archive = ssp.export(scenario(tmp_path, fmu3), tmp_path / "s.ssp")
    done = subprocess.run([sys.executable, "-m", "uvms_cosim.export.libcosim_run", str(archive),
                           "--out", str(tmp_path / "x.csv")],
                          capture_output=True, text=True, timeout=300)
    assert done.returncode == 2
    assert done.stderr == (f"libcosim_run: error: libcosim cannot load {archive}: plant, "
                           "traj, ctrl are FMI 3.0 FMUs, and libcosim runs FMI 1.0 and 2.0 "
                           "FMUs only\n")
    assert not (tmp_path / "x.csv").exists()
