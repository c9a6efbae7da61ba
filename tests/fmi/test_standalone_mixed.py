"""Standalone FMI 2.0 and FMI 3.0 FMUs in one plain C process without Python, as a
master that speaks both standards runs them (tests/c_host/mixed.c): the first one
instantiated starts the runtime it carries, the others run on that interpreter; each
gives the outputs of its run alone, and the paper loop across the two standards gives
that of each standard's own loop."""

from __future__ import annotations

import io
import json
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest
from test_fmi3_c_host import _size, _token, _vr, compile_host3
from test_standalone import (
    GUARD_DIR,
    HOST_SOURCE,
    _references,
    compile_host,
    host_arguments,
    needs_namespace,
    newer_pythons,
    packed_copy,
    paper_wiring,
    paper_with_pd,
    run_without_python,
)
from test_standalone3 import PD_GAINS, STEPS, H, _inputs, _outputs

from uvms_cosim.fmi import runtime

pytestmark = [pytest.mark.fmi, pytest.mark.slow]

VERSION = ".".join(map(str, sys.version_info[:3]))
PLATFORM = {2: "linux64", 3: "x86_64-linux"}
CALL = {2: "fmi2Instantiate", 3: "fmi3InstantiateCoSimulation"}


@pytest.fixture(scope="module")
def mixed(tmp_path_factory) -> Path:
    """tests/c_host/mixed.c compiled, outside the Python installations the tests hide."""
    from uvms_cosim.fmi.guard3.build import fmi3_header_dir

    out = tmp_path_factory.mktemp("mixed") / "mixed"
    subprocess.run(["gcc", "-std=gnu11", "-O2", "-Wall", "-Wextra", "-Werror",
                    f"-I{GUARD_DIR}", f"-I{fmi3_header_dir()}",
                    str(HOST_SOURCE.with_name("mixed.c")), "-o", str(out), "-ldl", "-lm"],
                   check=True, capture_output=True, text=True)
    return out


@pytest.fixture(scope="module")
def loops(tmp_path_factory) -> dict[int, Path]:
    """The single-standard loops, tests/c_host/loop.c and loop3.c, compiled: {version:
    program}."""
    out = tmp_path_factory.mktemp("loops")
    return {2: compile_host(HOST_SOURCE.with_name("loop.c"), out / "loop"),
            3: compile_host3(out / "loop3", HOST_SOURCE.with_name("loop3.c"))}


def _wiring(version: int, instance: str, fmu: Path, name: str) -> list[str]:
    """The wiring of loop.c (``version`` 2) or loop3.c (3) that runs FMU `name`
    (unzipped in `fmu`) as `instance` alone: every Real or Float64 input set to a
    non-zero value, every output recorded."""
    if version == 2:
        library, uri, guid, *options = host_arguments(fmu, name)
        lines = [f"fmu {instance} {library} {uri} {guid}"]
        lines += [f"set {instance} {options[k + 1].replace('=', ' ')}"
                  for k in range(len(options)) if options[k] == "-r"]
        return lines + [f"record {instance} {vr}"
                        for vr in options[options.index("-o") + 1].split(",")]
    lines = [f"fmu {instance} {fmu / 'binaries' / PLATFORM[3] / f'{name}.so'} "
             f"{fmu / 'resources'}/ {_token(fmu)}"]
    lines += [f"set {instance} {_vr(name, v)} " + " ".join(map(repr, values))
              for v, values in _inputs(name).items()]
    return lines + [f"record {instance} {_vr(name, v)} {_size(name, v)}"
                    for v in _outputs(name)]


def _mixed_wiring(version: int, lines: list[str]) -> list[str]:
    """The lines of :func:`_wiring` as mixed.c reads them: the fmu statement says its
    standard, and a record of FMI 2.0 counts its one value."""
    fmu, *rest = lines
    return [f"fmu{version}{fmu[len('fmu'):]}",
            *(f"{line} 1" if version == 2 and line.startswith("record ") else line
              for line in rest)]


