"""Output folders and files: what may be replaced, atomically, with the user's umask."""

from __future__ import annotations

import json
import os
import signal
import stat
import subprocess
import sys
import time
from pathlib import Path

import pytest

from uvms_cosim.cosim.output import (
    MANIFEST,
    OutputError,
    Staging,
    check_target,
    claim_folder,
    write_manifest,
)


def snapshot(root: Path) -> dict[str, tuple[int, bytes | None]]:
    """Every path under ``root`` (itself included) with its mode and content."""
    out = {}
    for path in [root, *sorted(root.rglob("*"))]:
        info = path.lstat()
        data = path.read_bytes() if stat.S_ISREG(info.st_mode) else None
        out[path.relative_to(root).as_posix()] = (info.st_mode, data)
    return out


def written(folder: Path, command=("uvms-cosim", "run", "x.toml")) -> Path:
    """A results folder written through Staging, holding results.csv and a sub-folder."""
    with Staging(folder, command) as staging:
        (staging.path / "results.csv").write_text("time\n0\n", encoding="utf-8")
        (staging.path / "sub").mkdir()
        (staging.path / "sub" / "metrics.json").write_text("{}\n", encoding="utf-8")
    return folder


def refused(tmp_path: Path, target: Path, message: str, **kwargs) -> None:
    """``target`` is refused with exactly ``message`` and nothing under tmp_path changes."""
    before = snapshot(tmp_path)
    with pytest.raises(OutputError) as info:
        Staging(target, ["uvms-cosim"], **kwargs)
    assert str(info.value) == message
    assert snapshot(tmp_path) == before


def test_a_new_folder_gets_a_manifest_listing_its_files(tmp_path):
    out = written(tmp_path / "out")
    manifest = json.loads((out / MANIFEST).read_text(encoding="utf-8"))
    assert manifest["written_by"] == "uvms-cosim"
    assert manifest["command"] == ["uvms-cosim", "run", "x.toml"]
    assert manifest["files"] == ["results.csv", "sub/metrics.json"]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out"]


def test_a_folder_it_wrote_is_replaced_and_an_empty_one_used(tmp_path):
    out = written(tmp_path / "out")
    with Staging(out, ["again"]) as staging:
        (staging.path / "new.csv").write_text("1\n", encoding="utf-8")
    assert sorted(p.name for p in out.iterdir()) == [MANIFEST, "new.csv"]
    empty = tmp_path / "empty"
    empty.mkdir()
    written(empty)
    assert (empty / "results.csv").is_file()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["empty", "out"]


def test_a_file_is_refused(tmp_path):
    thesis = tmp_path / "thesis.tex"
    thesis.write_text("chapter 1\n", encoding="utf-8")
    refused(tmp_path, thesis, f"--out {thesis}: is a file, not a results folder; choose "
            "another --out, or add --force to replace it")


def test_a_folder_of_other_files_is_refused(tmp_path):
    notes = tmp_path / "notes"
    notes.mkdir()
    for name in ("a.txt", "b.txt", "c.txt", "d.txt"):
        (notes / name).write_text(name, encoding="utf-8")
    refused(tmp_path, notes, f"--out {notes}: holds files that uvms-cosim did not write "
            "(a.txt, b.txt, c.txt and 1 more); choose another --out, or add --force to "
            "replace it")


def test_a_file_added_to_a_results_folder_is_refused(tmp_path):
    out = written(tmp_path / "out")
    (out / "sub" / "my-notes.md").write_text("keep me\n", encoding="utf-8")
    refused(tmp_path, out, f"--out {out}: holds files that uvms-cosim did not write "
            "(sub/my-notes.md); choose another --out, or add --force to replace it")


def test_a_forged_or_broken_manifest_does_not_make_a_folder_ours(tmp_path):
    out = written(tmp_path / "out")
    manifest = out / MANIFEST
    manifest.write_text(manifest.read_text().replace('"uvms-cosim"', '"other"'))
    with pytest.raises(OutputError, match="did not write"):
        check_target(out)
    manifest.write_text("{not json")
    with pytest.raises(OutputError, match="did not write"):
        check_target(out)


def test_force_replaces_a_file_or_a_folder_of_other_files(tmp_path):
    thesis = tmp_path / "thesis"
    thesis.write_text("chapter 1\n", encoding="utf-8")
    with Staging(thesis, ["uvms-cosim"], force=True) as staging:
        (staging.path / "results.csv").write_text("1\n", encoding="utf-8")
    assert (thesis / "results.csv").is_file()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["thesis"]


