"""The ``uvms-cosim`` command line: argparse over plain functions.

Exit codes: 0 success; 1 a run failed midway (partial results are written and
marked); 2 bad input (scenario, override, FMU or a parameter an FMU rejects at
initialization), reported as one line on stderr, with nothing written.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import subprocess
import sys
import tempfile
import time as _time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .figures import Curves, write_figures
from .master import AlgebraicLoopError, InitializationError, RunResult, exchange_order, run
from .metrics import PULSE, compute_metrics, metrics_table
from .scenario import ALGORITHMS, ScenarioError, System, load_models, load_scenario, resolve

DEFAULT_FMU_DIR = Path("build/fmus")
EXIT_FAILED = 1
EXIT_BAD_INPUT = 2


class CommandError(Exception):
    """A problem the user must fix; the command prints it and exits with 2."""


# --------------------------------------------------------------------------- FMUs
def _builder() -> Callable:
    """The FMU build function, imported only when needed."""
    import importlib

    for module in ("uvms_cosim.fmu_build", "uvms_cosim.fmu"):
        try:
            found = importlib.import_module(module)
        except ImportError:
            continue
        if hasattr(found, "build_fmus"):
            return found.build_fmus
    raise CommandError("this installation cannot build FMUs: no build_fmus function in "
                       "uvms_cosim.fmu_build or uvms_cosim.fmu")


def build_command(out: Path) -> int:
    """``uvms-cosim build``: build every built-in FMU into ``out``."""
    for path in _builder()(Path(out)):
        print(path)
    return 0


def _build_missing(names: Sequence[str], fmu_dir: Path) -> None:
    print(f"building {', '.join(names)} into {fmu_dir}", file=sys.stderr)
    _builder()(Path(fmu_dir), list(names))


def validate_command(fmus: Sequence[str], fmu_dir: Path) -> int:
    """``uvms-cosim validate``: check FMUs; returns the number of problems (at most 125)."""
    from . import validate

    try:
        paths = validate.resolve_fmus(fmus, fmu_dir, _build_missing)
    except FileNotFoundError as exc:
        raise CommandError(str(exc)) from None
    reports = validate.validate_fmus(paths, lambda text: print(text, file=sys.stderr))
    for report in reports:
        print(validate.format_report(report))
        print()
    print(validate.summary_line(reports))
    return validate.exit_code(reports)


# --------------------------------------------------------------------------- progress
class Progress:
    """Simulated time, % and real-time factor on stderr.

    On a terminal one line is redrawn (at most 10 times a second); otherwise a line is
    printed every ``period`` seconds of wall time, so logs stay short.
    """

    def __init__(self, label: str, start: float, step: float, stream=None,
                 period: float = 10.0) -> None:
        self.label = label
        self.start = start
        self.step = step
        self.stream = stream if stream is not None else sys.stderr
        self.tty = bool(getattr(self.stream, "isatty", lambda: False)())
        self.period = period
        self.t0 = _time.perf_counter()
        self.last = self.t0
        self.drawn = False

    def line(self, k: int, n: int) -> str:
        wall = _time.perf_counter() - self.t0
        sim = k * self.step
        rtf = sim / wall if wall > 0 else float("inf")
        width = 30
        filled = int(width * k / n) if n else width
        bar = "#" * filled + "." * (width - filled)
        return (f"{self.label} [{bar}] t = {self.start + sim:.3f} s {100.0 * k / n:5.1f}% "
                f"{rtf:.2f}x real time")

    def __call__(self, k: int, n: int) -> None:
        now = _time.perf_counter()
        if self.tty:
            if now - self.last >= 0.1 or k == n:
                self.stream.write("\r" + self.line(k, n))
                self.stream.flush()
                self.drawn = True
                self.last = now
        elif now - self.last >= self.period:
            self.stream.write(self.line(k, n) + "\n")
            self.last = now

    def close(self) -> None:
        if self.drawn:
            self.stream.write("\n")
            self.stream.flush()


# --------------------------------------------------------------------------- running
@dataclass
class Prepared:
    """A scenario checked and ready to run."""

    system: System
    algorithm: str
    in_process: bool


def prepare(scenario_file: str, overrides: Sequence[str] = (), in_process: bool = False,
            algorithm: str | None = None, fmu_dir: Path = DEFAULT_FMU_DIR,
            build_missing: bool = True) -> Prepared:
    """Load and check a scenario against its FMUs (or the declarations, in process).

    Raises
    ------
    ScenarioError
        For any problem with the scenario, its FMUs or the overrides.
    """
    scenario = load_scenario(scenario_file)
    if in_process:
        from .in_process import builtin_models, check

        models = builtin_models(scenario)
    else:
        models = load_models(scenario, fmu_dir, _build_missing if build_missing else None)
    system = resolve(scenario, models, overrides)
    try:
        exchange_order(system.models, system.connections)
    except AlgebraicLoopError as exc:
        raise ScenarioError(scenario.file, "connections", str(exc)) from None
    chosen = algorithm or scenario.experiment.algorithm
    if in_process:
        check(system, chosen)
    return Prepared(system, chosen, in_process)


def execute(prepared: Prepared, progress: bool = True) -> RunResult:
    """Run a prepared scenario through the master or in process."""
    system = prepared.system
    exp = system.experiment
    bar = Progress(system.scenario.name, exp.start, exp.step) if progress else None
    try:
        if prepared.in_process:
            from .in_process import run_in_process

            return run_in_process(system, bar, prepared.algorithm)
        return run(system, bar, prepared.algorithm)
    finally:
        if bar is not None:
            bar.close()


def pulse_of(system: System) -> tuple[float, float]:
    """(start, stop) of the end-effector pulse from the plant's parameters, s."""
    inst = system.roles.get("q", (None, ""))[0]
    if inst is None:
        return PULSE
    model = system.models[inst]
    out = []
    for name, default in zip(("pulse_start", "pulse_stop"), PULSE):
        v = model.variables.get(name)
        value = system.values[inst].get(name, v.start if v is not None else None)
        out.append(float(value) if isinstance(value, int | float) else default)
    return out[0], out[1]


