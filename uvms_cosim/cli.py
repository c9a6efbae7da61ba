"""The ``uvms-cosim`` command line: argparse over plain functions.

Exit codes: 0 success; 1 a run failed midway (partial results are written and
marked); 2 bad input (scenario, override, FMU, a parameter an FMU rejects at
initialization, an output path the tool may not replace, a stale FMU with
``--no-rebuild``), reported as one line on stderr, with nothing written.
"""

from __future__ import annotations

import argparse
import codecs
import dataclasses
import json
import os
import subprocess
import sys
import threading
import time as _time
from collections.abc import Sequence
from pathlib import Path

from . import __version__
from .cosim.master import InitializationError, RunResult, format_log
from .cosim.output import (
    OutputError,
    Staging,
    check_target,
    claim_folder,
    column_units,
    read_csv,
    write_csv,
    write_json,
    write_manifest,
)
from .cosim.scenario import ALGORITHMS, ScenarioError, load_scenario
from .cosim.service import (
    DEFAULT_FMU_DIR,
    Prepared,
    builtin_names,
    execute,
    prepare,
    ready_fmus,
)
from .fmi.stale import FmuDirError, built_by_us, check_fmu_dir
from .studies.figures import Curves, write_figures
from .studies.metrics import metrics_table
from .studies.run_metrics import controller_of, pulse_of, run_metrics

EXIT_FAILED = 1
EXIT_BAD_INPUT = 2


class CommandError(Exception):
    """A problem the user must fix; the command prints it and exits with 2."""


# --------------------------------------------------------------------------- FMUs
STANDALONE_FMU_DIR = Path("build/fmus-standalone")
FMI3_FMU_DIR = Path("build/fmus-fmi3")
FMI3_STANDALONE_FMU_DIR = Path("build/fmus-fmi3-standalone")


def build_command(out: Path, standalone: bool = False, fmi_version: int = 2,
                  force: bool = False) -> int:
    """``uvms-cosim build``: build every built-in FMU into ``out``; the paths go to
    stdout, each FMU's size to stderr. An FMU file there that is not as uvms-cosim
    built it is replaced only with ``force``."""
    from .fmi.build import build_fmus, buildable

    check_fmu_dir(out, must_exist=False, option="--out")
    targets = [Path(out) / f"{name}.fmu" for name in buildable(fmi_version)]
    foreign = [p for p in targets if os.path.lexists(p) and not built_by_us(p)]
    folders = [p for p in foreign if p.is_dir() and not p.is_symlink()]
    if folders:
        raise CommandError(f"--out {out}: {folders[0].name} is a folder, not an FMU file; "
                           "move it away or choose another --out")
    if foreign and not force:
        names = [p.name for p in foreign]
        listed = names[0] if len(names) == 1 else ", ".join(names[:-1]) + " and " + names[-1]
        it = "it" if len(names) == 1 else "them"
        raise CommandError(f"--out {out}: holds {listed}, not as uvms-cosim built {it}; "
                           f"choose another --out, or add --force to replace {it}")
    for path in build_fmus(Path(out), standalone=standalone, fmi_version=fmi_version):
        print(path)
        print(f"{path.name}: {path.stat().st_size / 1e6:.1f} MB", file=sys.stderr)
    return 0


def validate_command(fmus: Sequence[str], fmu_dir: Path, rebuild: bool = True) -> int:
    """``uvms-cosim validate``: check FMUs; returns the number of problems (at most 125)."""
    from .fmi import validate
    from .fmi.declarations import COMPONENTS

    ready_fmus([f for f in fmus or COMPONENTS if f in COMPONENTS and not Path(f).exists()],
               fmu_dir, rebuild)
    try:
        paths = validate.resolve_fmus(fmus, fmu_dir)
    except FileNotFoundError as exc:
        raise CommandError(str(exc)) from None
    reports = validate.validate_fmus(paths, lambda text: print(text, file=sys.stderr))
    for report in reports:
        print(validate.format_report(report))
        print()
    print(validate.summary_line(reports))
    return validate.exit_code(reports)


# --------------------------------------------------------------------------- running
def _report_partial(name: str, result: RunResult) -> None:
    if result.partial:
        print(f"uvms-cosim: {name}: run failed at t = {result.partial['time']:.6g} s, "
              f"results are partial: {result.partial['reason']}", file=sys.stderr)


