"""The built FMUs in the FMI cross-check layout, imported the way the cross-check does.

The four FMUs and their committed cross-check files (``fmus/<Model>/``: ``_ref.csv``,
``_ref.opt``, ``_in.csv``, ``ReadMe.txt``) are put in
``fmus/2.0/cs/linux64/uvms-cosim/<version>/<Model>/`` of a vendor repository in a
temporary folder. fmpy's vendor-repository check must find no problem there. Each FMU
is then imported by fmpy as ``fmpy.cross_check`` simulates it (``_ref.opt`` and
``_in.csv``) and by a plain C host following the same procedure
(``cross_check_host.c``); each result must pass fmpy's ``validate_result`` and
reproduce ``_ref.csv`` to the reference's RelTol.
"""

from __future__ import annotations

import shutil
import subprocess
import xml.etree.ElementTree as ET
import zipfile
from pathlib import Path

import numpy as np
import pytest
from fmpy import simulate_fmu
from fmpy.cross_check import validate_result
from fmpy.cross_check.validate_vendor_repo import validate_repo
from fmpy.util import read_csv, read_ref_opt_file

from uvms_cosim import __version__
from uvms_cosim.fmi import readme, reference
from uvms_cosim.fmi.declarations import COMPONENTS
from uvms_cosim.fmi.folders import FMUS_DIR

pytestmark = [
    pytest.mark.fmi,
    # fmpy's validate_signal imports its filters from a scipy namespace deprecated in 1.8.
    pytest.mark.filterwarnings(
        "ignore:Please import `.*` from the `scipy.ndimage` namespace:DeprecationWarning"),
]

NAMES = list(COMPONENTS)
HOST_SOURCE = Path(__file__).with_name("cross_check_host.c")
ABI_DIR = Path(__file__).resolve().parents[2] / "uvms_cosim" / "fmi" / "guard"
"""Where fmi2_abi.h, the FMI 2.0 declarations the host compiles against, lives."""


def model_folder(repo: Path, name: str) -> Path:
    return repo / "fmus" / "2.0" / "cs" / "linux64" / "uvms-cosim" / __version__ / name


@pytest.fixture(scope="module")
def vendor_repo(fmus, tmp_path_factory) -> Path:
    """A vendor repository holding the built FMUs and the committed cross-check files."""
    repo = tmp_path_factory.mktemp("vendor")
    for name in NAMES:
        folder = model_folder(repo, name)
        folder.mkdir(parents=True)
        shutil.copy(fmus[name], folder / f"{name}.fmu")
        for file in reference.cross_check_files(name):
            shutil.copy(FMUS_DIR / name / file, folder / file)
    return repo