def run_metrics(prepared: Prepared, result: RunResult, overrides: Sequence[str]) -> dict:
    """metrics.json of one run."""
    system = prepared.system
    signals = result.signals()
    metrics = compute_metrics(result.time, signals, system.roles, pulse_of(system))
    simulated = float(result.time[-1] - result.time[0]) if len(result.time) else 0.0
    metrics.update(
        scenario=system.scenario.name,
        scenario_file=str(system.scenario.file),
        description=system.scenario.description,
        overrides=list(overrides),
        mode="in-process" if prepared.in_process else "fmi",
        algorithm=prepared.algorithm,
        start=system.experiment.start, stop=system.experiment.stop,
        step=system.experiment.step,
        steps=result.steps,
        wall_time=result.wall_time,
        realtime_factor=simulated / result.wall_time if result.wall_time > 0 else None,
        partial=result.partial,
    )
    return metrics


def write_csv(path: Path, result: RunResult) -> None:
    """results.csv: ``time`` then one column per recorded variable, full precision."""
    table = np.column_stack([result.time, result.data]) if result.data.size else \
        result.time[:, None]
    header = ",".join(["time", *result.columns])
    np.savetxt(path, table, delimiter=",", header=header, comments="", fmt="%.17g")


def _json(path: Path, data) -> None:
    path.write_text(json.dumps(data, indent=2, allow_nan=True) + "\n", encoding="utf-8")


