"""``uvms-cosim validate``: the built FMUs pass every check, a stock pythonfmu FMU and a
crashing one are reported with exact problems and an exit code equal to their number,
and a standard-compliant FMU of another tool passes with contract findings only."""

from __future__ import annotations

import re
import subprocess
import sys
import zipfile
from dataclasses import replace
from pathlib import Path

import pytest
from fmpy import read_model_description

from uvms_cosim.fmi import validate
from uvms_cosim.fmi.declarations import COMPONENTS

pytestmark = pytest.mark.fmi

TOY_SOURCE = Path(__file__).resolve().parents[1] / "toy_fmu" / "FirstOrder.py"


def cli(*args) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "uvms_cosim", *map(str, args)],
                          capture_output=True, text=True, timeout=600)


def table(stdout: str) -> dict[str, list[tuple[str, str, str]]]:
    """{model: [(check, result, detail), ...]} from validate's printed tables."""
    out: dict[str, list[tuple[str, str, str]]] = {}
    model = None
    for line in stdout.splitlines():
        head = re.match(r"^(\S+) \(.*\): \d+ problem\(s\)(, \d+ contract finding\(s\))?$",
                        line)
        if head:
            model = head.group(1)
            out[model] = []
            continue
        row = re.match(r"^  (\S.*?)  +(passed|failed|finding|skipped) +(.*)$", line)
        if row and model is not None:
            out[model].append((row.group(1).strip(), row.group(2), row.group(3)))
    return out


@pytest.fixture(scope="module")
def stock_toy(tmp_path_factory) -> Path:
    """tests/toy_fmu/FirstOrder.py as pythonfmu packs it: no guard, no InitialUnknowns."""
    out = tmp_path_factory.mktemp("stock_toy")
    subprocess.run([sys.executable, "-m", "pythonfmu", "build", "-f", str(TOY_SOURCE), "-d",
                    str(out)], check=True, capture_output=True, timeout=300)
    return out / "FirstOrder.fmu"


@pytest.fixture(scope="module")
def crashing_toy(stock_toy, tmp_path_factory) -> Path:
    """The stock toy whose fmi2DoStep dereferences NULL (SIGSEGV in the host)."""
    target = tmp_path_factory.mktemp("crashing_toy") / "FirstOrder.fmu"
    with zipfile.ZipFile(stock_toy) as src, zipfile.ZipFile(target, "w") as dst:
        for info in src.infolist():
            data = src.read(info)
            if info.filename == "resources/FirstOrder.py":
                text = data.decode()
                marker = "    def do_step(self, current_time, step_size):\n"
                assert marker in text
                text = text.replace(marker, marker + "        import ctypes\n"
                                                     "        ctypes.string_at(0)\n")
                data = text.encode()
            dst.writestr(info, data)
    return target


@pytest.fixture(scope="module")
def reports(fmus) -> dict[str, validate.FmuReport]:
    """The validation of every built FMU, each in its child process."""
    return {r.model: r for r in validate.validate_fmus(list(fmus.values()))}


# ------------------------------------------------------------------ the built FMUs
def test_cli_passes_every_check_of_the_built_fmus(fmus):
    fmu_dir = next(iter(fmus.values())).parent
    done = cli("validate", "--fmu-dir", fmu_dir)
    assert done.returncode == 0, done.stdout + done.stderr
    rows = table(done.stdout)
    assert list(rows) == list(COMPONENTS)
    for model, checks in rows.items():
        assert len(checks) == len(validate.INVALID_PARAMETERS[model]) + 16, model
        results = {check: result for check, result, _ in checks}
        if model == "JointTrajectory":  # no inputs
            assert results.pop("bad call: NaN input") == results.pop("bad call: inf input") \
                == "skipped"
        assert set(results.values()) == {"passed"}, model
    assert done.stdout.splitlines()[-1] == (
        "6 FMU(s): 107 checks passed, 0 failed, 0 contract findings, 2 skipped; 0 problem(s) "
        "in 0 FMU(s)")
    assert f"  {validate.CONTRACT_HEADING}" in done.stdout.splitlines()
    assert [line for line in done.stderr.splitlines()] == [
        f"validating {fmu_dir / name}.fmu" for name in COMPONENTS]