def _report_stopped(name: str, result: RunResult) -> None:
    if result.stopped_early:
        print(f"uvms-cosim: {name}: stopped early: {result.stopped_early['reason']}",
              file=sys.stderr)


def _warn_unconnected(prepared: Prepared) -> None:
    text = prepared.system.unconnected_text()
    if text:
        print(f"uvms-cosim: warning: {prepared.system.scenario.name}: {text} (--strict "
              "makes this an error)", file=sys.stderr)


def _write_run(folder: Path, prepared: Prepared, result: RunResult, metrics: dict,
               figures: bool) -> None:
    write_csv(folder / "results.csv", result)
    write_json(folder / "results.units.json", column_units(result, prepared.system))
    write_json(folder / "metrics.json", metrics)
    (folder / "log.txt").write_text(format_log(result.log), encoding="utf-8")
    if figures and len(result.time):
        write_figures(folder, [_curves(prepared, result)])


def _curves(prepared: Prepared, result: RunResult) -> Curves:
    system = prepared.system
    return Curves(system.scenario.name, result.time, result.signals(), system.roles,
                  pulse_of(system), controller_of(system))


def run_command(scenario: str, out: Path | None, overrides: Sequence[str], in_process: bool,
                algorithm: str | None, fmu_dir: Path, figures: bool = True,
                progress: bool = True, stop: float | None = None,
                step: float | None = None, redraw: bool | None = None,
                strict: bool = False, force: bool = False, rebuild: bool = True,
                command: Sequence[str] = ("uvms-cosim", "run")) -> int:
    """``uvms-cosim run``: one scenario into ``out`` (default results/<stem>).

    ``force`` allows replacing an ``out`` that is not a results folder; ``command``
    is recorded in the folder's manifest.
    """
    out = Path(out) if out is not None else Path("results") / Path(scenario).stem
    check_target(out, force=force)  # before running, so that no run is wasted
    prepared = prepare(scenario, overrides, in_process, algorithm, fmu_dir, stop=stop,
                       step=step, strict=strict, rebuild=rebuild)
    # redraw: a child of compare, which reports the warnings and failures itself.
    if not redraw:
        _warn_unconnected(prepared)
    result = _execute(prepared, progress, redraw)
    metrics = run_metrics(prepared, result, overrides)
    with Staging(out, command, force=force) as staging:
        _write_run(staging.path, prepared, result, metrics, figures)
    print(metrics_table([(prepared.system.scenario.name, metrics)]))
    print(f"\nwritten to {out}")
    if not redraw:
        _report_partial(prepared.system.scenario.name, result)
        _report_stopped(prepared.system.scenario.name, result)
    return EXIT_FAILED if result.partial else 0


def _execute(prepared: Prepared, progress: bool, redraw: bool | None = None) -> RunResult:
    try:
        return execute(prepared, progress, redraw)
    except InitializationError as exc:
        raise ScenarioError(prepared.system.scenario.file, None, str(exc)) from None


def _child_command(scenario: str, out: Path, overrides: Sequence[str], in_process: bool,
                   algorithm: str | None, fmu_dir: Path, stop: float | None,
                   step: float | None) -> list[str]:
    # --no-rebuild: the FMUs are fresh, and parallel runs must not rebuild them.
    cmd = [sys.executable, "-m", "uvms_cosim", "run", scenario, "--out", str(out),
           "--quiet", "--no-figures", "--fmu-dir", str(fmu_dir), "--no-rebuild"]
    for option, value in (("--stop", stop), ("--step", step)):
        if value is not None:
            cmd += [option, repr(value)]
    for text in overrides:
        cmd += ["--set", text]
    if in_process:
        cmd.append("--in-process")
    if algorithm:
        cmd += ["--algorithm", algorithm]
    return cmd


