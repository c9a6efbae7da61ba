"""SSP export of Enumeration variables, with the Tank FMU of tests/c_fmu."""

from __future__ import annotations

import subprocess
import sys
import zipfile
from pathlib import Path

import pyssp_standard
import pytest
import xmlschema
from lxml import etree

from uvms_cosim.export import ssp

pytestmark = pytest.mark.fmi

SCHEMAS = Path(pyssp_standard.__file__).parent / "resources"

TANKS = """\
name = "tanks"
connections = [["a.valve_state", "b.valve"]]

[experiment]
stop = 1.0
step = 0.1

[components.a]
fmu = "Tank.fmu"
parameters = { valve = "closed", inflow = 0.3 }

[components.b]
fmu = "Tank.fmu"
parameters = { inflow = 0.3 }
"""


@pytest.fixture(scope="module")
def archive(tank_fmu, tmp_path_factory) -> Path:
    folder = tmp_path_factory.mktemp("ssp_enum")
    (folder / "Tank.fmu").write_bytes(tank_fmu.read_bytes())
    scenario = folder / "tanks.toml"
    scenario.write_text(TANKS, encoding="utf-8")
    return ssp.export(scenario, folder / "tanks.ssp", fmu_dir=folder)


def _root(archive: Path):
    with zipfile.ZipFile(archive) as z:
        return etree.fromstring(z.read(ssp.SSD_NAME))


def test_enumeration_connectors_and_values_are_ssp_enumerations(archive):
    root = _root(archive)
    types = {(e.get("name"), c.get("name")):
             etree.QName(c[0]).localname + ":" + (c[0].get("name") or "")
             for e in root.iterfind(".//ssd:Component", ssp.NS)
             for c in e.iterfind("ssd:Connectors/ssd:Connector", ssp.NS)}
    assert types == {("a", "inflow"): "Real:", ("a", "valve"): "Enumeration:Valve",
                     ("a", "valve_state"): "Enumeration:Valve", ("a", "volume"): "Real:",
                     ("a", "steps"): "Integer:", ("a", "full"): "Boolean:",
                     ("b", "inflow"): "Real:", ("b", "valve"): "Enumeration:Valve",
                     ("b", "volume"): "Real:", ("b", "steps"): "Integer:",
                     ("b", "valve_state"): "Enumeration:Valve", ("b", "full"): "Boolean:"}
    enumerations = root.findall("ssd:Enumerations/ssc:Enumeration", ssp.NS)
    assert [(e.get("name"), [(i.get("name"), i.get("value")) for i in e]) for e in
            enumerations] == [("Valve", [("closed", "1"), ("open", "2")])]
    valve = root.find(".//ssd:Component[@name='a']//ssv:Parameter[@name='valve']", ssp.NS)
    assert (valve[0].tag, dict(valve[0].attrib)) == (
        f"{{{ssp.NS['ssv']}}}Enumeration", {"value": "closed", "name": "Valve"})


def test_ssd_with_enumerations_is_valid_ssp_1_0(archive):
    with zipfile.ZipFile(archive) as z:
        data = z.read(ssp.SSD_NAME).decode("utf-8")
    for schema in (xmlschema.XMLSchema10(str(SCHEMAS / "SystemStructureDescription.xsd")),
                   xmlschema.XMLSchema11(str(SCHEMAS / "SystemStructureDescription11.xsd"))):
        assert list(schema.iter_errors(data)) == []
    ssv = xmlschema.XMLSchema10(str(SCHEMAS / "SystemStructureParameterValues.xsd"))
    for pset in etree.fromstring(data.encode()).findall(".//ssv:ParameterSet", ssp.NS):
        assert list(ssv.iter_errors(etree.tostring(pset).decode())) == []


def test_fmpy_parameter_set_gives_an_enumeration_value_its_number(archive):
    params = ssp.fmpy_parameter_set(archive)
    assert [(p.name, p.type, p.value) for p in params.parameters] == [
        ("a.inflow", "Real", "0.3"), ("a.valve", "Enumeration", "1"),
        ("b.inflow", "Real", "0.3")]


def test_osp_structure_writes_an_enumeration_value_as_its_number(archive, tmp_path):
    scenario = archive.parent / "tanks.toml"
    folder = ssp.export(scenario, tmp_path / "osp", osp=True, fmu_dir=archive.parent)
    root = etree.parse(str(folder / ssp.OSP_NAME)).getroot()
    ns = {"o": ssp.OSP_SYSTEM_NS}
    value = root.find(".//o:Simulator[@name='a']/o:InitialValues/"
                      "o:InitialValue[@variable='valve']/o:Integer", ns)
    assert value.get("value") == "1"


def test_libcosim_runner_refuses_enumerations_with_one_line(archive, tmp_path):
    done = subprocess.run([sys.executable, "-m", "uvms_cosim.export.libcosim_run", str(archive),
                           "--out", str(tmp_path / "lc.csv")],
                          capture_output=True, text=True, timeout=600)
    assert done.returncode == 2
    assert done.stderr == (f"libcosim_run: error: libcosim cannot load {archive}: it does not "
                           "support FMI 2.0 Enumeration variables (a.valve, a.valve_state, "
                           "b.valve, b.valve_state)\n")
    assert not (tmp_path / "lc.csv").exists()
