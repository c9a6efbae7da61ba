"""Built FMUs record what they were built from; stale ones are rebuilt or refused."""

from __future__ import annotations

import os
import re
import shutil
import subprocess
import sys
import zipfile
from pathlib import Path

import numpy as np
import pytest
from conftest import GUARD

from uvms_cosim.fmi.build import (
    BUILD_RECORD,
    changed_since_built,
    recorded_build,
    source_digest,
)
from uvms_cosim.fmi.stale import (
    FmuDirError,
    built_by_us,
    check_fmu_dir,
    ensure_fmus,
    stale_reason,
)

REPO = Path(__file__).resolve().parents[2]

pytestmark = pytest.mark.fmi


def test_every_built_fmu_records_the_digest_of_this_checkout(fmus):
    for name, path in fmus.items():
        record = recorded_build(path)
        assert record["options"] == {"guard": GUARD}
        assert record["digest"] == source_digest(name, {"guard": GUARD})
        assert stale_reason(name, path) is None


def test_the_digest_covers_options_and_differs_per_fmu():
    assert source_digest("PDController", {"guard": True}) != \
        source_digest("PDController", {"guard": False})
    assert source_digest("PDController", {"guard": True}) != \
        source_digest("NNController", {"guard": True})


def test_a_folder_of_fmus_that_is_a_file_or_missing_is_refused(tmp_path):
    file = tmp_path / "fmus"
    file.write_text("x", encoding="utf-8")
    with pytest.raises(FmuDirError) as info:
        check_fmu_dir(file, must_exist=False)
    assert str(info.value) == f"--fmu-dir {file}: is a file; expected a folder of FMUs"
    with pytest.raises(FmuDirError) as info:
        check_fmu_dir(file / "fmus", must_exist=False)
    assert str(info.value) == f"--fmu-dir {file / 'fmus'}: {file} is a file, not a folder"
    lost = tmp_path / "no" / "fmus"
    with pytest.raises(FmuDirError) as info:
        check_fmu_dir(lost)
    assert str(info.value) == (f"--fmu-dir {lost}: no such folder; build the FMUs there with "
                               f"'uvms-cosim build --out {lost}', or leave out --fmu-dir for "
                               "the default folder")
    check_fmu_dir(lost, must_exist=False)  # the default folder: made when FMUs are built
    check_fmu_dir(tmp_path)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["fmus"]


def cli(*args, cwd: Path, env: dict | None = None) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "uvms_cosim", *map(str, args)],
                          capture_output=True, text=True, cwd=cwd, env=env)


def read_results(folder: Path) -> tuple[list[str], np.ndarray]:
    path = folder / "results.csv"
    with open(path, encoding="utf-8") as f:
        header = f.readline().strip().split(",")
    return header, np.loadtxt(path, delimiter=",", skiprows=1, ndmin=2)