class _Child:
    """A child ``uvms-cosim run`` whose stderr is read as it comes (and shown if asked)."""

    def __init__(self, cmd: list[str], show: bool) -> None:
        # Bytes, not text: text mode would turn the progress line's "\r" into newlines.
        self.proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
        self.t0 = _time.perf_counter()
        self.chunks: list[str] = []
        # A reader thread, so that a child that writes much never blocks on a full pipe.
        self.reader = threading.Thread(target=self._read, args=(show,), daemon=True)
        self.reader.start()

    def _read(self, show: bool) -> None:
        decoder = codecs.getincrementaldecoder("utf-8")(errors="replace")
        while data := self.proc.stderr.read1(256):
            chunk = decoder.decode(data)
            self.chunks.append(chunk)
            if show:
                sys.stderr.write(chunk)
                sys.stderr.flush()
        self.chunks.append(decoder.decode(b"", final=True))

    def result(self) -> subprocess.CompletedProcess:
        self.reader.join()
        return subprocess.CompletedProcess(self.proc.args, self.proc.returncode, None,
                                           "".join(self.chunks))


def _run_children(commands: Sequence[list[str]], labels: Sequence[str], workers: int,
                  progress: bool) -> list[subprocess.CompletedProcess]:
    """Run the commands, at most ``workers`` at a time; results in order.

    With ``progress``, one run at a time on a terminal shows each child's own
    progress line; otherwise a line when each run starts and ends.
    """
    redraw = progress and workers == 1 and sys.stderr.isatty()
    pending = list(enumerate(commands))
    running: dict[int, _Child] = {}
    done: dict[int, subprocess.CompletedProcess] = {}
    try:
        while pending or running:
            while pending and len(running) < workers:
                k, cmd = pending.pop(0)
                if progress and not redraw:
                    print(f"running {labels[k]}", file=sys.stderr)
                if redraw:
                    cmd = [c for c in cmd if c != "--quiet"] + ["--redraw-progress"]
                running[k] = _Child(cmd, show=redraw)
            for k, child in list(running.items()):
                if child.proc.poll() is None:
                    continue
                done[k] = child.result()
                if progress and not redraw:
                    print(f"finished {labels[k]} in {_time.perf_counter() - child.t0:.1f} s",
                          file=sys.stderr)
                del running[k]
            if running:
                _time.sleep(0.05)
    finally:
        for child in running.values():
            child.proc.kill()
            child.proc.wait()
    return [done[k] for k in range(len(commands))]


def compare_command(scenarios: Sequence[str], out: Path | None, overrides: Sequence[str],
                    in_process: bool, algorithm: str | None, fmu_dir: Path,
                    figures: bool = True, progress: bool = True,
                    workers: int | None = None, stop: float | None = None,
                    step: float | None = None, strict: bool = False, force: bool = False,
                    rebuild: bool = True,
                    command: Sequence[str] = ("uvms-cosim", "compare")) -> int:
    """``uvms-cosim compare``: several scenarios, overlaid figures and one metrics table.

    Every scenario is checked first, so that a bad one stops the comparison before
    anything runs. Each run then takes its own worker process, ``workers`` at a time
    (default 1, so that each run's wall time is measured on an unloaded machine):
    FMUs that embed Python share their host's interpreter, so a fresh process per
    run keeps one run's module state out of the next.
    """
    out = Path(out) if out is not None else Path("results") / "compare"
    check_target(out, force=force)
    if not in_process:  # the FMUs of every scenario built or rebuilt at once, said once
        ready_fmus(sorted({name for s in scenarios for name in builtin_names(load_scenario(s))}),
                   fmu_dir, rebuild)
    prepared = [prepare(s, overrides, in_process, algorithm, fmu_dir, build=False, stop=stop,
                        step=step, strict=strict) for s in scenarios]
    for p in prepared:
        _warn_unconnected(p)
    labels: list[str] = []
    for p in prepared:
        label, k = p.system.scenario.name, 2
        while label in labels:
            label, k = f"{p.system.scenario.name}-{k}", k + 1
        labels.append(label)
    with Staging(out, command, force=force) as staging:
        commands = [_child_command(s, staging.path / label, overrides, in_process, algorithm,
                                   fmu_dir, stop, step) for s, label in zip(scenarios, labels)]
        workers = max(1, min(len(commands), workers or 1))
        children = _run_children(commands, labels, workers, progress)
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
            time, columns, data = read_csv(folder / "results.csv")
            signals = {c: data[:, j] for j, c in enumerate(columns)}
            curves.append(Curves(label, time, signals, p.system.roles, pulse_of(p.system),
                                 controller_of(p.system)))
        table = metrics_table(list(zip(labels, metrics)))
        (staging.path / "metrics.md").write_text(table + "\n", encoding="utf-8")
        write_json(staging.path / "metrics.json", {"scenarios": labels,
                                                   "metrics": dict(zip(labels, metrics))})
        if figures:
            write_figures(staging.path, [c for c in curves if len(c.time)])
    print(table)
    print(f"\nwritten to {out}")
    partial = False
    for label, m in zip(labels, metrics):
        if m.get("partial"):
            partial = True
            print(f"uvms-cosim: {label}: run failed at t = {m['partial']['time']:.6g} s, "
                  f"results are partial: {m['partial']['reason']}", file=sys.stderr)
        if m.get("stopped_early"):
            print(f"uvms-cosim: {label}: stopped early: {m['stopped_early']['reason']}",
                  file=sys.stderr)
    return EXIT_FAILED if partial else 0