@pytest.mark.parametrize("force", [False, True])
def test_the_working_folder_and_its_parents_are_never_replaced(tmp_path, monkeypatch, force):
    work = tmp_path / "a" / "work"
    work.mkdir(parents=True)
    (work / "data.csv").write_text("1\n", encoding="utf-8")
    monkeypatch.chdir(work)
    for target in (".", "..", str(tmp_path), "../work", "/"):
        refused(tmp_path, Path(target), f"--out {target}: is the working folder or one of "
                "its parents, which is never replaced; choose another --out", force=force)


def test_a_file_on_the_path_is_refused(tmp_path):
    (tmp_path / "file").write_text("x", encoding="utf-8")
    target = tmp_path / "file" / "out"
    refused(tmp_path, target, f"--out {target}: {tmp_path / 'file'} is a file, not a "
            "folder; choose another --out", force=True)


def test_files_written_as_archives(tmp_path):
    ssp = tmp_path / "system.ssp"
    ssp.write_bytes(b"not an archive")
    refused(tmp_path, ssp, f"--out {ssp}: exists and was not written by uvms-cosim; "
            "choose another --out, or add --force to replace it", kind="file")
    folder = tmp_path / "folder.ssp"
    folder.mkdir()
    refused(tmp_path, folder, f"--out {folder}: is a folder; choose another --out, or add "
            "--force to replace it", kind="file")


def test_a_failure_midway_leaves_the_previous_results_intact(tmp_path):
    out = written(tmp_path / "out")
    before = snapshot(tmp_path)
    with pytest.raises(RuntimeError, match="disk full"), Staging(out, ["x"]) as staging:
        (staging.path / "results.csv").write_text("half", encoding="utf-8")
        raise RuntimeError("disk full")
    assert snapshot(tmp_path) == before
    with pytest.raises(KeyboardInterrupt), Staging(out, ["x"]):
        raise KeyboardInterrupt
    assert snapshot(tmp_path) == before


@pytest.mark.parametrize("mask", [0o022, 0o077])
def test_folders_and_files_get_the_umask(tmp_path, mask):
    old = os.umask(mask)
    try:
        out = written(tmp_path / "out")
    finally:
        os.umask(old)
    for path in [out, out / "sub"]:
        assert stat.S_IMODE(path.stat().st_mode) == 0o777 & ~mask
    for path in [out / "results.csv", out / MANIFEST, out / "sub" / "metrics.json"]:
        assert stat.S_IMODE(path.stat().st_mode) == 0o666 & ~mask


def test_a_folder_filled_in_place_is_claimed_continued_or_replaced_with_force(tmp_path):
    sweep = tmp_path / "sweep"
    assert claim_folder(sweep, ["uvms-cosim", "sweep"])
    (sweep / "sweep.sqlite").write_bytes(b"store")
    # Continued as it is (--resume); its manifest is rewritten at the end.
    assert claim_folder(sweep, ["again"], keep=True)
    assert (sweep / "sweep.sqlite").read_bytes() == b"store"
    write_manifest(sweep, ["again"])
    assert json.loads((sweep / MANIFEST).read_text())["files"] == ["sweep.sqlite"]
    # A kept folder without a manifest stays someone else's.
    legacy = tmp_path / "legacy"
    legacy.mkdir()
    assert not claim_folder(legacy, ["x"], keep=True)
    assert sorted(p.name for p in legacy.iterdir()) == []
    # A file in the way is refused, and replaced with --force.
    thesis = tmp_path / "thesis"
    thesis.write_text("chapter 1\n", encoding="utf-8")
    refused(tmp_path, thesis, f"--out {thesis}: is a file, not a results folder; choose "
            "another --out, or add --force to replace it")
    assert claim_folder(thesis, ["x"], force=True)
    assert sorted(p.name for p in thesis.iterdir()) == [MANIFEST]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["legacy", "sweep", "thesis"]


def test_a_databases_companion_files_belong_to_it_and_no_other_file_does(tmp_path):
    # SQLite keeps -wal and -shm beside a database while any connection to it is open,
    # in this process or another: a manifest written then must not name them (they may
    # be gone a moment later), nor may they make the folder someone else's.
    sweep = tmp_path / "sweep"
    assert claim_folder(sweep, ["uvms-cosim", "sweep"])
    for name in ("sweep.sqlite", "sweep.sqlite-wal", "sweep.sqlite-shm", "notes.md-wal"):
        (sweep / name).write_bytes(b"x")
    write_manifest(sweep, ["uvms-cosim", "sweep"])
    assert json.loads((sweep / MANIFEST).read_text())["files"] == [
        "notes.md-wal", "sweep.sqlite"]
    (sweep / "sweep.sqlite-wal").unlink()
    (sweep / "sweep.sqlite-journal").write_bytes(b"x")
    assert claim_folder(sweep, ["again"])
    # A companion-like name of a file the manifest does not list is foreign.
    (sweep / "results.csv-wal").write_bytes(b"mine")
    refused(tmp_path, sweep, f"--out {sweep}: holds files that uvms-cosim did not write "
            "(results.csv-wal); choose another --out, or add --force to replace it")



