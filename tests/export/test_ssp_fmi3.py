"""export-ssp refuses FMI 3.0 FMUs, which libcosim does not run, in one line."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[2]

pytestmark = pytest.mark.fmi


@pytest.mark.parametrize("osp", [False, True])
def test_export_of_fmi3_fmus_is_refused_before_writing(fmus3, tmp_path, osp):
    fmu_dir = next(iter(fmus3.values())).parent
    out = tmp_path / ("osp" if osp else "system.ssp")
    scenario = REPO / "scenarios" / "paper-nn.toml"
    done = subprocess.run([sys.executable, "-m", "uvms_cosim", "export-ssp", str(scenario),
                           "--out", str(out), "--fmu-dir", str(fmu_dir),
                           *(["--osp"] if osp else [])],
                          capture_output=True, text=True, timeout=300)
    assert done.returncode == 2
    assert done.stderr == (
        f"uvms-cosim: error: {scenario}: components.plant.fmu: {fmu_dir / 'UvmsArm.fmu'} is "
        "an FMI 3.0 FMU, and export-ssp writes for OSP libcosim, which runs FMI 1.0 and 2.0 "
        "FMUs only; use the FMI 2.0 build ('uvms-cosim build')\n")
    assert not out.exists()
    assert list(tmp_path.iterdir()) == []