def plot_command(files: Sequence[Path], out: Path | None, labels: Sequence[str],
                 roles: Sequence[str], force: bool = False,
                 command: Sequence[str] = ("uvms-cosim", "plot")) -> int:
    """``uvms-cosim plot``: the figures of results CSVs already on disk."""
    from .studies.replot import ReplotError, replot

    given = {}
    for text in roles:
        role, eq, target = text.partition("=")
        if not eq or "." not in target:
            raise CommandError(f"--role {text}: expected ROLE=INSTANCE.VARIABLE")
        given[role.strip()] = target.strip()
    out = Path(out) if out is not None else Path("results") / "plot"
    try:
        with Staging(out, command, force=force) as staging:
            written = replot([Path(f) for f in files], staging.path, labels, given)
    except ReplotError as exc:
        raise CommandError(str(exc)) from None
    for path in written:
        print(out / path.name)
    return 0


# --------------------------------------------------------------------------- argparse
def _set_option(p: argparse.ArgumentParser) -> None:
    p.add_argument("--set", dest="overrides", action="append", default=[],
                   metavar="INSTANCE.VAR=VALUE",
                   help="override a parameter (repeatable), e.g. plant.m[3]=3")


def _experiment_options(p: argparse.ArgumentParser) -> None:
    p.add_argument("--stop", type=float, metavar="T",
                   help="stop time in s (default: the scenario's)")
    p.add_argument("--step", type=float, metavar="H",
                   help="communication step in s; must divide the interval (default: "
                        "the scenario's)")


def _fmu_dir_option(p: argparse.ArgumentParser) -> None:
    p.add_argument("--fmu-dir", type=Path, default=DEFAULT_FMU_DIR, metavar="DIR",
                   help="folder of the built-in FMUs, built there when missing and "
                        "rebuilt when stale (default: build/fmus)")
    p.add_argument("--no-rebuild", action="store_true",
                   help="refuse (exit 2) a built-in FMU built from other sources than this "
                        "checkout instead of rebuilding it")


def _force_option(p: argparse.ArgumentParser, what: str = "a file or a folder") -> None:
    p.add_argument("--force", action="store_true",
                   help=f"allow --out to replace {what} that uvms-cosim did not write")


