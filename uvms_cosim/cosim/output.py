"""Result files of a run, and the folder swap that writes them all or nothing."""

from __future__ import annotations

import json
import os
import shutil
import tempfile
from pathlib import Path

import numpy as np

from .master import RunResult
from .scenario import System


def write_csv(path: Path, result: RunResult) -> None:
    """results.csv: ``time`` then one column per recorded variable, full precision."""
    table = np.column_stack([result.time, result.data]) if result.data.size else \
        result.time[:, None]
    header = ",".join(["time", *result.columns])
    np.savetxt(path, table, delimiter=",", header=header, comments="", fmt="%.17g")


def column_units(result: RunResult, system: System) -> dict[str, str]:
    """results.units.json: the unit of each results.csv column ("" when it has none)."""
    units = {"time": "s"}
    for column in result.columns:
        inst, _, var = column.partition(".")
        variable = system.models[inst].variables.get(var)
        units[column] = (variable.unit or "") if variable is not None else ""
    return units


def read_csv(path: Path) -> tuple[np.ndarray, list[str], np.ndarray]:
    """(time, columns, data) of a results.csv."""
    with open(path, encoding="utf-8") as f:
        columns = f.readline().strip().split(",")
    table = np.loadtxt(path, delimiter=",", skiprows=1, ndmin=2)
    return table[:, 0], columns[1:], table[:, 1:]


def write_json(path: Path, data: object) -> None:
    """``data`` as indented JSON (NaN and infinities allowed)."""
    path.write_text(json.dumps(data, indent=2, allow_nan=True) + "\n", encoding="utf-8")


class Staging:
    """A temporary folder next to ``out`` that replaces ``out`` on :meth:`commit`."""

    def __init__(self, out: Path) -> None:
        self.out = Path(out)
        self.out.parent.mkdir(parents=True, exist_ok=True)
        self.path = Path(tempfile.mkdtemp(prefix=f".{self.out.name}.", dir=self.out.parent))

    def commit(self) -> None:
        """Put the staged folder in place of ``out`` (the old one is removed after)."""
        old = None
        if self.out.exists():
            old = Path(tempfile.mkdtemp(prefix=f".{self.out.name}.old.", dir=self.out.parent))
            os.replace(self.out, old / "previous")
        os.replace(self.path, self.out)
        if old is not None:
            shutil.rmtree(old, ignore_errors=True)

    def discard(self) -> None:
        """Remove the staged folder; ``out`` stays as it was."""
        shutil.rmtree(self.path, ignore_errors=True)
