"""The master runs FMI 3.0 FMUs: the paper runs through the FMI 3.0 builds, and a
system that mixes FMI 2.0 and 3.0 FMUs with element-wise connections, equal the FMI
2.0 runs."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from uvms_cosim.cosim.output import read_csv

REPO = Path(__file__).resolve().parents[2]

pytestmark = pytest.mark.fmi


def cli(*args) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "uvms_cosim", *map(str, args)],
                          capture_output=True, text=True, timeout=600)


@pytest.fixture(scope="module")
def fmus3_dir(fmus3) -> Path:
    return next(iter(fmus3.values())).parent


def _run(scenario: Path, fmu_dir: Path, out: Path, *extra: str):
    done = cli("run", scenario, "--no-figures", "--quiet", "--fmu-dir", fmu_dir,
               "--out", out, *extra)
    assert done.returncode == 0, done.stderr
    return read_csv(out / "results.csv")


def _assert_columns_agree(a, b, tolerance: float = 1e-12) -> None:
    t_a, cols_a, data_a = a
    t_b, cols_b, data_b = b
    assert np.array_equal(t_a, t_b)
    assert cols_a == cols_b
    for k, name in enumerate(cols_a):
        error = np.max(np.abs(data_a[:, k] - data_b[:, k]))
        assert error <= tolerance, f"{name}: {error}"


@pytest.mark.parametrize("scenario", ["paper-nn.toml", "paper-pd.toml"])
def test_paper_run_through_fmi3_fmus_equals_fmi2(scenario, fmus, fmus3_dir, tmp_path):
    fmus2_dir = next(iter(fmus.values())).parent
    path = REPO / "scenarios" / scenario
    fmi2 = _run(path, fmus2_dir, tmp_path / "fmi2")
    fmi3 = _run(path, fmus3_dir, tmp_path / "fmi3")
    log = (tmp_path / "fmi3" / "log.txt").read_text()
    assert "fmi3InstantiateCoSimulation: instance 'plant'" in log
    _assert_columns_agree(fmi3, fmi2)


MIXED = """
name = "mixed"
connections = [
    ["plant.q", "ctrl.q"],
    ["plant.dq", "ctrl.dq"],
    ["plant.i", "ctrl.i"],
    ["traj.q_d", "ctrl.q_d"],
    ["traj.dq_d", "ctrl.dq_d"],
    ["traj.ddq_d", "ctrl.ddq_d"],
    # element by element into an FMI 3.0 array, out of order
    ["ctrl.u_e[3]", "plant.u_e[3]"],
    ["ctrl.u_e[1]", "plant.u_e[1]"],
    ["ctrl.u_e[2]", "plant.u_e[2]"],
]
record = ["plant.q", "plant.i", "ctrl.u_e", "ctrl.V1", "traj.q_d"]

[experiment]
start = 0.0
stop = 1.0
step = 1e-3

[components.plant]
fmu = "{plant}"
parameters = {{ m = [1.0, 1.0, 2.5], "q0[2]" = 0.1 }}

[components.traj]
fmu = "JointTrajectory"

[components.ctrl]
fmu = "{ctrl}"
parameters = {{ hidden = 8 }}
"""


def test_mixed_fmi2_and_fmi3_system_with_element_connections(fmus, fmus3_dir, tmp_path):
    """FMI 3.0 plant and controller, FMI 2.0 reference: the same run as all FMI 2.0,
    with the controller's command sent element by element into the plant's array and
    array parameters set element-wise and whole."""
    fmus2_dir = next(iter(fmus.values())).parent
    mixed = tmp_path / "mixed.toml"
    mixed.write_text(MIXED.format(plant=fmus3_dir / "UvmsArm.fmu",
                                  ctrl=fmus3_dir / "NNController.fmu"))
    all2 = tmp_path / "all2.toml"
    all2.write_text(MIXED.format(plant=fmus2_dir / "UvmsArm.fmu",
                                 ctrl=fmus2_dir / "NNController.fmu"))
    reference = _run(all2, fmus2_dir, tmp_path / "all2")
    result = _run(mixed, fmus2_dir, tmp_path / "mixed")
    _assert_columns_agree(result, reference)
    # The settings took effect: the run is not the default one.
    default = _run(REPO / "scenarios" / "paper-nn.toml", fmus2_dir, tmp_path / "nn",
                   "--stop", "1")
    q2 = reference[1].index("plant.q[2]")
    assert reference[2][0, q2] == 0.1 != default[2][0, default[1].index("plant.q[2]")]


def test_missing_fmu_in_a_folder_of_fmi3_builds_is_built_for_fmi3(fmus3, tmp_path):
    folder = tmp_path / "fmus3"
    folder.mkdir()
    for name in ("UvmsArm", "JointTrajectory", "PDController"):
        (folder / f"{name}.fmu").write_bytes(fmus3[name].read_bytes())
    done = cli("run", REPO / "scenarios" / "paper-nn.toml", "--no-figures", "--quiet",
               "--fmu-dir", folder, "--out", tmp_path / "out", "--stop", "0.01")
    assert done.returncode == 0, done.stderr
    assert f"building NNController for FMI 3.0 into {folder}" in done.stderr
    log = (tmp_path / "out" / "log.txt").read_text()
    assert "fmi3InstantiateCoSimulation: instance 'ctrl'" in log


STOPPER = """
from pythonfmu3 import Fmi3Causality, Fmi3Slave, Fmi3StepResult, Fmi3Variability, Float64


