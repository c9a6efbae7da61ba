"""The reports of a sweep, from its store: CSV table, summaries, box plots, worst cases.

- ``cases.csv``: one row per case: id, scenario, status, every varied parameter,
  every metric (vector metrics one column per joint: ``rms_e[1]``...), error text.
- ``summary.json`` and ``summary.md``: per scenario (and, when the sweep has a grid,
  per scenario and grid point), count, failures, mean, std, min, percentiles 5, 25,
  50, 75, 95 and max of the summary metrics; a per-joint metric is summarised per
  joint and through its largest joint (``rms_e[max]``).
- ``boxplots.png``: one panel per summary metric, one box per scenario (and grid
  point), so that NN and PD sit side by side.
- ``worst-<scenario>.toml``: the case with the largest ``worst`` metric of each
  scenario, written out as a plain scenario file that ``uvms-cosim run`` reruns.
"""

from __future__ import annotations

import csv
import json
import math
import os
import re
import shutil
import tempfile
from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np

from ..cosim.scenario import load_scenario, override_value, parse_override
from .sweep_store import CaseRow

PERCENTILES = (5, 25, 50, 75, 95)
"""Percentiles of the summaries."""


def flatten_metrics(metrics: Mapping | None) -> dict[str, float | None]:
    """Metrics with one entry per scalar: a list ``rms_e`` becomes ``rms_e[1]``..."""
    out: dict[str, float | None] = {}
    for key, value in (metrics or {}).items():
        if isinstance(value, list):
            for k, v in enumerate(value, 1):
                out[f"{key}[{k}]"] = v
        else:
            out[key] = value
    return out


def metric_value(metrics: Mapping | None, name: str) -> float | None:
    """A scalar from metrics: ``rms_ee``, ``rms_e[2]`` or ``rms_e[max]`` (largest joint)."""
    if not metrics:
        return None
    base, _, index = name.partition("[")
    value = metrics.get(base)
    if value is None:
        return None
    if isinstance(value, list):
        if not index:
            index = "max]"
        if index == "max]":
            finite = [v for v in value if v is not None]
            return max(finite) if finite else None
        k = int(index.rstrip("]"))
        return value[k - 1] if 0 < k <= len(value) else None
    return float(value) if not index else None


def summary_columns(rows: Sequence[CaseRow], metrics: Sequence[str]) -> list[str]:
    """The scalar columns summarised for ``metrics``: per joint plus ``[max]`` for lists."""
    out = []
    for name in metrics:
        sample = next((r.metrics[name] for r in rows if r.status == "done" and r.metrics
                       and r.metrics.get(name) is not None), None)
        if isinstance(sample, list):
            out += [f"{name}[{k}]" for k in range(1, len(sample) + 1)] + [f"{name}[max]"]
        elif sample is not None or "[" in name:
            out.append(name)
    return out


def statistics_of(values: Sequence[float]) -> dict[str, float | int | None]:
    """Count, mean, sample std, min, percentiles and max of finite values."""
    x = np.asarray([v for v in values if v is not None and math.isfinite(v)], dtype=float)
    out: dict[str, float | int | None] = {"n": int(x.size)}
    if x.size == 0:
        out.update(dict.fromkeys(["mean", "std", "min", *[f"p{p}" for p in PERCENTILES],
                                  "max"]))
        return out
    out["mean"] = float(np.mean(x))
    out["std"] = float(np.std(x, ddof=1)) if x.size > 1 else 0.0
    out["min"] = float(np.min(x))
    for p, v in zip(PERCENTILES, np.percentile(x, PERCENTILES)):
        out[f"p{p}"] = float(v)
    out["max"] = float(np.max(x))
    return out


def _grid_targets(spec) -> list[str]:
    targets = list(spec.grid)
    for entry in spec.scenarios:
        targets += [t for t in entry.grid if t not in targets]
    return targets