def test_an_edited_gain_default_rebuilds_the_fmus_or_is_refused(tmp_path, fmus):
    """A copy of the checkout whose PD gain default is edited after its FMUs were built."""
    copy = tmp_path / "checkout"
    ignore = shutil.ignore_patterns("__pycache__", "*.fmu")
    for part in ("uvms_cosim", "fmus"):
        shutil.copytree(REPO / part, copy / part, ignore=ignore)
    scenario = copy / "pd.toml"
    text = (REPO / "scenarios" / "paper-pd.toml").read_text(encoding="utf-8")
    scenario.write_text(text.replace("stop = 5.0", "stop = 0.3"), encoding="utf-8")
    fmu_dir = copy / "fmus-built"
    fmu_dir.mkdir()
    for path in fmus.values():
        shutil.copy2(path, fmu_dir)
    env = {**os.environ, "PYTHONPATH": str(copy)}
    run = ("run", scenario, "--fmu-dir", fmu_dir, "--no-figures", "--quiet")
    where = subprocess.run([sys.executable, "-c", "import uvms_cosim; print(uvms_cosim.__file__)"],
                           capture_output=True, text=True, cwd=copy, env=env, check=True)
    assert where.stdout.strip() == str(copy / "uvms_cosim" / "__init__.py")

    # Built from the same sources: used as they are.
    done = cli(*run, "--out", "before", cwd=copy, env=env)
    assert done.returncode == 0, done.stderr
    assert "building" not in done.stderr
    _, before = read_results(copy / "before")

    parameters = copy / "uvms_cosim" / "model" / "parameters.py"
    text = parameters.read_text(encoding="utf-8")
    assert text.count("lambda2: float = 300.0") == 1
    parameters.write_text(text.replace("lambda2: float = 300.0", "lambda2: float = 150.0"))

    stamp = {p.name: p.read_bytes() for p in fmu_dir.iterdir()}
    done = cli(*run, "--out", "refused", "--no-rebuild", cwd=copy, env=env)
    assert done.returncode == 2
    assert done.stderr == (
        f"uvms-cosim: error: stale FMUs in {fmu_dir}: JointTrajectory, PDController, UvmsArm "
        "(built from other sources or another Python than this checkout's); rebuild them "
        f"with 'uvms-cosim build --out {fmu_dir}', or leave out --no-rebuild\n")
    # Every command that uses the built-in FMUs refuses the same way, writing nothing.
    sweep = copy / "sweep.toml"
    sweep.write_text(f'[scenarios]\nPD = "{scenario}"\n[seeds]\ncount = 1\n',
                     encoding="utf-8")
    stale = (f"stale FMUs in {fmu_dir}: PDController (built from other sources or another "
             f"Python than this checkout's); rebuild them with 'uvms-cosim build --out "
             f"{fmu_dir}', or leave out --no-rebuild\n")
    for args, prefix in (
            (("validate", "PDController", "--fmu-dir", fmu_dir), "uvms-cosim: error: "),
            (("export-ssp", scenario, "--out", "refused.ssp", "--fmu-dir", fmu_dir),
             "uvms-cosim: error: "),
            (("sweep", sweep, "--out", "refused", "--fmu-dir", fmu_dir, "--workers", "1"),
             "uvms-cosim sweep: ")):
        done = cli(*args, "--no-rebuild", cwd=copy, env=env)
        assert done.returncode == 2, done.stderr
        if args[0] == "validate":
            assert done.stderr == prefix + stale
        else:
            assert done.stderr == prefix + stale.replace(
                "PDController", "JointTrajectory, PDController, UvmsArm")
    assert {p.name: p.read_bytes() for p in fmu_dir.iterdir()} == stamp
    assert not (copy / "refused").exists() and not (copy / "refused.ssp").exists()

    done = cli(*run, "--out", "after", cwd=copy, env=env)
    assert done.returncode == 0, done.stderr
    assert f"rebuilding JointTrajectory, PDController, UvmsArm in {fmu_dir}: " in done.stderr
    header, after = read_results(copy / "after")
    done = cli(*run, "--out", "in-process", "--in-process", cwd=copy, env=env)
    assert done.returncode == 0, done.stderr
    header_ip, in_process = read_results(copy / "in-process")
    assert header_ip == header
    # The FMU path follows the edit and agrees with the in-process run of the copy.
    assert np.abs(after - in_process).max() <= 1e-9
    e1 = header.index("plant.q[1]")
    assert np.abs(after[:, e1] - before[:, e1]).max() > 1e-3
    # Fresh again: a second run rebuilds nothing.
    done = cli(*run, "--out", "after", "--no-rebuild", cwd=copy, env=env)
    assert done.returncode == 0, done.stderr


@pytest.mark.parametrize("command", ["run", "validate", "export-ssp", "sweep", "build"])
def test_every_command_refuses_an_fmu_dir_that_is_a_file_or_missing(tmp_path, command):
    (tmp_path / "fmus").write_text("x", encoding="utf-8")
    scenario = REPO / "scenarios" / "paper-pd.toml"
    sweep = tmp_path / "sweep.toml"
    sweep.write_text(f'[scenarios]\nPD = "{scenario}"\n[seeds]\ncount = 1\n', encoding="utf-8")
    args = {"run": ("run", scenario, "--out", "out"), "validate": ("validate",),
            "export-ssp": ("export-ssp", scenario, "--out", "out.ssp"),
            "sweep": ("sweep", sweep, "--out", "out"), "build": ("build",)}[command]
    option = "--out" if command == "build" else "--fmu-dir"
    prefix = "uvms-cosim sweep: " if command == "sweep" else "uvms-cosim: error: "
    cases = [("fmus", "is a file; expected a folder of FMUs"),
             ("fmus/x", "fmus is a file, not a folder")]
    if command != "build":  # build makes its --out folder
        cases.append(("no/fmus", "no such folder; build the FMUs there with 'uvms-cosim "
                                 "build --out no/fmus', or leave out --fmu-dir for the "
                                 "default folder"))
    for folder, problem in cases:
        done = cli(*args, option, folder, cwd=tmp_path)
        assert (done.returncode, done.stderr) == (2, f"{prefix}{option} {folder}: {problem}\n")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["fmus", "sweep.toml"]


def foreign_copy(fmu: Path, target: Path, tool: str) -> None:
    """``fmu`` as another tool would have written it: no build record, another
    generationTool (the bytes of everything else unchanged)."""
    with zipfile.ZipFile(fmu) as src, zipfile.ZipFile(target, "w", zipfile.ZIP_DEFLATED) as dst:
        for info in src.infolist():
            if info.filename == BUILD_RECORD:
                continue
            data = src.read(info)
            if info.filename == "modelDescription.xml":
                data = re.sub(rb'generationTool="[^"]*"', f'generationTool="{tool}"'.encode(),
                              data)
            dst.writestr(info, data)


