"""Sweeps of real FMU co-simulations on Dask: a LocalCluster and a scheduler by address."""

from __future__ import annotations

import contextlib
import json
import os
import re
import shutil
import signal
import sqlite3
import subprocess
import sys
import time
from pathlib import Path

import psutil
import pytest

from uvms_cosim.fmi.build import build_fmus
from uvms_cosim.studies.sweep import (
    Progress,
    SweepInterruptedError,
    dask_client,
    expand_cases,
    load_sweep,
    run_sweep,
)
from uvms_cosim.studies.sweep_store import SweepStore

REPO = Path(__file__).resolve().parents[2]
STOP = 0.3  # s: short cases, the machinery is under test, not the controllers
IGNORED = {"wall_time", "realtime_factor"}  # timing, not results
WORKER_RESTART = 180  # s: longest wait for a killed worker's replacement


@pytest.fixture(scope="module")
def fmu_dir(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("fmus")
    build_fmus(out)
    return out


@pytest.fixture(scope="module")
def scenarios(tmp_path_factory) -> Path:
    """The paper's NN and PD scenarios, cut to STOP seconds, as files of their own."""
    folder = tmp_path_factory.mktemp("scenarios")
    for name in ("nn", "pd"):
        text = (REPO / "scenarios" / f"paper-{name}.toml").read_text(encoding="utf-8")
        assert "stop = 5.0" in text
        (folder / f"{name}.toml").write_text(text.replace("stop = 5.0", f"stop = {STOP}"),
                                             encoding="utf-8")
    return folder


@pytest.fixture(scope="module")
def client():
    with dask_client(workers=2) as c:
        yield c


def write_sweep(folder: Path, scenarios: Path, body: str, labels=("NN", "PD")) -> Path:
    lines = ["[scenarios]"] + [f'{k} = "{scenarios / (k.lower() + ".toml")}"' for k in labels]
    path = folder / "sweep.toml"
    path.write_text("\n".join(lines) + "\n" + body, encoding="utf-8")
    return path


def results(out: Path) -> dict[str, dict]:
    with SweepStore.open(out / "sweep.sqlite", resume=True) as store:
        return {r.case_id: r for r in store.rows()}


def without_timing(metrics: dict) -> dict:
    return {k: v for k, v in metrics.items() if k not in IGNORED}


def run_cli(args: list[str], cwd: Path, timeout: float = 120) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, *args], cwd=cwd, capture_output=True, text=True,
                          timeout=timeout)


def listening(pid: int) -> set[tuple[str, int]]:
    """The (address, port) pairs on which a process listens (TCP)."""
    return {(c.laddr.ip, c.laddr.port) for c in psutil.Process(pid).net_connections("inet")
            if c.status == psutil.CONN_LISTEN}


def test_local_cluster_listens_on_loopback_only(client):
    info = client.scheduler_info()
    assert info["address"].startswith("tcp://127.0.0.1:")
    assert len(info["workers"]) == 2
    for address, worker in info["workers"].items():
        assert address.startswith("tcp://127.0.0.1:")
        assert worker["nanny"].startswith("tcp://127.0.0.1:")
    # What the sockets say, not only what Dask reports: every listening socket of
    # the scheduler (this process), of the workers and of their nannies, the
    # scheduler's HTTP routes included, is on loopback.
    ours = listening(os.getpid())
    assert {("127.0.0.1", port) for port in info["services"].values()} <= ours
    workers = set(client.run(os.getpid).values())
    nannies = {psutil.Process(p).ppid() for p in workers}
    for pid in workers | nannies | {os.getpid()}:
        sockets = listening(pid)
        assert sockets and {ip for ip, _ in sockets} == {"127.0.0.1"}, (pid, sockets)