@pytest.mark.parametrize("name", list(COMPONENTS))
def test_guard_messages_name_the_variable_and_what_is_allowed(reports, fmus, name):
    component = COMPONENTS[name]
    n = len(component.variables)
    out = next(k for k, v in enumerate(component.variables) if v.causality == "output")
    par = next(k for k, v in enumerate(component.variables)
               if v.causality == "parameter" and v.type == "Real")
    out_name, par_name = component.variables[out].name, component.variables[par].name
    guid = read_model_description(str(fmus[name])).guid
    expected = {
        "bad call: wrong GUID":
            f"fmi2Instantiate: instance 'validate': fmuGUID "
            f"'00000000-0000-0000-0000-000000000000' does not match this FMU's GUID '{guid}' "
            f"(modelDescription.xml of model {name})",
        "bad call: doStep before initialization":
            "fmi2DoStep is not allowed in state instantiated; it is allowed in: stepComplete",
        "bad call: zero step": "fmi2DoStep: communicationStepSize must be finite and > 0, got 0",
        "bad call: negative step":
            "fmi2DoStep: communicationStepSize must be finite and > 0, got -0.001",
        "bad call: communication point ahead of time":
            "fmi2DoStep: currentCommunicationPoint 0.01 is not the current time 0 of instance "
            "'validate' (the start time, advanced by each completed step)",
        f"bad call: setReal on output {out_name}":
            f"fmi2SetReal: '{out_name}' (value reference {out}) is an output; only inputs "
            "(from instantiation until fmi2Terminate) and parameters (before "
            "fmi2ExitInitializationMode) can be set",
        f"bad call: setReal on fixed parameter {par_name} after initialization":
            f"fmi2SetReal: '{par_name}' (value reference {par}) is a fixed parameter; it can "
            "be set only in states instantiated and initializationMode, not in stepComplete",
        f"bad call: NaN parameter {par_name}":
            f"fmi2SetReal: value nan for '{par_name}' (value reference {par}) is not finite; "
            "only finite Real values are accepted",
        f"bad call: unknown value reference {n}":
            f"fmi2SetReal: unknown value reference {n}; this FMU has value references 0 to "
            f"{n - 1}",
    }
    if name != "JointTrajectory":
        first = component.variables[0].name  # every FMU with inputs declares one first
        for label, text in (("NaN", "nan"), ("inf", "inf")):
            expected[f"bad call: {label} input {first}"] = (
                f"fmi2SetReal: value {text} for '{first}' "
                "(value reference 0) is not finite; only finite Real values are accepted")
    checks = {c.name: c for c in reports[name].checks}
    for check, message in expected.items():
        status = "NULL" if check == "bad call: wrong GUID" else "fmi2Error"
        assert (checks[check].result, checks[check].detail) == ("passed", f"{status}: {message}")
    assert reports[name].problems == 0


def test_invalid_parameters_are_refused_with_their_name(reports):
    prefix = "fmi2Error: validate: invalid parameter value: "
    expected = {
        "UvmsArm": {
            "invalid parameter m[1] = 0": "arm.m[1] must be > 0, got 0.0",
            "invalid parameter l[1] = 0": "arm.l[1] must be > 0, got 0.0",
            "invalid parameter w_min = 10 and w_max = 5":
                "disturbance.w_min must be <= w_max, got w_min=10.0 > w_max=5.0",
            "invalid parameter strips = 0": "arm.strips must be an integer >= 1, got 0",
            "invalid parameter w_period = -0.001":
                "disturbance.w_period must be > 0, got -0.001"},
        "JointTrajectory": {"invalid parameter l[1] = 0": "trajectory.l[1] must be > 0, got 0.0"},
        "NNController": {
            "invalid parameter hidden = 0": "nn.hidden must be an integer >= 1, got 0",
            "invalid parameter u_max = -1": "nn.u_max must be >= 0 (0 disables the limit), "
                                            "got -1.0"},
        "PDController": {
            "invalid parameter u_max = -1": "pd.u_max must be >= 0 (0 disables the limit), "
                                            "got -1.0"},
    }
    for name, messages in expected.items():
        got = {c.name: (c.result, c.detail) for c in reports[name].checks
               if c.name.startswith("invalid parameter")}
        assert got == {k: ("passed", prefix + v) for k, v in messages.items()}, name


def test_state_and_reset_checks_ran(reports):
    for name, report in reports.items():
        checks = {c.name: c for c in report.checks}
        assert checks["state: get/set"].detail == "saved at step 25, 35 steps identical", name
        assert checks["state: serialize"].detail.endswith(
            " bytes into a fresh instance, 35 steps identical"), name
        assert checks["reset"].detail == (
            "35 steps after fmi2Reset identical to a fresh instance"), name
        assert checks["declarations"].detail == (
            f"{len(COMPONENTS[name].variables)} variables as declared")