def _run(command: list[str], wiring: list[str], folder: Path) -> subprocess.CompletedProcess:
    """`command` on `wiring` (written into `folder`) for 0.3 s at 1 ms, with every Python
    installation hidden."""
    folder.mkdir(parents=True, exist_ok=True)
    (folder / "wiring.txt").write_text("\n".join(wiring) + "\n")
    return run_without_python([command[0], str(folder / "wiring.txt"), repr(H),
                               repr(STEPS * H), *command[1:]])


def _runtime_unpacked(fmu: Path) -> bool:
    return (fmu / "resources" / runtime.RUNTIME_DIR).is_dir()


PAIRS = {
    "PD-2.0-then-NN-3.0": ((2, "PDController"), (3, "NNController")),
    "NN-3.0-then-PD-2.0": ((3, "NNController"), (2, "PDController")),
    "NN-2.0-then-NN-3.0": ((2, "NNController"), (3, "NNController")),
    "NN-3.0-then-NN-2.0": ((3, "NNController"), (2, "NNController")),
}
"""Which standalone FMUs run together, in their order of instantiation: two models, and
one model in both standards (two copies of its Python model in one interpreter)."""


@needs_namespace
@pytest.mark.parametrize("pair", list(PAIRS))
def test_fmi2_and_fmi3_standalone_fmus_share_one_c_process_without_python(
        standalone, standalone3, mixed, loops, tmp_path, pair):
    """Instantiated in this order (logging on), each still packed as a host unzips
    it: the first starts the Python runtime it carries, unpacked from its archive; the
    second runs on that interpreter and leaves its own archive packed; every output of
    each, step by step, is that of its run alone in loop.c or loop3.c, bit for bit."""
    built = {2: standalone, 3: standalone3}
    fmus = [(version, f"{name}{version}",
             packed_copy(built[version][name], tmp_path / f"{name}{version}"), name)
            for version, name in PAIRS[pair]]
    wirings = [(version, _wiring(version, instance, fmu, name))
               for version, instance, fmu, name in fmus]
    together = [_mixed_wiring(version, lines) for version, lines in wirings]
    # Both instantiated before any set or record of either.
    done = _run([str(mixed), "-l"], [lines[0] for lines in together]
                + [line for lines in together for line in lines[1:]], tmp_path / "mixed")
    assert done.returncode == 0, done.stderr

    (version, instance, fmu, _), (other_version, other, other_fmu, _) = fmus
    home = fmu / "binaries" / PLATFORM[version] / ".." / ".." / "resources" / runtime.RUNTIME_DIR
    assert done.stderr.splitlines() == [
        "no python",
        f"[OK] {instance} (logAll): {CALL[version]}: instance '{instance}' runs on Python "
        f"{VERSION} started from {home} (unpacked from its archive now)",
        f"[OK] {other} (logAll): {CALL[other_version]}: instance '{other}' runs on the "
        f"Python {VERSION} already running in this process"]
    assert (_runtime_unpacked(fmu), _runtime_unpacked(other_fmu)) == (True, False)

    alone = []
    for version, lines in wirings:
        single = _run([str(loops[version])], lines, tmp_path / f"alone{version}")
        assert (single.returncode, single.stderr) == (0, "no python\n"), single.stderr
        alone.append([row.split(",") for row in single.stdout.splitlines()])
    rows = [row.split(",") for row in done.stdout.splitlines()]
    assert len(rows) == STEPS + 1 and float(rows[-1][0]) == STEPS * H
    assert [row[0] for row in rows] == [row[0] for row in alone[0]] == [
        row[0] for row in alone[1]]
    width = len(alone[0][0]) - 1
    assert [row[1:1 + width] for row in rows] == [row[1:] for row in alone[0]]
    assert [row[1 + width:] for row in rows] == [row[1:] for row in alone[1]]
    # Each answered its inputs, and the NN controller's adaptation moves its outputs.
    for run in alone:
        assert any(float(x) != 0.0 for x in run[-1][1:])
    assert len({tuple(row[1:]) for row in rows}) == STEPS + 1


