"""What the FMI 3.0 guard fixes in pythonfmu3 0.3.4, each shown on pythonfmu3's bare
binary and on the guarded FMU, and ``uvms-cosim validate`` on both."""

from __future__ import annotations

import json
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest

from uvms_cosim.fmi import validate

pytestmark = pytest.mark.fmi

_BUILD3 = ("import sys; from pathlib import Path; from uvms_cosim.fmi.build import build_fmus; "
           "build_fmus(Path(sys.argv[1]), sys.argv[3:], guard=sys.argv[2] == '1', "
           "fmi_version=3)")


def _build(out: Path, guard: bool, *names: str) -> Path:
    subprocess.run([sys.executable, "-c", _BUILD3, str(out), "1" if guard else "0", *names],
                   check=True, capture_output=True, timeout=600)
    return out


@pytest.fixture(scope="module")
def guarded(tmp_path_factory) -> Path:
    return _build(tmp_path_factory.mktemp("guarded3"), True, "JointTrajectory",
                  "PDController")


@pytest.fixture(scope="module")
def bare(tmp_path_factory) -> Path:
    return _build(tmp_path_factory.mktemp("bare3"), False, "JointTrajectory", "PDController")


def _child(code: str, fmu: Path) -> subprocess.CompletedProcess:
    """Run ``code`` with ``fmu`` (unzipped to ``folder``) in a fresh interpreter: a bare
    pythonfmu3 FMU may take its host down."""
    folder = fmu.parent / f"{fmu.stem}-unzipped"
    if not folder.is_dir():
        with zipfile.ZipFile(fmu) as zf:
            zf.extractall(folder)
    prelude = (
        "import ctypes, sys\n"
        "from fmpy import read_model_description\n"
        "from fmpy.fmi3 import FMU3Slave, fmi3Boolean, fmi3Float64\n"
        f"folder = {str(folder)!r}\n"
        "md = read_model_description(folder)\n"
        "vr = {v.name: v.valueReference for v in md.modelVariables}\n"
        "log = []\n"
        "slave = FMU3Slave(guid=md.guid, unzipDirectory=folder, "
        "modelIdentifier=md.coSimulation.modelIdentifier, instanceName='t')\n"
        "slave.instantiate(loggingOn=True, logMessage=lambda e, s, c, m: "
        "log.append(m.decode()))\n")
    return subprocess.run([sys.executable, "-c", prelude + code], capture_output=True,
                          text=True, timeout=120)


_DO_STEP_FLAGS = """
slave.enterInitializationMode(startTime=0.0)
slave.exitInitializationMode()
flags = [fmi3Boolean(True), fmi3Boolean(False), fmi3Boolean(True)]
last = fmi3Float64(-1.0)
slave.fmi3DoStep(slave.component, 0.0, 0.01, fmi3Boolean(True), ctypes.byref(flags[0]),
                 ctypes.byref(flags[1]), ctypes.byref(flags[2]), ctypes.byref(last))
print(flags[0].value, flags[2].value, last.value)
"""


def test_do_step_sets_event_and_early_return_flags(bare, guarded):
    """pythonfmu3 leaves eventHandlingNeeded and earlyReturn as the host left them."""
    done = _child(_DO_STEP_FLAGS, bare / "JointTrajectory.fmu")
    assert done.stdout.split() == ["True", "True", "0.01"], done.stderr
    done = _child(_DO_STEP_FLAGS, guarded / "JointTrajectory.fmu")
    assert done.stdout.split() == ["False", "False", "0.01"], done.stderr


_START_TIME = """
slave.enterInitializationMode(startTime=1.0)
print(repr(slave.getFloat64([vr['q_d']], nValues=3)[1]))
slave.exitInitializationMode()
slave.doStep(currentCommunicationPoint=1.0, communicationStepSize=0.5)
print(repr(slave.getFloat64([vr['q_d']], nValues=3)[1]))
"""