def test_sweep_gives_the_metrics_of_the_same_runs_one_by_one(client, fmu_dir, scenarios,
                                                              tmp_path):
    spec = load_sweep(write_sweep(tmp_path, scenarios, "[seeds]\ncount = 3\n"))
    outcome = run_sweep(spec, tmp_path / "out", client=client, fmu_dir=fmu_dir,
                        progress_stream=None)
    assert (outcome.total, outcome.ran, outcome.done, outcome.failed) == (6, 6, 6, 0)
    rows = results(tmp_path / "out")
    assert len({r.worker for r in rows.values()}) == 2  # both workers took cases
    # The reference: `uvms-cosim run SCENARIO --set ...`, one process per case, two
    # at a time; plus each scenario's worst case from the file the sweep wrote.
    jobs = {}
    for case in expand_cases(spec):
        cmd = ["-m", "uvms_cosim", "run", case.scenario_file, "--out",
               str(tmp_path / case.case_id), "--quiet", "--no-figures", "--fmu-dir",
               str(fmu_dir)]
        for text in case.overrides:
            cmd += ["--set", text]
        jobs[case.case_id] = cmd
    for label in ("NN", "PD"):
        jobs[f"worst-{label}"] = ["-m", "uvms_cosim", "run",
                                  str(tmp_path / "out" / f"worst-{label}.toml"), "--out",
                                  str(tmp_path / f"worst-{label}"), "--quiet",
                                  "--no-figures", "--fmu-dir", str(fmu_dir)]
    pending = list(jobs.items())
    running: list[tuple[str, subprocess.Popen]] = []
    while pending or running:
        while pending and len(running) < 2:
            key, cmd = pending.pop(0)
            running.append((key, subprocess.Popen([sys.executable, *cmd], cwd=tmp_path,
                                                  stdout=subprocess.DEVNULL,
                                                  stderr=subprocess.PIPE, text=True)))
        key, proc = running.pop(0)
        _, err = proc.communicate(timeout=120)
        assert proc.returncode == 0, err
    for cid, row in rows.items():
        alone = json.loads((tmp_path / cid / "metrics.json").read_text())
        expected = {k: alone[k] for k in row.metrics}
        assert without_timing(row.metrics) == without_timing(expected), cid
        assert row.metrics["steps"] == round(STOP / 1e-3)
    summary = json.loads((tmp_path / "out" / "summary.json").read_text())
    for label in ("NN", "PD"):
        worst = summary["worst"][label]
        alone = json.loads((tmp_path / f"worst-{label}" / "metrics.json").read_text())
        assert alone["rms_ee"] == worst["rms_ee"]
        assert worst["rms_ee"] == max(r.metrics["rms_ee"] for r in rows.values()
                                      if r.scenario == label)


def test_limit_runs_and_reports_only_the_first_cases(client, fmu_dir, scenarios, tmp_path):
    sweep = write_sweep(tmp_path, scenarios, "[seeds]\ncount = 3\n[experiment]\nstop = 0.05\n")
    spec = load_sweep(sweep)
    first = expand_cases(spec)[:2]
    outcome = run_sweep(spec, tmp_path / "out", client=client, fmu_dir=fmu_dir,
                        progress_stream=None, limit=2)
    assert (outcome.total, outcome.ran, outcome.done) == (2, 2, 2)
    assert set(results(tmp_path / "out")) == {c.case_id for c in first}


def test_invalid_parameter_is_a_failed_case_with_the_fmus_message(client, fmu_dir,
                                                                   scenarios, tmp_path):
    spec = load_sweep(write_sweep(tmp_path, scenarios, '[grid]\n"plant.m[1]" = [-1.0, 1.0]\n',
                                  labels=("NN",)))
    outcome = run_sweep(spec, tmp_path / "out", client=client, fmu_dir=fmu_dir,
                        progress_stream=None)
    assert (outcome.done, outcome.failed) == (1, 1)
    by_mass = {r.params["plant.m[1]"]: r for r in results(tmp_path / "out").values()}
    bad = by_mass[-1.0]
    assert bad.status == "failed" and bad.metrics is None
    assert "plant (UvmsArm)" in bad.error
    assert "m[1] must be > 0, got -1.0" in bad.error  # the FMU's own words
    assert by_mass[1.0].status == "done" and by_mass[1.0].error is None


