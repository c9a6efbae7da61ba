"""Standalone FMUs: each carries its own Python runtime and runs where no Python is
installed, with the same outputs as the normal build."""

from __future__ import annotations

import glob
import shlex
import subprocess
import sys
import tomllib
import xml.etree.ElementTree as ET
import zipfile
from pathlib import Path

import pytest

from uvms_cosim.fmi import runtime
from uvms_cosim.fmi.arrays import fmi3_variables
from uvms_cosim.fmi.declarations import COMPONENTS

pytestmark = [pytest.mark.fmi, pytest.mark.slow]

REPO = Path(__file__).resolve().parents[2]
GUARD_DIR = REPO / "uvms_cosim" / "fmi" / "guard"
HOST_SOURCE = REPO / "tests" / "c_host" / "host.c"

def python_installations() -> list[str]:
    """Every folder that holds a Python of this machine, the running venv included."""
    found = {sys.prefix, sys.base_prefix, *glob.glob("/usr/lib/python3*"),
             *glob.glob("/usr/local/lib/python3*")}
    pyenv = Path.home() / ".pyenv"
    if pyenv.is_dir():
        found = {p for p in found if not p.startswith(str(pyenv))} | {str(pyenv)}
    return sorted(p for p in found if Path(p).is_dir())


def _can_hide() -> bool:
    return subprocess.run(["unshare", "-m", "true"], capture_output=True).returncode == 0


needs_namespace = pytest.mark.skipif(not _can_hide(),
                                     reason="needs unshare -m (root) to hide Python")


def unzip_fmus(fmus: dict[str, Path], out: Path) -> dict[str, Path]:
    """{name: folder under ``out`` holding FMU file ``fmus[name]`` unzipped}."""
    unzipped = {}
    for name, fmu in fmus.items():
        unzipped[name] = out / name
        with zipfile.ZipFile(fmu) as z:
            z.extractall(unzipped[name])
    return unzipped


@pytest.fixture(scope="module")
def normal(fmus, tmp_path_factory) -> dict[str, Path]:
    return unzip_fmus(fmus, tmp_path_factory.mktemp("normal"))


def compile_host(source: Path, out: Path) -> Path:
    subprocess.run(["gcc", "-std=gnu11", "-O2", "-Wall", "-Wextra", "-Werror",
                    f"-I{GUARD_DIR}", str(source), "-o", str(out), "-ldl", "-lm"],
                   check=True, capture_output=True, text=True)
    return out


@pytest.fixture(scope="module")
def c_host(tmp_path_factory) -> Path:
    # Outside the venv and the Python installations, which the tests hide.
    return compile_host(HOST_SOURCE, tmp_path_factory.mktemp("c_host") / "host")


@pytest.fixture(scope="module")
def loop_host(tmp_path_factory) -> Path:
    return compile_host(HOST_SOURCE.with_name("loop.c"),
                        tmp_path_factory.mktemp("loop_host") / "loop")


def host_arguments(fmu_dir: Path, name: str) -> list[str]:
    """C host arguments that run FMU `name` for 1 s at 1 ms with non-zero inputs and
    print every Real output."""
    guid = ET.parse(fmu_dir / "modelDescription.xml").getroot().get("guid")
    component = COMPONENTS[name]
    settings, outputs = [], []
    for vr, v in enumerate(component.variables):
        if v.causality == "input" and v.type == "Real":
            settings += ["-r", f"{vr}={0.05 * (1 + vr % 5)!r}"]
        elif v.causality == "output" and v.type == "Real":
            outputs.append(str(vr))
    return [str(fmu_dir / "binaries" / "linux64" / f"{name}.so"),
            (fmu_dir / "resources").as_uri(), guid, *settings, "-h", "0.001", "-T", "1",
            "-o", ",".join(outputs)]


