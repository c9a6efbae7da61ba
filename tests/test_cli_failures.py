"""How a run that fails midway is reported: one line with the cause, log.txt, tables.

The paper's NN loop diverges at a 50 ms communication step: the plant's state stops
being finite in the step from t = 0.2 s. Every path (the FMUs, --in-process,
compare) must end that run as a marked partial result with exit code 1.
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from uvms_cosim.studies.metrics import ORDER, VEHICLE_KEYS

ROOT = Path(__file__).resolve().parents[1]
SCENARIOS = ROOT / "scenarios"
DIVERGED = ("plant (UvmsArm): fmi2DoStep at t = 0.2 s: the arm's state is not finite after "
            "the step (q[1] = nan): the closed loop diverged (fmi2DoStep returned error)")
DIVERGED_IN_PROCESS = ("plant (UvmsArm): doStep at t = 0.2 s: the arm's state is not finite "
                       "after the step (q[1] = nan): the closed loop diverged")


def cli(*args, cwd: Path | None = None) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "uvms_cosim", *map(str, args)],
                          capture_output=True, text=True, cwd=cwd)


def scenario(tmp_path: Path, name: str, stop: float, step: float) -> Path:
    text = (SCENARIOS / f"{name}.toml").read_text(encoding="utf-8")
    assert "stop = 5.0" in text and "step = 1e-3" in text
    path = tmp_path / f"{name}.toml"
    path.write_text(text.replace("stop = 5.0", f"stop = {stop}")
                    .replace("step = 1e-3", f"step = {step}"), encoding="utf-8")
    return path


@pytest.fixture(scope="module")
def fmu_dir(fmus) -> Path:
    return next(iter(fmus.values())).parent


@pytest.mark.fmi
@pytest.mark.parametrize("in_process", [False, True])
def test_a_diverged_run_is_a_marked_partial_result_with_its_cause(tmp_path, fmu_dir,
                                                                  in_process):
    out = tmp_path / "out"
    done = cli("run", scenario(tmp_path, "paper-nn", 1.0, 0.05), "--out", out, "--fmu-dir",
               fmu_dir, "--no-figures", "--quiet", *(["--in-process"] if in_process else []))
    assert done.returncode == 1, done.stderr
    reason = DIVERGED_IN_PROCESS if in_process else DIVERGED
    assert done.stderr.splitlines() == [
        f"uvms-cosim: paper-nn: run failed at t = 0.2 s, results are partial: {reason}"]
    metrics = json.loads((out / "metrics.json").read_text(encoding="utf-8"))
    assert metrics["partial"] == {"time": 0.2, "instance": "plant", "reason": reason}
    assert metrics["steps"] == 4
    table = np.loadtxt(out / "results.csv", delimiter=",", skiprows=1, ndmin=2)
    np.testing.assert_array_equal(table[:, 0], 0.05 * np.arange(5))
    assert np.all(np.isfinite(table))
    assert "| rms_e | rad | PARTIAL |" in done.stdout.splitlines()
    log = (out / "log.txt").read_text(encoding="utf-8").splitlines()
    cause = ("at t = 0.2 s: the arm's state is not finite after the step (q[1] = nan): the "
             "closed loop diverged")
    if in_process:
        assert log == [f"plant [Error] logStatusError: doStep {cause}"]
    else:
        # The slave's own line is the first error, then what pythonfmu's binary and the
        # guard add (information lines, such as which Python the FMU runs on, may come
        # before it).
        errors = [line for line in log if " [Error] " in line]
        assert errors[0] == f"plant [Error] logStatusError: plant: fmi2DoStep {cause}"
        assert any("fmi2DoStep failed in the Python model" in line for line in errors[1:])
        assert not any("is not allowed" in line for line in log)


@pytest.mark.fmi
def test_compare_marks_the_failed_run_in_every_row(tmp_path, fmu_dir):
    nn = scenario(tmp_path, "paper-nn", 1.0, 0.05)
    pd_dir = tmp_path / "pd"
    pd_dir.mkdir()
    pd = scenario(pd_dir, "paper-pd", 0.2, 1e-3)
    out = tmp_path / "cmp"
    done = cli("compare", nn, pd, "--out", out, "--fmu-dir", fmu_dir, "--no-figures",
               "--quiet")
    assert done.returncode == 1, done.stderr
    assert done.stderr.splitlines()[-1] == (
        f"uvms-cosim: paper-nn: run failed at t = 0.2 s, results are partial: {DIVERGED}")
    lines = (out / "metrics.md").read_text(encoding="utf-8").splitlines()
    assert lines[0] == "| metric | unit | paper-nn | paper-pd |"
    rows = [line for line in lines[2:] if line.startswith("| ")]
    # Every metric but the vehicle's, which a run without a vehicle does not show.
    assert len(rows) == len(ORDER) - len(VEHICLE_KEYS)
    for row in rows:
        nn_cell, pd_cell = [c.strip() for c in row.strip("|").split("|")][2:]
        assert nn_cell == "PARTIAL", row
        assert pd_cell not in ("PARTIAL", "")
    assert f"paper-nn: PARTIAL, stopped at t = 0.2 s: {DIVERGED}" in lines
    assert (out / "paper-nn" / "log.txt").is_file()


@pytest.mark.fmi
@pytest.mark.parametrize("in_process", [False, True])
def test_outputs_that_are_not_finite_at_the_start_are_bad_input(tmp_path, fmu_dir, in_process):
    done = cli("run", scenario(tmp_path, "paper-pd", 0.01, 1e-3), "--out", tmp_path / "out",
               "--fmu-dir", fmu_dir, "--set", "ctrl.lambda2=1e308", "--set", "plant.q0[1]=3",
               *(["--in-process"] if in_process else []))
    assert done.returncode == 2
    call, status = ("computing the outputs", "") if in_process else (
        "fmi2GetReal", " (fmi2GetReal returned error)")
    assert done.stderr.splitlines() == [
        f"uvms-cosim: error: {tmp_path / 'paper-pd.toml'}: ctrl (PDController): {call} at t = "
        "0 s: the PD controller's output u_e is not finite (-inf, 1.83697e-14, 300): the "
        f"closed loop diverged{status}"]
    assert not (tmp_path / "out").exists()


def _build_from_copy(tmp_path: Path, edit) -> Path:
    """Build the four FMUs from a copy of the package that ``edit`` changed."""
    root = tmp_path / "checkout"
    shutil.copytree(ROOT / "uvms_cosim", root / "uvms_cosim",
                    ignore=shutil.ignore_patterns("__pycache__"))
    shutil.copytree(ROOT / "fmus", root / "fmus")
    edit(root / "uvms_cosim")
    out = tmp_path / "fmus"
    code = ("import sys; from pathlib import Path; from uvms_cosim.fmi.build import build_fmus; "
            "build_fmus(Path(sys.argv[1]))")
    done = subprocess.run([sys.executable, "-c", code, str(out)], cwd=root, text=True,
                          capture_output=True, env={**os.environ, "PYTHONPATH": str(root)},
                          timeout=900)
    assert done.returncode == 0, done.stderr
    return out


@pytest.mark.fmi
def test_a_python_exception_inside_an_fmu_is_named_with_its_file_and_line(tmp_path):
    """A defect in the controller's code, as the FMU path reports it."""
    def break_the_weight_step(package: Path) -> None:
        source = package / "model" / "controllers.py"
        lines = source.read_text(encoding="utf-8").splitlines(keepends=True)
        at = lines.index("        xi1, xi2, xi3 = self.xi\n")
        lines.insert(at, "        h = h / (h < 0.04)\n")  # fails at a long step
        source.write_text("".join(lines), encoding="utf-8")
        break_the_weight_step.line = at + 1

    fmu_dir = _build_from_copy(tmp_path, break_the_weight_step)
    # In a child: an FMU's Python modules are imported once per process, and this one
    # may already have loaded the NNController of the checkout.
    done = subprocess.run([sys.executable, "-c", _RUN_AND_REPORT,
                           str(scenario(tmp_path, "paper-nn", 0.2, 0.05)), str(fmu_dir)],
                          cwd=tmp_path, capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, done.stderr
    result = json.loads(done.stdout)
    assert (result["steps"], result["rows"]) == (0, 1)
    assert result["partial"]["reason"] == (
        "ctrl (NNController): fmi2DoStep at t = 0 s: ZeroDivisionError: float division by "
        f"zero (uvms_cosim/model/controllers.py, line {break_the_weight_step.line}) "
        "(fmi2DoStep returned error)")
    assert not [m for m in result["log"] if "is not allowed" in m]


_RUN_AND_REPORT = """
import json, sys
from pathlib import Path
from uvms_cosim.cosim.master import run
from uvms_cosim.cosim.scenario import load_models, load_scenario, resolve
parsed = load_scenario(sys.argv[1])
result = run(resolve(parsed, load_models(parsed, Path(sys.argv[2])), []))
print(json.dumps({"steps": result.steps, "rows": len(result.time), "partial": result.partial,
                  "log": [m.message for m in result.log]}))
"""
