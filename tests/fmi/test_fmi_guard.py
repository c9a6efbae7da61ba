"""The FMI guard: bad calls return fmi2Error with a message, good runs are unchanged,
and the FMUs run in a plain C host without Python loaded."""

from __future__ import annotations

import csv
import io
import platform
import shutil
import subprocess
import sys
import textwrap
import xml.etree.ElementTree as ET
import zipfile
from ctypes import byref, c_int, c_uint
from dataclasses import replace
from pathlib import Path

import pytest
from fmpy.fmi2 import FMU2Slave, fmi2LastSuccessfulTime

from uvms_cosim.fmi.declarations import Component, Variable
from uvms_cosim.fmi.guard import FORWARD_SUFFIX, install
from uvms_cosim.fmi.guard.build import PYTHON_VERSION
from uvms_cosim.fmi.validate import DISCARD, ERROR, FATAL, OK, Log
from uvms_cosim.fmi.validate import call_status as status

pytestmark = pytest.mark.fmi

REPO = Path(__file__).resolve().parents[2]
GUARD_DIR = REPO / "uvms_cosim" / "fmi" / "guard"
HOST_SOURCE = REPO / "tests" / "c_host" / "host.c"

TOY_SOURCE = textwrap.dedent('''
    import numpy as np
    from pythonfmu import Boolean, Fmi2Causality, Fmi2Slave, Fmi2Variability, Integer, Real
    from pythonfmu.enums import Fmi2Status


    class Toy(Fmi2Slave):
        def __init__(self, **kwargs):
            super().__init__(**kwargs)
            self.u, self.y, self.gain, self.n, self.on, self.count = 0.0, 0.0, 2.0, 3, True, 0
            c, v = Fmi2Causality, Fmi2Variability
            self.register_variable(Real("u", causality=c.input, variability=v.continuous))
            self.register_variable(Real("y", causality=c.output, variability=v.continuous))
            self.register_variable(Real("gain", causality=c.parameter, variability=v.fixed))
            self.register_variable(Integer("n", causality=c.parameter, variability=v.fixed))
            self.register_variable(Boolean("on", causality=c.parameter, variability=v.fixed))
            self.register_variable(Integer("count", causality=c.output, variability=v.discrete))

        def enter_initialization_mode(self):
            self.log("entering initialization")

        def exit_initialization_mode(self):
            if self.gain < 0:
                self.log(f"gain = {self.gain} must be >= 0", Fmi2Status.error)
                raise ValueError("gain must be >= 0")

        def do_step(self, t, dt):
            if self.u > 1e3:
                self.log(f"u = {self.u} is out of range", Fmi2Status.error)
                raise RuntimeError("u out of range")
            if self.u < -1e3:
                return False
            k = self.gain * (self.n if self.on else 1)
            self.y = float(np.exp(-dt) * self.y + (1 - np.exp(-dt)) * k * self.u)
            self.count += 1
            return True
''')

TOY = Component("Toy", "first-order lag y' = gain n u - y", (
    Variable("u", "Real", "input", "", "input", 0.0),
    Variable("y", "Real", "output", "", "output"),
    Variable("gain", "Real", "parameter", "", "gain", 2.0),
    Variable("n", "Integer", "parameter", "", "multiplier", 3),
    Variable("on", "Boolean", "parameter", "", "multiplier on", True),
    Variable("count", "Integer", "output", "", "steps done"),
))
U, Y, GAIN, N, ON, COUNT = range(6)


def guid_of(fmu_dir: Path) -> str:
    return ET.parse(fmu_dir / "modelDescription.xml").getroot().get("guid")


@pytest.fixture(scope="module")
def toy_plain(tmp_path_factory) -> Path:
    """The toy FMU as pythonfmu builds it, unzipped."""
    work = tmp_path_factory.mktemp("toy")
    script = work / "toy_slave.py"
    script.write_text(TOY_SOURCE)
    subprocess.run([sys.executable, "-m", "pythonfmu", "build", "-f", str(script), "-d",
                    str(work)], check=True, capture_output=True)
    plain = work / "plain"
    with zipfile.ZipFile(work / "Toy.fmu") as z:
        z.extractall(plain)
    return plain


@pytest.fixture(scope="module")
def toy(toy_plain, tmp_path_factory) -> Path:
    """The toy FMU with the guard installed."""
    guarded = tmp_path_factory.mktemp("toy_guarded") / "Toy"
    shutil.copytree(toy_plain, guarded)
    install(guarded, TOY, guid_of(guarded))
    return guarded