# ------------------------------------------------------------------ broken FMUs
STOCK_PROBLEMS = [
    ("fmpy validate", "failed", "ModelStructure/InitialUnknowns does not contain the "
     "expected set of variables. Expected {positive, steps, y} but was {}."),
    ("state: get/set", "skipped", "canGetAndSetFMUstate is false"),
    ("state: serialize", "skipped", "canSerializeFMUstate is false"),
    ("reset", "passed", "35 steps after fmi2Reset identical to a fresh instance"),
    ("declarations", "skipped", "not a uvms-cosim FMU (generationTool 'PythonFMU 0.7.0'): "
     "no declaration table"),
    ("bad call: wrong GUID", "finding", "fmi2Instantiate returned an instance for a wrong GUID"),
    ("bad call: doStep before initialization", "finding", "returned fmi2OK"),
    ("bad call: zero step", "finding", "returned fmi2OK"),
    ("bad call: negative step", "finding", "returned fmi2OK"),
    ("bad call: communication point ahead of time", "finding", "returned fmi2OK"),
    ("bad call: setReal on output y", "finding", "returned fmi2OK"),
    ("bad call: setReal on fixed parameter tau after initialization", "finding",
     "returned fmi2OK"),
    ("bad call: NaN parameter tau", "finding", "returned fmi2OK"),
    ("bad call: unknown value reference 9", "finding",
     "returned fmi2Fatal but logged no message"),
    ("bad call: NaN input u", "finding", "returned fmi2OK"),
    ("bad call: inf input u", "finding", "returned fmi2OK"),
    ("invalid parameters", "skipped", "not a uvms-cosim FMU: its physical limits are unknown"),
]


def test_stock_pythonfmu_fmu_counts_only_what_the_standard_requires(stock_toy):
    done = cli("validate", stock_toy)
    assert done.returncode == 1, done.stdout + done.stderr  # its model description
    assert table(done.stdout) == {"FirstOrder": STOCK_PROBLEMS}
    assert done.stdout.splitlines()[0] == (f"FirstOrder ({stock_toy}): 1 problem(s), 11 "
                                           "contract finding(s)")
    assert done.stdout.splitlines()[-1] == (
        "1 FMU(s): 1 checks passed, 1 failed, 11 contract findings, 4 skipped; 1 problem(s) "
        "in 1 FMU(s)")


def test_a_crash_is_a_problem_and_the_next_fmu_is_still_checked(crashing_toy, fmus):
    done = cli("validate", crashing_toy, fmus["PDController"])
    rows = table(done.stdout)
    assert rows["FirstOrder"][:3] == STOCK_PROBLEMS[:3]
    assert rows["FirstOrder"][3:] == [
        ("process", "failed", "crashed with signal 11 during check 'reset'")]
    assert {result for _, result, _ in rows["PDController"]} == {"passed"}
    assert done.returncode == 2  # fmpy's problem and the crash


@pytest.fixture(scope="module")
def early_step_crashing_toy(stock_toy, tmp_path_factory) -> Path:
    """The stock toy whose fmi2DoStep before initialization dereferences NULL."""
    target = tmp_path_factory.mktemp("early_crash_toy") / "FirstOrder.fmu"
    with zipfile.ZipFile(stock_toy) as src, zipfile.ZipFile(target, "w") as dst:
        for info in src.infolist():
            data = src.read(info)
            if info.filename == "resources/FirstOrder.py":
                text = data.decode()
                for marker, added in (
                        ("    def exit_initialization_mode(self):\n",
                         "        self._ready = True\n"),
                        ("    def do_step(self, current_time, step_size):\n",
                         "        if not getattr(self, '_ready', False):\n"
                         "            import ctypes\n"
                         "            ctypes.string_at(0)\n")):
                    assert marker in text
                    text = text.replace(marker, marker + added)
                data = text.encode()
            dst.writestr(info, data)
    return target


def test_a_crash_in_a_contract_check_of_another_fmu_is_a_finding(early_step_crashing_toy):
    done = cli("validate", early_step_crashing_toy)
    rows = table(done.stdout)["FirstOrder"]
    assert rows == [*STOCK_PROBLEMS[:6], (
        "process", "finding",
        "crashed with signal 11 during check 'bad call: doStep before initialization'")]
    assert done.returncode == 1  # fmpy's problem only