def _values_at(model: str, variable: str, version: int) -> tuple[int, int]:
    """The value reference and number of values of `variable` of `model` in mixed.c's
    wiring: FMI 3.0, the variable's own; FMI 2.0, its first element's, the others
    following it."""
    references = _references(model, variable, version)
    if version == 3:
        (vr, names), = references
        return vr, len(names)
    first = references[0][0]
    assert [vr for vr, _ in references] == list(range(first, first + len(references)))
    return first, len(references)


RECORDED = (("plant", "q"), ("traj", "q_d"), ("ctrl", "u_e"), ("pd", "u_e"))
"""The signals that :func:`paper_wiring` records, in its order."""


def _mixed_paper_wiring(standards: dict[str, int], fmus: dict[int, dict[str, Path]],
                        scenario: dict) -> list[str]:
    """mixed.c's wiring of the loop of `scenario`, each instance of the standard
    `standards` gives it (its FMU in ``fmus[standard]``), connected across the
    standards value reference to value reference."""
    models = {instance: spec["fmu"] for instance, spec in scenario["components"].items()}
    lines = []
    for instance, model in models.items():
        version, fmu = standards[instance], fmus[standards[instance]][model]
        if version == 2:
            library, uri, guid = host_arguments(fmu, model)[:3]
            lines.append(f"fmu2 {instance} {library} {uri} {guid}")
        else:
            lines.append(f"fmu3 {instance} {fmu / 'binaries' / PLATFORM[3] / f'{model}.so'} "
                         f"{fmu / 'resources'}/ {_token(fmu)}")

    def at(instance: str, variable: str) -> tuple[str, int]:
        vr, n = _values_at(models[instance], variable, standards[instance])
        return f"{instance} {vr}", n

    for instance, spec in scenario["components"].items():
        for variable, value in spec.get("parameters", {}).items():
            values = value if isinstance(value, list) else [value]
            where, n = at(instance, variable)
            assert n == len(values)
            lines.append(f"set {where} " + " ".join(map(repr, values)))
    for source, target in scenario["connections"]:
        (where_from, n), (where_to, m) = at(*source.split(".")), at(*target.split("."))
        assert n == m
        lines.append(f"connect {where_from} {where_to} {n}")
    for instance, variable in RECORDED:
        where, n = at(instance, variable)
        lines.append(f"record {where} {n}")
    return lines


STANDARDS = {
    "plant-2.0": {"plant": 2, "traj": 3, "ctrl": 3, "pd": 2},
    "plant-3.0": {"plant": 3, "traj": 2, "ctrl": 2, "pd": 3},
}
"""Which standard each instance of the paper loop runs in; the plant is instantiated
first."""


@needs_namespace
@pytest.mark.parametrize("standards", list(STANDARDS))
def test_paper_loop_across_the_two_standards_equals_each_standard_alone(
        standalone, standalone3, mixed, loops, tmp_path, standards):
    """The paper NN loop with a PD controller beside it, two FMUs of each standard
    connected to each other, in one C process without Python: the plant, first,
    starts its runtime and the three others run on it; the results are those of the
    same loop of FMI 2.0 FMUs in loop.c and of FMI 3.0 FMUs in loop3.c, bit for bit."""
    scenario = paper_with_pd(PD_GAINS)
    chosen = STANDARDS[standards]
    built = {2: standalone, 3: standalone3}
    packed = {version: {} for version in built}
    for instance, spec in scenario["components"].items():
        model, version = spec["fmu"], chosen[instance]
        packed[version][model] = packed_copy(built[version][model],
                                             tmp_path / "packed" / f"{model}{version}")
    done = _run([str(mixed), "-l"], _mixed_paper_wiring(chosen, packed, scenario),
                tmp_path / "mixed")
    assert done.returncode == 0, done.stderr

    plant = packed[chosen["plant"]]["UvmsArm"]
    home = (plant / "binaries" / PLATFORM[chosen["plant"]] / ".." / ".." / "resources"
            / runtime.RUNTIME_DIR)
    assert done.stderr.splitlines() == [
        "no python",
        f"[OK] plant (logAll): {CALL[chosen['plant']]}: instance 'plant' runs on Python "
        f"{VERSION} started from {home} (unpacked from its archive now)",
        *(f"[OK] {instance} (logAll): {CALL[chosen[instance]]}: instance '{instance}' "
          f"runs on the Python {VERSION} already running in this process"
          for instance in ("traj", "ctrl", "pd"))]
    assert [fmu.name for version in packed for fmu in packed[version].values()
            if _runtime_unpacked(fmu)] == [plant.name]

    for version in built:
        wiring, _ = paper_wiring(built[version], version, scenario)
        alone = _run([str(loops[version])], wiring.splitlines(), tmp_path / f"alone{version}")
        assert (alone.returncode, alone.stderr) == (0, "no python\n"), alone.stderr
        assert done.stdout == alone.stdout, version
    rows = done.stdout.splitlines()
    assert len(rows) == STEPS + 1 and len(rows[-1].split(",")) == 1 + 4 * 3
    # The PD controller beside the loop took its gains and answered.
    assert any(float(x) != 0.0 for x in rows[-1].split(",")[10:])