def open_fmu(fmu_dir: Path, stage: str = "step", *, guid: str | None = None,
             name: str = "toy", logging_on: bool = False,
             model: str = "Toy") -> tuple[FMU2Slave, Log]:
    """Instantiate and bring to `stage`: instantiated, setup, initialization or step."""
    log = Log()
    slave = FMU2Slave(guid=guid or guid_of(fmu_dir), unzipDirectory=str(fmu_dir),
                      modelIdentifier=model, instanceName=name)
    slave.instantiate(callbacks=log.callbacks, loggingOn=logging_on)
    if stage in ("setup", "initialization", "step"):
        slave.setupExperiment(startTime=0.0)
    if stage in ("initialization", "step"):
        slave.enterInitializationMode()
    if stage == "step":
        slave.exitInitializationMode()
    return slave, log


def errors(log: Log) -> list[str]:
    return [m[3] for m in log.messages if m[1] == ERROR]


# -- bad calls: fmi2Error and a message naming the variable and what is allowed -------

def _set_boolean_raw(s: FMU2Slave, vr: int, value: int) -> None:
    s.fmi2SetBoolean(s.component, (c_uint * 1)(vr), 1, (c_int * 1)(value))


BAD_CALLS = {
    "doStep before initialization": (
        "setup", lambda s: s.doStep(0.0, 0.1),
        "fmi2DoStep is not allowed in state instantiated; it is allowed in: stepComplete"),
    "doStep in initialization mode": (
        "initialization", lambda s: s.doStep(0.0, 0.1),
        "fmi2DoStep is not allowed in state initializationMode; it is allowed in: "
        "stepComplete"),
    "zero step": (
        "step", lambda s: s.doStep(0.0, 0.0),
        "fmi2DoStep: communicationStepSize must be finite and > 0, got 0"),
    "negative step": (
        "step", lambda s: s.doStep(0.0, -0.1),
        "fmi2DoStep: communicationStepSize must be finite and > 0, got -0.1"),
    "communication point ahead": (
        "step", lambda s: s.doStep(0.5, 0.1),
        "fmi2DoStep: currentCommunicationPoint 0.5 is not the current time 0 of instance "
        "'toy' (the start time, advanced by each completed step)"),
    "communication point repeated": (
        "step", lambda s: (s.doStep(0.0, 0.1), s.doStep(0.0, 0.1)),
        "fmi2DoStep: currentCommunicationPoint 0 is not the current time "
        "0.10000000000000001 of instance 'toy' (the start time, advanced by each "
        "completed step)"),
    "set an output": (
        "step", lambda s: s.setReal([Y], [1.0]),
        "fmi2SetReal: 'y' (value reference 1) is an output; only inputs (from "
        "instantiation until fmi2Terminate) and parameters (before "
        "fmi2ExitInitializationMode) can be set"),
    "set an output before initialization": (
        "instantiated", lambda s: s.setInteger([COUNT], [4]),
        "fmi2SetInteger: 'count' (value reference 5) is an output; only inputs (from "
        "instantiation until fmi2Terminate) and parameters (before "
        "fmi2ExitInitializationMode) can be set"),
    "set a parameter after initialization": (
        "step", lambda s: s.setReal([GAIN], [1.0]),
        "fmi2SetReal: 'gain' (value reference 2) is a fixed parameter; it can be set only "
        "in states instantiated and initializationMode, not in stepComplete"),
    "unknown value reference": (
        "step", lambda s: s.setReal([99], [1.0]),
        "fmi2SetReal: unknown value reference 99; this FMU has value references 0 to 5"),
    "get unknown value reference": (
        "step", lambda s: s.getReal([6]),
        "fmi2GetReal: unknown value reference 6; this FMU has value references 0 to 5"),
    "NaN input": (
        "step", lambda s: s.setReal([U], [float("nan")]),
        "fmi2SetReal: value nan for 'u' (value reference 0) is not finite; only finite Real "
        "values are accepted"),
    "infinite parameter": (
        "initialization", lambda s: s.setReal([GAIN], [float("-inf")]),
        "fmi2SetReal: value -inf for 'gain' (value reference 2) is not finite; only finite "
        "Real values are accepted"),
    "Integer set as Real": (
        "initialization", lambda s: s.setReal([N], [2.0]),
        "fmi2SetReal: 'n' (value reference 3) is of type Integer; use "
        "fmi2GetInteger/fmi2SetInteger"),
    "Real read as Integer": (
        "step", lambda s: s.getInteger([Y]),
        "fmi2GetInteger: 'y' (value reference 1) is of type Real; use "
        "fmi2GetReal/fmi2SetReal"),
    "Boolean neither true nor false": (
        "initialization", lambda s: _set_boolean_raw(s, ON, 7),
        "fmi2SetBoolean: value 7 for 'on' (value reference 4) is neither fmi2True (1) nor "
        "fmi2False (0)"),
    "get before initialization": (
        "instantiated", lambda s: s.getReal([Y]),
        "fmi2GetReal is not allowed in state instantiated; it is allowed in: "
        "initializationMode, stepComplete, stepFailed, terminated, error"),
    "initialization without setupExperiment": (
        "instantiated", lambda s: s.enterInitializationMode(),
        "fmi2EnterInitializationMode: fmi2SetupExperiment must be called first (state "
        "instantiated)"),
    "setupExperiment after initialization": (
        "step", lambda s: s.setupExperiment(startTime=0.0),
        "fmi2SetupExperiment is not allowed in state stepComplete; it is allowed in: "
        "instantiated"),
    "exitInitializationMode twice": (
        "step", lambda s: s.exitInitializationMode(),
        "fmi2ExitInitializationMode is not allowed in state stepComplete; it is allowed in: "
        "initializationMode"),
    "doStep after terminate": (
        "step", lambda s: (s.terminate(), s.doStep(0.0, 0.1)),
        "fmi2DoStep is not allowed in state terminated; it is allowed in: stepComplete"),
    "set an input after terminate": (
        "step", lambda s: (s.terminate(), s.setReal([U], [1.0])),
        "fmi2SetReal is not allowed in state terminated; it is allowed in: instantiated, "
        "initializationMode, stepComplete"),
    "step past stopTime": (
        "instantiated", lambda s: (s.setupExperiment(startTime=0.0, stopTime=0.15),
                                   s.enterInitializationMode(), s.exitInitializationMode(),
                                   s.doStep(0.0, 0.1), s.doStep(0.1, 0.1)),
        "fmi2DoStep: the step from 0.10000000000000001 by 0.10000000000000001 passes the "
        "stopTime 0.14999999999999999 given to fmi2SetupExperiment"),
    "stopTime before startTime": (
        "instantiated", lambda s: s.setupExperiment(startTime=1.0, stopTime=0.5),
        "fmi2SetupExperiment: stopTime 0.5 must be finite and not before startTime 1"),
    "unknown log category": (
        "step", lambda s: s.setDebugLogging(True, ["logEverything"]),
        "fmi2SetDebugLogging: unknown log category 'logEverything'; the categories of this "
        "FMU are: logStatusWarning, logStatusDiscard, logStatusError, logStatusFatal, logAll"),
    "FMU state not supported": (
        "step", lambda s: s.getFMUstate(),
        "fmi2GetFMUstate is not supported by this FMU (canGetAndSetFMUstate is false in "
        "modelDescription.xml)"),
    "call after an error": (
        "step", lambda s: (status(s.setReal, [Y], [1.0]), s.doStep(0.0, 0.1)),
        "fmi2DoStep is not allowed in state error (after an earlier fmi2Error); it is "
        "allowed in: stepComplete"),
}