@pytest.fixture(scope="module")
def c_host(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("cross_check_host") / "cross_check_host"
    subprocess.run(["gcc", "-std=gnu11", "-O2", "-Wall", "-Wextra", "-Werror",
                    f"-I{ABI_DIR}", str(HOST_SOURCE), "-o", str(out), "-ldl", "-lm"],
                   check=True, capture_output=True, text=True)
    return out


def experiment(folder: Path) -> tuple[dict, np.ndarray]:
    """(_ref.opt options, _ref.csv as fmpy reads it) of the model in ``folder``."""
    name = folder.name
    return (read_ref_opt_file(str(folder / f"{name}_ref.opt")),
            read_csv(str(folder / f"{name}_ref.csv")))


def import_with_fmpy(folder: Path) -> np.ndarray:
    """The result of the simulation fmpy.cross_check runs for the model in ``folder``."""
    name = folder.name
    opt, ref = experiment(folder)
    inputs = folder / f"{name}_in.csv"
    return simulate_fmu(str(folder / f"{name}.fmu"), validate=False,
                        step_size=opt["StepSize"], stop_time=opt["StopTime"],
                        input=read_csv(str(inputs)) if inputs.exists() else None,
                        output=list(ref.dtype.names[1:]))


def import_with_c_host(host: Path, folder: Path, work: Path) -> np.ndarray:
    """The result of the C host for the model in ``folder``, as fmpy reads a CSV."""
    name = folder.name
    unzipped = work / name
    with zipfile.ZipFile(folder / f"{name}.fmu") as zf:
        zf.extractall(unzipped)
    md = ET.parse(unzipped / "modelDescription.xml").getroot()
    references = [f"{v.get('name')}={v.get('valueReference')}"
                  for v in md.iter("ScalarVariable") if v.find("Real") is not None]
    out = work / f"{name}_out.csv"
    # env -i: the host process gets nothing of this Python process.
    done = subprocess.run(["env", "-i", "PATH=/usr/bin:/bin", str(host),
                           str(unzipped / "binaries" / "linux64" / f"{name}.so"),
                           (unzipped / "resources").as_uri(), md.get("guid"), str(folder),
                           str(out), *references],
                          capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr
    return read_csv(str(out))


def assert_passes_cross_check(result: np.ndarray, folder: Path) -> None:
    """fmpy's validate_result passes, and the result reproduces the reference to RelTol."""
    opt, ref = experiment(folder)
    assert validate_result(result, ref, opt["StartTime"], opt["StopTime"]) is None
    names = ref.dtype.names
    # The result's rows at the reference times (all of them, with this reference).
    at = np.searchsorted(result["time"], ref["time"] - 0.5 * opt["StepSize"])
    np.testing.assert_allclose(result["time"][at], ref["time"], rtol=0, atol=1e-12)
    worst = reference.deviation(np.column_stack([result[n][at] for n in names]),
                                np.column_stack([ref[n] for n in names]))
    assert worst.max() <= opt["RelTol"], (
        f"{names[1 + int(np.argmax(worst))]} is {worst.max():.3g} off the reference")


def test_vendor_repository_check_finds_no_problem(vendor_repo):
    fmu_count, result_count, problems = validate_repo(str(vendor_repo))
    assert (fmu_count, result_count, problems) == (len(NAMES), 0, [])


@pytest.mark.parametrize("name", NAMES)
def test_reference_files_follow_the_cross_check_rules(vendor_repo, name):
    folder = model_folder(vendor_repo, name)
    opt, ref = experiment(folder)
    # Every communication point from StartTime to StopTime, and no more rows than
    # fmpy.cross_check accepts without a warning.
    rows = ref.size
    assert rows == reference.ROWS <= 1000
    np.testing.assert_array_equal(ref["time"], opt["StartTime"] + opt["StepSize"] * np.arange(
        rows))
    assert ref["time"][-1] == opt["StopTime"]
    assert list(ref.dtype.names[1:]) == COMPONENTS[name].names("output")
    header = (folder / f"{name}_ref.csv").read_text(encoding="utf-8").splitlines()[0]
    assert header == ",".join(f'"{n}"' for n in ref.dtype.names)
    inputs = COMPONENTS[name].names("input")
    if inputs:
        table = read_csv(str(folder / f"{name}_in.csv"))
        assert list(table.dtype.names[1:]) == inputs
        assert table["time"][0] <= opt["StartTime"] and table["time"][-1] >= opt["StopTime"]
    else:
        assert not (folder / f"{name}_in.csv").exists()


@pytest.mark.parametrize("name", NAMES)
def test_fmpy_import_passes_the_cross_check(vendor_repo, name):
    folder = model_folder(vendor_repo, name)
    assert_passes_cross_check(import_with_fmpy(folder), folder)


@pytest.mark.parametrize("name", NAMES)
def test_c_host_import_passes_the_cross_check(vendor_repo, c_host, tmp_path, name):
    folder = model_folder(vendor_repo, name)
    assert_passes_cross_check(import_with_c_host(c_host, folder, tmp_path), folder)


def test_deviation_is_relative_to_the_largest_reference_value():
    ref = np.array([[0.0, 1.0, 0.0, -4.0], [1e-3, 4.0, 0.0, 2.0]])
    res = np.array([[0.0, 1.0, 0.0, -4.0], [1e-3, 2.0, 0.0, 2.0 + 2.0**-30]])
    np.testing.assert_array_equal(reference.deviation(res, ref), [0.5, 0.0, 2.0**-32])
    res[0, 2] = 1e-300  # any difference from an all-zero reference column
    assert reference.deviation(res, ref)[1] == np.inf
    with pytest.raises(ValueError, match=r"result has shape \(1, 4\), reference \(2, 4\)"):
        reference.deviation(res[:1], ref)


@pytest.mark.parametrize("name", NAMES)
def test_committed_cross_check_files_are_the_generated_ones(tmp_path, name):
    reference.write_references(tmp_path, [name])
    readme.write_readmes(tmp_path, [name])
    for file in reference.cross_check_files(name):
        committed, fresh = FMUS_DIR / name / file, tmp_path / name / file
        if file.endswith("_ref.csv"):
            # The committed file may come from another machine, whose libm and SIMD
            # code can differ in the last bit.
            names, rows = reference.read_csv(committed)
            assert names == reference.read_csv(fresh)[0]
            assert reference.deviation(rows, reference.read_csv(fresh)[1]).max() <= (
                reference.REL_TOL)
        else:
            assert committed.read_text(encoding="utf-8") == fresh.read_text(encoding="utf-8")