CTYPES_MIXED = r"""
import ctypes, json, sys
# FMUS: a JSON list, in the order of instantiation, of {"version": 2 or 3, "library",
# "id": the GUID or token, "resources": the URI or path, "sets": [[vr, [values]]],
# "records": [[vr, n]]}; n values at vr of an FMI 2.0 FMU are the Reals vr, vr + 1 ...
# Runs them side by side for STEPS steps of H; prints the rows (the time, then every
# record of each FMU) as one JSON list, the log on stderr.
fmus, h, steps = json.loads(sys.argv[1]), float(sys.argv[2]), int(sys.argv[3])
B, D, I, P, S = ctypes.c_bool, ctypes.c_double, ctypes.c_int, ctypes.c_void_p, ctypes.c_size_t
# The FMI 2.0 message comes as the format "%s" and its one argument.
Log2 = ctypes.CFUNCTYPE(None, P, ctypes.c_char_p, I, ctypes.c_char_p, ctypes.c_char_p,
                        ctypes.c_char_p)
Log3 = ctypes.CFUNCTYPE(None, P, I, ctypes.c_char_p, ctypes.c_char_p)
log2 = Log2(lambda env, name, status, category, form, text: print(f"[{status}] {text.decode()}",
                                                                  file=sys.stderr))
log3 = Log3(lambda env, status, category, text: print(f"[{status}] {text.decode()}",
                                                      file=sys.stderr))
class Callbacks(ctypes.Structure):
    _fields_ = [("logger", Log2), ("allocate", P), ("free", P), ("step", P), ("env", P)]
callbacks = Callbacks(log2, None, None, None, None)

def refs(vr, n, version):
    return (ctypes.c_uint * n)(*range(vr, vr + n)) if version == 2 else (ctypes.c_uint * 1)(vr)

for f in fmus:
    lib = f["lib"] = ctypes.CDLL(f["library"])
    if f["version"] == 2:
        lib.fmi2Instantiate.restype = P
        lib.fmi2SetupExperiment.argtypes = [P, I, D, D, I, D]
        lib.fmi2DoStep.argtypes = [P, D, D, I]
        f["c"] = P(lib.fmi2Instantiate(b"py", 1, f["id"].encode(), f["resources"].encode(),
                                       ctypes.byref(callbacks), 0, 1))
    else:
        lib.fmi3InstantiateCoSimulation.restype = P
        lib.fmi3InstantiateCoSimulation.argtypes = [ctypes.c_char_p] * 3 + [B] * 4 + [
            P, S, P, Log3, P]
        lib.fmi3EnterInitializationMode.argtypes = [P, B, D, D, B, D]
        lib.fmi3DoStep.argtypes = [P, D, D, B, P, P, P, P]
        f["c"] = P(lib.fmi3InstantiateCoSimulation(
            b"py", f["id"].encode(), f["resources"].encode(), False, True, False, False, None,
            0, None, log3, None))
    assert f["c"].value, "the instantiation returned NULL"

def call(f, function, *args):
    assert getattr(f["lib"], function)(f["c"], *args) == 0, function

def values(f, vr, n):
    out = (D * n)()
    if f["version"] == 2:
        call(f, "fmi2GetReal", refs(vr, n, 2), S(n), out)
    else:
        call(f, "fmi3GetFloat64", refs(vr, n, 3), S(1), out, S(n))
    return list(out)

for f in fmus:
    if f["version"] == 2:
        call(f, "fmi2SetupExperiment", 0, 0.0, 0.0, 1, steps * h)
        call(f, "fmi2EnterInitializationMode")
    else:
        call(f, "fmi3EnterInitializationMode", False, 0.0, 0.0, True, steps * h)
for f in fmus:
    for vr, given in f["sets"]:
        n = len(given)
        if f["version"] == 2:
            call(f, "fmi2SetReal", refs(vr, n, 2), S(n), (D * n)(*given))
        else:
            call(f, "fmi3SetFloat64", refs(vr, n, 3), S(1), (D * n)(*given), S(n))
for f in fmus:
    call(f, "fmi2ExitInitializationMode" if f["version"] == 2 else "fmi3ExitInitializationMode")
flags, last = (B * 3)(), D()
rows = []
for k in range(steps + 1):
    rows.append([k * h] + [x for f in fmus for vr, n in f["records"] for x in values(f, vr, n)])
    for f in fmus if k < steps else ():
        if f["version"] == 2:
            call(f, "fmi2DoStep", k * h, h, 1)
        else:
            call(f, "fmi3DoStep", k * h, h, True, ctypes.byref(flags, 0),
                 ctypes.byref(flags, 1), ctypes.byref(flags, 2), ctypes.byref(last))
for f in fmus:
    call(f, "fmi2Terminate" if f["version"] == 2 else "fmi3Terminate")
    (f["lib"].fmi2FreeInstance if f["version"] == 2 else f["lib"].fmi3FreeInstance)(f["c"])
print(json.dumps(rows))
"""