def test_a_manifest_rewrite_cut_short_leaves_the_previous_manifest(tmp_path, monkeypatch):
    sweep = tmp_path / "sweep"
    assert claim_folder(sweep, ["uvms-cosim", "sweep"])
    previous = (sweep / MANIFEST).read_bytes()
    real = Path.write_text

    def cut_short(self, text, *args, **kwargs):
        real(self, text[:10], *args, **kwargs)
        raise KeyboardInterrupt

    monkeypatch.setattr(Path, "write_text", cut_short)
    with pytest.raises(KeyboardInterrupt):
        write_manifest(sweep, ["uvms-cosim", "sweep", "--resume"])
    monkeypatch.setattr(Path, "write_text", real)
    assert sorted(p.name for p in sweep.iterdir()) == [MANIFEST]
    assert (sweep / MANIFEST).read_bytes() == previous


# --------------------------------------------------------------------------- commands
REPO = Path(__file__).resolve().parents[2]


def cli(*args, cwd: Path, umask: int = -1) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "uvms_cosim", *map(str, args)],
                          capture_output=True, text=True, cwd=cwd, umask=umask)


def short_scenario(folder: Path, name: str = "paper-pd", stop: float = 0.05) -> Path:
    text = (REPO / "scenarios" / f"{name}.toml").read_text(encoding="utf-8")
    path = folder / f"{name}.toml"
    path.write_text(text.replace("stop = 5.0", f"stop = {stop}"), encoding="utf-8")
    return path


@pytest.fixture
def work(tmp_path) -> Path:
    """A working folder holding a short scenario, a user's file and a user's folder."""
    short_scenario(tmp_path)
    (tmp_path / "thesis.tex").write_text("chapter 1\n", encoding="utf-8")
    (tmp_path / "notes").mkdir()
    (tmp_path / "notes" / "todo.md").write_text("- read\n", encoding="utf-8")
    return tmp_path


def refused_by_cli(work: Path, args, message: str) -> None:
    before = snapshot(work)
    done = cli(*args, cwd=work)
    assert (done.returncode, done.stderr) == (2, message + "\n")
    assert snapshot(work) == before


@pytest.mark.parametrize("command", ["run", "compare"])
def test_run_and_compare_refuse_a_file_a_foreign_folder_and_the_working_folder(work, command):
    run = (command, "paper-pd.toml", "--in-process", "--no-figures", "--quiet")
    refused_by_cli(work, (*run, "--out", "thesis.tex"),
                   "uvms-cosim: error: --out thesis.tex: is a file, not a results folder; "
                   "choose another --out, or add --force to replace it")
    refused_by_cli(work, (*run, "--out", "notes"),
                   "uvms-cosim: error: --out notes: holds files that uvms-cosim did not "
                   "write (todo.md); choose another --out, or add --force to replace it")
    for target in (".", "..", "notes/.."):
        for force in ((), ("--force",)):
            refused_by_cli(work, (*run, "--out", target, *force),
                           f"uvms-cosim: error: --out {target}: is the working folder or "
                           "one of its parents, which is never replaced; choose another "
                           "--out")


def test_run_replaces_its_own_folder_and_with_force_a_file(work):
    run = ("run", "paper-pd.toml", "--in-process", "--no-figures", "--quiet")
    for _ in range(2):
        done = cli(*run, "--out", "results", cwd=work)
        assert done.returncode == 0, done.stderr
    done = cli(*run, "--out", "thesis.tex", "--force", cwd=work)
    assert done.returncode == 0, done.stderr
    assert sorted(p.name for p in (work / "thesis.tex").iterdir()) == [
        MANIFEST, "log.txt", "metrics.json", "results.csv", "results.units.json"]
    assert sorted(p.name for p in work.iterdir()) == [
        "notes", "paper-pd.toml", "results", "thesis.tex"]


@pytest.mark.parametrize("mask", [0o022, 0o077])
def test_run_results_get_the_umask(work, mask):
    done = subprocess.run([sys.executable, "-m", "uvms_cosim", "run", "paper-pd.toml",
                           "--in-process", "--quiet", "--out", "deep/out"],
                          capture_output=True, text=True, cwd=work, umask=mask)
    assert done.returncode == 0, done.stderr
    out = work / "deep" / "out"
    for folder in (work / "deep", out):
        assert stat.S_IMODE(folder.stat().st_mode) == 0o777 & ~mask
    files = list(out.iterdir())
    assert {p.suffix for p in files} == {".json", ".csv", ".png", ".txt"}
    for path in files:
        assert stat.S_IMODE(path.stat().st_mode) == 0o666 & ~mask, path.name


