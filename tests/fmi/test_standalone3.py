"""Standalone FMI 3.0 FMUs (``uvms-cosim build --fmi-version 3 --standalone``): each
carries its own Python runtime and runs where no Python is installed, in Python hosts
of the build's version (sharing its interpreter) and of another one, with the outputs
of the normal FMI 3.0 build bit for bit."""

from __future__ import annotations

import json
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest
from test_fmi3_c_host import (
    HOST3_SOURCE,
    _fmpy_rows,
    _rows,
    _size,
    _token,
    _vr,
    compile_host3,
)
from test_standalone import (
    _damage_crc,
    needs_namespace,
    newer_pythons,
    packed_copy,
    paper_wiring,
    paper_with_pd,
    run_without_python,
    unzip_fmus,
)

from uvms_cosim.fmi import runtime
from uvms_cosim.fmi.arrays import fmi3_variables
from uvms_cosim.fmi.declarations import COMPONENTS

pytestmark = [pytest.mark.fmi, pytest.mark.slow]

REPO = Path(__file__).resolve().parents[2]
H, STEPS = 1e-3, 300
"""The runs compared: 0.3 s at 1 ms."""


@pytest.fixture(scope="module")
def normal3(fmus3, tmp_path_factory) -> dict[str, Path]:
    return unzip_fmus(fmus3, tmp_path_factory.mktemp("normal3"))


@pytest.fixture(scope="module")
def host3(tmp_path_factory) -> Path:
    # Outside the venv and the Python installations, which the tests hide.
    return compile_host3(tmp_path_factory.mktemp("host3") / "host3")


@pytest.fixture(scope="module")
def loop3(tmp_path_factory) -> Path:
    return compile_host3(tmp_path_factory.mktemp("loop3") / "loop3",
                         HOST3_SOURCE.with_name("loop3.c"))


def _inputs(name: str) -> dict[str, list[float]]:
    """Non-zero values for every Float64 input of FMU ``name``."""
    return {a.name: [0.05 * (1 + (vr + e) % 5) for e in range(a.dimension or 1)]
            for vr, a in enumerate(fmi3_variables(COMPONENTS[name]))
            if a.causality == "input" and a.fmi3_type == "Float64"}


def _outputs(name: str) -> list[str]:
    return [a.name for a in fmi3_variables(COMPONENTS[name])
            if a.causality == "output" and a.fmi3_type == "Float64"]


def host3_command(host: Path, fmu_dir: Path, name: str, *extra: str) -> list[str]:
    """host3 running FMU ``name`` with :func:`_inputs`, printing every Float64 output."""
    settings = [x for variable, values in _inputs(name).items()
                for x in ("-r", f"{_vr(name, variable)}=" + ":".join(map(repr, values)))]
    outputs = ",".join(f"{_vr(name, v)}:{_size(name, v)}" for v in _outputs(name))
    return [str(host), str(fmu_dir / "binaries" / "x86_64-linux" / f"{name}.so"),
            f"{fmu_dir / 'resources'}/", _token(fmu_dir), "-h", repr(H), "-T",
            repr(STEPS * H), *settings, "-o", outputs, *extra]


def fmpy_reference(fmu_dir: Path, name: str) -> list[list[float]]:
    return _fmpy_rows(fmu_dir, name, _inputs(name), {}, _outputs(name), H, STEPS)


@needs_namespace
@pytest.mark.parametrize("name", list(COMPONENTS))
def test_standalone3_fmu_runs_without_python_like_the_normal_build(standalone3, normal3,
                                                                   host3, name):
    hidden = run_without_python(host3_command(host3, standalone3[name], name))
    assert hidden.returncode == 0, hidden.stderr
    assert hidden.stderr == "no python\n"
    rows = _rows(hidden.stdout)
    assert len(rows) == STEPS + 1
    assert rows == fmpy_reference(normal3[name], name)


def _runtime_entries(fmu: Path) -> list[str]:
    """The runtime's archive and folders (complete, or the sibling it is unpacked into
    first) in the resources of the unzipped FMU ``fmu``."""
    return sorted(p.name for p in (fmu / "resources").iterdir()
                  if p.name in (runtime.RUNTIME_DIR, runtime.PACKED)
                  or p.name.startswith(runtime.RUNTIME_DIR + "."))