def _ctypes_fmus(wiring: list[str]) -> list[dict]:
    """The FMUS argument of CTYPES_MIXED for the fmu, set and record statements of a
    wiring of mixed.c, their order kept."""
    fmus = {}
    for line in wiring:
        statement, instance, *rest = line.split()
        if statement.startswith("fmu"):
            library, resources, identity = rest
            fmus[instance] = {"version": int(statement[len("fmu"):]), "library": library,
                              "id": identity, "resources": resources, "sets": [],
                              "records": []}
        elif statement == "set":
            fmus[instance]["sets"].append([int(rest[0]), [float(x) for x in rest[1:]]])
        else:
            assert statement == "record", line
            fmus[instance]["records"].append([int(rest[0]), int(rest[1])])
    return list(fmus.values())


@pytest.mark.parametrize("pair", ["PD-2.0-then-NN-3.0", "NN-3.0-then-PD-2.0"])
@pytest.mark.parametrize("python", newer_pythons()[:1], ids=lambda p: p.name)
def test_python_host_of_another_version_runs_fmi2_and_fmi3_standalone_fmus_side_by_side(
        standalone, standalone3, mixed, tmp_path, python, pair):
    """In a host of another Python version, the first FMU loads the runtime it carries
    into a link-map namespace of its own and the FMU of the other standard finds it
    there; in a host of the build's version both share the host's interpreter and
    unpack nothing; the outputs of both hosts, and of the C host, are the same, bit for
    bit."""
    built = {2: standalone, 3: standalone3}
    runs, logs = {}, {}
    for host in (python, Path(sys.executable)):
        fmus = [(version, f"{name}{version}",
                 packed_copy(built[version][name], tmp_path / host.name / f"{name}{version}"),
                 name) for version, name in PAIRS[pair]]
        together = [_mixed_wiring(version, _wiring(version, instance, fmu, name))
                    for version, instance, fmu, name in fmus]
        wiring = [line for lines in together for line in lines]
        done = subprocess.run([str(host), "-I", "-c", CTYPES_MIXED,
                               json.dumps(_ctypes_fmus(wiring)), repr(H), str(STEPS)],
                              capture_output=True, text=True, timeout=300,
                              env={"PATH": "/usr/bin:/bin"})
        assert done.returncode == 0, done.stderr
        runs[host] = json.loads(done.stdout)
        logs[host] = [line for line in done.stderr.splitlines() if " runs on " in line]
        unpacked = [_runtime_unpacked(fmu) for _, _, fmu, _ in fmus]
        assert unpacked == ([True, False] if host == python else [False, False])
    assert runs[python] == runs[Path(sys.executable)]
    c_host = _run([str(mixed)], [lines[0] for lines in together]
                  + [line for lines in together for line in lines[1:]], tmp_path / "c")
    assert c_host.returncode == 0, c_host.stderr
    assert runs[python] == [[float(x) for x in row.split(",")]
                            for row in c_host.stdout.splitlines()]

    version = subprocess.run([str(python), "-c", "import platform; "
                              "print(platform.python_version())"],
                             capture_output=True, text=True, check=True).stdout.strip()
    (first_version, first_name), (second_version, _) = PAIRS[pair]
    home = (tmp_path / python.name / f"{first_name}{first_version}" / "binaries"
            / PLATFORM[first_version] / ".." / ".." / "resources" / runtime.RUNTIME_DIR)
    namespace = f"in a link-map namespace of its own (the host runs Python {version})"
    assert logs[python] == [
        f"[0] {CALL[first_version]}: instance 'py' runs on Python {VERSION} started from "
        f"{home} (unpacked from its archive now), {namespace}",
        f"[0] {CALL[second_version]}: instance 'py' runs on the Python {VERSION} another FMU "
        f"started {namespace}"]
    assert logs[Path(sys.executable)] == [
        f"[0] {CALL[v]}: instance 'py' runs on the Python {VERSION} already running in this "
        "process" for v in (first_version, second_version)]