def run_without_python(command: list[str], extra_env: dict[str, str] | None = None
                       ) -> subprocess.CompletedProcess:
    """`command` with every Python installation hidden (tmpfs over each) and a clean
    environment; prints "no python" first when the machine's python3 cannot start."""
    mounts = "; ".join(f"mount -t tmpfs none {shlex.quote(p)}" for p in python_installations())
    env = " ".join(shlex.quote(f"{k}={v}") for k, v in (extra_env or {}).items())
    script = (f"set -e; {mounts}; "
              "if ! env -i PATH=/usr/bin:/bin python3 -c 'import encodings' 2>/dev/null; "
              "then echo 'no python' >&2; fi; "
              f"exec env -i PATH=/usr/bin:/bin {env} {shlex.join(command)}")
    return subprocess.run(["unshare", "-m", "sh", "-c", script], capture_output=True,
                          text=True, timeout=300)


def packed_copy(fmu: Path, target: Path) -> Path:
    """A copy of the unzipped FMU `fmu` as a host unzips it: its runtime still packed
    (earlier tests may have run the fixture's FMUs, which unpacks it)."""
    import shutil

    shutil.copytree(fmu, target, ignore=lambda folder, names: [
        n for n in names if Path(folder).name == "resources" and n == runtime.RUNTIME_DIR])
    return target


@needs_namespace
@pytest.mark.parametrize("name", list(COMPONENTS))
def test_standalone_fmu_runs_without_python_like_the_normal_build(standalone, normal, c_host,
                                                                  name):
    hidden = run_without_python([str(c_host), *host_arguments(standalone[name], name)])
    assert hidden.returncode == 0, hidden.stderr
    assert hidden.stderr.startswith("no python\n"), hidden.stderr
    reference = subprocess.run(["env", "-i", "PATH=/usr/bin:/bin", str(c_host),
                                *host_arguments(normal[name], name)],
                               capture_output=True, text=True, timeout=300)
    assert reference.returncode == 0, reference.stderr
    assert hidden.stdout == reference.stdout
    assert len(hidden.stdout.splitlines()) == 1002  # header, t = 0 and 1000 steps


@needs_namespace
def test_runtime_is_unpacked_once_where_the_fmu_starts_it(standalone, c_host, tmp_path):
    fmu = packed_copy(standalone["PDController"], tmp_path / "PDController")
    home = fmu / "binaries" / "linux64" / ".." / ".." / "resources" / runtime.RUNTIME_DIR
    started = (f"fmi2Instantiate: instance 'host' runs on Python "
               f"{'.'.join(map(str, sys.version_info[:3]))} started from {home}")
    for run, note in ((1, " (unpacked from its archive now)"), (2, "")):
        done = run_without_python([str(c_host), *host_arguments(fmu, "PDController"),
                                   "-l", "-T", "0.01"])
        assert done.returncode == 0, done.stderr
        assert f"{started}{note}\n" in done.stderr, run
        assert sorted(p.name for p in (fmu / "resources").iterdir()
                      if p.name.startswith(runtime.RUNTIME_DIR + ".")
                      or p.name in (runtime.RUNTIME_DIR, runtime.PACKED)
                      ) == [runtime.RUNTIME_DIR, runtime.PACKED]


def test_python_host_of_the_same_version_never_unpacks_the_runtime(standalone, tmp_path):
    fmu = packed_copy(standalone["PDController"], tmp_path / "PDController")
    done = subprocess.run([sys.executable, "-I", "-c", CTYPES_HOST,
                           *ctypes_arguments(fmu, "PDController")], capture_output=True,
                          text=True, timeout=300, env={"PATH": "/usr/bin:/bin"})
    assert done.returncode == 0, done.stderr
    version = ".".join(map(str, sys.version_info[:3]))
    assert (f"[0] fmi2Instantiate: instance 'py' runs on the Python {version} already "
            "running in this process") in done.stderr.splitlines()
    assert not (fmu / "resources" / runtime.RUNTIME_DIR).exists()


def _damage_crc(archive: Path, member: str) -> None:
    """Flip the CRC that the central directory of zip `archive` records for `member`."""
    data = bytearray(archive.read_bytes())
    entry = data.rfind(member.encode()) - 46  # the last copy of the name is the directory's
    assert data[entry:entry + 4] == b"PK\x01\x02"
    data[entry + 16] ^= 0xFF
    archive.write_bytes(bytes(data))