class _Staging:
    """A temporary folder next to ``out`` that replaces ``out`` on :meth:`commit`."""

    def __init__(self, out: Path) -> None:
        self.out = Path(out)
        self.out.parent.mkdir(parents=True, exist_ok=True)
        self.path = Path(tempfile.mkdtemp(prefix=f".{self.out.name}.", dir=self.out.parent))

    def commit(self) -> None:
        old = None
        if self.out.exists():
            old = Path(tempfile.mkdtemp(prefix=f".{self.out.name}.old.", dir=self.out.parent))
            os.replace(self.out, old / "previous")
        os.replace(self.path, self.out)
        if old is not None:
            shutil.rmtree(old, ignore_errors=True)

    def discard(self) -> None:
        shutil.rmtree(self.path, ignore_errors=True)


def _report_partial(name: str, result: RunResult) -> None:
    if result.partial:
        print(f"uvms-cosim: {name}: run failed at t = {result.partial['time']:.6g} s, "
              f"results are partial: {result.partial['reason']}", file=sys.stderr)


def _write_run(folder: Path, prepared: Prepared, result: RunResult, metrics: dict,
               figures: bool) -> None:
    write_csv(folder / "results.csv", result)
    _json(folder / "metrics.json", metrics)
    if figures and len(result.time):
        write_figures(folder, [_curves(prepared, result)])


def _curves(prepared: Prepared, result: RunResult) -> Curves:
    system = prepared.system
    return Curves(system.scenario.name, result.time, result.signals(), system.roles,
                  pulse_of(system))


def run_command(scenario: str, out: Path | None, overrides: Sequence[str], in_process: bool,
                algorithm: str | None, fmu_dir: Path, figures: bool = True,
                progress: bool = True) -> int:
    """``uvms-cosim run``: one scenario into ``out`` (default results/<stem>)."""
    prepared = prepare(scenario, overrides, in_process, algorithm, fmu_dir)
    result = _execute(prepared, progress)
    out = Path(out) if out is not None else Path("results") / Path(scenario).stem
    metrics = run_metrics(prepared, result, overrides)
    staging = _Staging(out)
    try:
        _write_run(staging.path, prepared, result, metrics, figures)
        staging.commit()
    except BaseException:
        staging.discard()
        raise
    print(metrics_table([(prepared.system.scenario.name, metrics)]))
    print(f"\nwritten to {out}")
    _report_partial(prepared.system.scenario.name, result)
    return EXIT_FAILED if result.partial else 0


def _execute(prepared: Prepared, progress: bool) -> RunResult:
    try:
        return execute(prepared, progress)
    except InitializationError as exc:
        raise ScenarioError(prepared.system.scenario.file, None, str(exc)) from None


def _read_csv(path: Path) -> tuple[np.ndarray, list[str], np.ndarray]:
    """(time, columns, data) of a results.csv."""
    with open(path, encoding="utf-8") as f:
        columns = f.readline().strip().split(",")
    table = np.loadtxt(path, delimiter=",", skiprows=1, ndmin=2)
    return table[:, 0], columns[1:], table[:, 1:]


def _child_command(scenario: str, out: Path, overrides: Sequence[str], in_process: bool,
                   algorithm: str | None, fmu_dir: Path) -> list[str]:
    cmd = [sys.executable, "-m", "uvms_cosim", "run", scenario, "--out", str(out),
           "--quiet", "--no-figures", "--fmu-dir", str(fmu_dir)]
    for text in overrides:
        cmd += ["--set", text]
    if in_process:
        cmd.append("--in-process")
    if algorithm:
        cmd += ["--algorithm", algorithm]
    return cmd


def _run_children(commands: Sequence[list[str]], labels: Sequence[str], workers: int
                  ) -> list[subprocess.CompletedProcess]:
    """Run the commands, at most ``workers`` at a time; results in order."""
    pending = list(enumerate(commands))
    running: dict[int, tuple[subprocess.Popen, float]] = {}
    done: dict[int, subprocess.CompletedProcess] = {}
    try:
        while pending or running:
            while pending and len(running) < workers:
                k, cmd = pending.pop(0)
                print(f"running {labels[k]}", file=sys.stderr)
                running[k] = (subprocess.Popen(cmd, stdout=subprocess.PIPE,
                                               stderr=subprocess.PIPE, text=True),
                              _time.perf_counter())
            for k, (proc, t0) in list(running.items()):
                if proc.poll() is None:
                    continue
                out, err = proc.communicate()
                done[k] = subprocess.CompletedProcess(proc.args, proc.returncode, out, err)
                print(f"finished {labels[k]} in {_time.perf_counter() - t0:.1f} s",
                      file=sys.stderr)
                del running[k]
            if running:
                _time.sleep(0.05)
    finally:
        for proc, _ in running.values():
            proc.kill()
            proc.wait()
    return [done[k] for k in range(len(commands))]


