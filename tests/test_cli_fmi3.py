"""``uvms-cosim build --fmi-version``: exact output and exit codes."""

from __future__ import annotations

import subprocess
import sys
import xml.etree.ElementTree as ET
import zipfile
from pathlib import Path

import pytest

from uvms_cosim.fmi.declarations import COMPONENTS


def cli(*args) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "uvms_cosim", *map(str, args)],
                          capture_output=True, text=True, timeout=600)


@pytest.mark.fmi
def test_build_fmi3_standalone_prints_the_fmus_it_wrote(standalone3_build):
    done, out = standalone3_build
    assert done.returncode == 0, done.stderr
    assert done.stdout.splitlines() == [str(out / f"{name}.fmu") for name in COMPONENTS]
    sizes = [f"{name}.fmu: {(out / f'{name}.fmu').stat().st_size / 1e6:.1f} MB"
             for name in COMPONENTS]
    assert done.stderr.splitlines() == sizes
    for name in COMPONENTS:
        with zipfile.ZipFile(out / f"{name}.fmu") as zf:
            root = ET.fromstring(zf.read("modelDescription.xml"))
            assert "resources/python-runtime.zip" in zf.namelist()
        assert root.get("fmiVersion") == "3.0"


def test_build_fmi3_standalone_defaults_to_its_own_folder(monkeypatch):
    from uvms_cosim import cli as cli_module

    calls = []
    monkeypatch.setattr(cli_module, "build_command", lambda *args: calls.append(args) or 0)
    assert cli_module.main(["build", "--fmi-version", "3", "--standalone"]) == 0
    assert cli_module.main(["build", "--fmi-version", "3"]) == 0
    assert cli_module.main(["build", "--standalone"]) == 0
    assert cli_module.main(["build", "--force"]) == 0
    assert calls == [(Path("build/fmus-fmi3-standalone"), True, 3, False),
                     (Path("build/fmus-fmi3"), False, 3, False),
                     (Path("build/fmus-standalone"), True, 2, False),
                     (Path("build/fmus"), False, 2, True)]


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