def test_start_time_other_than_zero_is_passed_on_to_the_model(bare, guarded):
    """pythonfmu3 does not pass the start time on: the bare FMU's reference when
    initialized at t = 1 s is the one of t = 0 (amplitude 1, phase pi/2 for joint 2:
    cos(0) = 1); a step then takes the host's communication point. The guarded FMU's
    are the trajectory's at 1 s and, after the step, at 1.5 s."""
    from uvms_cosim.model.trajectory import SinusoidalTrajectory

    reference = SinusoidalTrajectory()
    done = _child(_START_TIME, bare / "JointTrajectory.fmu")
    assert done.stdout.splitlines() == [
        repr(reference.evaluate(0.0)[0][1]), repr(reference.evaluate(1.5)[0][1])], done.stderr
    assert reference.evaluate(0.0)[0][1] == 1.0 != reference.evaluate(1.0)[0][1]
    done = _child(_START_TIME, guarded / "JointTrajectory.fmu")
    assert done.stdout.splitlines() == [
        repr(reference.evaluate(1.0)[0][1]), repr(reference.evaluate(1.5)[0][1])], done.stderr


_NONFINITE_START = """
try:
    slave.enterInitializationMode(startTime=float('nan'))
except Exception as exc:
    print('refused', type(exc).__name__)
print(log[-1] if log else '')
"""


def test_non_finite_start_time_is_refused(guarded):
    done = _child(_NONFINITE_START, guarded / "JointTrajectory.fmu")
    assert done.stdout.splitlines() == [
        "refused FMICallException",
        "fmi3EnterInitializationMode: startTime nan must be finite"], done.stderr


_AFTER_FAILURE = """
slave.enterInitializationMode(startTime=0.0)
slave.setFloat64([vr['u_max']], [-1.0])
try:
    slave.exitInitializationMode()
except Exception as exc:
    print('failed', exc.status)
try:
    slave.getFloat64([vr['u_e']], nValues=3)
except Exception as exc:
    print('refused', exc.status)
print(log[-1])
slave.reset()
slave.enterInitializationMode(startTime=0.0)
slave.exitInitializationMode()
print(slave.getFloat64([vr['u_e']], nValues=3))
slave.freeInstance()
print('freed')
"""


def test_failed_model_is_an_error_then_only_reset_or_free(guarded):
    done = _child(_AFTER_FAILURE, guarded / "PDController.fmu")
    assert done.returncode == 0, done.stderr
    lines = done.stdout.splitlines()
    assert lines[0] == "failed 3"  # fmi3Error, where pythonfmu3 says fmi3Fatal
    assert lines[1] == "refused 3"
    assert lines[2] == ("fmi3GetFloat64: the Python model of instance 't' failed earlier, "
                        "so only fmi3Reset and fmi3FreeInstance are possible")
    assert lines[3:] == ["[0.0, 0.0, 0.0]", "freed"]


def test_bare_model_failure_is_fatal(bare):
    done = _child(_AFTER_FAILURE.split("try:\n    slave.getFloat64")[0],
                  bare / "PDController.fmu")
    assert done.stdout.splitlines()[0] == "failed 4", done.stderr


def _validate(fmu: Path) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "uvms_cosim", "validate", str(fmu)],
                          capture_output=True, text=True, timeout=600)


def _results(stdout: str) -> dict[str, str]:
    out = {}
    for line in stdout.splitlines():
        parts = line.split()
        for result in ("passed", "failed", "skipped"):
            if f" {result} " in f" {line} " and parts:
                name = line.split(f" {result} ")[0].strip()
                out[name] = result
    return out


def test_validate_passes_the_guarded_fmi3_fmu(guarded):
    done = _validate(guarded / "PDController.fmu")
    assert done.returncode == 0, done.stdout
    results = _results(done.stdout)
    for name in ("fmpy validate", "state: get/set", "state: serialize", "reset",
                 "several instances", "declarations", "bad call: wrong instantiation token",
                 "bad call: doStep before initialization", "bad call: NaN input q",
                 "bad call: setReal on output u_e", "invalid parameter u_max = -1"):
        assert results[name] == "passed", name
    (reset,) = [line for line in done.stdout.splitlines() if line.split()[:1] == ["reset"]]
    assert reset.split(None, 2)[2] == "35 steps after fmi3Reset identical to a fresh instance"