def compare_command(scenarios: Sequence[str], out: Path | None, overrides: Sequence[str],
                    in_process: bool, algorithm: str | None, fmu_dir: Path,
                    figures: bool = True, progress: bool = True,
                    workers: int | None = None) -> int:
    """``uvms-cosim compare``: several scenarios, overlaid figures and one metrics table.

    Every scenario is checked first, so that a bad one stops the comparison before
    anything runs. Each run then takes its own worker process, ``workers`` at a time
    (default 1, so that each run's wall time is measured on an unloaded machine):
    FMUs that embed Python share their host's interpreter, so a fresh process per
    run keeps one run's module state out of the next.
    """
    prepared = [prepare(s, overrides, in_process, algorithm, fmu_dir) for s in scenarios]
    labels: list[str] = []
    for p in prepared:
        label, k = p.system.scenario.name, 2
        while label in labels:
            label, k = f"{p.system.scenario.name}-{k}", k + 1
        labels.append(label)
    out = Path(out) if out is not None else Path("results") / "compare"
    staging = _Staging(out)
    try:
        commands = [_child_command(s, staging.path / label, overrides, in_process, algorithm,
                                   fmu_dir) for s, label in zip(scenarios, labels)]
        workers = max(1, min(len(commands), workers or 1))
        children = _run_children(commands, labels, workers)
        for label, child in zip(labels, children):
            if child.returncode not in (0, EXIT_FAILED):
                lines = child.stderr.strip().splitlines()
                text = lines[-1] if lines else f"exit code {child.returncode}"
                text = text.removeprefix("uvms-cosim: error: ")
                if child.returncode < 0:
                    text = (f"the run crashed (signal {-child.returncode}); its last "
                            f"message: {text}")
                raise CommandError(f"{label}: {text}")
        metrics, curves = [], []
        for label, p in zip(labels, prepared):
            folder = staging.path / label
            metrics.append(json.loads((folder / "metrics.json").read_text(encoding="utf-8")))
            time, columns, data = _read_csv(folder / "results.csv")
            signals = {c: data[:, j] for j, c in enumerate(columns)}
            curves.append(Curves(label, time, signals, p.system.roles, pulse_of(p.system)))
        table = metrics_table(list(zip(labels, metrics)))
        (staging.path / "metrics.md").write_text(table + "\n", encoding="utf-8")
        _json(staging.path / "metrics.json", {"scenarios": labels,
                                              "metrics": dict(zip(labels, metrics))})
        if figures:
            write_figures(staging.path, [c for c in curves if len(c.time)])
        staging.commit()
    except BaseException:
        staging.discard()
        raise
    print(table)
    print(f"\nwritten to {out}")
    partial = False
    for label, m in zip(labels, metrics):
        if m.get("partial"):
            partial = True
            print(f"uvms-cosim: {label}: run failed at t = {m['partial']['time']:.6g} s, "
                  f"results are partial: {m['partial']['reason']}", file=sys.stderr)
    return EXIT_FAILED if partial else 0