def test_an_fmu_that_uvms_cosim_did_not_build_is_used_as_it_is(tmp_path, fmus):
    # A user's own PDController.fmu (another tool's, or one edited by hand) under the
    # built-in name is neither checked against the sources nor replaced.
    fmu_dir = tmp_path / "mine"
    fmu_dir.mkdir()
    for name in ("JointTrajectory", "UvmsArm"):
        shutil.copy2(fmus[name], fmu_dir)
    foreign_copy(fmus["PDController"], fmu_dir / "PDController.fmu", "OtherTool 2.1")
    stamp = {p.name: p.read_bytes() for p in fmu_dir.iterdir()}
    scenario = tmp_path / "pd.toml"
    text = (REPO / "scenarios" / "paper-pd.toml").read_text(encoding="utf-8")
    scenario.write_text(text.replace("stop = 5.0", "stop = 0.05"), encoding="utf-8")
    note = (f"using PDController.fmu in {fmu_dir} as it is: not as uvms-cosim built it, so not "
            "checked against the sources nor rebuilt\n")
    for extra in ((), ("--no-rebuild",)):
        done = cli("run", scenario, "--fmu-dir", fmu_dir, "--no-figures", "--quiet", "--out",
                   "out", "--force", *extra, cwd=tmp_path)
        assert (done.returncode, done.stderr) == (0, note)
        assert {p.name: p.read_bytes() for p in fmu_dir.iterdir()} == stamp
    # One of its own FMUs changed after its build (a start value edited by hand, the
    # build record kept) is the user's now: used as it is, not rebuilt over.
    edited = fmu_dir / "PDController.fmu"
    with zipfile.ZipFile(fmus["PDController"]) as src, \
            zipfile.ZipFile(edited, "w", zipfile.ZIP_DEFLATED) as dst:
        for info in src.infolist():
            data = src.read(info)
            if info.filename == "modelDescription.xml":
                data = data.replace(b'name="lambda1"', b'name="lambda1" ', 1)
            dst.writestr(info, data)
    assert recorded_build(edited) is not None and changed_since_built(edited)
    assert not built_by_us(edited) and built_by_us(fmus["PDController"])
    stamp = {p.name: p.read_bytes() for p in fmu_dir.iterdir()}
    done = cli("run", scenario, "--fmu-dir", fmu_dir, "--no-figures", "--quiet", "--out",
               "out", "--force", cwd=tmp_path)
    assert (done.returncode, done.stderr) == (0, note)
    assert {p.name: p.read_bytes() for p in fmu_dir.iterdir()} == stamp
    # One that is not an FMU at all is kept too, and the run names it.
    (fmu_dir / "PDController.fmu").write_text("my notes\n", encoding="utf-8")
    done = cli("run", scenario, "--fmu-dir", fmu_dir, "--no-figures", "--quiet", "--out",
               "out2", cwd=tmp_path)
    assert done.returncode == 2
    assert done.stderr.startswith(note)
    assert str(fmu_dir / "PDController.fmu") in done.stderr.splitlines()[1]
    assert (fmu_dir / "PDController.fmu").read_text(encoding="utf-8") == "my notes\n"
    assert not (tmp_path / "out2").exists()


def test_an_fmu_of_an_older_uvms_cosim_without_a_record_is_still_rebuilt(tmp_path, fmus):
    fmu_dir = tmp_path / "old"
    fmu_dir.mkdir()
    old = fmu_dir / "PDController.fmu"
    foreign_copy(fmus["PDController"], old, "uvms-cosim 0.0.9")
    assert built_by_us(old) and stale_reason("PDController", old) == (
        "built by an older version, no build digest recorded")
    assert not built_by_us(tmp_path / "missing.fmu")
    ensure_fmus(["PDController"], fmu_dir, say=lambda text: None)
    assert recorded_build(old)["digest"] == source_digest("PDController", {"guard": True})


def test_build_replaces_its_own_fmus_but_not_anothers_without_force(tmp_path, fmus):
    out = tmp_path / "fmus"
    out.mkdir()
    shutil.copy2(fmus["JointTrajectory"], out)  # its own build: replaced without asking
    (out / "PDController.fmu").write_text("my own\n", encoding="utf-8")
    (out / "notes.md").write_text("keep\n", encoding="utf-8")
    stamp = {p.name: p.read_bytes() for p in out.iterdir()}
    done = cli("build", "--out", out, cwd=tmp_path)
    assert (done.returncode, done.stderr) == (
        2, f"uvms-cosim: error: --out {out}: holds PDController.fmu, not as uvms-cosim "
        "built it; choose another --out, or add --force to replace it\n")
    assert {p.name: p.read_bytes() for p in out.iterdir()} == stamp
    (out / "UvmsArm.fmu").mkdir()
    done = cli("build", "--out", out, "--force", cwd=tmp_path)
    assert (done.returncode, done.stderr) == (
        2, f"uvms-cosim: error: --out {out}: UvmsArm.fmu is a folder, not an FMU file; move "
        "it away or choose another --out\n")
    (out / "UvmsArm.fmu").rmdir()
    done = cli("build", "--out", out, "--force", cwd=tmp_path)
    assert done.returncode == 0, done.stderr
    assert (out / "notes.md").read_text(encoding="utf-8") == "keep\n"
    for name in ("JointTrajectory", "PDController"):
        assert stale_reason(name, out / f"{name}.fmu") is None