def test_validate_finds_what_bare_pythonfmu3_accepts(bare):
    done = _validate(bare / "PDController.fmu")
    results = _results(done.stdout)
    failed = sorted(name for name, result in results.items() if result == "failed")
    assert failed == ["bad call: NaN input q", "bad call: NaN parameter lambda1",
                      "bad call: communication point ahead of time", "bad call: inf input q",
                      "bad call: negative step", "bad call: wrong instantiation token",
                      "bad call: zero step"]
    assert done.returncode == len(failed)


def test_validate_goes_on_in_a_fresh_process_after_a_fatal_status(bare):
    """fmi3Fatal leaves every instance unusable: the child that saw it stops, naming the
    next check of the plan, and a fresh child starts there."""
    cmd = [sys.executable, "-m", "uvms_cosim.fmi.validate", "--child",
           str(bare / "PDController.fmu")]
    first = subprocess.run(cmd, capture_output=True, text=True, timeout=600)
    events = [json.loads(line[len(validate._MARK):]) for line in first.stdout.splitlines()
              if line.startswith(validate._MARK)]
    checks = [e["check"] for e in events if "check" in e]
    assert first.returncode == 0
    assert (checks[-1]["name"], checks[-1]["fatal"]) == (
        "bad call: doStep before initialization", True)
    assert not any(c["fatal"] for c in checks[:-1])
    assert events[-1] == {"resume": len(checks) - 1}  # fmpy's check is not in the plan
    again = subprocess.run([*cmd, "--resume", str(events[-1]["resume"])],
                           capture_output=True, text=True, timeout=600)
    starts = [json.loads(line[len(validate._MARK):])["start"]
              for line in again.stdout.splitlines()
              if line.startswith(validate._MARK) and '"start"' in line]
    assert starts[:2] == ["load", "bad call: zero step"]


def test_pythonfmu3_array_setter_fails_with_numpy_2_4():
    """pythonfmu3's own array setter calls numpy.reshape(newshape=...); our slaves
    never use it."""
    import numpy as np
    from pythonfmu3 import Dimension, Float64, Fmi3Causality, Fmi3Slave

    from uvms_cosim.fmi.slave3 import PlantSlave3

    class Plain(Fmi3Slave):
        def __init__(self, **kwargs):
            super().__init__(**kwargs)
            self.x = np.zeros(3)
            self.register_variable(Float64("x", causality=Fmi3Causality.input,
                                           start=[0.0, 0.0, 0.0],
                                           dimensions=[Dimension(start="3")]))

        def do_step(self, current_time, step_size):
            return True

    if tuple(int(p) for p in np.__version__.split(".")[:2]) >= (2, 4):
        with pytest.raises(TypeError, match="newshape"):
            Plain(instance_name="plain").set_float64([0], [1.0, 2.0, 3.0])
    plant = PlantSlave3(instance_name="plant")
    plant.set_float64([0], [1.0, 2.0, 3.0])
    assert plant.get_float64([0]) == [1.0, 2.0, 3.0]
    with pytest.raises(ValueError, match="plant: 3 values expected for these variables, "
                                         "got 2"):
        plant.set_float64([0], [1.0, 2.0])
    time_vr = len(plant.arrays) - 1
    with pytest.raises(TypeError, match="plant: cannot set the independent variable time"):
        plant.set_float64([0, time_vr], [1.0, 2.0, 3.0, 1.0])
    # Alone and before initialization, a set of time is the start time (the guard's
    # fmi3EnterInitializationMode makes it); after, it is refused.
    plant.set_float64([time_vr], [2.0])
    plant.enter_initialization_mode()
    plant.exit_initialization_mode()
    assert plant.get_float64([time_vr]) == [2.0]
    with pytest.raises(TypeError, match="plant: cannot set the independent variable time"):
        plant.set_float64([time_vr], [1.0])


