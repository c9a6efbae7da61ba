"""docs/own-fmu.md's worked example: a PID controller FMU written with plain pythonfmu,
built as the page says and run against the built-in plant and reference."""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from uvms_cosim.cosim.output import read_csv

REPO = Path(__file__).resolve().parents[2]
EXAMPLE = REPO / "examples" / "own_controller"

pytestmark = pytest.mark.fmi


def cli(*args, cwd=None) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "uvms_cosim", *map(str, args)],
                          capture_output=True, text=True, cwd=cwd, timeout=600)


@pytest.fixture(scope="module")
def example(tmp_path_factory) -> Path:
    """A copy of the example folder with the FMU built in it, as the page says."""
    folder = tmp_path_factory.mktemp("own") / "own_controller"
    shutil.copytree(EXAMPLE, folder, ignore=shutil.ignore_patterns("build"))
    subprocess.run([sys.executable, "-m", "pythonfmu", "build", "-f", "pid_controller.py",
                    "-d", "build"], cwd=folder, check=True, capture_output=True, timeout=300)
    assert (folder / "build" / "PIDController.fmu").is_file()
    return folder


def run(example: Path, fmus: dict, out: Path, *overrides: str, scenario: str = "pid.toml"
        ) -> dict:
    sets = [a for o in overrides for a in ("--set", o)]
    done = cli("run", example / scenario, "--out", out, "--no-figures", "--quiet",
               "--fmu-dir", next(iter(fmus.values())).parent, *sets)
    assert done.returncode == 0, done.stderr
    return json.loads((out / "metrics.json").read_text())


def test_without_integral_the_own_fmu_is_the_builtin_pd(example, fmus, tmp_path):
    # The same law in the same floating-point order: the whole run agrees exactly.
    run(example, fmus, tmp_path / "pid0", "ctrl.Ki=0")
    pd = cli("run", REPO / "scenarios" / "paper-pd.toml", "--out", tmp_path / "pd",
             "--no-figures", "--quiet", "--fmu-dir", next(iter(fmus.values())).parent)
    assert pd.returncode == 0, pd.stderr
    t_own, cols_own, own = read_csv(tmp_path / "pid0" / "results.csv")
    t_pd, cols_pd, ref = read_csv(tmp_path / "pd" / "results.csv")
    assert np.array_equal(t_own, t_pd)
    for name in ("plant.q[1]", "plant.q[2]", "plant.q[3]", "plant.i[1]"):
        assert np.array_equal(own[:, cols_own.index(name)], ref[:, cols_pd.index(name)])
    assert np.array_equal(own[:, cols_own.index("ctrl.u_e[2]")],
                          ref[:, cols_pd.index("ctrl.u_e[2]")])


def test_integral_action_removes_most_of_the_joint_1_lag(example, fmus, tmp_path):
    pid = run(example, fmus, tmp_path / "pid")
    pd = run(example, fmus, tmp_path / "pid0", "ctrl.Ki=0")
    assert pid["rms_e"][0] < 0.5 * pd["rms_e"][0]
    assert pid["rms_u"] is not None and pid["controller"] == "PIDController"