@needs_namespace
def test_damaged_bundled_runtime_gives_null_and_a_message(standalone, c_host, tmp_path):
    fmu = packed_copy(standalone["PDController"], tmp_path / "PDController")
    resources = fmu / "binaries" / "linux64" / ".." / ".." / "resources"
    packed = fmu / "resources" / runtime.PACKED
    intact = packed.read_bytes()

    def instantiate() -> list[str]:
        done = run_without_python([str(c_host), *host_arguments(fmu, "PDController")])
        lines = done.stderr.splitlines()
        assert done.returncode == 1, done.stderr
        assert lines[-1] == "host: fmi2Instantiate returned NULL"
        return lines

    prefix = ("[Error] host (logStatusError): fmi2Instantiate: instance 'host': cannot "
              f"unpack the Python runtime '{resources / runtime.PACKED}': ")
    packed.write_bytes(intact[:1000])  # truncated: no central directory
    assert prefix + "it is not a zip archive (no end record)" in instantiate()
    packed.write_bytes(intact)
    _damage_crc(packed, runtime.PRELOAD)
    assert prefix + f"member '{runtime.PRELOAD}' is damaged (CRC mismatch)" in instantiate()
    # All or nothing: no runtime folder, complete or partial, is left behind.
    assert [p.name for p in (fmu / "resources").iterdir()
            if p.name.startswith(runtime.RUNTIME_DIR + ".")
            or p.name in (runtime.RUNTIME_DIR, runtime.PACKED)] == [runtime.PACKED]

    packed.write_bytes(intact)
    done = run_without_python([str(c_host), *host_arguments(fmu, "PDController")])
    assert done.returncode == 0, done.stderr  # unpacked, then damaged below
    home = resources / runtime.RUNTIME_DIR
    stdlib = fmu / "resources" / runtime.RUNTIME_DIR / runtime.STDLIB_ZIP
    stdlib.write_bytes(stdlib.read_bytes()[:1000])  # truncated: no central directory
    assert (f"[Error] host (logStatusError): fmi2Instantiate: instance 'host': the Python "
            f"runtime at '{home}' did not start: init_fs_encoding: failed to get the Python "
            "codec of the filesystem encoding") in instantiate()
    stdlib.unlink()
    assert any(f"fmi2Instantiate: instance 'host': the Python home '{home}' holds no Python "
               f"{runtime.VERSION} standard library ({home}/{runtime.STDLIB_ZIP} is missing)"
               in line for line in instantiate())


def test_archive_holds_the_runtime_its_licences_and_only_linux64(standalone, tmp_path):
    for name, fmu in standalone.items():
        with zipfile.ZipFile(fmu.parent / "fmus" / f"{name}.fmu") as z:
            # Packed, and stored: a host unzipping the FMU does not inflate it.
            assert z.getinfo(f"resources/{runtime.PACKED}").compress_type == zipfile.ZIP_STORED
            assert not any(n.startswith(f"resources/{runtime.RUNTIME_DIR}/")
                           for n in z.namelist())
        home = tmp_path / name
        with zipfile.ZipFile(fmu / "resources" / runtime.PACKED) as z:
            assert {i.compress_type for i in z.infolist()} == {zipfile.ZIP_DEFLATED}
            z.extractall(home)
        assert sorted(p.name for p in (fmu / "binaries").iterdir()) == ["linux64"], name
        with zipfile.ZipFile(home / runtime.STDLIB_ZIP) as z:
            assert {i.compress_type for i in z.infolist()} == {zipfile.ZIP_STORED}
            assert "encodings/__init__.pyc" in z.namelist()
            assert not any(n.endswith(".py") for n in z.namelist())
        assert (home / "site-packages" / "numpy" / "__init__.pyc").is_file()
        assert not (home / "site-packages" / "numpy" / "_core" / "tests").exists()
        licenses = fmu / "documentation" / "licenses"
        assert "Python Software Foundation" in (licenses / "CPython" / "LICENSE.txt"
                                                ).read_text()
        numpy_licence = (licenses / "numpy" / "LICENSE.txt").read_text()
        assert "OpenBLAS" in numpy_licence  # the licences of what the numpy wheel bundles
        guide = (fmu / "documentation" / "readme.md").read_text()
        assert "## Host requirements" in guide and "carries its own Python" in guide
        assert (fmu / "documentation" / "index.html").is_file()
        size = (fmu.parent / "fmus" / f"{name}.fmu").stat().st_size
        assert size < 40e6, f"{name}.fmu is {size / 1e6:.1f} MB"


