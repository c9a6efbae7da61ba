"""The FMI 3.0 FMUs in a plain C host (clean environment, no LD_PRELOAD) and in fmpy's
FMU3Slave: the same values, bit for bit; the guard refuses what FMI 3.0 forbids."""

from __future__ import annotations

import csv
import io
import subprocess
import sys
import xml.etree.ElementTree as ET
import zipfile
from pathlib import Path

import pytest

from uvms_cosim.fmi.arrays import fmi3_variables
from uvms_cosim.fmi.declarations import COMPONENTS

pytestmark = pytest.mark.fmi

REPO = Path(__file__).resolve().parents[2]
HOST3_SOURCE = REPO / "tests" / "c_host" / "host3.c"
_BUILD3 = ("import sys; from pathlib import Path; from uvms_cosim.fmi.build import build_fmus; "
           "build_fmus(Path(sys.argv[1]), sys.argv[3:], guard=sys.argv[2] == '1', "
           "fmi_version=3)")


def _unzipped(out: Path, names: list[str], guard: bool) -> dict[str, Path]:
    subprocess.run([sys.executable, "-c", _BUILD3, str(out), "1" if guard else "0", *names],
                   check=True, capture_output=True, timeout=600)
    folders = {}
    for name in names:
        folders[name] = out / name
        with zipfile.ZipFile(out / f"{name}.fmu") as zf:
            zf.extractall(folders[name])
    return folders


@pytest.fixture(scope="module")
def fmu3_dirs(fmus3, tmp_path_factory) -> dict[str, Path]:
    out = tmp_path_factory.mktemp("unzipped3")
    folders = {}
    for name in ("UvmsArm", "PDController"):
        with zipfile.ZipFile(fmus3[name]) as zf:
            zf.extractall(out / name)
        folders[name] = out / name
    return folders


def compile_host3(out: Path, source: Path = HOST3_SOURCE) -> Path:
    """tests/c_host/host3.c (or another FMI 3.0 host ``source``) compiled into the
    program ``out``."""
    from uvms_cosim.fmi.guard3.build import fmi3_header_dir

    subprocess.run(["gcc", "-std=gnu11", "-O2", "-Wall", "-Wextra", "-Werror",
                    f"-I{fmi3_header_dir()}", str(source), "-o", str(out), "-ldl",
                    "-lm", "-lpthread"], check=True, capture_output=True, text=True)
    return out


@pytest.fixture(scope="module")
def host3(tmp_path_factory) -> Path:
    return compile_host3(tmp_path_factory.mktemp("host3") / "host3")


def _token(fmu_dir: Path) -> str:
    return ET.parse(fmu_dir / "modelDescription.xml").getroot().get("instantiationToken")


def _vr(name: str, variable: str) -> int:
    return [a.name for a in fmi3_variables(COMPONENTS[name])].index(variable)


def _size(name: str, variable: str) -> int:
    return fmi3_variables(COMPONENTS[name])[_vr(name, variable)].dimension or 1


def run_host3(host: Path, fmu_dir: Path, model: str, args: list[str],
              token: str | None = None) -> subprocess.CompletedProcess:
    library = fmu_dir / "binaries" / "x86_64-linux" / f"{model}.so"
    # env -i: nothing of this Python process leaks into the host.
    return subprocess.run(["env", "-i", "PATH=/usr/bin:/bin", str(host), str(library),
                           f"{fmu_dir / 'resources'}/", token or _token(fmu_dir), *args],
                          capture_output=True, text=True, timeout=120)


def _rows(text: str) -> list[list[float]]:
    return [[float(x) for x in row] for row in list(csv.reader(io.StringIO(text)))[1:]]


def _fmpy_rows(fmu_dir: Path, model: str, floats: dict[str, list[float]],
               ints: dict[str, int], outputs: list[str], h: float, steps: int,
               logging_on: bool = False):
    """The same run through fmpy's FMU3Slave, call by call (``logging_on``: its log
    printed on stdout)."""
    from fmpy.fmi3 import FMU3Slave

    slave = FMU3Slave(guid=_token(fmu_dir), unzipDirectory=str(fmu_dir),
                      modelIdentifier=model, instanceName="fmpy")
    slave.instantiate(loggingOn=logging_on)
    slave.enterInitializationMode(startTime=0.0)
    for name, values in floats.items():
        slave.setFloat64([_vr(model, name)], values)
    for name, value in ints.items():
        slave.setInt32([_vr(model, name)], [value])
    slave.exitInitializationMode()
    vrs = [_vr(model, name) for name in outputs]
    rows = []
    for n in range(steps + 1):
        t = n * h
        rows.append([t, *slave.getFloat64(vrs, nValues=sum(_size(model, name)
                                                            for name in outputs))])
        if n < steps:
            slave.doStep(t, (n + 1) * h - t)
    slave.terminate()
    slave.freeInstance()
    return rows