@pytest.mark.parametrize("case", list(BAD_CALLS))
def test_bad_call_returns_error_and_says_why(toy, case):
    stage, call, message = BAD_CALLS[case]
    slave, log = open_fmu(toy, stage)
    assert status(call, slave) == ERROR
    assert errors(log)[-1] == message
    assert all(m[0] == "toy" for m in log.messages)
    slave.freeInstance()


def test_unguarded_pythonfmu_accepts_the_same_calls(toy_plain):
    """The reason for the guard: pythonfmu alone answers fmi2OK to bad calls."""
    slave, _ = open_fmu(toy_plain, "setup")
    assert status(slave.doStep, 0.0, 0.1) == OK
    slave.freeInstance()
    slave, _ = open_fmu(toy_plain)
    assert status(slave.setReal, [Y], [1.0]) == OK
    assert status(slave.doStep, 5.0, 0.0) == OK
    slave.freeInstance()


def test_wrong_guid_is_refused(toy):
    log = Log()
    slave = FMU2Slave(guid="not-the-guid", unzipDirectory=str(toy), modelIdentifier="Toy",
                      instanceName="ctrl")
    with pytest.raises(Exception, match="Failed to instantiate"):
        slave.instantiate(callbacks=log.callbacks)
    assert log.messages == [(
        "ctrl", ERROR, "logStatusError",
        f"fmi2Instantiate: instance 'ctrl': fmuGUID 'not-the-guid' does not match this "
        f"FMU's GUID '{guid_of(toy)}' (modelDescription.xml of model Toy)")]
    slave.freeLibrary()


def test_model_exchange_is_refused(toy):
    log = Log()
    slave = FMU2Slave(guid=guid_of(toy), unzipDirectory=str(toy), modelIdentifier="Toy",
                      instanceName="me")
    component = slave.fmi2Instantiate(b"me", 0, guid_of(toy).encode(),
                                      (toy / "resources").as_uri().encode(),
                                      byref(log.callbacks), 0, 0)
    assert component is None
    assert log.texts == ["fmi2Instantiate: instance 'me': fmuType 0 is not supported; this "
                         "FMU provides only fmi2CoSimulation (1)"]
    slave.freeLibrary()