def test_normal_build_leaves_out_other_platforms(normal):
    for name, fmu in normal.items():
        assert sorted(p.name for p in (fmu / "binaries").iterdir()) == ["linux64"], name


def test_paper_loop_on_standalone_fmus_in_a_python_host(standalone, fmus, tmp_path):
    """In a Python host of the build's version the FMUs share its interpreter: the
    paper run through them is the normal build's, bit for bit."""
    results = {}
    for label, fmu_dir in (("standalone", next(iter(standalone.values())).parent / "fmus"),
                           ("normal", next(iter(fmus.values())).parent)):
        out = tmp_path / label
        done = subprocess.run([sys.executable, "-m", "uvms_cosim", "run",
                               str(REPO / "scenarios" / "paper-nn.toml"),
                               "--no-figures", "--quiet", "--fmu-dir", str(fmu_dir),
                               "--out", str(out)], capture_output=True, text=True,
                              timeout=600)
        assert done.returncode == 0, done.stderr
        results[label] = (out / "results.csv").read_bytes()
    assert results["standalone"] == results["normal"]


def _references(name: str, variable: str, fmi_version: int) -> list[tuple[int, list[str]]]:
    """The value references of `variable` of FMU `name`, each with the scalar names of
    the declaration table it carries: one per element of a vector in FMI 2.0, one for
    the whole array in FMI 3.0."""
    component = COMPONENTS[name]
    if fmi_version == 3:
        found = [(vr, [component.variables[e].name for e in a.elements])
                 for vr, a in enumerate(fmi3_variables(component)) if a.name == variable]
    else:
        found = [(vr, [v.name]) for vr, v in enumerate(component.variables)
                 if v.name == variable or v.name.startswith(variable + "[")]
    assert found, (name, variable)
    return found


def paper_with_pd(pd_parameters: dict[str, float] | None = None) -> dict:
    """scenarios/paper-nn.toml with a PD controller `pd` fed the same signals beside the
    NN controller (its voltages recorded, not applied), with `pd_parameters` if given."""
    scenario = tomllib.loads((REPO / "scenarios" / "paper-nn.toml").read_text())
    pd_inputs = {v.name.split("[")[0] for v in COMPONENTS["PDController"].variables
                 if v.causality == "input"}
    pairs = [tuple(c) for c in scenario["connections"]]
    # The PD controller reads what the NN controller reads, before the NN's voltages
    # go to the plant.
    pairs[-1:-1] = [(src, "pd." + dst.split(".")[1]) for src, dst in pairs
                    if dst.startswith("ctrl.") and dst.split(".")[1] in pd_inputs]
    scenario["connections"] = [list(pair) for pair in pairs]
    scenario["components"]["pd"] = {"fmu": "PDController"}
    if pd_parameters:
        scenario["components"]["pd"]["parameters"] = pd_parameters
    return scenario


