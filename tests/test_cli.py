"""The uvms-cosim command line, through a subprocess as users call it.

Each FMU run takes its own process: FMUs that embed Python share the interpreter of
the process that loads them.
"""

from __future__ import annotations

import io
import json
import os
import pty
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from uvms_cosim.cosim.progress import Progress
from uvms_cosim.cosim.service import execute, prepare

ROOT = Path(__file__).resolve().parents[1]
SCENARIOS = ROOT / "scenarios"
INTERFACE_KEYS = {"rms_e", "max_e", "rms_u", "rms_i", "rms_ee", "max_ee", "energy",
                  "pulse_peak_e", "wall_time", "steps"}

sys.path.insert(0, str(Path(__file__).parent / "toy_fmu"))
from build_toy import build_toy  # noqa: E402


def cli(*args, cwd: Path | None = None) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "uvms_cosim", *map(str, args)],
                          capture_output=True, text=True, cwd=cwd)


def short(tmp_path: Path, name: str, stop: float = 0.2) -> Path:
    """A copy of a shipped scenario that stops at ``stop`` s."""
    text = (SCENARIOS / f"{name}.toml").read_text(encoding="utf-8")
    assert "stop = 5.0" in text
    path = tmp_path / f"{name}.toml"
    path.write_text(text.replace("stop = 5.0", f"stop = {stop}"), encoding="utf-8")
    return path


def read_csv(path: Path) -> tuple[list[str], np.ndarray]:
    with open(path, encoding="utf-8") as f:
        header = f.readline().strip().split(",")
    return header, np.loadtxt(path, delimiter=",", skiprows=1, ndmin=2)