def test_resume_after_an_interruption_runs_only_the_unfinished_cases(
        client, fmu_dir, scenarios, tmp_path, monkeypatch):
    spec = load_sweep(write_sweep(tmp_path, scenarios, "[seeds]\ncount = 6\n",
                                  labels=("PD",)))
    update = Progress.update

    def interrupt_after_two(self, failed):
        update(self, failed)
        if self.done == 2:
            raise KeyboardInterrupt  # Ctrl-C while results are arriving

    monkeypatch.setattr(Progress, "update", interrupt_after_two)
    with pytest.raises(SweepInterruptedError, match="--resume"):
        run_sweep(spec, tmp_path / "out", client=client, fmu_dir=fmu_dir,
                  progress_stream=None)
    monkeypatch.setattr(Progress, "update", update)
    before = results(tmp_path / "out")
    finished = {k for k, r in before.items() if r.status == "done"}
    assert len(before) == 6 and len(finished) == 2
    outcome = run_sweep(spec, tmp_path / "out", client=client, fmu_dir=fmu_dir,
                        progress_stream=None, resume=True)
    assert (outcome.ran, outcome.done, outcome.pending) == (4, 6, 0)
    after = results(tmp_path / "out")
    assert all(r.runs == 1 for r in after.values())  # no case ran twice
    assert all(after[k].metrics == before[k].metrics for k in finished)
    # A third time: nothing left to do, and no cluster is needed for it.
    again = run_sweep(spec, tmp_path / "out", client=None, scheduler="tcp://127.0.0.1:9",
                      fmu_dir=fmu_dir, progress_stream=None, resume=True)
    assert (again.ran, again.done) == (0, 6)


def test_a_killed_worker_loses_no_case(client, fmu_dir, scenarios, tmp_path, monkeypatch):
    spec = load_sweep(write_sweep(tmp_path, scenarios, "[seeds]\ncount = 8\n",
                                  labels=("NN",)))
    update = Progress.update
    killed = []

    def kill_a_worker(self, failed):
        update(self, failed)
        if not killed:
            # The worker that did not deliver this result is busy with another case.
            pids = client.run(os.getpid)
            last = max(results(tmp_path / "out").values(), key=lambda r: r.finished or 0)
            victim = next(p for p in pids.values() if not last.worker.endswith(f":{p}"))
            os.kill(victim, signal.SIGKILL)
            killed.append(victim)

    monkeypatch.setattr(Progress, "update", kill_a_worker)
    outcome = run_sweep(spec, tmp_path / "out", client=client, fmu_dir=fmu_dir,
                        progress_stream=None)
    assert killed
    assert (outcome.total, outcome.done, outcome.failed, outcome.pending) == (8, 8, 0, 0)
    rows = results(tmp_path / "out")
    assert len(rows) == 8 and all(r.runs == 1 for r in rows.values())
    # The nanny restarts it for the next test: a new process that imports Dask and
    # numpy, which on a loaded 2-core machine took over a minute once.
    client.wait_for_workers(2, timeout=WORKER_RESTART)


def test_a_case_whose_worker_dies_every_time_is_recorded_as_failed(client, fmu_dir, scenarios,
                                                                   tmp_path):
    # What an FMU that crashes its process (a segmentation fault) does to a sweep:
    # every worker that runs the case dies. The scheduler gives up on the case after
    # its allowed failures, and on the cases queued on the same workers too; those
    # get a run alone at the end, and finish.
    from distributed.diagnostics.plugin import WorkerPlugin

    spec = load_sweep(write_sweep(tmp_path, scenarios, "[seeds]\ncount = 5\n",
                                  labels=("NN",)))
    victim = expand_cases(spec)[1].case_id

    class DieOnTheCase(WorkerPlugin):
        def transition(self, key, start, finish, **kwargs):
            if finish == "executing" and f"uvms-case-{victim}-" in str(key):
                os._exit(1)

    client.register_plugin(DieOnTheCase(), name="die-on-the-case")
    try:
        outcome = run_sweep(spec, tmp_path / "out", client=client, fmu_dir=fmu_dir,
                            progress_stream=None)
    finally:
        client.unregister_worker_plugin("die-on-the-case")
    assert (outcome.total, outcome.done, outcome.failed, outcome.pending) == (5, 4, 1, 0)
    rows = results(tmp_path / "out")
    assert all(r.runs == 1 for r in rows.values())
    assert rows[victim].status == "failed" and rows[victim].metrics is None
    assert rows[victim].error.startswith("the worker process died while running this case, "
                                         "several times (a crashing FMU?): ")
    assert all(r.status == "done" for cid, r in rows.items() if cid != victim)
    client.wait_for_workers(2, timeout=WORKER_RESTART)  # the nannies restart them