def paper_wiring(fmus: dict[str, Path], fmi_version: int = 2, scenario: dict | None = None
                 ) -> tuple[str, list[str]]:
    """The wiring file of tests/c_host/loop.c (``fmi_version`` 3: loop3.c) for the loop
    of `scenario` (default :func:`paper_with_pd`), so that all four FMUs run in one
    process; and the names of the recorded columns (those of the master's results)."""
    scenario = scenario or paper_with_pd()
    models = {instance: spec["fmu"] for instance, spec in scenario["components"].items()}
    lines = []
    for instance, name in models.items():
        fmu = fmus[name]
        root = ET.parse(fmu / "modelDescription.xml").getroot()
        if fmi_version == 3:
            lines.append(f"fmu {instance} {fmu / 'binaries' / 'x86_64-linux' / f'{name}.so'} "
                         f"{fmu / 'resources'}/ {root.get('instantiationToken')}")
        else:
            lines.append(f"fmu {instance} {fmu / 'binaries' / 'linux64' / f'{name}.so'} "
                         f"{(fmu / 'resources').as_uri()} {root.get('guid')}")
    for instance, spec in scenario["components"].items():
        for variable, value in spec.get("parameters", {}).items():
            values = value if isinstance(value, list) else [value]
            references = _references(models[instance], variable, fmi_version)
            if fmi_version == 3:  # an array is one reference, set with all its values
                lines.append(f"set {instance} {references[0][0]} "
                             + " ".join(map(repr, values)))
            else:
                lines += [f"set {instance} {vr} {v!r}"
                          for (vr, _), v in zip(references, values, strict=True)]
    # FMI 3.0: a connection and a record carry the number of values of the reference.
    count = (lambda names: f" {len(names)}") if fmi_version == 3 else (lambda names: "")
    for src, dst in scenario["connections"]:
        (a, x), (b, y) = src.split("."), dst.split(".")
        for (vr_from, names), (vr_to, _) in zip(_references(models[a], x, fmi_version),
                                                _references(models[b], y, fmi_version),
                                                strict=True):
            lines.append(f"connect {a} {vr_from} {b} {vr_to}{count(names)}")
    columns = []
    for instance, variable in (("plant", "q"), ("traj", "q_d"), ("ctrl", "u_e"),
                               ("pd", "u_e")):
        for vr, names in _references(models[instance], variable, fmi_version):
            lines.append(f"record {instance} {vr}{count(names)}")
            columns += [f"{instance}.{name}" for name in names]
    return "\n".join(lines) + "\n", columns


