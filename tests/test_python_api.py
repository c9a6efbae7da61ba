"""The examples of docs/python-api.md, run as they are written."""

from __future__ import annotations

import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
PAGE = REPO / "docs" / "python-api.md"


def examples() -> str:
    blocks = re.findall(r"```python\n(.*?)```", PAGE.read_text(encoding="utf-8"), re.S)
    assert len(blocks) == 4
    return "\n".join(blocks)


@pytest.mark.fmi
def test_the_python_api_page_runs(tmp_path, fmus):
    # The page's code in one script, run from a copy of the scenario folder with the
    # session's FMUs as build/fmus, so that it builds nothing and writes only here.
    (tmp_path / "scenarios").symlink_to(REPO / "scenarios")
    (tmp_path / "build").mkdir()
    (tmp_path / "build" / "fmus").symlink_to(next(iter(fmus.values())).parent)
    script = tmp_path / "api.py"
    script.write_text(examples(), encoding="utf-8")
    done = subprocess.run([sys.executable, str(script)], cwd=tmp_path, capture_output=True,
                          text=True, timeout=600, env={**os.environ, "PYTHONWARNINGS": "error"})
    assert done.returncode == 0, done.stderr
    lines = done.stdout.splitlines()
    assert lines[0].startswith("5000 steps,")
    assert lines[2].startswith("rms_e per joint: [0.01")
    assert {p.name for p in (tmp_path / "results" / "my-run").iterdir()} >= {
        "results.csv", "metrics.json", "joints.png"}
    assert lines[-1] == "paper-nn (5001, 3)"  # the label comes from metrics.json