def self_signed(folder: Path) -> tuple[str, str]:
    """(certificate, key) PEM files of a throw-away self-signed certificate."""
    cert, key = folder / "cert.pem", folder / "key.pem"
    subprocess.run(["openssl", "req", "-x509", "-newkey", "rsa:2048", "-nodes", "-days", "1",
                    "-subj", "/CN=uvms-cosim-test", "-keyout", str(key), "-out", str(cert)],
                   check=True, capture_output=True)
    return str(cert), str(key)


@pytest.mark.parametrize("protocol", [
    "tcp",
    pytest.param("tls", marks=pytest.mark.skipif(shutil.which("openssl") is None,
                                                 reason="no openssl to make certificates")),
])
def test_sweep_on_a_dask_scheduler_and_worker_started_by_address(
        protocol, client, fmu_dir, scenarios, tmp_path):
    sweep = write_sweep(tmp_path, scenarios, "[seeds]\ncount = 2\n")
    tls: list[str] = []
    if protocol == "tls":
        cert, key = self_signed(tmp_path)
        tls = ["--tls-ca-file", cert, "--tls-cert", cert, "--tls-key", key]
    info = tmp_path / "scheduler.json"
    procs = []
    try:
        procs.append(subprocess.Popen(
            [sys.executable, "-m", "dask", "scheduler", "--host", "127.0.0.1", "--port", "0",
             "--protocol", protocol, "--no-dashboard", "--scheduler-file", str(info), *tls],
            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL))
        deadline = time.monotonic() + 60
        address = None
        while address is None:
            assert time.monotonic() < deadline and procs[0].poll() is None
            time.sleep(0.1)
            try:
                address = json.loads(info.read_text())["address"]
            except (FileNotFoundError, ValueError, KeyError):
                continue
        assert address.startswith(f"{protocol}://127.0.0.1:")
        procs.append(subprocess.Popen(
            [sys.executable, "-m", "dask", "worker", address, "--nworkers", "2", "--nthreads",
             "1", "--host", "127.0.0.1", "--no-dashboard", *tls],
            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL))
        done = run_cli(["-m", "uvms_cosim", "sweep", str(sweep), "--scheduler", address,
                        "--out", str(tmp_path / "remote"), "--fmu-dir", str(fmu_dir), *tls],
                       cwd=tmp_path)
        assert done.returncode == 0, done.stderr
        assert "4 cases: 4 done, 0 failed" in done.stdout
        assert done.stderr == ""  # no progress bar when stderr is not a terminal
    finally:
        for proc in reversed(procs):
            proc.send_signal(signal.SIGINT)
        for proc in reversed(procs):
            try:
                proc.wait(timeout=20)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait()
    # The same cases on the local cluster give the same numbers.
    local = run_sweep(load_sweep(sweep), tmp_path / "local", client=client, fmu_dir=fmu_dir,
                      progress_stream=None, report=False)
    assert local.done == 4
    remote, here = results(tmp_path / "remote"), results(tmp_path / "local")
    assert remote.keys() == here.keys()
    for cid in here:
        assert without_timing(remote[cid].metrics) == without_timing(here[cid].metrics)


def done_count(store: Path) -> int:
    """Finished cases in a store, read as another process would (the CLI writes it)."""
    try:
        # closing(): a connection's own "with" only commits, and the connection (in a
        # reference cycle with its statement cache) would stay open until a garbage
        # collection, keeping the store's -wal and -shm files beside it.
        with contextlib.closing(sqlite3.connect(store, timeout=5)) as db:
            return db.execute("SELECT count(*) FROM cases WHERE status != 'pending'"
                              ).fetchone()[0]
    except sqlite3.OperationalError:  # not created yet
        return 0


