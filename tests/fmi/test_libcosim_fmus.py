"""Each FMU alone in OSP libcosim (libcosimpy) against the same run in fmpy.

Both hosts run in child processes, libcosim because it is a C++ host into which the
FMU's compiled layer loads (a crash there must not end the test run), fmpy so that
both start from a fresh interpreter.

libcosim counts time in integer nanoseconds. Its fixed-step algorithm passes
``currentCommunicationPoint = t_k = k * 1e6 / 1e9`` and
``communicationStepSize = t_(k+1) - t_k`` (both converted from nanoseconds), so the
step size it hands the FMU varies in the last bits around 1e-3. The fmpy run below
uses the same arithmetic, and then the outputs agree bit for bit; with the naive
``t_k = k h``, ``h = 1e-3`` they differ by float rounding only (see
``test_naive_time_differs_only_by_rounding``).

libcosim's initialization: the initial values are set before fmi2SetupExperiment, then
fmi2EnterInitializationMode and fmi2ExitInitializationMode, with no fmi2DoStep in
between; the fmpy run sets the inputs in the same (instantiated) state. Before each
step libcosim sets the inputs it holds again; with constant inputs that changes
nothing.
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from uvms_cosim.fmi.declarations import COMPONENTS

pytestmark = pytest.mark.fmi

STEPS = 1000
STEP_NS = 1_000_000

_CONTROLLER = {
    "q": (0.05, 0.9, -0.02), "dq": (0.1, -0.1, 0.05), "i": (20.0, 35.0, 12.0),
    "q_d": (0.0, 1.0, 0.0), "dq_d": (1.0, 0.0, 1.0), "ddq_d": (0.0, -1.0, 0.0),
}
INPUTS: dict[str, dict[str, float]] = {
    "UvmsArm": {f"u_e[{k + 1}]": v for k, v in enumerate((120.0, 40.0, 15.0))},
    "JointTrajectory": {},
    **{name: {f"{s}[{k + 1}]": values[k] for s, values in _CONTROLLER.items()
              for k in range(3) if f"{s}[{k + 1}]" in COMPONENTS[name].by_name()}
       for name in ("NNController", "PDController")},
    # A thrust in every axis and an arm's interface (a rigid mass of 4 kg at the mount);
    # a vehicle drifting off its station.
    "Vehicle": {**{f"tau[{k}]": v for k, v in enumerate((400.0, -300.0, 600.0, 150.0, -200.0,
                                                          100.0), start=1)},
                "mount_inertia[1]": 4.0, "mount_inertia[7]": 4.0, "mount_inertia[12]": 4.0,
                "mount_bias[3]": -39.0},
    "VehicleController": {"position[1]": 0.3, "position[3]": -0.2, "quaternion[1]": 0.995,
                          "quaternion[2]": 0.0998, "nu[1]": 0.1, "nu[6]": -0.05},
}
"""The constant inputs of each FMU, the same in both hosts."""

CHILD = r'''
import json, os, sys
fmu, name, inputs, steps, step_ns, mode = sys.argv[1:7]
inputs, steps, step_ns = json.loads(inputs), int(steps), int(step_ns)
rows = []
if mode == "libcosim":
    from libcosimpy.CosimExecution import CosimExecution
    from libcosimpy.CosimLogging import CosimLogLevel, log_output_level
    from libcosimpy.CosimObserver import CosimObserver
    from libcosimpy.CosimSlave import CosimLocalSlave

    log_output_level(CosimLogLevel.WARNING)
    execution = CosimExecution.from_step_size(step_ns)
    slave = CosimLocalSlave(fmu, name)
    index = execution.add_local_slave(slave)
    variables = {v.name.decode(): v for v in execution.slave_variables(index)}
    for var, value in inputs.items():
        assert execution.real_initial_value(index, variables[var].reference, value), var
    outputs = [n for n, v in variables.items() if v.causality == 2 and v.type == 0]  # output, Real
    observer = CosimObserver.create_last_value()
    execution.add_observer(observer)
    vrs = [variables[n].reference for n in outputs]
    for _ in range(steps):
        assert execution.step(1)
        rows.append(observer.last_real_values(index, vrs))
    end = execution.status().current_time
else:
    from fmpy import read_model_description, extract
    from fmpy.fmi2 import FMU2Slave

    folder = extract(fmu)
    md = read_model_description(folder)
    by_name = {v.name: v for v in md.modelVariables}
    outputs = [v.name for v in md.modelVariables if v.causality == "output" and v.type == "Real"]
    vrs = [by_name[n].valueReference for n in outputs]
    s = FMU2Slave(guid=md.guid, unzipDirectory=folder, modelIdentifier=name, instanceName=name)
    s.instantiate()
    in_vrs = [by_name[n].valueReference for n in inputs]
    if in_vrs:
        s.setReal(in_vrs, list(inputs.values()))
    s.setupExperiment(startTime=0.0)
    s.enterInitializationMode()
    s.exitInitializationMode()
    for k in range(steps):
        if mode == "fmpy":  # libcosim's times: integer nanoseconds converted to s
            t, h = k * step_ns / 1e9, (k + 1) * step_ns / 1e9 - k * step_ns / 1e9
        else:
            t, h = k * (step_ns / 1e9), step_ns / 1e9
        if in_vrs:
            s.setReal(in_vrs, list(inputs.values()))
        s.doStep(t, h)
        rows.append(s.getReal(vrs))
    end = round((k + 1) * step_ns)
with open("/proc/self/maps") as maps:  # every libpython mapped into this process
    pythons = sorted({line.split()[-1] for line in maps if "/libpython" in line})
print(json.dumps({"outputs": outputs, "rows": rows, "end_ns": end, "libpython": pythons}))
sys.stdout.flush()
os._exit(0)
'''


def run(fmu: Path, name: str, mode: str) -> dict:
    """One host's run of ``STEPS`` steps: {"outputs", "rows", "end_ns", "libpython"}."""
    done = subprocess.run([sys.executable, "-c", CHILD, str(fmu), name, json.dumps(INPUTS[name]),
                           str(STEPS), str(STEP_NS), mode],
                          capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, f"{mode} run of {name} ended with {done.returncode}: " \
                                 f"{done.stderr[-2000:]}"
    return json.loads(done.stdout.strip().splitlines()[-1])


@pytest.fixture(scope="module")
def runs(fmus) -> dict[str, dict[str, dict]]:
    """{FMU: {mode: run}} for the libcosim run and fmpy with libcosim's time arithmetic."""
    return {name: {mode: run(path, name, mode) for mode in ("libcosim", "fmpy")}
            for name, path in fmus.items()}


@pytest.mark.parametrize("name", list(COMPONENTS))
def test_libcosim_run_equals_fmpy_run_bit_for_bit(runs, name):
    lib, ref = runs[name]["libcosim"], runs[name]["fmpy"]
    assert lib["end_ns"] == ref["end_ns"] == STEPS * STEP_NS
    assert sorted(lib["outputs"]) == sorted(ref["outputs"]) == sorted(
        v.name for v in COMPONENTS[name].variables
        if v.causality == "output" and v.type == "Real")
    order = [lib["outputs"].index(n) for n in ref["outputs"]]
    got = np.array(lib["rows"])[:, order]
    expected = np.array(ref["rows"])
    assert got.shape == expected.shape == (STEPS, len(ref["outputs"]))
    assert np.all(np.isfinite(expected))
    np.testing.assert_array_equal(got, expected)
    if name == "PDController":  # memoryless: eq. 22 with lambda1 = lambda2 = 300
        u = {n: expected[-1, j] for j, n in enumerate(ref["outputs"])}
        assert u["u_e[1]"] == pytest.approx(300 * (1.0 - 0.1) + 300 * (0.0 - 0.05), rel=1e-14)
    else:  # the state moves over the second
        assert np.any(expected[-1] != expected[0])


@pytest.mark.skipif(not Path("/proc/self/maps").is_file(), reason="needs /proc")
def test_libcosim_process_has_one_libpython(runs):
    """The FMU's layer needs libpython (DT_NEEDED, with the builder's lib folder as
    RUNPATH); in libcosimpy's process that resolves to the interpreter's own copy."""
    for name in COMPONENTS:
        assert len(runs[name]["libcosim"]["libpython"]) == 1, runs[name]["libcosim"]
        assert runs[name]["libcosim"]["libpython"] == runs[name]["fmpy"]["libpython"]


def test_naive_time_differs_only_by_rounding(fmus, runs):
    """fmpy with t_k = k h and a constant h against libcosim's nanosecond times."""
    naive = run(fmus["JointTrajectory"], "JointTrajectory", "fmpy-naive")
    lib = runs["JointTrajectory"]["libcosim"]
    order = [lib["outputs"].index(n) for n in naive["outputs"]]
    got, expected = np.array(lib["rows"])[:, order], np.array(naive["rows"])
    assert np.any(got != expected)  # the time points differ in the last bits
    np.testing.assert_allclose(got, expected, rtol=0, atol=1e-12)