# ------------------------------------------------------------------ another tool's FMU
TANK_CHECKS = [
    ("fmpy validate", "passed", "no problem"),
    ("state: get/set", "passed", "saved at step 25, 35 steps identical"),
    ("state: serialize", "passed", "64 bytes into a fresh instance, 35 steps identical"),
    ("reset", "passed", "35 steps after fmi2Reset identical to a fresh instance"),
    ("declarations", "skipped", "not a uvms-cosim FMU (generationTool 'hand-written C'): no "
     "declaration table"),
    ("bad call: wrong GUID", "passed", "NULL: fmi2Instantiate: wrong GUID or FMU type"),
    ("bad call: doStep before initialization", "finding", "returned fmi2OK"),
    ("bad call: zero step", "finding", "returned fmi2OK"),
    ("bad call: negative step", "finding", "returned fmi2OK"),
    ("bad call: communication point ahead of time", "finding", "returned fmi2OK"),
    ("bad call: setReal on output volume", "finding", "returned fmi2OK"),
    ("bad call: setReal on fixed parameter capacity after initialization", "finding",
     "returned fmi2OK"),
    ("bad call: NaN parameter capacity", "finding", "returned fmi2OK"),
    ("bad call: unknown value reference 4", "passed",
     "fmi2Error: fmi2SetReal: unknown value reference 4"),
    ("bad call: NaN input inflow", "finding", "returned fmi2OK"),
    ("bad call: inf input inflow", "finding", "returned fmi2OK"),
    ("invalid parameters", "skipped", "not a uvms-cosim FMU: its physical limits are unknown"),
]


def test_standard_compliant_fmu_of_another_tool_passes_with_contract_findings(tank_fmu):
    done = cli("validate", tank_fmu)
    assert done.returncode == 0, done.stdout + done.stderr
    assert table(done.stdout) == {"Tank": TANK_CHECKS}
    lines = done.stdout.splitlines()
    assert lines[0] == f"Tank ({tank_fmu}): 0 problem(s), 9 contract finding(s)"
    assert lines[7] == f"  {validate.CONTRACT_HEADING}"
    assert lines[-1] == ("1 FMU(s): 6 checks passed, 0 failed, 9 contract findings, 2 "
                         "skipped; 0 problem(s) in 0 FMU(s)")


def test_unknown_fmu_argument_is_bad_input(tmp_path):
    done = cli("validate", tmp_path / "missing.fmu", "--fmu-dir", tmp_path)
    assert done.returncode == 2
    assert done.stderr == (f"uvms-cosim: error: {tmp_path / 'missing.fmu'}: no such FMU, and "
                           "not a built-in one (UvmsArm, JointTrajectory, NNController, "
                           "PDController, Vehicle, VehicleController)\n")


# ------------------------------------------------------------------ pieces
def test_contract_checks_count_as_problems_only_for_uvms_cosim_fmus():
    checks = [validate.failed("fmpy validate", "p"), validate.failed("bad call: x", ["q", "r"])]
    checks[1].kind = validate.CONTRACT
    ours = validate.FmuReport("a.fmu", "A", checks, ours=True)
    other = validate.FmuReport("b.fmu", "B", checks, ours=False)
    assert (ours.problems, ours.findings, validate.exit_code([ours])) == (3, 0, 3)
    assert (other.problems, other.findings, validate.exit_code([other])) == (1, 2, 1)
    assert [other.shown(c) for c in checks] == ["failed", "finding"]
    assert [ours.shown(c) for c in checks] == ["failed", "failed"]


def test_exit_code_is_the_number_of_problems_capped_at_125():
    one = validate.FmuReport("a.fmu", "A", [validate.failed("x", ["p"] * 100)])
    two = validate.FmuReport("b.fmu", "B", [validate.failed("y", ["q"] * 30),
                                            validate.passed("z")])
    assert validate.exit_code([two]) == 30
    assert validate.exit_code([one, two]) == 125
    assert validate.exit_code([]) == 0
    assert "capped at 125" in " ".join(cli("validate", "--help").stdout.split())


def test_declaration_mismatches_name_each_difference(fmus):
    md = read_model_description(str(fmus["PDController"]))
    pd = COMPONENTS["PDController"]
    assert validate.declaration_mismatches(md, pd) == []
    lambda1 = pd.by_name()["lambda1"]
    changed = replace(pd, variables=tuple(
        replace(v, unit="V", start=301.0) if v is lambda1 else v for v in pd.variables))
    assert validate.declaration_mismatches(md, changed) == [
        "lambda1: unit is 'V.s/rad', declared 'V'",
        "lambda1: start is '300.0', declared 301.0"]
    shorter = replace(pd, variables=pd.variables[:-1])
    assert validate.declaration_mismatches(md, shorter) == [
        "variables are not the declared ones in order: missing [], undeclared ['u_max']"]