def _parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="uvms-cosim",
        description="Co-simulation of the robust NN control of an underwater "
                    "vehicle-manipulator arm (FMI 2.0 co-simulation FMUs).")
    parser.add_argument("--version", action="version", version=f"uvms-cosim {__version__}")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")

    def run_options(p: argparse.ArgumentParser) -> None:
        _set_option(p)
        p.add_argument("--in-process", action="store_true",
                       help="run the components as plain Python objects, without FMI")
        p.add_argument("--algorithm", choices=ALGORITHMS,
                       help="communication algorithm (default: the scenario's)")
        _fmu_dir_option(p)
        _experiment_options(p)
        _force_option(p)
        p.add_argument("--no-figures", action="store_true", help="skip the PNG figures")
        p.add_argument("--quiet", action="store_true", help="no progress bar")
        p.add_argument("--strict", action="store_true",
                       help="refuse (exit 2) unconnected inputs and instances without any "
                            "connection, which are otherwise a warning (as strict = true "
                            "in the scenario's [experiment])")

    p = sub.add_parser("run", help="run one scenario",
                       description="Run one scenario; writes results.csv, metrics.json "
                                   "and PNG figures.")
    p.add_argument("scenario", metavar="SCENARIO", help="scenario file (.toml)")
    p.add_argument("--out", type=Path, metavar="DIR",
                   help="output folder (default: results/<scenario stem>)")
    # compare's child runs draw their progress line through the parent's terminal.
    p.add_argument("--redraw-progress", action="store_true", help=argparse.SUPPRESS)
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
    p.add_argument("--out", type=Path, default=None, metavar="DIR",
                   help="output folder (default: build/fmus, build/fmus-standalone "
                        "with --standalone, build/fmus-fmi3 with --fmi-version 3, "
                        "build/fmus-fmi3-standalone with both)")
    p.add_argument("--fmi-version", type=int, choices=(2, 3), default=2, metavar="{2,3}",
                   help="build FMI 2.0 (default) or FMI 3.0 co-simulation FMUs")
    p.add_argument("--standalone", action="store_true",
                   help="each FMU carries its own Python runtime and numpy, to run where "
                        "no Python is installed")
    p.add_argument("--force", action="store_true",
                   help="replace FMU files in --out that are not as uvms-cosim built them "
                        "(its own builds are always replaced)")
    p = sub.add_parser("plot", help="draw the figures of results CSVs already on disk",
                       description="Draw the figures of run/compare from results CSVs "
                                   "(results.csv, the CSV of the libcosim runner, or one "
                                   "of another master), overlaid when several.")
    p.add_argument("files", nargs="+", type=Path, metavar="RESULTS.csv",
                   help="results files (time first, one column per instance.variable)")
    p.add_argument("--out", type=Path, metavar="DIR",
                   help="output folder (default: results/plot)")
    p.add_argument("--label", dest="labels", action="append", default=[], metavar="NAME",
                   help="legend label of each file, in order (default: the scenario in "
                        "a metrics.json beside it, else the file name)")
    p.add_argument("--role", dest="roles", action="append", default=[],
                   metavar="ROLE=INSTANCE.VARIABLE",
                   help="the signal of a role (q, q_d, ee, ee_d, u, i, W1_norm, W2_norm, "
                        "V1) when its name does not tell")
    _force_option(p)
    _validate_parser(sub)
    _export_ssp_parser(sub)
    _sweep_parser(sub)
    return parser


def _validate_parser(sub) -> None:
    p = sub.add_parser(
        "validate", help="check FMUs; the exit code is the number of problems",
        description="Check FMUs against FMI 2.0: fmpy's validator, FMU state save/restore "
                    "and serialization, fmi2Reset; then against this project's contract: "
                    "the declaration table (built-in FMUs) and calls the standard forbids "
                    "(each must return fmi2Error and log why). A failed contract check is a "
                    "problem of a uvms-cosim FMU and a 'contract' finding, not counted, of "
                    "any other FMU. Each FMU is checked in its own process, so a crash is "
                    "reported as a problem. FMI 3.0 FMUs get the same checks in FMI 3.0 "
                    "terms, and two instances stepped in turn (see docs/fmi3.md).",
        epilog="Exit code: the total number of problems, capped at 125 (0: all passed); "
               "2 for an FMU argument that does not exist.")
    p.add_argument("fmus", nargs="*", metavar="FMU",
                   help="a built-in FMU name or a path to an .fmu (default: the four "
                        "built-in FMUs)")
    _fmu_dir_option(p)


def _export_ssp_parser(sub) -> None:
    p = sub.add_parser(
        "export-ssp", help="export a scenario as an SSP archive (or an OSP structure)",
        description="Write the scenario's system as an SSP 1.0 archive: SystemStructure.ssd "
                    "with the components, their parameter values, the connections and the "
                    "default experiment (with the step for OSP libcosim), and the FMUs "
                    "under resources/.")
    p.add_argument("scenario", metavar="SCENARIO", help="scenario file (.toml)")
    p.add_argument("--out", type=Path, required=True, metavar="FILE",
                   help="the .ssp file to write; with --osp a folder (or a .zip)")
    p.add_argument("--osp", action="store_true",
                   help="write OspSystemStructure.xml and the FMUs into the folder --out")
    _set_option(p)
    _fmu_dir_option(p)
    _experiment_options(p)
    _force_option(p)