def test_python_failure_in_initialization_is_an_error_and_freeable(toy):
    slave, log = open_fmu(toy, "initialization", logging_on=False)
    slave.setReal([GAIN], [-1.0])
    assert status(slave.exitInitializationMode) == ERROR
    # The slave's own message comes through even with logging off, as an error.
    assert ("toy", ERROR, "logStatusError", "gain = -1.0 must be >= 0") in log.messages
    assert log.texts[-1] == ("fmi2ExitInitializationMode failed in the Python model (see the "
                             "messages before this one); the instance can now only be reset "
                             "or freed")
    assert FATAL not in [m[1] for m in log.messages]
    assert status(slave.getReal, [Y]) == ERROR
    assert log.texts[-1] == ("fmi2GetReal: the Python model failed earlier, so only "
                             "fmi2Reset and fmi2FreeInstance are possible")
    slave.freeInstance()


def test_python_failure_in_step_then_reset_runs_again(toy):
    slave, log = open_fmu(toy)
    slave.setReal([U], [1.0])
    slave.doStep(0.0, 0.1)
    first = slave.getReal([Y])
    slave.setReal([U], [5e3])
    assert status(slave.doStep, 0.1, 0.1) == ERROR
    assert "u = 5000.0 is out of range" in errors(log)
    slave.reset()  # a new Python object replaces the failed one
    assert status(slave.doStep, 0.0, 0.1) == ERROR
    assert errors(log)[-1] == ("fmi2DoStep is not allowed in state instantiated; it is "
                               "allowed in: stepComplete")
    slave.reset()
    slave.setupExperiment(startTime=0.0)
    slave.enterInitializationMode()
    slave.exitInitializationMode()
    slave.setReal([U], [1.0])
    slave.doStep(0.0, 0.1)
    assert slave.getReal([Y]) == first
    assert slave.getInteger([COUNT]) == [1]
    slave.terminate()
    slave.freeInstance()


def test_reset_returns_to_instantiated_and_restarts_time(toy):
    slave, _ = open_fmu(toy)
    slave.setReal([U], [1.0])
    for k in range(3):
        slave.doStep(k * 0.1, 0.1)
    slave.reset()
    slave.setupExperiment(startTime=2.0)
    slave.enterInitializationMode()
    slave.exitInitializationMode()
    assert slave.getReal([U, Y]) == [0.0, 0.0]  # start values again
    assert status(slave.doStep, 0.3, 0.1) == ERROR
    slave.reset()
    slave.setupExperiment(startTime=2.0)
    slave.enterInitializationMode()
    slave.exitInitializationMode()
    slave.doStep(2.0, 0.1)
    assert slave.getRealStatus(fmi2LastSuccessfulTime) == pytest.approx(2.1, abs=0.0)
    slave.freeInstance()


def test_discarded_step_stops_stepping(toy):
    slave, log = open_fmu(toy)
    slave.doStep(0.0, 0.1)
    slave.setReal([U], [-5e3])
    assert status(slave.doStep, 0.1, 0.1) == DISCARD
    assert slave.getRealStatus(fmi2LastSuccessfulTime) == 0.1
    assert status(slave.doStep, 0.1, 0.1) == ERROR
    assert errors(log)[-1] == ("fmi2DoStep is not allowed in state stepFailed; it is allowed "
                               "in: stepComplete")
    slave.freeInstance()
    slave, _ = open_fmu(toy)
    slave.setReal([U], [-5e3])
    assert status(slave.doStep, 0.0, 0.1) == DISCARD
    slave.terminate()
    slave.freeInstance()


def test_debug_logging_filters_only_ok_messages(toy):
    slave, log = open_fmu(toy, "step", logging_on=False)
    assert "entering initialization" not in log.texts
    slave.freeInstance()
    slave, log = open_fmu(toy, "step", logging_on=True)
    assert ("toy", OK, "logAll", "entering initialization") in log.messages
    slave.freeInstance()


def test_communication_point_within_tolerance_is_accepted(toy):
    slave, _ = open_fmu(toy)
    t = 0.0
    for _ in range(10):
        slave.doStep(t, 0.1)
        t += 0.1
    slave.doStep(1.0 + 1e-12, 0.1)  # 10 * 0.1 summed is not 1.0; the host's 1.0 is fine
    slave.freeInstance()