@needs_namespace
def test_runtime_is_unpacked_once_where_the_fmu_starts_it(standalone3, host3, tmp_path):
    fmu = packed_copy(standalone3["PDController"], tmp_path / "PDController")
    home = fmu / "binaries" / "x86_64-linux" / ".." / ".." / "resources" / runtime.RUNTIME_DIR
    started = ("[OK] host3 (logAll): fmi3InstantiateCoSimulation: instance 'host3' runs on "
               f"Python {'.'.join(map(str, sys.version_info[:3]))} started from {home}")
    for run, note in ((1, " (unpacked from its archive now)"), (2, "")):
        done = run_without_python(host3_command(host3, fmu, "PDController", "-l"))
        assert done.returncode == 0, done.stderr
        assert f"{started}{note}\n" in done.stderr, run
        assert _runtime_entries(fmu) == [runtime.RUNTIME_DIR, runtime.PACKED]


@needs_namespace
def test_damaged_bundled_runtime_refuses_the_instance_and_says_why(standalone3, host3,
                                                                   tmp_path):
    fmu = packed_copy(standalone3["PDController"], tmp_path / "PDController")
    packed = fmu / "resources" / runtime.PACKED
    shown = fmu / "binaries" / "x86_64-linux" / ".." / ".." / "resources" / runtime.PACKED
    intact = packed.read_bytes()
    prefix = ("[Error] host3 (logStatusError): fmi3InstantiateCoSimulation: instance "
              f"'host3': cannot unpack the Python runtime '{shown}': ")

    def refusal() -> str:
        done = run_without_python(host3_command(host3, fmu, "PDController"))
        assert done.returncode == 1, done.stderr
        assert done.stdout == ""
        no_python, cause, last = done.stderr.splitlines()
        assert (no_python, last) == ("no python",
                                     "host3: fmi3InstantiateCoSimulation returned NULL")
        return cause

    packed.write_bytes(intact[:1000])  # truncated: no central directory
    assert refusal() == prefix + "it is not a zip archive (no end record)"
    packed.write_bytes(intact)
    _damage_crc(packed, runtime.PRELOAD)
    assert refusal() == prefix + f"member '{runtime.PRELOAD}' is damaged (CRC mismatch)"
    # All or nothing: no runtime folder, complete or partial, is left behind.
    assert _runtime_entries(fmu) == [runtime.PACKED]


_FMPY_HOST = r"""
import json, sys
from pathlib import Path
sys.path.insert(0, sys.argv[1])
from test_fmi3_c_host import _fmpy_rows
from test_standalone3 import H, STEPS, _inputs, _outputs
fmu_dir, name = Path(sys.argv[2]), sys.argv[3]
rows = _fmpy_rows(fmu_dir, name, _inputs(name), {}, _outputs(name), H, STEPS,
                  logging_on=True)
print(json.dumps(rows))
"""


def test_fmpy_of_the_build_python_shares_its_interpreter_and_unpacks_nothing(
        standalone3, normal3, tmp_path):
    fmu = packed_copy(standalone3["NNController"], tmp_path / "NNController")
    done = subprocess.run([sys.executable, "-c", _FMPY_HOST, str(Path(__file__).parent),
                           str(fmu), "NNController"], capture_output=True, text=True,
                          timeout=300)
    assert done.returncode == 0, done.stderr
    *log, rows = done.stdout.splitlines()
    version = ".".join(map(str, sys.version_info[:3]))
    assert log == ["[OK] fmi3InstantiateCoSimulation: instance 'fmpy' runs on the Python "
                   f"{version} already running in this process"]
    assert json.loads(rows) == fmpy_reference(normal3["NNController"], "NNController")
    assert not (fmu / "resources" / runtime.RUNTIME_DIR).exists()