def test_plant_in_a_c_host_equals_fmpy_bit_for_bit(fmu3_dirs, host3):
    arm = fmu3_dirs["UvmsArm"]
    u, q, i, seed = (_vr("UvmsArm", n) for n in ("u_e", "q", "i", "seed"))
    done = run_host3(host3, arm, "UvmsArm", ["-r", f"{u}=1:0:-1", "-i", f"{seed}=7",
                                              "-T", "0.05", "-o", f"{q}:3,{i}:3"])
    assert done.returncode == 0, done.stderr
    expected = _fmpy_rows(arm, "UvmsArm", {"u_e": [1.0, 0.0, -1.0]}, {"seed": 7},
                          ["q", "i"], 0.01, 5)
    assert _rows(done.stdout) == expected


def test_state_serialized_and_restored_in_a_c_host_repeats_the_run(fmu3_dirs, host3):
    arm = fmu3_dirs["UvmsArm"]
    u, q = _vr("UvmsArm", "u_e"), _vr("UvmsArm", "q")
    done = run_host3(host3, arm, "UvmsArm", ["-r", f"{u}=2:1:0", "-T", "0.1", "-s",
                                              "-o", f"{q}:3"])
    assert done.returncode == 0, done.stderr
    rows = _rows(done.stdout)
    assert len(rows) == 11 + 6  # 0..10, then 5..10 again from the restored state
    assert rows[11:] == rows[5:11]
    assert rows[5] != rows[10]


def test_c_host_wrong_token_is_refused_and_named(fmu3_dirs, host3):
    done = run_host3(host3, fmu3_dirs["PDController"], "PDController",
                     ["-o", "4:3"], token="another-build")
    assert done.returncode == 1
    token = _token(fmu3_dirs["PDController"])
    assert (f"fmi3InstantiateCoSimulation: instance 'host3': instantiationToken "
            f"'another-build' is not this FMU's '{token}' (another build of PDController?)"
            in done.stderr)


def test_c_host_set_of_wrong_type_is_refused(fmu3_dirs, host3):
    w_min = _vr("UvmsArm", "w_min")
    done = run_host3(host3, fmu3_dirs["UvmsArm"], "UvmsArm",
                     ["-i", f"{w_min}=7", "-o", "1:3"])
    assert done.returncode == 1
    assert (f"fmi3SetInt32: 'w_min' (value reference {w_min}) is of type Float64; use "
            "fmi3GetFloat64/fmi3SetFloat64") in done.stderr


def test_unguarded_pythonfmu3_binary_does_not_load_in_a_c_host(tmp_path, host3):
    """pythonfmu3's own binary leaves libpython's symbols unresolved."""
    bare = _unzipped(tmp_path, ["PDController"], guard=False)["PDController"]
    done = run_host3(host3, bare, "PDController", ["-o", "4:3"])
    assert done.returncode == 1
    assert "PDController.so: undefined symbol: _Py_NoneStruct" in done.stderr


def test_steps_each_on_a_new_host_thread_equal_one_thread(fmu3_dirs, host3):
    """Every step from a thread of its own (one at a time): the guard gives each host
    thread a Python thread state; the run is the single-threaded one, bit for bit."""
    arm = fmu3_dirs["UvmsArm"]
    u, q, i = (_vr("UvmsArm", n) for n in ("u_e", "q", "i"))
    args = ["-r", f"{u}=3:-1:2", "-T", "0.2", "-o", f"{q}:3,{i}:3"]
    one = run_host3(host3, arm, "UvmsArm", args)
    hops = run_host3(host3, arm, "UvmsArm", [*args, "-t"])
    assert one.returncode == 0 and hops.returncode == 0, one.stderr + hops.stderr
    assert len(_rows(one.stdout)) == 21
    assert hops.stdout == one.stdout