def test_plain_resource_path_and_percent_encoding(toy, tmp_path):
    spaced = tmp_path / "with space" / "Toy"
    shutil.copytree(toy, spaced)
    log = Log()
    slave = FMU2Slave(guid=guid_of(spaced), unzipDirectory=str(spaced), modelIdentifier="Toy",
                      instanceName="s")
    for location in ((spaced / "resources").as_uri(), str(spaced / "resources")):
        component = slave.fmi2Instantiate(b"s", 1, guid_of(spaced).encode(),
                                          location.encode(), byref(log.callbacks), 0, 0)
        assert component is not None, log.texts
        slave.fmi2FreeInstance(component)
    component = slave.fmi2Instantiate(b"s", 1, guid_of(spaced).encode(), b"file:///nowhere",
                                      byref(log.callbacks), 0, 0)
    assert component is None
    assert log.texts[-1].startswith("fmi2Instantiate: instance 's': fmuResourceLocation "
                                    "'file:///nowhere' is not the resources folder")
    slave.freeLibrary()


# -- good runs are unaffected ------------------------------------------------------------

def run_fmpy(fmu_dir: Path, settings: dict[int, float], outputs: list[int], step: float = 0.01,
             stop: float = 1.0, model: str = "Toy",
             guid: str | None = None, free: bool = True) -> list[list[float]]:
    """The C host's schedule in fmpy: rows of time and Real outputs."""
    slave, _ = open_fmu(fmu_dir, "initialization", model=model, guid=guid)
    for vr, value in settings.items():
        slave.setReal([vr], [value])
    slave.exitInitializationMode()
    rows = [[0.0, *slave.getReal(outputs)]]
    for k in range(round(stop / step)):
        slave.doStep(k * step, step)
        rows.append([(k + 1) * step, *slave.getReal(outputs)])
    slave.terminate()
    if free:
        slave.freeInstance()
    return rows


def test_guarded_run_equals_unguarded(toy, toy_plain):
    settings = {U: 0.7, GAIN: 1.5}
    assert run_fmpy(toy, settings, [Y, U]) == run_fmpy(toy_plain, settings, [Y, U])


# -- the C host --------------------------------------------------------------------------