def groups(rows: Sequence[CaseRow], targets: Sequence[str]) -> dict[str, list[CaseRow]]:
    """Rows by scenario (empty ``targets``) or by scenario and grid point, in order."""
    out: dict[str, list[CaseRow]] = {}
    for row in rows:
        parts = [row.scenario] + [f"{t}={row.params[t]}" for t in targets if t in row.params]
        out.setdefault(" ".join(parts), []).append(row)
    return out


def summarize(rows: Sequence[CaseRow], metrics: Sequence[str],
              targets: Sequence[str] = ()) -> dict[str, dict]:
    """group -> {cases, done, failed, pending, metrics: column -> statistics}."""
    columns = summary_columns(rows, metrics)
    out = {}
    for name, members in groups(rows, targets).items():
        done = [r for r in members if r.status == "done"]
        out[name] = {
            "cases": len(members), "done": len(done),
            "failed": sum(r.status == "failed" for r in members),
            "pending": sum(r.status == "pending" for r in members),
            "metrics": {c: statistics_of([metric_value(r.metrics, c) for r in done])
                        for c in columns},
        }
    return out


def _fmt(value) -> str:
    if value is None:
        return "-"
    if isinstance(value, int):
        return str(value)
    return f"{value:.4g}"


def summary_markdown(title: str, tables: Mapping[str, Mapping[str, dict]],
                     units: Mapping[str, str]) -> str:
    """Markdown of :func:`summarize` results: one table per group.

    The statistics cover the finished cases only; every row says how many cases of
    its group failed (a failed case has no metrics: its partial run's numbers would
    read as a result).
    """
    stats = ["mean", "std", "min", *[f"p{p}" for p in PERCENTILES], "max"]
    lines = [f"# Sweep {title}", ""]
    for heading, table in tables.items():
        lines += [f"## {heading}", ""]
        for group, s in table.items():
            lines += [f"### {group}", "",
                      f"{s['cases']} cases: {s['done']} done, {s['failed']} failed, "
                      f"{s['pending']} not run.", ""]
            if not s["metrics"]:
                continue
            lines.append("| metric | unit | n | failed | " + " | ".join(stats) + " |")
            lines.append("|---" * (len(stats) + 4) + "|")
            for col, st in s["metrics"].items():
                unit = units.get(col.partition("[")[0], "")
                lines.append(f"| {col} | {unit} | {st['n']} | {s['failed']} | "
                             + " | ".join(_fmt(st[k]) for k in stats) + " |")
            lines.append("")
    return "\n".join(lines) + "\n"


def write_csv(rows: Sequence[CaseRow], path: Path) -> Path:
    """The table of cases as CSV (UTF-8, one header row)."""
    params: list[str] = []
    metrics: list[str] = []
    for row in rows:
        params += [p for p in row.params if p not in params]
        metrics += [m for m in flatten_metrics(row.metrics) if m not in metrics]
    header = ["case_id", "index", "scenario", "status", *params, *metrics, "worker",
              "run_time", "runs", "error"]
    with open(path, "w", newline="", encoding="utf-8") as f:
        w = csv.writer(f)
        w.writerow(header)
        for r in rows:
            flat = flatten_metrics(r.metrics)
            w.writerow([r.case_id, r.index, r.scenario, r.status,
                        *[r.params.get(p, "") for p in params],
                        *["" if flat.get(m) is None else repr(flat[m]) for m in metrics],
                        r.worker or "", "" if r.run_time is None else f"{r.run_time:.3f}",
                        r.runs, r.error or ""])
    return path


