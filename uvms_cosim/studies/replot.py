"""The figures of results already on disk: results.csv of ``run`` or ``compare``, the
CSV of ``python -m uvms_cosim.export.libcosim_run``, or a CSV of another master.

A results CSV has a ``time`` column and one column per recorded variable, named
``instance.variable`` (``plant.q[1]``); fmpy's CSV of a single FMU has bare names
(``q[1]``), read here as variables of an instance with an empty name. The metric
roles (``q``, ``q_d``, ...) are found from the variable names, or given explicitly.
"""

from __future__ import annotations

import csv
import json
from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np

from .figures import Curves, write_figures
from .metrics import PULSE

ROLE_VARIABLES = {"q": "q", "q_d": "q_d", "ee": "ee", "ee_d": "ee_d", "u": "u_e", "i": "i",
                  "W1_norm": "W1_norm", "W2_norm": "W2_norm", "V1": "V1"}
"""Role -> the variable name that stands for it in the built-in FMUs."""


class ReplotError(ValueError):
    """A results file that cannot be plotted; the text names the file and the cause."""


def read_results(path: Path) -> tuple[np.ndarray, dict[str, np.ndarray]]:
    """(time, {"instance.variable": values}) of a results CSV.

    Raises
    ------
    ReplotError
        For a missing or unreadable file, one without a ``time`` column first, or
        rows of the wrong length.
    """
    path = Path(path)
    try:
        with open(path, encoding="utf-8", newline="") as f:
            header = next(csv.reader(f), None)
            table = np.loadtxt(f, delimiter=",", ndmin=2) if header and \
                header[0].strip() == "time" else None
    except FileNotFoundError:
        raise ReplotError(f"{path}: no such file") from None
    except (OSError, UnicodeDecodeError, ValueError) as exc:
        raise ReplotError(f"{path}: cannot read it as a results CSV: {exc}") from None
    if table is None:
        raise ReplotError(f"{path}: expected a CSV whose first column is 'time'")
    if table.size == 0:
        raise ReplotError(f"{path}: no rows")
    if table.shape[1] != len(header):
        raise ReplotError(f"{path}: {len(header)} columns in the header, "
                          f"{table.shape[1]} in the rows")
    names = [h.strip() for h in header[1:]]
    signals = {(n if "." in n else f".{n}"): table[:, j + 1] for j, n in enumerate(names)}
    return table[:, 0], signals


def _instance_of(name: str, variable: str) -> str | None:
    inst, _, var = name.rpartition(".")
    base = var.partition("[")[0]
    return inst if base == variable else None


def find_roles(signals: Mapping[str, np.ndarray], given: Mapping[str, str] | None = None,
               file: Path | str = "") -> dict[str, tuple[str, str]]:
    """Role -> (instance, variable) from the column names, ``given`` overriding.

    Raises
    ------
    ReplotError
        When a role's variable is found in several instances (and not given), or a
        given signal is not in the file.
    """
    roles: dict[str, tuple[str, str]] = {}
    for role, target in (given or {}).items():
        inst, _, var = target.rpartition(".")
        if f"{inst}.{var}" not in signals and f"{inst}.{var}[1]" not in signals:
            raise ReplotError(f"{file}: --role {role}={target}: no such signal in the file")
        roles[role] = (inst, var)
    for role, variable in ROLE_VARIABLES.items():
        if role in roles:
            continue
        found = sorted({i for n in signals if (i := _instance_of(n, variable)) is not None})
        if len(found) > 1:
            choices = ", ".join(f"{i}.{variable}" for i in found)
            raise ReplotError(f"{file}: the role '{role}' could be any of {choices}; choose "
                              f"one with --role {role}=INSTANCE.VARIABLE")
        if found:
            roles[role] = (found[0], variable)
    return roles


def _metrics_beside(path: Path) -> dict:
    """metrics.json next to a results.csv of ``run``, if there is one."""
    beside = Path(path).with_name("metrics.json")
    try:
        data = json.loads(beside.read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return {}
    return data if isinstance(data, dict) else {}


def load_curves(path: Path, label: str | None = None,
                roles: Mapping[str, str] | None = None) -> Curves:
    """The plottable run of one results CSV.

    The label is ``label``, else the scenario named in a metrics.json beside the
    file, else the file's name. The controller (for the colour) comes from that
    metrics.json, else from the NN's signals when the file has them.
    """
    time, signals = read_results(path)
    found = find_roles(signals, roles, path)
    meta = _metrics_beside(path)
    controller = meta.get("controller")
    if controller is None and ("W1_norm" in found or "V1" in found):
        controller = "NNController"
    name = label or meta.get("scenario") or Path(path).stem
    return Curves(str(name), time, signals, found, PULSE, controller)


def replot(files: Sequence[Path], out: Path, labels: Sequence[str] = (),
           roles: Mapping[str, str] | None = None) -> list[Path]:
    """Draw the figures of ``files`` (overlaid when several) into the folder ``out``.

    Raises
    ------
    ReplotError
        For a file that cannot be plotted, more labels than files, or nothing to draw.
    """
    if len(labels) > len(files):
        raise ReplotError(f"{len(labels)} --label for {len(files)} file(s); expected at most "
                          "one per file")
    runs = [load_curves(f, labels[k] if k < len(labels) else None, roles)
            for k, f in enumerate(files)]
    if not any(r.roles for r in runs):
        raise ReplotError(f"{files[0]}: none of the signals {sorted(ROLE_VARIABLES.values())} "
                          "is in the file(s); name them with --role ROLE=INSTANCE.VARIABLE")
    return write_figures(out, runs)