def test_exported_functions_are_fmi3_only(guarded):
    with zipfile.ZipFile(guarded / "PDController.fmu") as zf:
        library = zf.read("binaries/x86_64-linux/PDController.so")
    path = guarded / "guard.so"
    path.write_bytes(library)
    symbols = subprocess.run(["nm", "-D", "--defined-only", str(path)], capture_output=True,
                             text=True, check=True).stdout.split("\n")
    names = {line.split()[-1] for line in symbols if line.strip()}
    functions = {n for n in names if not n.startswith("_")}
    assert functions and all(n.startswith("fmi3") for n in functions), functions
    assert {"fmi3InstantiateCoSimulation", "fmi3DoStep", "fmi3GetFloat64"} <= functions
    assert len(functions) == 75  # every function of fmi3Functions.h


_STATE_REUSE = """
import gc
slave.enterInitializationMode(startTime=0.0)
slave.exitInitializationMode()
def held():
    return sum(1 for o in gc.get_objects()
               if isinstance(o, dict) and o.get("model") == "JointTrajectory" and "core" in o)
state = slave.getFMUState()
for k in range(10):
    slave.doStep(k * 0.01, 0.01)
    slave.fmi3GetFMUState(slave.component, ctypes.byref(state))  # the same state again
expected = slave.getFloat64([vr['q_d']], nValues=3)
slave.doStep(0.1, 0.01)
slave.setFMUState(state)
print(held(), slave.getFloat64([vr['q_d']], nValues=3) == expected)
"""


def test_fmu_state_passed_back_is_overwritten_without_a_leak(bare, guarded):
    """pythonfmu3 keeps every state a reused FMU state held; the guard releases it."""
    done = _child(_STATE_REUSE, bare / "JointTrajectory.fmu")
    assert done.stdout.split() == ["11", "True"], done.stderr
    done = _child(_STATE_REUSE, guarded / "JointTrajectory.fmu")
    assert done.stdout.split() == ["1", "True"], done.stderr


_SERIALIZE_SIZE = """
slave.enterInitializationMode(startTime=0.0)
slave.exitInitializationMode()
state = slave.getFMUState()
size = ctypes.c_size_t()
slave.fmi3SerializedFMUStateSize(slave.component, state, ctypes.byref(size))
buffer = (ctypes.c_uint8 * (size.value + 64))()
print(size.value)
try:
    slave.fmi3SerializeFMUState(slave.component, state, buffer, size.value + 64)
    print('accepted')
except Exception as exc:
    print('refused', exc.status)
print(log[-1] if log else '')
"""


def test_serialize_into_a_buffer_of_another_size_is_refused(bare, guarded):
    """pythonfmu3 copies as many bytes as the host says, reading past the state."""
    done = _child(_SERIALIZE_SIZE, bare / "JointTrajectory.fmu")
    assert done.stdout.splitlines()[1] == "accepted", done.stderr
    done = _child(_SERIALIZE_SIZE, guarded / "JointTrajectory.fmu")
    size, status, message = done.stdout.splitlines()
    assert status == "refused 3", done.stderr
    assert message == (f"fmi3SerializeFMUState: a buffer of {int(size) + 64} bytes for a "
                       f"state of {size} bytes; fmi3SerializedFMUStateSize gives the size")


_COUNTS = """
slave.enterInitializationMode(startTime=0.0)
slave.exitInitializationMode()
for n in (2, 4):
    try:
        slave.getFloat64([vr['q_d']], nValues=n)
    except Exception as exc:
        print('refused', exc.status, log[-1])
try:
    slave.setFloat64([vr['time']], [1.0])
except Exception as exc:
    print('refused', exc.status, log[-1])
"""


def test_value_counts_and_the_independent_variable(guarded):
    done = _child(_COUNTS, guarded / "JointTrajectory.fmu")
    assert done.stdout.splitlines() == [
        "refused 3 fmi3GetFloat64: nValues = 2, but the variables hold 3 values",
        "refused 3 fmi3GetFloat64: nValues = 4, but the variables hold 3 values",
        "refused 3 fmi3SetFloat64: 'time' (value reference 9) is the independent variable "
        "and cannot be set"], done.stderr
