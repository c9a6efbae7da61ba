"""``uvms-cosim build --fmi-version``: exact output and exit codes."""

from __future__ import annotations

import subprocess
import sys
import xml.etree.ElementTree as ET
import zipfile

import pytest

from uvms_cosim.fmi.declarations import COMPONENTS


def cli(*args) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "uvms_cosim", *map(str, args)],
                          capture_output=True, text=True, timeout=600)


def test_standalone_fmi3_is_refused(tmp_path):
    done = cli("build", "--fmi-version", "3", "--standalone", "--out", tmp_path / "x")
    assert done.returncode == 2
    assert done.stderr == ("uvms-cosim: error: --standalone: standalone FMUs are built for "
                           "FMI 2.0 only; leave out --fmi-version 3 or --standalone\n")
    assert not (tmp_path / "x").exists()


def test_unknown_fmi_version_is_refused():
    done = cli("build", "--fmi-version", "1")
    assert done.returncode == 2
    assert done.stderr.splitlines()[-1] == ("uvms-cosim build: error: argument --fmi-version: "
                                            "invalid choice: 1 (choose from 2, 3)")


@pytest.mark.fmi
def test_build_fmi3_prints_the_fmus_it_wrote(tmp_path):
    out = tmp_path / "fmus3"
    done = cli("build", "--fmi-version", "3", "--out", out)
    assert done.returncode == 0, done.stderr
    assert done.stdout.splitlines() == [str(out / f"{name}.fmu") for name in COMPONENTS]
    for name in COMPONENTS:
        with zipfile.ZipFile(out / f"{name}.fmu") as zf:
            root = ET.fromstring(zf.read("modelDescription.xml"))
            assert sorted(n for n in zf.namelist() if n.startswith("binaries/")) == [
                f"binaries/x86_64-linux/{name}.so",
                f"binaries/x86_64-linux/{name}_pythonfmu3.so"]
        assert (root.get("fmiVersion"), root.get("modelName")) == ("3.0", name)