def export_ssp_command(scenario: str, out: Path, osp: bool, overrides: Sequence[str],
                       fmu_dir: Path, stop: float | None = None,
                       step: float | None = None, force: bool = False, rebuild: bool = True,
                       command: Sequence[str] = ("uvms-cosim", "export-ssp")) -> int:
    """``uvms-cosim export-ssp``: the scenario as an SSP archive or an OSP folder."""
    from .export.ssp import export

    out = Path(out)
    if not osp and out.suffix != ".ssp":
        raise CommandError(f"--out {out}: expected a file name ending in .ssp")
    kind = "folder" if osp and out.suffix != ".zip" else "file"
    check_target(out, kind=kind, force=force)
    ready_fmus(builtin_names(load_scenario(scenario)), fmu_dir, rebuild)
    notes: list[str] = []
    try:
        with Staging(out, command, kind=kind, force=force) as staging:
            export(scenario, staging.path, osp=osp, overrides=overrides, fmu_dir=fmu_dir,
                   stop=stop, step=step, note=notes.append)
    except OSError as exc:
        raise CommandError(str(exc)) from None
    print(out)
    for text in notes:
        print(f"uvms-cosim export-ssp: {text}", file=sys.stderr)
    return 0


def _sweep_parser(sub) -> None:
    p = sub.add_parser(
        "sweep", help="run a Monte Carlo / parameter sweep on Dask",
        description="Run every case of a sweep file on a Dask cluster (a loopback "
                    "LocalCluster by default) and write a SQLite store, a CSV table, "
                    "summaries, box plots and each scenario's worst case.")
    p.add_argument("sweep", type=Path, help="the sweep file (TOML)")
    where = p.add_mutually_exclusive_group()
    where.add_argument("--workers", type=int, default=None, metavar="N",
                       help="worker processes of the local cluster (default: the cores)")
    where.add_argument("--scheduler", default=None, metavar="ADDRESS",
                       help="an existing Dask scheduler, e.g. tcp://host:8786 or "
                            "tls://host:8786")
    p.add_argument("--out", type=Path, default=None, metavar="DIR",
                   help="output folder (default: results/sweep-<name>)")
    p.add_argument("--resume", action="store_true",
                   help="continue the sweep in DIR; finished cases are not run again")
    p.add_argument("--retry-failed", action="store_true",
                   help="with --resume, run the failed cases again as well")
    p.add_argument("--list", action="store_true",
                   help="print the cases (with their overrides) and their count; run nothing")
    p.add_argument("--limit", type=int, metavar="N",
                   help="run only the first N cases (a quick look before a long sweep)")
    _force_option(p, "a sweep, a file or a folder")
    _fmu_dir_option(p)
    _experiment_options(p)
    p.add_argument("--tls-ca-file", default=None, help="CA certificate of a TLS cluster")
    p.add_argument("--tls-cert", default=None, help="this client's TLS certificate")
    p.add_argument("--tls-key", default=None, help="this client's TLS private key")