def box_plots(rows: Sequence[CaseRow], columns: Sequence[str], targets: Sequence[str],
              units: Mapping[str, str], path: Path) -> Path | None:
    """Box plots of ``columns`` over the finished cases, one box per group; PNG."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    by_group = groups([r for r in rows if r.status == "done"], targets)
    if not by_group or not columns:
        return None
    ncols = min(3, len(columns))
    nrows = math.ceil(len(columns) / ncols)
    width = max(4.0, 0.8 * len(by_group) + 1.5)
    fig, axes = plt.subplots(nrows, ncols, figsize=(width * ncols, 3.6 * nrows),
                             squeeze=False)
    labels = list(by_group)
    for ax, col in zip(axes.flat, columns):
        data = [[v for v in (metric_value(r.metrics, col) for r in members)
                 if v is not None and math.isfinite(v)] for members in by_group.values()]
        ax.boxplot([d if d else [np.nan] for d in data], showfliers=True)
        flat = [v for d in data for v in d]
        # NN and PD errors can differ tenfold: on a linear axis one of them is a line.
        if flat and min(flat) > 0 and max(flat) / min(flat) > 10:
            ax.set_yscale("log")
        ax.set_xticks(range(1, len(labels) + 1), labels, rotation=30, ha="right",
                      fontsize=8)
        unit = units.get(col.partition("[")[0], "")
        ax.set_title(f"{col} ({unit})" if unit else col, fontsize=10)
        ax.grid(axis="y", alpha=0.3)
    for ax in list(axes.flat)[len(columns):]:
        ax.set_visible(False)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


# --------------------------------------------------------------------------- TOML out
_BARE = re.compile(r"^[A-Za-z0-9_\-]+$")


def toml_key(key: str) -> str:
    """A TOML key, quoted when it is not a bare key."""
    return key if _BARE.match(key) else json.dumps(key)


def toml_value(value) -> str:
    """A TOML value for str, bool, int, float and lists of them."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, int):
        return str(value)
    if isinstance(value, float):
        if not math.isfinite(value):
            raise ValueError(f"TOML scenario values are finite, got {value}")
        return repr(value)
    if isinstance(value, str):
        return json.dumps(value)  # JSON's escapes are valid in TOML basic strings
    if isinstance(value, list | tuple):
        return "[" + ", ".join(toml_value(v) for v in value) + "]"
    raise TypeError(f"no TOML form for {value!r}")


def _apply(parameters: dict, var: str, value) -> None:
    """Set ``var`` (``m[3]`` or ``seed``) in a parameters table as written in a file."""
    base, _, index = var.partition("[")
    if index and isinstance(parameters.get(base), list):
        k = int(index.rstrip("]")) - 1
        items = list(parameters[base])
        items[k] = value
        parameters[base] = items
    else:
        parameters[var] = value


def scenario_toml(scenario_file: str | Path, overrides: Sequence[str],
                  experiment: Mapping[str, float], header: Sequence[str] = ()) -> str:
    """A plain scenario file: the base scenario with the overrides written in.

    FMU paths of components that are files become absolute, so that the text
    works from any folder.
    """
    s = load_scenario(scenario_file)
    params = {inst: dict(spec.parameters) for inst, spec in s.components.items()}
    for text in overrides:
        inst, var, raw = parse_override(text)
        _apply(params[inst], var, override_value(raw.strip()))
    exp = {"start": s.experiment.start, "stop": s.experiment.stop,
           "step": s.experiment.step, **experiment}
    lines = [f"# {h}" for h in header]
    lines += [f"name = {toml_value(s.name)}",
              f"description = {toml_value(s.description)}"]
    lines.append("connections = [")
    lines += [f"    [{toml_value(a)}, {toml_value(b)}]," for a, b in s.connections]
    lines.append("]")
    if s.record is not None:
        lines.append(f"record = {toml_value(list(s.record))}")
    lines += ["", "[experiment]"]
    lines += [f"{k} = {toml_value(float(v))}" for k, v in exp.items()]
    lines.append(f"algorithm = {toml_value(s.experiment.algorithm)}")
    for inst, spec in s.components.items():
        fmu = spec.fmu if spec.builtin else str(spec.path)
        lines += ["", f"[components.{toml_key(inst)}]", f"fmu = {toml_value(fmu)}"]
        if params[inst]:
            lines.append(f"[components.{toml_key(inst)}.parameters]")
            lines += [f"{toml_key(k)} = {toml_value(v)}" for k, v in params[inst].items()]
    if s.metrics:
        lines += ["", "[metrics]"]
        lines += [f"{toml_key(k)} = {toml_value(v)}" for k, v in s.metrics.items()]
    return "\n".join(lines) + "\n"


