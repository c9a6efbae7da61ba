"""Re-plotting results on disk: roles from column names, labels, and refusals."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from uvms_cosim import __version__
from uvms_cosim.studies.replot import ReplotError, find_roles, load_curves, read_results


def write_results(path: Path, columns: list[str], rows: int = 20) -> Path:
    t = np.linspace(0.0, 0.019, rows)
    table = np.column_stack([t] + [np.sin(t * (k + 1)) for k in range(len(columns))])
    np.savetxt(path, table, delimiter=",", header=",".join(["time", *columns]),
               comments="", fmt="%.17g")
    return path


RUN_COLUMNS = ["plant.q[1]", "plant.q[2]", "traj.q_d[1]", "traj.q_d[2]", "ctrl.u_e[1]",
               "ctrl.u_e[2]", "ctrl.V1"]


def test_roles_come_from_the_variable_names(tmp_path):
    time, signals = read_results(write_results(tmp_path / "r.csv", RUN_COLUMNS))
    assert len(time) == 20
    assert find_roles(signals) == {"q": ("plant", "q"), "q_d": ("traj", "q_d"),
                                   "u": ("ctrl", "u_e"), "V1": ("ctrl", "V1")}
    run = load_curves(tmp_path / "r.csv")
    assert run.label == "r" and run.controller == "NNController"
    assert np.array_equal(run.role("q")[:, 1], signals["plant.q[2]"])


def test_bare_names_of_a_single_fmu_and_fmpys_quoted_header(tmp_path):
    path = tmp_path / "fmpy.csv"
    path.write_text('"time","q[1]","i[1]"\n0.0,1.0,2.0\n0.001,1.5,2.5\n', encoding="utf-8")
    _, signals = read_results(path)
    assert find_roles(signals) == {"q": ("", "q"), "i": ("", "i")}
    assert load_curves(path).role("q")[:, 0].tolist() == [1.0, 1.5]


def test_an_ambiguous_role_is_refused_unless_given(tmp_path):
    path = write_results(tmp_path / "r.csv", ["plant.q[1]", "ctrl.q[1]"])
    _, signals = read_results(path)
    with pytest.raises(ReplotError) as err:
        find_roles(signals, file=path)
    assert str(err.value) == (f"{path}: the role 'q' could be any of ctrl.q, plant.q; "
                              "choose one with --role q=INSTANCE.VARIABLE")
    assert find_roles(signals, {"q": "plant.q"}, path) == {"q": ("plant", "q")}
    with pytest.raises(ReplotError, match=r"--role q=arm.q: no such signal in the file"):
        find_roles(signals, {"q": "arm.q"}, path)


def test_the_label_comes_from_metrics_json_beside_the_file(tmp_path):
    folder = tmp_path / "paper-pd"
    folder.mkdir()
    write_results(folder / "results.csv", RUN_COLUMNS[:4])
    (folder / "metrics.json").write_text(json.dumps({"scenario": "paper-pd",
                                                     "controller": "PDController"}))
    run = load_curves(folder / "results.csv")
    assert (run.label, run.controller) == ("paper-pd", "PDController")
    assert load_curves(folder / "results.csv", label="mine").label == "mine"


def cli(*args, cwd=None) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "uvms_cosim", *map(str, args)],
                          capture_output=True, text=True, cwd=cwd, timeout=300)


def test_plot_command_draws_and_refuses_bad_input(tmp_path):
    good = write_results(tmp_path / "r.csv", RUN_COLUMNS)
    out = tmp_path / "figs"
    done = cli("plot", good, "--out", out, "--label", "nn")
    assert done.returncode == 0, done.stderr
    assert sorted(p.name for p in out.iterdir()) == [".uvms-cosim.json", "errors.png",
                                                     "joints.png", "nn.png", "voltages.png"]
    bad = tmp_path / "notes.txt"
    bad.write_text("not a table\n")
    done = cli("plot", bad, "--out", tmp_path / "none")
    assert done.returncode == 2
    assert done.stderr == f"uvms-cosim: error: {bad}: expected a CSV whose first column " \
                          "is 'time'\n"
    assert not (tmp_path / "none").exists()
    done = cli("plot", good, "--label", "a", "--label", "b", "--out", tmp_path / "none")
    assert (done.returncode, done.stderr) == (2, "uvms-cosim: error: 2 --label for 1 file(s); "
                                                 "expected at most one per file\n")
    assert [p.name for p in tmp_path.iterdir() if p.name.startswith(".")] == []


def test_version():
    done = cli("--version")
    assert (done.returncode, done.stdout) == (0, f"uvms-cosim {__version__}\n")