def sweep_command(args: argparse.Namespace, command: Sequence[str] = ("uvms-cosim", "sweep")
                  ) -> int:
    """``uvms-cosim sweep``; returns the exit code.

    0 when every case finished without error, 1 when some cases failed, 2 for a bad
    sweep file or output folder, 3 when cases were left unrun (lost cluster), 130
    when interrupted.
    """
    from .studies.sweep import (
        STORE_NAME,
        SweepError,
        SweepInterruptedError,
        case_listing,
        expand_cases,
        load_sweep,
        run_sweep,
        tls_security,
    )
    from .studies.sweep import builtin_names as sweep_fmu_names
    from .studies.sweep_store import StoreError

    if args.workers is not None and args.workers < 1:
        print("uvms-cosim sweep: --workers must be >= 1", file=sys.stderr)
        return 2
    if args.retry_failed and not args.resume:
        print("uvms-cosim sweep: --retry-failed needs --resume", file=sys.stderr)
        return 2
    if args.limit is not None and args.limit < 1:
        print("uvms-cosim sweep: --limit must be >= 1", file=sys.stderr)
        return 2
    try:
        security = tls_security(args.tls_ca_file, args.tls_cert, args.tls_key)
        spec = load_sweep(args.sweep)
        changed = {k: v for k, v in (("stop", args.stop), ("step", args.step)) if v is not None}
        if changed:
            spec = dataclasses.replace(spec, experiment={**spec.experiment, **changed})
        if args.list:
            print(case_listing(expand_cases(spec)[:args.limit]))
            return 0
        out = Path(args.out or Path("results") / f"sweep-{spec.name}")
        resume = args.resume and (out / STORE_NAME).is_file()
        if (out / STORE_NAME).exists() and not (args.resume or args.force):
            raise OutputError(f"--out {out}: already holds a sweep; continue it with "
                              "--resume, choose another --out, or add --force to replace it")
        if not resume:
            check_target(out, force=args.force)
        # Stale FMUs are rebuilt (or refused) before anything is written.
        ready_fmus(sweep_fmu_names(spec), args.fmu_dir, not args.no_rebuild)
        ours = claim_folder(out, command, force=args.force, keep=resume)
        outcome = run_sweep(spec, out, workers=args.workers, scheduler=args.scheduler,
                            security=security, resume=args.resume,
                            retry_failed=args.retry_failed, fmu_dir=args.fmu_dir,
                            rebuild=not args.no_rebuild, limit=args.limit)
        if ours:
            write_manifest(out, command)
    except (SweepError, StoreError, ValueError, OutputError, FmuDirError) as exc:
        print(f"uvms-cosim sweep: {exc}", file=sys.stderr)
        return 2
    except SweepInterruptedError as exc:
        end_of_bar = "\n" if sys.stderr.isatty() else ""  # the bar is drawn on a terminal
        print(f"{end_of_bar}uvms-cosim sweep: {exc}", file=sys.stderr)
        return 130
    except OSError as exc:  # the scheduler is unreachable (TimeoutError is an OSError)
        print(f"uvms-cosim sweep: cannot use the cluster: {exc}; the store keeps every "
              "finished case, continue with --resume", file=sys.stderr)
        return 3
    print(f"{outcome.total} cases: {outcome.done} done, {outcome.failed} failed, "
          f"{outcome.pending} not run ({outcome.ran} run now); store {outcome.store}")
    for path in outcome.outputs:
        print(f"  {path}")
    if outcome.pending:
        return 3
    return 1 if outcome.failed else 0


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of ``uvms-cosim``; returns the exit code."""
    args = _parser().parse_args(argv)
    try:
        # The command as typed, recorded in the manifest of what it writes.
        command = ["uvms-cosim", *(sys.argv[1:] if argv is None else map(str, argv))]
        if args.command == "build":
            default = {(2, False): DEFAULT_FMU_DIR, (2, True): STANDALONE_FMU_DIR,
                       (3, False): FMI3_FMU_DIR, (3, True): FMI3_STANDALONE_FMU_DIR
                       }[args.fmi_version, args.standalone]
            return build_command(args.out or default, args.standalone, args.fmi_version,
                                 args.force)
        if args.command == "validate":
            return validate_command(args.fmus, args.fmu_dir, not args.no_rebuild)
        if args.command == "export-ssp":
            return export_ssp_command(args.scenario, args.out, args.osp, args.overrides,
                                      args.fmu_dir, args.stop, args.step, args.force,
                                      not args.no_rebuild, command)
        if args.command == "sweep":
            return sweep_command(args, command)
        if args.command == "plot":
            return plot_command(args.files, args.out, args.labels, args.roles, args.force,
                                command)
        if args.command == "compare":
            return compare_command(args.scenarios, args.out, args.overrides,
                                   args.in_process, args.algorithm, args.fmu_dir,
                                   not args.no_figures, not args.quiet, args.jobs,
                                   args.stop, args.step, args.strict, args.force,
                                   not args.no_rebuild, command)
        common = dict(overrides=args.overrides, in_process=args.in_process,
                      algorithm=args.algorithm, fmu_dir=args.fmu_dir,
                      figures=not args.no_figures, progress=not args.quiet,
                      stop=args.stop, step=args.step, strict=args.strict, force=args.force,
                      rebuild=not args.no_rebuild, command=command)
        return run_command(args.scenario, args.out, **common,
                           redraw=True if args.redraw_progress else None)
    except (ScenarioError, CommandError, OutputError, FmuDirError) as exc:
        print(f"uvms-cosim: error: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except KeyboardInterrupt:
        print("uvms-cosim: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