@pytest.fixture(scope="module")
def c_host(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("c_host") / "host"
    subprocess.run(["gcc", "-std=gnu11", "-O2", "-Wall", "-Wextra", "-Werror",
                    f"-I{GUARD_DIR}", str(HOST_SOURCE), "-o", str(out), "-ldl", "-lm"],
                   check=True, capture_output=True, text=True)
    return out


def run_c_host(host: Path, fmu_dir: Path, args: list[str], model: str = "Toy",
               env: dict[str, str] | None = None,
               guid: str | None = None) -> subprocess.CompletedProcess:
    library = fmu_dir / "binaries" / "linux64" / f"{model}.so"
    # env -i: nothing of this Python process leaks into the host.
    return subprocess.run(["env", "-i", "PATH=/usr/bin:/bin",
                           *[f"{k}={v}" for k, v in (env or {}).items()],
                           str(host), str(library), (fmu_dir / "resources").as_uri(),
                           guid or guid_of(fmu_dir), *args],
                          capture_output=True, text=True, timeout=120)


def parse_csv(text: str) -> list[list[float]]:
    rows = list(csv.reader(io.StringIO(text)))
    return [[float(x) for x in row] for row in rows[1:]]


def test_c_host_without_python_matches_fmpy(toy, c_host, tmp_path):
    settings_file = tmp_path / "settings.txt"
    settings_file.write_text("# toy settings\nr 0 0.7\nr 2 1.5\n")
    done = run_c_host(c_host, toy, ["-f", str(settings_file), "-o", "1,0"])
    assert done.returncode == 0, done.stderr
    assert parse_csv(done.stdout) == run_fmpy(toy, {U: 0.7, GAIN: 1.5}, [Y, U])


def test_c_host_sets_integer_and_boolean(toy, c_host):
    done = run_c_host(c_host, toy, ["-r", "0=1", "-i", "3=1", "-b", "4=0", "-o", "1",
                                    "-h", "0.5"])
    assert done.returncode == 0, done.stderr
    rows = parse_csv(done.stdout)
    assert rows[-1][0] == 1.0 and 0.0 < rows[-1][1] < 2.0  # gain 2, no multiplier


def test_unguarded_fmu_fails_in_c_host(toy_plain, c_host):
    """pythonfmu issue #202, which the guard fixes."""
    done = run_c_host(c_host, toy_plain, ["-o", "1"])
    assert done.returncode == 1
    assert "undefined symbol" in done.stderr


def test_c_host_bad_guid_and_bad_set(toy, c_host):
    done = run_c_host(c_host, toy, ["-o", "1"], guid="0000")
    assert done.returncode == 1
    assert "fmuGUID '0000' does not match" in done.stderr
    done = run_c_host(c_host, toy, ["-r", "1=2", "-o", "1"])
    assert done.returncode == 1
    assert "'y' (value reference 1) is an output" in done.stderr


def test_c_host_honours_uvms_cosim_pythonpath(toy, c_host, tmp_path):
    """UVMS_COSIM_PYTHONPATH comes first on the embedded interpreter's path."""
    (tmp_path / "numpy").mkdir()
    (tmp_path / "numpy" / "__init__.py").write_text(
        "import sys\nprint('numpy from UVMS_COSIM_PYTHONPATH', file=sys.stderr)\n"
        "raise ImportError('not a real numpy')\n")
    done = run_c_host(c_host, toy, ["-o", "1"], env={"UVMS_COSIM_PYTHONPATH": str(tmp_path)})
    assert done.returncode == 1
    assert "numpy from UVMS_COSIM_PYTHONPATH" in done.stderr
    assert "the Python model could not be created" in done.stderr


# -- the host process is left alone -------------------------------------------------------

def environment(stderr: str, when: str) -> list[str]:
    """The environment the C host printed with -E, ``when`` before or after."""
    prefix = f"env-{when}: "
    return [line[len(prefix):] for line in stderr.splitlines() if line.startswith(prefix)]


@pytest.mark.parametrize("host_python", [False, True], ids=["plain", "host-PYTHONHOME"])
def test_c_host_environment_unchanged_and_its_python_variables_ignored(
        toy, c_host, tmp_path, host_python):
    """Loading, instantiating, running and freeing leaves the environment as it was; a
    PYTHONHOME / PYTHONPATH of the host (here pointing nowhere) does not reach the FMU."""
    env = {"LANG": "C", "UVMS_TEST_MARK": "a=b c"}
    if host_python:
        env |= {"PYTHONHOME": str(tmp_path / "no-python"),
                "PYTHONPATH": str(tmp_path / "no-packages")}
    done = run_c_host(c_host, toy, ["-E", "-r", "0=0.7", "-o", "1"], env=env)
    assert done.returncode == 0, done.stderr
    before = environment(done.stderr, "before")
    assert before == environment(done.stderr, "after")
    assert sorted(before) == sorted(["PATH=/usr/bin:/bin",
                                     *[f"{k}={v}" for k, v in env.items()]])
    assert parse_csv(done.stdout) == run_fmpy(toy, {U: 0.7}, [Y])


def test_c_host_log_says_which_python_runs(toy, c_host):
    done = run_c_host(c_host, toy, ["-l", "-o", "1", "-T", "0.1"])
    assert done.returncode == 0, done.stderr
    assert (f"[OK] host (logAll): fmi2Instantiate: instance 'host' runs on Python "
            f"{platform.python_version()} started from {sys.base_prefix}\n") in done.stderr


def test_python_host_shares_its_interpreter_and_says_so(toy):
    slave, log = open_fmu(toy, "instantiated", logging_on=True)
    assert ("toy", OK, "logAll", f"fmi2Instantiate: instance 'toy' runs on the Python "
            f"{platform.python_version()} already running in this process") in log.messages
    slave.freeInstance()


OTHER_PYTHON_HOST = r"""
import ctypes, sys
library, guid, resources = sys.argv[1:]
fmu = ctypes.CDLL(library)
# The guard logs "%s" and the text as the one variadic argument.
Logger = ctypes.CFUNCTYPE(None, ctypes.c_void_p, ctypes.c_char_p, ctypes.c_int,
                          ctypes.c_char_p, ctypes.c_char_p, ctypes.c_char_p)
messages = []
logger = Logger(lambda env, name, status, category, form, text:
                messages.append(text.decode()))
class Callbacks(ctypes.Structure):
    _fields_ = [("logger", Logger), ("allocate", ctypes.c_void_p),
                ("free", ctypes.c_void_p), ("step", ctypes.c_void_p),
                ("environment", ctypes.c_void_p)]
callbacks = Callbacks(logger, None, None, None, None)
fmu.fmi2Instantiate.restype = ctypes.c_void_p
component = fmu.fmi2Instantiate(b"other", 1, guid.encode(), resources.encode(),
                                ctypes.byref(callbacks), 0, 0)
print(component is None)
print(*messages, sep="\n")
"""


def other_python_versions() -> list[Path]:
    """Interpreters of this machine whose version is not the build's."""
    candidates = [*Path.home().glob(".pyenv/versions/3.1*/bin/python3.1*"),
                  *Path("/usr/bin").glob("python3.1*")]
    return sorted({p for p in candidates if p.name[len("python"):] != PYTHON_VERSION
                   and p.name[len("python"):].replace(".", "").isdigit()})


@pytest.mark.parametrize("python", other_python_versions(), ids=lambda p: p.name)
def test_python_host_of_another_version_is_refused_with_a_message(toy, python):
    library = toy / "binaries" / "linux64" / "Toy.so"
    done = subprocess.run([str(python), "-I", "-c", OTHER_PYTHON_HOST, str(library),
                           guid_of(toy), (toy / "resources").as_uri()],
                          capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr
    version = subprocess.run([str(python), "-c", "import platform; "
                              "print(platform.python_version())"],
                             capture_output=True, text=True, check=True).stdout.strip()
    assert done.stdout.splitlines() == [
        "True", f"fmi2Instantiate: instance 'other': the host process runs Python "
                f"{version}, and this FMU's Python model needs Python {PYTHON_VERSION}"]

def _damaged_home(home: Path) -> Path:
    encodings = home / "lib" / f"python{PYTHON_VERSION}" / "encodings"
    encodings.mkdir(parents=True)
    (encodings / "__init__.py").write_text("raise ImportError('damaged runtime')\n")
    return home


BAD_HOMES = {
    "missing": (lambda home: home,
                "the Python home '{home}' is not a folder"),
    "empty": (lambda home: (home.mkdir(), home)[1],
              f"the Python home '{{home}}' holds no Python {PYTHON_VERSION} standard library "
              f"({{home}}/lib/python{PYTHON_VERSION}/encodings/__init__.py is missing)"),
    "damaged": (_damaged_home,
                "the Python runtime at '{home}' did not start: init_fs_encoding: failed to "
                "get the Python codec of the filesystem encoding"),
}


@pytest.mark.parametrize("case", list(BAD_HOMES))
def test_bad_python_home_gives_null_and_a_message_and_the_host_goes_on(toy, c_host,
                                                                       tmp_path, case):
    make, message = BAD_HOMES[case]
    home = make(tmp_path / "home")
    done = run_c_host(c_host, toy, ["-o", "1"], env={"UVMS_COSIM_PYTHONHOME": str(home)})
    lines = done.stderr.splitlines()
    # The host's own exit code and its own last line: it was not ended by Python.
    assert done.returncode == 1, done.stderr
    assert lines[-1] == "host: fmi2Instantiate returned NULL"
    assert ("[Error] host (logStatusError): fmi2Instantiate: instance 'host': "
            + message.format(home=home)) in lines
    assert "Fatal Python error" not in done.stderr

# -- the built binary --------------------------------------------------------------------

def test_install_is_reproducible(toy_plain, toy, tmp_path):
    again = tmp_path / "Toy"
    shutil.copytree(toy_plain, again)
    install(again, TOY, guid_of(again))
    install(again, TOY, guid_of(again))  # installing twice keeps pythonfmu's library
    lib = Path("binaries") / "linux64"
    assert (again / lib / "Toy.so").read_bytes() == (toy / lib / "Toy.so").read_bytes()
    assert ((again / lib / f"Toy{FORWARD_SUFFIX}.so").read_bytes()
            == (toy_plain / lib / "Toy.so").read_bytes())


@pytest.mark.skipif(shutil.which("readelf") is None, reason="needs binutils")
def test_binary_links_libpython_and_exports_only_fmi(toy):
    library = toy / "binaries" / "linux64" / "Toy.so"
    dynamic = subprocess.run(["readelf", "-d", str(library)], capture_output=True,
                             text=True, check=True).stdout
    assert "Shared library: [libpython3" in dynamic
    assert "runpath" in dynamic.lower() or "rpath" in dynamic.lower()
    symbols = subprocess.run(["readelf", "--dyn-syms", "-W", str(library)],
                             capture_output=True, text=True, check=True).stdout
    defined = {line.split()[-1] for line in symbols.splitlines()
               if " GLOBAL " in line and " UND " not in line}
    assert defined and all(name.startswith("fmi2") for name in defined)
    assert len(defined) == 34


def test_install_refuses_mismatched_declarations(toy_plain, tmp_path):
    fmu = tmp_path / "Toy"
    shutil.copytree(toy_plain, fmu)
    swapped = replace(TOY, variables=(TOY.variables[1], TOY.variables[0], *TOY.variables[2:]))
    with pytest.raises(ValueError, match=r"declared \('y', 0, 'Real', 'output'\)"):
        install(fmu, swapped, guid_of(fmu))
    with pytest.raises(ValueError, match="is not the GUID"):
        install(fmu, TOY, "0000")
    assert not (fmu / "binaries" / "linux64" / f"Toy{FORWARD_SUFFIX}.so").exists()


# -- FMU state, which the project's FMUs declare ---------------------------------------

@pytest.fixture(scope="module")
def toy_stateful(toy_plain, tmp_path_factory) -> Path:
    """The toy FMU with canGetAndSetFMUstate and canSerializeFMUstate, guarded."""
    fmu = tmp_path_factory.mktemp("toy_state") / "Toy"
    shutil.copytree(toy_plain, fmu)
    md = fmu / "modelDescription.xml"
    md.write_text(md.read_text().replace('canGetAndSetFMUstate="false"',
                                         'canGetAndSetFMUstate="true"')
                  .replace('canSerializeFMUstate="false"', 'canSerializeFMUstate="true"'))
    install(fmu, TOY, guid_of(fmu))
    return fmu


def test_fmu_state_carries_the_guards_time(toy_stateful):
    slave, log = open_fmu(toy_stateful)
    slave.setReal([U], [1.0])
    slave.doStep(0.0, 0.1)
    saved = slave.getFMUstate()
    y1 = slave.getReal([Y])
    slave.doStep(0.1, 0.1)
    slave.setFMUstate(saved)
    assert slave.getReal([Y]) == y1
    assert status(slave.doStep, 0.2, 0.1) == ERROR  # time went back to 0.1 with the state
    assert "currentCommunicationPoint 0.20000000000000001 is not the current time " \
           "0.10000000000000001" in errors(log)[-1]
    slave.reset()
    slave.setupExperiment(startTime=0.0)
    slave.enterInitializationMode()
    slave.exitInitializationMode()
    serialized = slave.serializeFMUstate(saved)
    restored = slave.deSerializeFMUstate(serialized)
    slave.setFMUstate(restored)
    assert slave.getReal([Y]) == y1
    slave.doStep(0.1, 0.1)
    slave.freeFMUstate(saved)
    slave.freeFMUstate(restored)
    slave.freeInstance()


# -- the project's FMUs, once their build exists -----------------------------------------

REAL_FMUS = ("UvmsArm", "JointTrajectory", "NNController", "PDController")


@pytest.fixture(scope="module")
def real_fmus(fmus, tmp_path_factory) -> dict[str, Path]:
    """The project's FMUs as ``uvms_cosim.fmi.build`` builds them (guarded), unzipped."""
    from conftest import GUARD, build_in_child

    out = tmp_path_factory.mktemp("real_fmus")
    built = fmus if GUARD else build_in_child(out / "fmus", guard=True)
    unzipped = {}
    for name in REAL_FMUS:
        unzipped[name] = out / name
        with zipfile.ZipFile(built[name]) as z:
            z.extractall(unzipped[name])
    return unzipped


# The bad-call matrix of the project's FMUs is uvms_cosim.fmi.validate's (tests/test_validate.py
# checks its exact messages).


CHILD = """
import os, runpy, sys
from pathlib import Path
checks = runpy.run_path(sys.argv[1])
checks[sys.argv[2]](*[Path(a) if "/" in a else a for a in sys.argv[3:]])
sys.stdout.flush()
os._exit(0)  # no interpreter shutdown with the FMU's Python objects still alive
"""


def in_child(function: str, *args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-c", CHILD, __file__, function, *args],
                          capture_output=True, text=True, timeout=600)


def print_fmpy_run(fmu: Path, model: str, settings: str, outputs: str, step: str) -> None:
    pairs = dict(item.split("=") for item in settings.split(","))
    rows = run_fmpy(fmu, {int(k): float(v) for k, v in pairs.items()},
                    [int(x) for x in outputs.split(",")], step=float(step), model=model,
                    free=False)
    for row in rows:
        print(",".join(repr(x) for x in row))


@pytest.mark.slow
def test_project_fmu_in_c_host_matches_fmpy(real_fmus, c_host):
    from uvms_cosim.fmi.declarations import COMPONENTS

    component = COMPONENTS["PDController"]
    fmu = real_fmus["PDController"]
    idx = {v.name: k for k, v in enumerate(component.variables)}
    settings = {idx["q_d[1]"]: 0.3, idx["q[1]"]: 0.1, idx["dq_d[2]"]: -0.2}
    outputs = ",".join(str(idx[v]) for v in ("u_e[1]", "u_e[2]", "u_e[3]"))
    args = [a for vr, x in settings.items() for a in ("-r", f"{vr}={x!r}")]
    done = run_c_host(c_host, fmu, [*args, "-o", outputs, "-h", "0.05"],
                      model="PDController")
    assert done.returncode == 0, done.stderr
    reference = in_child("print_fmpy_run", str(fmu), "PDController",
                         ",".join(f"{k}={v!r}" for k, v in settings.items()), outputs, "0.05")
    assert reference.returncode == 0, reference.stderr
    rows = parse_csv("header\n" + reference.stdout)
    assert parse_csv(done.stdout) == rows
    assert any(row[1] != 0.0 for row in rows)