def test_a_compare_interrupted_midway_leaves_the_previous_results(work):
    run = ("compare", "paper-pd.toml", "paper-pd.toml", "--in-process", "--no-figures",
           "--quiet", "--out", "cmp")
    done = cli(*run, cwd=work)
    assert done.returncode == 0, done.stderr
    before = snapshot(work)
    short_scenario(work, stop=5.0)
    slow = subprocess.Popen([sys.executable, "-m", "uvms_cosim", *run], cwd=work,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    staged = []
    while not staged and slow.poll() is None:
        staged = [p for p in work.glob(".cmp.*") if (p / "paper-pd").is_dir()]
        time.sleep(0.02)
    slow.send_signal(signal.SIGINT)
    _, err = slow.communicate(timeout=60)
    assert staged and slow.returncode == 130, err
    short_scenario(work)
    assert snapshot(work) == before


def test_export_ssp_replaces_only_what_it_wrote(work, fmus):
    fmu_dir = next(iter(fmus.values())).parent
    export = ("export-ssp", "paper-pd.toml", "--fmu-dir", fmu_dir)
    (work / "system.ssp").write_bytes(b"someone's archive")
    refused_by_cli(work, (*export, "--out", "system.ssp"),
                   "uvms-cosim: error: --out system.ssp: exists and was not written by "
                   "uvms-cosim; choose another --out, or add --force to replace it")
    refused_by_cli(work, (*export, "--osp", "--out", "notes"),
                   "uvms-cosim: error: --out notes: holds files that uvms-cosim did not "
                   "write (todo.md); choose another --out, or add --force to replace it")
    for _ in range(2):
        for args in (("--out", "own.ssp"), ("--osp", "--out", "osp"),
                     ("--osp", "--out", "osp.zip")):
            done = cli(*export, *args, cwd=work)
            assert done.returncode == 0, done.stderr
    assert sorted(p.name for p in (work / "osp").iterdir()) == [
        MANIFEST, "JointTrajectory.fmu", "OspSystemStructure.xml", "PDController.fmu",
        "UvmsArm.fmu"]
    done = cli(*export, "--out", "system.ssp", "--force", cwd=work)
    assert done.returncode == 0, done.stderr
    assert (work / "system.ssp").read_bytes() == (work / "own.ssp").read_bytes()
    assert not list(work.glob(".*"))


def test_sweep_refuses_a_file_a_foreign_folder_and_a_finished_sweep(work):
    sweep = work / "sweep.toml"
    sweep.write_text(f'[scenarios]\nPD = "{work / "paper-pd.toml"}"\n[seeds]\ncount = 1\n',
                     encoding="utf-8")
    args = ("sweep", "sweep.toml", "--workers", "1")
    refused_by_cli(work, (*args, "--out", "thesis.tex"),
                   "uvms-cosim sweep: --out thesis.tex: is a file, not a results folder; "
                   "choose another --out, or add --force to replace it")
    refused_by_cli(work, (*args, "--out", "notes", "--resume"),
                   "uvms-cosim sweep: --out notes: holds files that uvms-cosim did not "
                   "write (todo.md); choose another --out, or add --force to replace it")
    refused_by_cli(work, (*args, "--out", ".", "--force"),
                   "uvms-cosim sweep: --out .: is the working folder or one of its parents, "
                   "which is never replaced; choose another --out")
    (work / "old").mkdir()
    (work / "old" / "sweep.sqlite").write_bytes(b"")
    refused_by_cli(work, (*args, "--out", "old"),
                   "uvms-cosim sweep: --out old: already holds a sweep; continue it with "
                   "--resume, choose another --out, or add --force to replace it")


def test_a_run_whose_writing_fails_midway_leaves_the_previous_results(work, monkeypatch):
    from uvms_cosim import cli as command_line

    monkeypatch.chdir(work)
    run = ["run", "paper-pd.toml", "--in-process", "--quiet", "--out", "res"]
    assert command_line.main(run) == 0
    before = snapshot(work)

    def disk_full(folder: Path, curves) -> None:
        (folder / "joints.png").write_bytes(b"half a figure")
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(command_line, "write_figures", disk_full)
    with pytest.raises(OSError, match="No space left"):
        command_line.main(run)
    assert snapshot(work) == before