# --------------------------------------------------------------------------- argparse
def _parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="uvms-cosim",
        description="Co-simulation of the robust NN control of an underwater "
                    "vehicle-manipulator arm (FMI 2.0 co-simulation FMUs).")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")

    def run_options(p: argparse.ArgumentParser) -> None:
        p.add_argument("--set", dest="overrides", action="append", default=[],
                       metavar="INSTANCE.VAR=VALUE",
                       help="override a parameter (repeatable), e.g. plant.m[3]=3")
        p.add_argument("--in-process", action="store_true",
                       help="run the components as plain Python objects, without FMI")
        p.add_argument("--algorithm", choices=ALGORITHMS,
                       help="communication algorithm (default: the scenario's)")
        p.add_argument("--fmu-dir", type=Path, default=DEFAULT_FMU_DIR,
                       help="folder of the built-in FMUs, built there when missing "
                            "(default: build/fmus)")
        p.add_argument("--no-figures", action="store_true", help="skip the PNG figures")
        p.add_argument("--quiet", action="store_true", help="no progress bar")

    p = sub.add_parser("run", help="run one scenario",
                       description="Run one scenario; writes results.csv, metrics.json "
                                   "and PNG figures.")
    p.add_argument("scenario", metavar="SCENARIO", help="scenario file (.toml)")
    p.add_argument("--out", type=Path, metavar="DIR",
                   help="output folder (default: results/<scenario stem>)")
    run_options(p)

    p = sub.add_parser("compare", help="run several scenarios and overlay them",
                       description="Run several scenarios; overlays them in the paper's "
                                   "figure layout and writes one metrics table.")
    p.add_argument("scenarios", nargs="+", metavar="SCENARIO", help="scenario files")
    p.add_argument("--out", type=Path, metavar="DIR",
                   help="output folder (default: results/compare)")
    p.add_argument("--jobs", type=int, default=1, metavar="N",
                   help="runs at a time, each in its own process (default: 1)")
    run_options(p)

    p = sub.add_parser("build", help="build the FMUs",
                       description="Build every built-in FMU.")
    p.add_argument("--out", type=Path, default=DEFAULT_FMU_DIR, metavar="DIR",
                   help="output folder (default: build/fmus)")
    _validate_parser(sub)
    # These commands live in their own modules, which parse and report for themselves.
    from .ssp import add_export_ssp_parser
    from .sweep import add_sweep_parser

    add_export_ssp_parser(sub)
    add_sweep_parser(sub)
    return parser


def _validate_parser(sub) -> None:
    p = sub.add_parser(
        "validate", help="check FMUs; the exit code is the number of problems",
        description="Check FMUs: fmpy's validator, the declaration table (built-in FMUs), "
                    "FMU state save/restore and serialization, fmi2Reset, and calls the "
                    "standard forbids (each must return fmi2Error and log why). Each FMU "
                    "is checked in its own process, so a crash is reported as a problem.",
        epilog="Exit code: the total number of problems, capped at 125 (0: all passed); "
               "2 for an FMU argument that does not exist.")
    p.add_argument("fmus", nargs="*", metavar="FMU",
                   help="a built-in FMU name or a path to an .fmu (default: the four "
                        "built-in FMUs)")
    p.add_argument("--fmu-dir", type=Path, default=DEFAULT_FMU_DIR,
                   help="folder of the built-in FMUs, built there when missing "
                        "(default: build/fmus)")


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of ``uvms-cosim``; returns the exit code."""
    args = _parser().parse_args(argv)
    try:
        if args.command == "build":
            return build_command(args.out)
        if args.command == "validate":
            return validate_command(args.fmus, args.fmu_dir)
        if args.command in ("export-ssp", "sweep"):
            return args.handler(args)
        if args.command == "compare":
            return compare_command(args.scenarios, args.out, args.overrides,
                                   args.in_process, args.algorithm, args.fmu_dir,
                                   not args.no_figures, not args.quiet, args.jobs)
        common = dict(overrides=args.overrides, in_process=args.in_process,
                      algorithm=args.algorithm, fmu_dir=args.fmu_dir,
                      figures=not args.no_figures, progress=not args.quiet)
        return run_command(args.scenario, args.out, **common)
    except (ScenarioError, CommandError) as exc:
        print(f"uvms-cosim: error: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except KeyboardInterrupt:
        print("uvms-cosim: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