CTYPES_HOST3 = r"""
import ctypes, json, os, sys, threading
# LIBRARY TOKEN RESOURCES INPUTS OUTPUTS H STEPS: INPUTS is {vr: [values]}, OUTPUTS
# [[vr, size]]; prints the rows "t, outputs" as one JSON list, the log on stderr.
# HOP=1: each step (doStep, then the get of the outputs) on a new thread.
library, token, resources, inputs, outputs, h, steps = sys.argv[1:]
inputs, outputs, h, steps = json.loads(inputs), json.loads(outputs), float(h), int(steps)
B, D, P = ctypes.c_bool, ctypes.c_double, ctypes.c_void_p
Log = ctypes.CFUNCTYPE(None, P, ctypes.c_int, ctypes.c_char_p, ctypes.c_char_p)
log = Log(lambda env, status, category, text: print(f"[{status}] {text.decode()}",
                                                    file=sys.stderr))
fmu = ctypes.CDLL(library)
fmu.fmi3InstantiateCoSimulation.restype = P
fmu.fmi3InstantiateCoSimulation.argtypes = [ctypes.c_char_p] * 3 + [B] * 4 + [
    P, ctypes.c_size_t, P, Log, P]
fmu.fmi3EnterInitializationMode.argtypes = [P, B, D, D, B, D]
fmu.fmi3DoStep.argtypes = [P, D, D, B, P, P, P, P]
c = P(fmu.fmi3InstantiateCoSimulation(b"py", token.encode(), resources.encode(), False,
                                      True, False, False, None, 0, None, log, None))
assert c.value, "fmi3InstantiateCoSimulation returned NULL"
assert fmu.fmi3EnterInitializationMode(c, False, 0.0, 0.0, True, steps * h) == 0
for vr, values in inputs.items():
    assert fmu.fmi3SetFloat64(c, (ctypes.c_uint * 1)(int(vr)), ctypes.c_size_t(1),
                              (D * len(values))(*values), ctypes.c_size_t(len(values))) == 0
assert fmu.fmi3ExitInitializationMode(c) == 0
refs = (ctypes.c_uint * len(outputs))(*[vr for vr, _ in outputs])
n = sum(size for _, size in outputs)
values = (D * n)()
flags, last = (B * 3)(), D()
rows = []
def row(t):
    status = fmu.fmi3GetFloat64(c, refs, ctypes.c_size_t(len(outputs)), values,
                                ctypes.c_size_t(n))
    rows.append([t, *values] if status == 0 else f"fmi3GetFloat64: {status}")
def step(k):
    t = k * h
    status = fmu.fmi3DoStep(c, t, (k + 1) * h - t, True, ctypes.byref(flags, 0),
                            ctypes.byref(flags, 1), ctypes.byref(flags, 2),
                            ctypes.byref(last))
    if status == 0:
        row((k + 1) * h)
    else:
        rows.append(f"fmi3DoStep: {status}")
hop = bool(os.environ.get("HOP"))
row(0.0)
for k in range(steps):
    thread = threading.Thread(target=step, args=(k,)) if hop else None
    if thread is None:
        step(k)
        continue
    thread.start()
    thread.join()  # one step at a time
assert fmu.fmi3Terminate(c) == 0
fmu.fmi3FreeInstance(c)
print(json.dumps(rows))
"""


@pytest.mark.parametrize("hop", [False, True], ids=["one-thread", "thread-per-step"])
@pytest.mark.parametrize("python", newer_pythons()[:1], ids=lambda p: p.name)
def test_python_host_of_another_version_runs_standalone3_fmus(standalone3, normal3,
                                                              tmp_path, python, hop):
    """In a host of another Python version, the bundled runtime runs in a link-map
    namespace of its own, from one host thread or a new one at each step: the outputs
    of the normal build in fmpy, bit for bit."""
    fmu = packed_copy(standalone3["UvmsArm"], tmp_path / "UvmsArm")
    inputs = {_vr("UvmsArm", v): values for v, values in _inputs("UvmsArm").items()}
    outputs = [[_vr("UvmsArm", v), _size("UvmsArm", v)] for v in _outputs("UvmsArm")]
    done = subprocess.run([str(python), "-I", "-c", CTYPES_HOST3,
                           str(fmu / "binaries" / "x86_64-linux" / "UvmsArm.so"),
                           _token(fmu), f"{fmu / 'resources'}/", json.dumps(inputs),
                           json.dumps(outputs), repr(H), str(STEPS)],
                          capture_output=True, text=True, timeout=300,
                          env={"PATH": "/usr/bin:/bin", **({"HOP": "1"} if hop else {})})
    assert done.returncode == 0, done.stderr
    assert json.loads(done.stdout) == fmpy_reference(normal3["UvmsArm"], "UvmsArm")
    version = subprocess.run([str(python), "-c", "import platform; "
                              "print(platform.python_version())"],
                             capture_output=True, text=True, check=True).stdout.strip()
    home = fmu / "binaries" / "x86_64-linux" / ".." / ".." / "resources" / runtime.RUNTIME_DIR
    assert [line for line in done.stderr.splitlines() if " runs on " in line] == [
        "[0] fmi3InstantiateCoSimulation: instance 'py' runs on Python "
        f"{'.'.join(map(str, sys.version_info[:3]))} started from {home} (unpacked from "
        f"its archive now), in a link-map namespace of its own (the host runs Python "
        f"{version})"]