def worst_cases(rows: Sequence[CaseRow], metric: str) -> dict[str, tuple[CaseRow, float]]:
    """scenario -> (row, value) of its finished case with the largest ``metric``."""
    out: dict[str, tuple[CaseRow, float]] = {}
    for row in rows:
        if row.status != "done":
            continue
        value = metric_value(row.metrics, metric)
        if value is None or not math.isfinite(value):
            continue
        if row.scenario not in out or value > out[row.scenario][1]:
            out[row.scenario] = (row, value)
    return out


def _safe(name: str) -> str:
    return re.sub(r"[^A-Za-z0-9_.\-]+", "_", name)


def write_reports(spec, rows: Sequence[CaseRow], out_dir: str | Path) -> list[Path]:
    """Write every report of a sweep into ``out_dir``; return the files written.

    The reports are written into a hidden folder inside ``out_dir`` first and each is
    then put in place by a rename, so that a failure or a Ctrl-C while they are drawn
    leaves the previous reports whole.

    Parameters
    ----------
    spec : the :class:`uvms_cosim.studies.sweep.SweepSpec`.
    rows : the store's rows of the sweep's cases.
    out_dir : destination folder.
    """
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    staging = Path(tempfile.mkdtemp(prefix=".reports.", dir=out_dir))
    try:
        drawn = _draw_reports(spec, rows, staging)
        for path in drawn:
            os.replace(path, out_dir / path.name)
    finally:
        shutil.rmtree(staging, ignore_errors=True)
    return [out_dir / path.name for path in drawn]


def _draw_reports(spec, rows: Sequence[CaseRow], out_dir: Path) -> list[Path]:
    """:func:`write_reports` into the (empty) folder ``out_dir``."""
    from .metrics import UNITS

    written = [write_csv(rows, out_dir / "cases.csv")]
    targets = _grid_targets(spec)
    tables = {"By scenario": summarize(rows, spec.summary)}
    if targets:
        tables["By scenario and grid point"] = summarize(rows, spec.summary, targets)
    doc = {"sweep": spec.name, "description": spec.description, "units": dict(UNITS),
           "percentiles": list(PERCENTILES), "by_scenario": tables["By scenario"]}
    if targets:
        doc["by_scenario_and_grid_point"] = tables["By scenario and grid point"]
    worst = worst_cases(rows, spec.worst)
    doc["worst"] = {name: {"case_id": row.case_id, spec.worst: value,
                           "overrides": list(row.overrides)}
                    for name, (row, value) in worst.items()}
    path = out_dir / "summary.json"
    path.write_text(json.dumps(doc, indent=2) + "\n", encoding="utf-8")
    written.append(path)
    path = out_dir / "summary.md"
    path.write_text(summary_markdown(spec.name, tables, UNITS), encoding="utf-8")
    written.append(path)
    columns = [c for c in summary_columns(rows, spec.summary)
               if not re.search(r"\[\d+\]$", c)]
    plot = box_plots(rows, columns, targets if len(targets) == 1 else (), UNITS,
                     out_dir / "boxplots.png")
    if plot is not None:
        written.append(plot)
    for name, (row, value) in worst.items():
        text = scenario_toml(row.scenario_file, row.overrides, spec.experiment, header=[
            f"Worst case of scenario '{name}' in sweep '{spec.name}': "
            f"{spec.worst} = {value:.6g}", f"case {row.case_id}; overrides: "
            + " ".join(row.overrides)])
        path = out_dir / f"worst-{_safe(name)}.toml"
        path.write_text(text, encoding="utf-8")
        written.append(path)
    return written