@needs_namespace
def test_four_standalone_fmus_in_one_c_process_without_python(standalone, normal, fmus,
                                                              loop_host, tmp_path):
    """The paper NN loop (with a PD controller beside it) for 1 s in a C master, all four
    standalone FMUs in one process: the normal build's results bit for bit, and the
    Python master's plant and controller signals to 1e-12."""
    runs = {}
    for label, fmus in (("standalone", standalone), ("normal", normal)):
        wiring, columns = paper_wiring(fmus)
        (tmp_path / f"{label}.txt").write_text(wiring)
        command = [str(loop_host), str(tmp_path / f"{label}.txt"), "0.001", "1"]
        if label == "standalone":
            done = run_without_python(command)
            assert done.stderr.startswith("no python\n"), done.stderr
        else:
            done = subprocess.run(["env", "-i", "PATH=/usr/bin:/bin", *command],
                                  capture_output=True, text=True, timeout=300)
        assert done.returncode == 0, done.stderr
        runs[label] = done.stdout
    assert runs["standalone"] == runs["normal"]
    rows = [[float(x) for x in line.split(",")] for line in runs["standalone"].splitlines()]
    assert len(rows) == 1001 and rows[-1][0] == 1.0

    out = tmp_path / "master"
    done = subprocess.run([sys.executable, "-m", "uvms_cosim", "run",
                           str(REPO / "scenarios" / "paper-nn.toml"), "--no-figures",
                           "--quiet", "--fmu-dir", str(next(iter(fmus.values())).parent),
                           "--out", str(out)],
                          capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, done.stderr
    header = (out / "results.csv").read_text().splitlines()[0].split(",")
    master = [[float(x) for x in line.split(",")]
              for line in (out / "results.csv").read_text().splitlines()[1:1002]]
    for k, column in enumerate(columns, start=1):
        if column.startswith("pd."):
            continue
        j = header.index(column)
        assert max(abs(row[k] - m[j]) for row, m in zip(rows, master)) <= 1e-12, column
    # The PD controller beside the loop saw the same signals and answered.
    assert any(row[columns.index("pd.u_e[1]") + 1] != 0.0 for row in rows)


def test_standalone_fmus_in_an_ssp_run_by_libcosim(standalone, fmus, tmp_path):
    """export-ssp takes the standalone FMUs, and libcosim (its worker threads calling the
    FMUs) runs the SSP with the normal build's results."""
    pytest.importorskip("libcosimpy")
    results = {}
    for label, fmu_dir in (("standalone", next(iter(standalone.values())).parent / "fmus"),
                           ("normal", next(iter(fmus.values())).parent)):
        ssp = tmp_path / f"{label}.ssp"
        done = subprocess.run([sys.executable, "-m", "uvms_cosim", "export-ssp",
                               str(REPO / "scenarios" / "paper-nn.toml"), "--fmu-dir",
                               str(fmu_dir), "--out", str(ssp)],
                              capture_output=True, text=True, timeout=300)
        assert done.returncode == 0, done.stderr
        with zipfile.ZipFile(ssp) as z:
            packed = {Path(n).name: z.getinfo(n).file_size for n in z.namelist()
                      if n.endswith(".fmu")}
        assert packed["NNController.fmu"] == (fmu_dir / "NNController.fmu").stat().st_size
        done = subprocess.run([sys.executable, "-m", "uvms_cosim.export.libcosim_run",
                               str(ssp), "--stop", "1", "--out", str(tmp_path / label)],
                              capture_output=True, text=True, timeout=600)
        assert done.returncode == 0, done.stderr
        results[label] = (tmp_path / label).read_bytes()
    assert results["standalone"] == results["normal"]
    assert len(results["normal"].splitlines()) == 1002


CTYPES_HOST = r"""
import ctypes, os, sys, threading
# Runs each FMU given as LIBRARY GUID RESOURCES VR=VALUE,... OUT_VR,... in turn in this
# process (1 s at 1 ms); prints "fmu K" and "time,outputs" rows. HOP=1: each step on a
# new thread of this process. DELETE_FIRST=1: the first FMU's unzipped folder is
# deleted once it is freed, as hosts that unzip an FMU per run do.
D = ctypes.c_double
Logger = ctypes.CFUNCTYPE(None, ctypes.c_void_p, ctypes.c_char_p, ctypes.c_int,
                          ctypes.c_char_p, ctypes.c_char_p, ctypes.c_char_p)
logger = Logger(lambda env, name, status, category, form, text:
                print(f"[{status}] {text.decode()}", file=sys.stderr))
class Callbacks(ctypes.Structure):
    _fields_ = [("logger", Logger), ("allocate", ctypes.c_void_p), ("free", ctypes.c_void_p),
                ("step", ctypes.c_void_p), ("environment", ctypes.c_void_p)]
callbacks = Callbacks(logger, None, None, None, None)
args = sys.argv[1:]
for k in range(len(args) // 5):
    library, guid, resources, settings, outputs = args[5 * k:5 * k + 5]
    fmu = ctypes.CDLL(library)
    fmu.fmi2Instantiate.restype = ctypes.c_void_p
    fmu.fmi2SetupExperiment.argtypes = [ctypes.c_void_p, ctypes.c_int, D, D, ctypes.c_int, D]
    fmu.fmi2DoStep.argtypes = [ctypes.c_void_p, D, D, ctypes.c_int]
    c = ctypes.c_void_p(fmu.fmi2Instantiate(b"py", 1, guid.encode(), resources.encode(),
                                            ctypes.byref(callbacks), 0, 1))
    assert c.value, "fmi2Instantiate returned NULL"
    assert fmu.fmi2SetupExperiment(c, 0, 0.0, 0.0, 1, 1.0) == 0
    assert fmu.fmi2EnterInitializationMode(c) == 0
    for item in settings.split(","):
        vr, value = item.split("=")
        assert fmu.fmi2SetReal(c, (ctypes.c_uint * 1)(int(vr)), 1, (D * 1)(float(value))) == 0
    assert fmu.fmi2ExitInitializationMode(c) == 0
    vrs = [int(x) for x in outputs.split(",")]
    refs, values = (ctypes.c_uint * len(vrs))(*vrs), (D * len(vrs))()
    print(f"fmu {k}")
    def row(t):
        assert fmu.fmi2GetReal(c, refs, len(vrs), values) == 0
        print(",".join(repr(x) for x in (t, *values)))
    def step(s):
        assert fmu.fmi2DoStep(c, s * 1e-3, 1e-3, 1) == 0
        row((s + 1) * 1e-3)
    row(0.0)
    for s in range(1000):
        if os.environ.get("HOP"):
            thread = threading.Thread(target=step, args=(s,))
            thread.start()
            thread.join()
        else:
            step(s)
    assert fmu.fmi2Terminate(c) == 0
    fmu.fmi2FreeInstance(c)
    if k == 0 and os.environ.get("DELETE_FIRST"):
        import shutil
        shutil.rmtree(os.path.dirname(os.path.dirname(os.path.dirname(library))))
"""


def ctypes_arguments(fmu_dir: Path, name: str) -> list[str]:
    """The CTYPES_HOST arguments of one FMU: the C host's inputs and outputs."""
    library, uri, guid, *rest = host_arguments(fmu_dir, name)
    settings = [rest[k + 1] for k in range(len(rest)) if rest[k] == "-r"]
    return [library, guid, uri, ",".join(settings), rest[rest.index("-o") + 1]]


def newer_pythons() -> list[Path]:
    found = [*Path.home().glob(".pyenv/versions/3.1*/bin/python3.1*"),
             *Path("/usr/bin").glob("python3.1*")]
    newer = set()
    for p in found:
        minor = p.name[len("python3."):]
        if minor.isdigit() and int(minor) > sys.version_info.minor:
            newer.add(p)
    return sorted(newer)


@pytest.mark.parametrize("hop", [False, True], ids=["one-thread", "thread-per-step"])
@pytest.mark.parametrize("python", newer_pythons(), ids=lambda p: p.name)
def test_python_host_of_another_version_runs_standalone_fmus(standalone, tmp_path, python,
                                                             hop):
    """A host of another Python version: the bundled runtime runs in a link-map namespace
    of its own, which the next FMUs find again (a second copy of the same FMU, as a
    host that unzips an FMU per run has, and another FMU), even after the folder of
    the FMU that started it is gone; the outputs are those of the build's Python."""

    runs = {}
    for host in (python, Path(sys.executable)):
        first = packed_copy(standalone["PDController"], tmp_path / host.name / "PDController")
        fmus = [(first, "PDController"), (standalone["PDController"], "PDController"),
                (standalone["NNController"], "NNController")]
        arguments = [a for fmu, name in fmus for a in ctypes_arguments(fmu, name)]
        env = {"PATH": "/usr/bin:/bin", "DELETE_FIRST": "1", **({"HOP": "1"} if hop else {})}
        done = subprocess.run([str(host), "-I", "-c", CTYPES_HOST, *arguments],
                              capture_output=True, text=True, timeout=600, env=env)
        assert done.returncode == 0, done.stderr
        assert not first.exists()
        runs[host] = done
    other, own = runs[python], runs[Path(sys.executable)]
    assert other.stdout == own.stdout
    assert other.stdout.count("\n") == 3 * 1002
    version = subprocess.run([str(python), "-c", "import platform; "
                              "print(platform.python_version())"],
                             capture_output=True, text=True, check=True).stdout.strip()
    ours = ".".join(map(str, sys.version_info[:3]))
    home = (tmp_path / python.name / "PDController" / "binaries" / "linux64" / ".." / ".."
            / "resources" / runtime.RUNTIME_DIR)
    origins = [line for line in other.stderr.splitlines() if " runs on " in line]
    assert origins == [
        f"[0] fmi2Instantiate: instance 'py' runs on Python {ours} started from {home} "
        f"(unpacked from its archive now), in a link-map namespace of its own (the host "
        f"runs Python {version})",
        *[f"[0] fmi2Instantiate: instance 'py' runs on the Python {ours} another FMU "
          f"started in a link-map namespace of its own (the host runs Python {version})"] * 2]


def test_validate_passes_on_the_standalone_fmus(standalone):
    fmu_dir = next(iter(standalone.values())).parent / "fmus"
    done = subprocess.run([sys.executable, "-m", "uvms_cosim", "validate", "--fmu-dir",
                           str(fmu_dir)], capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, done.stdout + done.stderr
    assert "6 FMU(s): 107 checks passed, 0 failed" in done.stdout