def test_archive_holds_the_runtime_and_the_guard_links_no_libpython(standalone3,
                                                                     standalone3_build):
    # One runtime for the whole build, so that any of its FMUs may start it first.
    assert len({(fmu / "resources" / runtime.PACKED).read_bytes()
                for fmu in standalone3.values()}) == 1
    for name, fmu in standalone3.items():
        with zipfile.ZipFile(standalone3_build[1] / f"{name}.fmu") as z:
            # Packed, and stored: a host unzipping the FMU does not inflate it.
            assert z.getinfo(f"resources/{runtime.PACKED}").compress_type == zipfile.ZIP_STORED
        with zipfile.ZipFile(fmu / "resources" / runtime.PACKED) as z:
            names = set(z.namelist())
        assert {runtime.STDLIB_ZIP, runtime.PRELOAD, "site-packages/numpy/__init__.pyc"
                } <= names, name
        assert sorted(p.name for p in (fmu / "binaries").iterdir()) == ["x86_64-linux"]
        needed = subprocess.run(["readelf", "-d", str(fmu / "binaries" / "x86_64-linux"
                                                      / f"{name}.so")],
                                capture_output=True, text=True, check=True).stdout
        assert "libpython" not in needed and "(NEEDED)" in needed, name
        guide = (fmu / "documentation" / "readme.md").read_text()
        assert "carries its own Python" in guide and "x86_64-linux" in guide


def test_the_runtime_holds_what_the_fmi3_slaves_import(standalone3):
    """The tracer ran the slaves through pythonfmu3's calls: the preloaded modules are
    what they import from the standard library and numpy."""
    with zipfile.ZipFile(standalone3["UvmsArm"] / "resources" / runtime.PACKED) as z:
        preload = z.read(runtime.PRELOAD).decode().split()
    assert {"numpy", "numpy.linalg", "json", "uuid", "ctypes"} <= set(preload)
    assert not any(m.startswith(("pythonfmu", "uvms_cosim", "_uvms_cosim")) for m in preload)