@pytest.fixture(scope="module")
def fmu_dir(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("fmus")
    done = cli("build", "--out", out)
    assert done.returncode == 0, done.stderr
    assert sorted(Path(p).name for p in done.stdout.split()) == [
        "JointTrajectory.fmu", "NNController.fmu", "PDController.fmu", "UvmsArm.fmu",
        "Vehicle.fmu", "VehicleController.fmu"]
    return out


# --------------------------------------------------------------------------- bad input
def test_toml_syntax_error(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text("[experiment]\nstop = 5.0\nstep = \n", encoding="utf-8")
    done = cli("run", bad, "--out", tmp_path / "out")
    assert done.returncode == 2
    assert done.stderr == (f"uvms-cosim: error: {bad}: invalid TOML: Invalid value (at line "
                           "3, column 8)\n")
    assert "Traceback" not in done.stderr
    assert not (tmp_path / "out").exists()


def test_unknown_fmu(tmp_path):
    text = (SCENARIOS / "paper-pd.toml").read_text(encoding="utf-8")
    bad = tmp_path / "bad.toml"
    bad.write_text(text.replace('fmu = "PDController"', 'fmu = "PIDController"'),
                   encoding="utf-8")
    done = cli("run", bad, "--out", tmp_path / "out")
    assert done.returncode == 2
    assert done.stderr == (
        f"uvms-cosim: error: {bad}: components.ctrl.fmu: unknown FMU 'PIDController'; "
        "expected a built-in name (JointTrajectory, NNController, PDController, UvmsArm, Vehicle, "
            "VehicleController) or a "
        "path to an .fmu file\n")
    assert not (tmp_path / "out").exists()


@pytest.mark.fmi
def test_non_numeric_set(tmp_path, fmu_dir):
    scenario = short(tmp_path, "paper-pd")
    done = cli("run", scenario, "--out", tmp_path / "out", "--fmu-dir", fmu_dir,
               "--set", "ctrl.lambda1=fast")
    assert done.returncode == 2
    assert done.stderr == (f"uvms-cosim: error: {scenario}: --set ctrl.lambda1=fast: "
                           "'ctrl.lambda1' is Real: expected a Real number, got 'fast'\n")
    assert not (tmp_path / "out").exists()


@pytest.mark.fmi
def test_parameter_rejected_by_the_fmu(tmp_path, fmu_dir):
    scenario = short(tmp_path, "paper-nn")
    done = cli("run", scenario, "--out", tmp_path / "out", "--fmu-dir", fmu_dir,
               "--set", "plant.m[1]=-1")
    assert done.returncode == 2
    assert done.stderr == (
        f"uvms-cosim: error: {scenario}: plant (UvmsArm): initialization failed: invalid "
        "parameter value: arm.m[1] must be > 0, got -1.0 (fmi2ExitInitializationMode "
        "returned error)\n")
    assert not (tmp_path / "out").exists()


def test_parameter_rejected_in_process(tmp_path):
    scenario = short(tmp_path, "paper-nn")
    done = cli("run", scenario, "--out", tmp_path / "out", "--in-process",
               "--set", "plant.m[1]=-1")
    assert done.returncode == 2
    assert done.stderr == (f"uvms-cosim: error: {scenario}: plant (UvmsArm): invalid "
                           "parameter value: arm.m[1] must be > 0, got -1.0\n")
    assert not (tmp_path / "out").exists()


def test_in_process_needs_the_standard_wiring(tmp_path):
    text = (SCENARIOS / "paper-pd.toml").read_text(encoding="utf-8")
    path = tmp_path / "odd.toml"
    path.write_text(text.replace('    ["plant.dq", "ctrl.dq"],\n', ""), encoding="utf-8")
    with pytest.raises(ValueError) as info:
        prepare(str(path), in_process=True)
    assert str(info.value) == (f"{path}: connections: --in-process needs the standard wiring; "
                               "missing plant.dq[1] -> ctrl.dq[1]")


# --------------------------------------------------------------------------- runs
@pytest.mark.fmi
@pytest.mark.parametrize("name", ["paper-nn", "paper-pd", "paper-nn-aw-saturated"])
def test_in_process_agrees_with_the_fmus(tmp_path, fmu_dir, name):
    scenario = short(tmp_path, name)
    out = tmp_path / "out"
    done = cli("run", scenario, "--out", out, "--fmu-dir", fmu_dir)
    assert done.returncode == 0, done.stderr
    header, table = read_csv(out / "results.csv")
    assert header[0] == "time"
    assert table.shape == (201, len(header))

    reference = execute(prepare(str(scenario), in_process=True), progress=False)
    assert header[1:] == reference.columns
    np.testing.assert_array_equal(table[:, 0], reference.time)
    difference = np.abs(table[:, 1:] - reference.data)
    worst = int(np.argmax(np.max(difference, axis=0)))
    assert np.max(difference) <= 1e-9, f"{reference.columns[worst]} differs"

    metrics = json.loads((out / "metrics.json").read_text(encoding="utf-8"))
    assert INTERFACE_KEYS <= set(metrics)
    assert metrics["steps"] == 200 and metrics["partial"] is None
    assert metrics["scenario"] == name and metrics["mode"] == "fmi"
    assert len(metrics["rms_e"]) == 3 and metrics["pulse_peak_e"] is None  # stops at 0.2 s
    figures = {p.name for p in out.glob("*.png")}
    assert {"joints.png", "ee_axes.png", "ee_3d.png", "voltages.png"} <= figures
    assert ("nn.png" in figures) == name.startswith("paper-nn")
    assert "| rms_e | rad |" in done.stdout
    units = json.loads((out / "results.units.json").read_text(encoding="utf-8"))
    assert list(units) == header
    assert (units["time"], units["plant.q[1]"], units["ctrl.u_e[3]"], units["plant.w[2]"]) \
        == ("s", "rad", "V", "N.m")
    assert metrics["controller"] == ("NNController" if name.startswith("paper-nn") else
                                     "PDController")


@pytest.mark.fmi
def test_jacobi_delays_the_controller_by_one_step(tmp_path, fmu_dir):
    scenario = short(tmp_path, "paper-pd", stop=0.05)
    tables = {}
    for algorithm in ("gauss-seidel", "jacobi"):
        out = tmp_path / algorithm
        done = cli("run", scenario, "--out", out, "--fmu-dir", fmu_dir, "--algorithm",
                   algorithm, "--no-figures")
        assert done.returncode == 0, done.stderr
        header, table = read_csv(out / "results.csv")
        tables[algorithm] = {c: table[:, j] for j, c in enumerate(header)}
    for algorithm, lag in (("gauss-seidel", 0), ("jacobi", 1)):
        s = tables[algorithm]
        for k in (1, 2, 3):
            law = 300.0 * (s[f"traj.dq_d[{k}]"] - s[f"plant.dq[{k}]"]) \
                + 300.0 * (s[f"traj.q_d[{k}]"] - s[f"plant.q[{k}]"])
            u = s[f"ctrl.u_e[{k}]"]
            n = len(u)
            np.testing.assert_allclose(u[lag:], law[:n - lag], rtol=1e-12, atol=1e-9)
    assert not np.allclose(tables["jacobi"]["plant.q[1]"], tables["gauss-seidel"]["plant.q[1]"],
                           rtol=0, atol=1e-12)


@pytest.mark.fmi
def test_compare_writes_one_table_and_overlays(tmp_path, fmu_dir):
    nn, pd = short(tmp_path, "paper-nn"), short(tmp_path, "paper-pd")
    out = tmp_path / "cmp"
    done = cli("compare", nn, pd, "--out", out, "--fmu-dir", fmu_dir)
    assert done.returncode == 0, done.stderr
    data = json.loads((out / "metrics.json").read_text(encoding="utf-8"))
    assert data["scenarios"] == ["paper-nn", "paper-pd"]
    assert INTERFACE_KEYS <= set(data["metrics"]["paper-pd"])
    table = (out / "metrics.md").read_text(encoding="utf-8")
    assert table.splitlines()[0] == "| metric | unit | paper-nn | paper-pd |"
    assert "| energy | J |" in table and "| rms_u | V |" in table
    for name in ("joints.png", "ee_axes.png", "ee_3d.png", "errors.png", "voltages.png",
                 "nn.png"):
        assert (out / name).is_file()
    assert (out / "paper-nn" / "results.csv").is_file()
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".cmp.")]
    # Not on a terminal: one line as each run starts and ends.
    assert [line.split(" in ")[0] for line in done.stderr.splitlines()] == [
        "running paper-nn", "finished paper-nn", "running paper-pd", "finished paper-pd"]