@pytest.mark.slow
def test_cli_survives_ctrl_c_and_a_killed_client(fmu_dir, scenarios, tmp_path):
    sweep = write_sweep(tmp_path, scenarios, "[experiment]\nstop = 1.0\n[seeds]\ncount = 10\n",
                        labels=("NN",))
    out = tmp_path / "out"
    cmd = [sys.executable, "-m", "uvms_cosim", "sweep", str(sweep), "--workers", "2", "--out",
           str(out), "--fmu-dir", str(fmu_dir)]

    def start_and_stop(extra: list[str], sig: int, after: int) -> subprocess.CompletedProcess:
        # A session of its own, so that Ctrl-C can reach the whole process group, the
        # local cluster's workers included, as a terminal's does.
        proc = subprocess.Popen(cmd + extra, cwd=tmp_path, stdout=subprocess.PIPE,
                                stderr=subprocess.PIPE, text=True, start_new_session=True)
        deadline = time.monotonic() + 120
        while done_count(out / "sweep.sqlite") < after:
            assert proc.poll() is None and time.monotonic() < deadline, proc.communicate()
            time.sleep(0.05)
        if sig == signal.SIGINT:
            os.killpg(proc.pid, sig)
        else:
            proc.send_signal(sig)
        stdout, stderr = proc.communicate(timeout=60)
        return subprocess.CompletedProcess(proc.args, proc.returncode, stdout, stderr)

    first = start_and_stop([], signal.SIGINT, 2)
    assert first.returncode == 130, first.stderr
    # One line, without a traceback or a warning from any worker.
    assert re.fullmatch(r"uvms-cosim sweep: interrupted after \d+ cases; every finished case "
                        rf"is in {re.escape(str(out / 'sweep.sqlite'))}; continue with "
                        r"--resume\n", first.stderr), first.stderr
    refused = run_cli(cmd[1:], cwd=tmp_path)
    assert refused.returncode == 2 and "--resume" in refused.stderr
    second = start_and_stop(["--resume"], signal.SIGKILL, done_count(out / "sweep.sqlite") + 2)
    assert second.returncode == -signal.SIGKILL
    before = done_count(out / "sweep.sqlite")
    last = run_cli(cmd[1:] + ["--resume"], cwd=tmp_path)
    assert last.returncode == 0, last.stderr
    assert f"10 cases: 10 done, 0 failed, 0 not run ({10 - before} run now)" in last.stdout
    rows = results(out)
    assert len(rows) == 10 and all(r.runs == 1 for r in rows.values())
    # The folder's manifest, rewritten at the end of the resumed sweep, lists every file
    # in it, so that the folder counts as the tool's own.
    manifest = json.loads((out / ".uvms-cosim.json").read_text(encoding="utf-8"))
    assert manifest["command"][:2] == ["uvms-cosim", "sweep"] and "--resume" in manifest["command"]
    # Every connection to the store is closed by now, so SQLite's -wal and -shm beside
    # it are gone: the manifest lists every file there is.
    assert manifest["files"] == sorted(p.relative_to(out).as_posix() for p in out.rglob("*")
                                       if p.is_file() and p.name != ".uvms-cosim.json")
    assert "sweep.sqlite" in manifest["files"]


def test_list_prints_the_cases_and_runs_nothing(scenarios, tmp_path):
    sweep = write_sweep(tmp_path, scenarios,
                        "[seeds]\ncount = 2\n[grid]\n\"plant.m[3]\" = [2.0, 3.0]\n")
    done = run_cli(["-m", "uvms_cosim", "sweep", str(sweep), "--list", "--out",
                    str(tmp_path / "out")], cwd=tmp_path)
    assert done.returncode == 0, done.stderr
    assert done.stdout.splitlines() == [
        "    1  NN  plant.m[3]=2.0 plant.seed=1",
        "    2  NN  plant.m[3]=2.0 plant.seed=2",
        "    3  NN  plant.m[3]=3.0 plant.seed=1",
        "    4  NN  plant.m[3]=3.0 plant.seed=2",
        "    5  PD  plant.m[3]=2.0 plant.seed=1",
        "    6  PD  plant.m[3]=2.0 plant.seed=2",
        "    7  PD  plant.m[3]=3.0 plant.seed=1",
        "    8  PD  plant.m[3]=3.0 plant.seed=2",
        "8 cases"]
    assert not (tmp_path / "out").exists()
    limited = run_cli(["-m", "uvms_cosim", "sweep", str(sweep), "--list", "--limit", "1"],
                      cwd=tmp_path)
    assert limited.stdout == "    1  NN  plant.m[3]=2.0 plant.seed=1\n1 case\n"
    bad = run_cli(["-m", "uvms_cosim", "sweep", str(sweep), "--limit", "0"], cwd=tmp_path)
    assert (bad.returncode, bad.stderr) == (2, "uvms-cosim sweep: --limit must be >= 1\n")