def _runtime_contents(fmu: Path) -> dict[str, list[str]]:
    """What the runtime packed in the unzipped FMU `fmu` holds: its files, the standard
    library modules in its zip, and the modules it imports as it starts."""
    with zipfile.ZipFile(fmu / "resources" / runtime.PACKED) as packed:
        with zipfile.ZipFile(io.BytesIO(packed.read(runtime.STDLIB_ZIP))) as stdlib:
            modules = stdlib.namelist()
        return {"files": sorted(packed.namelist()), "stdlib": sorted(modules),
                "preload": packed.read(runtime.PRELOAD).decode().split()}


def test_fmi2_and_fmi3_standalone_builds_carry_the_same_runtime(standalone, standalone3):
    """Whichever FMU starts the interpreter, of either standard, the others run on its
    runtime: it must hold what the slaves and pythonfmu or pythonfmu3 of both import."""
    contents = {(version, name): _runtime_contents(fmu)
                for version, built in ((2, standalone), (3, standalone3))
                for name, fmu in built.items()}
    first = contents[(2, "UvmsArm")]
    for key, content in contents.items():
        assert content == first, key


@needs_namespace
def test_mixed_host_refuses_a_bad_wiring_and_names_a_failing_call(standalone, standalone3,
                                                                  mixed, tmp_path):
    for line, why in (("fmu4 x lib res id", "an fmu is fmu2 or fmu3"),
                      ("record nobody 0 1", "no fmu of that name"),
                      ("connect a 0 b", "no statement")):
        done = _run([str(mixed)], [line], tmp_path / "bad")
        assert (done.returncode, done.stdout) == (2, ""), line
        assert done.stderr == f"no python\nmixed: {why} in the wiring line '{line}'\n"

    pd = _wiring(2, "pd", standalone["PDController"], "PDController")
    nn = _wiring(3, "nn", standalone3["NNController"], "NNController")
    token = _token(standalone3["NNController"])
    refused = _mixed_wiring(3, nn)[0].replace(f" {token}", " another-build")
    done = _run([str(mixed)], [_mixed_wiring(2, pd)[0], refused], tmp_path / "token")
    assert (done.returncode, done.stdout) == (1, "")
    assert done.stderr.splitlines() == [
        "no python",
        "[Error] nn (logStatusError): fmi3InstantiateCoSimulation: instance 'nn': "
        f"instantiationToken 'another-build' is not this FMU's '{token}' (another build of "
        "NNController?)",
        "mixed: fmi3InstantiateCoSimulation of nn returned NULL"]