@pytest.mark.fmi
def test_compare_progress_on_a_terminal_and_under_quiet(tmp_path, fmu_dir):
    nn, pd = short(tmp_path, "paper-nn"), short(tmp_path, "paper-pd")
    quiet = cli("compare", nn, pd, "--out", tmp_path / "q", "--fmu-dir", fmu_dir, "--quiet",
                "--no-figures")
    assert (quiet.returncode, quiet.stderr) == (0, "")
    # On a terminal each run redraws its own progress line, as `run` does.
    leader, follower = pty.openpty()
    try:
        done = subprocess.run([sys.executable, "-m", "uvms_cosim", "compare", str(nn), str(pd),
                               "--out", str(tmp_path / "t"), "--fmu-dir", str(fmu_dir),
                               "--no-figures"], stdout=subprocess.DEVNULL, stderr=follower,
                              timeout=300)
        os.close(follower)
        follower = -1
        shown = b""
        while True:
            try:
                data = os.read(leader, 65536)
            except OSError:  # the terminal's other end is closed: all read
                break
            if not data:
                break
            shown += data
    finally:
        os.close(leader)
        if follower >= 0:
            os.close(follower)
    assert done.returncode == 0
    text = shown.decode()
    for label in ("paper-nn", "paper-pd"):
        assert f"\r{label} [##############################] t = " in text
    assert "running paper-nn" not in text


@pytest.mark.fmi
def test_failing_fmu_gives_partial_results(tmp_path):
    fmu = build_toy(tmp_path)
    scenario = tmp_path / "toy.toml"
    scenario.write_text(f"""
[experiment]
stop = 1.0
step = 0.1

[components.lag]
fmu = "{fmu.name}"
parameters = {{ u = 1.0, fail_at = 4 }}
""", encoding="utf-8")
    out = tmp_path / "out"
    done = cli("run", scenario, "--out", out)
    assert done.returncode == 1
    reason = ("lag (FirstOrder): doStep failed at t = 0.3 s: step 4 at t=0.30000000000000004 s "
              "refused on purpose (fmi2DoStep returned discard)")
    assert done.stderr.splitlines()[-1] == (
        f"uvms-cosim: toy: run failed at t = 0.3 s, results are partial: {reason}")
    metrics = json.loads((out / "metrics.json").read_text(encoding="utf-8"))
    assert metrics["partial"] == {"time": 0.30000000000000004, "instance": "lag",
                                  "reason": reason}
    assert metrics["steps"] == 3
    header, table = read_csv(out / "results.csv")
    assert header == ["time", "lag.y", "lag.steps", "lag.positive"]
    np.testing.assert_allclose(table[:, 1], 1.0 - np.exp(-table[:, 0]), rtol=0, atol=1e-14)
    assert table.shape == (4, 4)
    assert "PARTIAL" in done.stdout


def test_progress_line():
    stream = io.StringIO()
    bar = Progress("run", 0.0, 1e-3, stream=stream, period=0.0)
    bar(2500, 5000)
    line = stream.getvalue().strip()
    assert line.startswith("run [###############...............] t = 2.500 s  50.0% ")
    assert line.endswith("x real time")


@pytest.mark.fmi
@pytest.mark.slow
def test_paper_comparison_shape(tmp_path, fmu_dir):
    """The full 5 s paper runs: the expected shape of docs/model.md."""
    out = tmp_path / "paper"
    done = cli("compare", SCENARIOS / "paper-nn.toml", SCENARIOS / "paper-pd.toml", "--out",
               out, "--fmu-dir", fmu_dir, "--no-figures")
    assert done.returncode == 0, done.stderr
    m = json.loads((out / "metrics.json").read_text(encoding="utf-8"))["metrics"]
    nn, pd = m["paper-nn"], m["paper-pd"]
    # PD: joint 1 lags by about the mean disturbance over the static stiffness.
    assert 0.25 < pd["rms_e"][0] < 0.40
    assert nn["rms_e"][0] < pd["rms_e"][0] / 10
    assert max(nn["peak_u"]) > 5 * max(pd["peak_u"])


@pytest.mark.fmi
def test_compare_makes_every_scenarios_fmus_ready_at_once(tmp_path, fmu_dir):
    # The missing FMUs of both scenarios are built in one go, said in one line.
    folder = tmp_path / "fmus"
    folder.mkdir()
    for name in ("NNController", "UvmsArm"):
        shutil.copy2(fmu_dir / f"{name}.fmu", folder)
    done = cli("compare", SCENARIOS / "paper-nn.toml", SCENARIOS / "paper-pd.toml", "--out",
               tmp_path / "cmp", "--fmu-dir", folder, "--stop", "0.05", "--no-figures",
               "--quiet")
    assert done.returncode == 0, done.stderr
    assert done.stderr == f"building JointTrajectory, PDController into {folder}\n"