def test_fmpy_and_uvms_cosim_validate_pass_on_the_standalone3_fmus(standalone3,
                                                                    standalone3_build):
    from fmpy.validation import validate_fmu

    _, fmu_dir = standalone3_build
    for name in COMPONENTS:
        assert validate_fmu(str(fmu_dir / f"{name}.fmu")) == [], name
    done = subprocess.run([sys.executable, "-m", "uvms_cosim", "validate", "--fmu-dir",
                           str(fmu_dir)], capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, done.stdout + done.stderr
    assert done.stdout.splitlines()[-1] == (
        "6 FMU(s): 113 checks passed, 0 failed, 0 contract findings, 2 skipped; 0 problem(s) "
        "in 0 FMU(s)")


def test_paper_run_through_standalone3_fmus_equals_the_normal_fmi3_run(standalone3_build,
                                                                      fmus3, tmp_path):
    results = {}
    for label, fmu_dir in (("standalone", standalone3_build[1]),
                           ("normal", next(iter(fmus3.values())).parent)):
        out = tmp_path / label
        done = subprocess.run([sys.executable, "-m", "uvms_cosim", "run",
                               str(REPO / "scenarios" / "paper-nn.toml"), "--no-figures",
                               "--quiet", "--stop", "0.5", "--fmu-dir", str(fmu_dir),
                               "--out", str(out)], capture_output=True, text=True,
                              timeout=600)
        assert done.returncode == 0, done.stderr
        results[label] = (out / "results.csv").read_bytes()
    assert results["standalone"] == results["normal"]
    assert len(results["normal"].splitlines()) == 502  # header, t = 0 and 500 steps


def _scenario_toml(scenario: dict) -> str:
    """The TOML text of `scenario` (strings, numbers, their lists; tables of them)."""
    def table(name: str, entries: dict) -> list[str]:
        lines = [f"[{name}]"] if name else []
        lines += [f"{k} = {json.dumps(v)}" for k, v in entries.items()
                  if not isinstance(v, dict)]
        for k, v in entries.items():
            if isinstance(v, dict):
                lines += table(f"{name}.{k}" if name else k, v)
        return lines

    return "\n".join(table("", scenario)) + "\n"


PD_GAINS = {"lambda1": 150.0, "lambda2": 250.0}
"""The gains of the PD controller beside the NN loop, set in initialization mode: not
its defaults, so that a set the FMU ignored would show."""


def _loop3_run(loop3: Path, wiring: str, folder: Path, hide_python: bool
               ) -> subprocess.CompletedProcess:
    """loop3 on `wiring` (written into `folder`) for 1 s at 1 ms, in a clean
    environment; `hide_python`: with every Python installation hidden too."""
    (folder / "wiring.txt").write_text(wiring)
    command = [str(loop3), str(folder / "wiring.txt"), "0.001", "1"]
    if hide_python:
        return run_without_python(command)
    # The normal build's guard finds the builder's libpython through its rpath.
    return subprocess.run(["env", "-i", "PATH=/usr/bin:/bin", *command],
                          capture_output=True, text=True, timeout=300)


@needs_namespace
def test_four_standalone3_fmus_in_one_c_process_without_python(standalone3, normal3, fmus3,
                                                               loop3, tmp_path):
    """The paper NN loop with a PD controller beside it for 1 s in a C master, all four
    standalone FMI 3.0 FMUs in one process: the first starts the bundled Python, the
    others share it; the normal build's results bit for bit, and the Python master's
    FMI 3.0 run of the same loop to 1e-12."""
    scenario = paper_with_pd(PD_GAINS)
    models = [spec["fmu"] for spec in scenario["components"].values()]
    # Each runtime still packed, as a host unzips the FMUs.
    packed = {name: packed_copy(standalone3[name], tmp_path / "packed" / name)
              for name in models}
    runs = {}
    for label, fmus in (("standalone", packed), ("normal", normal3)):
        wiring, columns = paper_wiring(fmus, 3, scenario)
        (tmp_path / label).mkdir()
        done = _loop3_run(loop3, wiring, tmp_path / label, label == "standalone")
        assert done.returncode == 0, done.stderr
        assert done.stderr == ("no python\n" if label == "standalone" else "")
        runs[label] = done.stdout
    assert runs["standalone"] == runs["normal"]
    # Only the plant, instantiated first, unpacked its runtime.
    assert [p.name for p in sorted((tmp_path / "packed").iterdir())
            if (p / "resources" / runtime.RUNTIME_DIR).exists()] == ["UvmsArm"]
    rows = [[float(x) for x in line.split(",")] for line in runs["normal"].splitlines()]
    assert len(rows) == 1001 and rows[-1][0] == 1.0
    assert {len(row) for row in rows} == {1 + len(columns)}

    (tmp_path / "paper-nn-pd.toml").write_text(_scenario_toml(scenario))
    out = tmp_path / "master"
    done = subprocess.run([sys.executable, "-m", "uvms_cosim", "run",
                           str(tmp_path / "paper-nn-pd.toml"), "--no-figures", "--quiet",
                           "--stop", "1", "--fmu-dir", str(next(iter(fmus3.values())).parent),
                           "--out", str(out)], capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, done.stderr
    header, *lines = (out / "results.csv").read_text().splitlines()
    master = [[float(x) for x in line.split(",")] for line in lines]
    assert [row[0] for row in rows] == [m[0] for m in master]
    for k, column in enumerate(columns, start=1):
        j = header.split(",").index(column)
        assert max(abs(row[k] - m[j]) for row, m in zip(rows, master)) <= 1e-12, column
    # The PD controller beside the loop took its gains and answered.
    pd = columns.index("pd.u_e[1]") + 1
    assert any(row[pd] != 0.0 for row in rows)


def test_loop3_names_the_failing_call_and_its_instance(normal3, loop3, tmp_path):
    wiring, _ = paper_wiring(normal3, 3)
    token = _token(normal3["PDController"])
    refused = wiring.replace(f" {token}\n", " another-build\n")
    assert refused != wiring
    done = _loop3_run(loop3, refused, tmp_path, hide_python=False)
    assert (done.returncode, done.stdout) == (1, "")
    assert done.stderr.splitlines() == [
        "[Error] pd (logStatusError): fmi3InstantiateCoSimulation: instance 'pd': "
        f"instantiationToken 'another-build' is not this FMU's '{token}' (another build "
        "of PDController?)",
        "loop3: fmi3InstantiateCoSimulation of pd returned NULL"]

    # A Float64 set of an Int32 parameter, in initialization mode.
    strips = _vr("UvmsArm", "strips")
    done = _loop3_run(loop3, wiring + f"set plant {strips} 3\n", tmp_path, hide_python=False)
    assert (done.returncode, done.stdout) == (1, "")
    assert done.stderr.splitlines() == [
        f"[Error] plant (logStatusError): fmi3SetFloat64: 'strips' (value reference {strips}) "
        "is of type Int32; use fmi3GetInt32/fmi3SetInt32",
        "loop3: fmi3SetFloat64 of plant returned Error"]