class Stopper(Fmi3Slave):
    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.time = 0.0
        self.y = 0.0
        self.register_variable(Float64("time", causality=Fmi3Causality.independent,
                                       variability=Fmi3Variability.continuous))
        self.register_variable(Float64("y", causality=Fmi3Causality.output,
                                       variability=Fmi3Variability.continuous))

    def do_step(self, current_time, step_size):
        self.time = current_time + step_size
        self.y = self.time
        return Fmi3StepResult(terminateSimulation=self.time >= 0.05 - 1e-12)
"""


def test_foreign_fmi3_fmu_that_ends_the_simulation(tmp_path):
    """A plain pythonfmu3 FMU (not ours, no guard) that sets terminateSimulation: the
    run ends at its time with the row of that time, and says so."""
    (tmp_path / "stopper.py").write_text(STOPPER)
    subprocess.run([sys.executable, "-m", "pythonfmu3", "build", "-f", "stopper.py",
                    "-d", "."], cwd=tmp_path, check=True, capture_output=True, timeout=300)
    scenario = tmp_path / "stop.toml"
    scenario.write_text('name = "stop"\nrecord = ["stop.y"]\n[experiment]\nstart = 0.0\n'
                        'stop = 0.1\nstep = 0.01\n[components.stop]\nfmu = "Stopper.fmu"\n')
    done = cli("run", scenario, "--no-figures", "--quiet", "--out", tmp_path / "out")
    assert done.returncode == 0, done.stderr
    assert done.stderr.splitlines()[-1] == (
        "uvms-cosim: stop: stopped early: stop (Stopper) ended the simulation at t = 0.05 s "
        "(terminateSimulation in the step from 0.04 s)")
    times, columns, data = read_csv(tmp_path / "out" / "results.csv")
    assert columns == ["stop.y"]
    assert np.array_equal(times, [0.0, 0.01, 0.02, 0.03, 0.04, 0.05])
    assert np.array_equal(data[:, 0], times)


@pytest.mark.parametrize("connection, message", [
    ('"plant.q", "ctrl.dq"',
     "units differ: 'plant.q[1]' is in rad, 'ctrl.dq[1]' in rad/s"),
    ('"plant.q[1]", "ctrl.q"',
     "vector lengths differ: 'plant.q[1]' has 1 elements, 'ctrl.q' has 3"),
])
def test_fmi3_arrays_get_the_unit_and_size_checks(fmus3, tmp_path, connection, message):
    scenario = tmp_path / "bad.toml"
    scenario.write_text(
        f'name = "bad"\nconnections = [[{connection}]]\n'
        f'[experiment]\nstart = 0.0\nstop = 0.01\nstep = 0.001\n'
        f'[components.plant]\nfmu = "{fmus3["UvmsArm"]}"\n'
        f'[components.ctrl]\nfmu = "{fmus3["PDController"]}"\n')
    done = cli("run", scenario, "--no-figures", "--quiet", "--out", tmp_path / "out")
    assert done.returncode == 2
    first = connection.replace('", "', '" -> "')
    assert done.stderr == (f"uvms-cosim: error: {scenario}: connections #1 ({first}): "
                           f"{message}\n")


def test_run_from_a_start_time_other_than_zero_equals_fmi2(fmus, fmus3_dir, tmp_path):
    """The FMI 3.0 FMUs start at the experiment's start time (which pythonfmu3 does not
    pass on; the guard does), as the FMI 2.0 ones do."""
    from uvms_cosim.model.trajectory import SinusoidalTrajectory

    fmus2_dir = next(iter(fmus.values())).parent
    text = (REPO / "scenarios" / "paper-nn.toml").read_text(encoding="utf-8")
    assert text.count("start = 0.0\n") == 1 and text.count("stop = 5.0\n") == 1
    scenario = tmp_path / "late.toml"
    scenario.write_text(text.replace("start = 0.0\n", "start = 1.0\n")
                        .replace("stop = 5.0\n", "stop = 1.2\n"), encoding="utf-8")
    fmi2 = _run(scenario, fmus2_dir, tmp_path / "fmi2")
    fmi3 = _run(scenario, fmus3_dir, tmp_path / "fmi3")
    _assert_columns_agree(fmi3, fmi2)
    time, columns, data = fmi3
    assert (time[0], len(time)) == (1.0, 201)
    # The reference starts where the trajectory is at t = 1 s, not at t = 0.
    q_d = SinusoidalTrajectory().evaluate(1.0)[0]
    assert [data[0, columns.index(f"traj.q_d[{k}]")] for k in (1, 2, 3)] == q_d
