"""Monte Carlo and parameter sweeps, each case a co-simulation through the FMUs on Dask.

A sweep file (TOML) names one or more base scenarios and the dimensions to vary::

    name = "robustness"
    description = "NN against PD over disturbance seeds and payloads"
    worst = "rms_ee"                      # the metric whose largest value is the worst case
    summary = ["rms_e", "rms_ee", "peak_u", "energy"]

    [scenarios]                           # label = file, relative to this file
    NN = "paper-nn.toml"
    PD = { file = "paper-pd.toml", set = { "ctrl.lambda1" = 300.0 } }

    [experiment]                          # optional: replaces the scenarios' time grid
    stop = 0.5

    [seeds]                               # Monte Carlo over disturbance realizations
    target = "plant.seed"                 # or targets = [...]; default "plant.seed"
    count = 50                            # seeds first .. first + count - 1
    first = 1                             # (or values = [1, 5, 9])

    [grid]                                # Cartesian product of the lists
    "plant.m[3]" = [2.0, 3.0, 4.0]

    [[perturb]]                           # random model errors, a seed of their own
    targets = ["plant.m[1]", "plant.m[2]", "plant.m[3]"]
    relative = 0.2                        # uniform in nominal * (1 +- 0.2)
    distribution = "uniform"              # or "normal" (relative = standard deviation)
    draws = 10
    seed = 7

The cases are the product scenarios x grid points x perturbation draws x seeds. A
case is a list of ``INSTANCE.VAR=VALUE`` overrides on its base scenario, and its id
is a hash of the scenario label, the scenario file's bytes, the experiment override
and the overrides: the same sweep file gives the same ids on every machine, so a
resumed sweep recognises its finished cases, and an edited scenario file makes new
cases instead of mixing old results in.

Execution: the client (this process) builds the FMUs once, ships them to every
worker through a Dask worker plugin (workers joining later get them too), submits
one task per case and records each result in the SQLite store
(:mod:`uvms_cosim.studies.sweep_store`) as it completes. Workers never touch the store.
"""

from __future__ import annotations

import contextlib
import dataclasses
import hashlib
import itertools
import json
import math
import os
import socket
import statistics
import sys
import tempfile
import time
import tomllib
from collections.abc import Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path

from ..cosim.scenario import (
    ModelInfo,
    Scenario,
    ScenarioError,
    builtin_model_info,
    check_keys,
    load_models,
    load_scenario,
    override_value,
    parse_override,
    read_model_info,
    resolve,
)
from .sweep_store import SweepStore

Value = float | int | bool

DEFAULT_SUMMARY = ("rms_e", "rms_ee", "peak_u", "energy")
"""Metrics summarised per scenario when the sweep file does not say."""

DEFAULT_WORST = "rms_ee"
"""Metric whose largest value marks a scenario's worst case by default."""

STORE_NAME = "sweep.sqlite"
"""File name of the store inside the output folder."""

_TOP_KEYS = ("name", "description", "worst", "summary", "scenarios", "experiment", "seeds",
             "grid", "perturb")
_SCENARIO_KEYS = ("file", "set", "grid")
_SEED_KEYS = ("target", "targets", "count", "first", "values")
_PERTURB_KEYS = ("name", "targets", "relative", "distribution", "draws", "seed")
_EXPERIMENT_KEYS = ("start", "stop", "step")
_DISTRIBUTIONS = ("uniform", "normal")


class SweepError(ValueError):
    """A problem with a sweep file; ``str(error)`` is ``"<file>: <entry>: <message>"``."""

    def __init__(self, file: str | Path, entry: str | None, message: str) -> None:
        self.file, self.entry, self.message = str(file), entry, message
        super().__init__(f"{file}: {entry}: {message}" if entry else f"{file}: {message}")


class SweepInterruptedError(RuntimeError):
    """The sweep was stopped (Ctrl-C) before every case had run; the store is intact."""


# --------------------------------------------------------------------------- the file
@dataclass(frozen=True)
class ScenarioEntry:
    """One base scenario of a sweep.

    Attributes
    ----------
    label : its name in the sweep file ("NN"), used in tables and plots.
    path : the scenario file, absolute.
    fixed : ``INSTANCE.VAR=VALUE`` overrides applied to every case of this scenario.
    grid : target -> values, a grid of this scenario only (product with the global one).
    """

    label: str
    path: Path
    fixed: tuple[str, ...] = ()
    grid: dict[str, tuple[Value, ...]] = field(default_factory=dict)


@dataclass(frozen=True)
class Perturbation:
    """Random relative perturbations of Real parameters around their nominal values.

    Draw k of target x multiplies the nominal value (the scenario's, after the fixed
    overrides and the grid point) by ``1 + relative * (2 u - 1)`` (uniform) or
    ``1 + relative * z`` (normal), with u, z from :func:`unit_draw` of
    ``(seed, k, x)``: independent of the order of the targets, of the other
    dimensions and of the numpy version.
    """

    name: str
    targets: tuple[str, ...]
    relative: float
    distribution: str
    draws: int
    seed: int

    def factor(self, draw: int, target: str) -> float:
        """The multiplicative factor of ``target`` in draw ``draw``."""
        u = unit_draw(self.seed, draw, target)
        if self.distribution == "uniform":
            return 1.0 + self.relative * (2.0 * u - 1.0)
        return 1.0 + self.relative * statistics.NormalDist().inv_cdf(u)


@dataclass(frozen=True)
class SweepSpec:
    """A sweep file as read and checked.

    Attributes
    ----------
    file : the sweep file.
    name, description : free text (name defaults to the file's stem).
    scenarios : the base scenarios, in file order.
    experiment : start/stop/step overriding every scenario's, or empty.
    seed_targets : the Integer parameters that take the seed value.
    seeds : the seed values; empty for no seed dimension.
    grid : target -> values, the global grid.
    perturbations : random perturbation dimensions.
    worst : the metric whose largest value marks the worst case.
    summary : the metrics of the summary and the box plots.
    """

    file: Path
    name: str
    description: str
    scenarios: tuple[ScenarioEntry, ...]
    experiment: dict[str, float]
    seed_targets: tuple[str, ...]
    seeds: tuple[int, ...]
    grid: dict[str, tuple[Value, ...]]
    perturbations: tuple[Perturbation, ...]
    worst: str = DEFAULT_WORST
    summary: tuple[str, ...] = DEFAULT_SUMMARY


@dataclass(frozen=True)
class Case:
    """One co-simulation of a sweep.

    Attributes
    ----------
    case_id : stable id (see :func:`case_id`).
    index : position in the expansion order.
    scenario : the scenario label.
    scenario_file : the base scenario file, absolute.
    scenario_sha : SHA-256 of the scenario file's bytes.
    experiment : the sweep's experiment override (may be empty).
    overrides : ``INSTANCE.VAR=VALUE`` texts, in application order.
    params : target -> value of every override (what varies, for the table).
    """

    case_id: str
    index: int
    scenario: str
    scenario_file: str
    scenario_sha: str
    experiment: dict[str, float]
    overrides: tuple[str, ...]
    params: dict[str, Value]


def case_listing(cases: Sequence[Case]) -> str:
    """One line per case (position, scenario label, overrides), then the count."""
    width = max((len(c.scenario) for c in cases), default=0)
    lines = [f"{c.index + 1:>5}  {c.scenario:<{width}}  {' '.join(c.overrides)}".rstrip()
             for c in cases]
    lines.append(f"{len(cases)} case{'s' if len(cases) != 1 else ''}")
    return "\n".join(lines)


def unit_draw(seed: int, draw: int, target: str) -> float:
    """A uniform number in (0, 1) determined by ``(seed, draw, target)`` alone.

    SHA-256 rather than a numpy generator: numpy does not promise the same stream
    across versions, and a case id (hence resume) depends on the drawn values.
    """
    digest = hashlib.sha256(f"{seed}\0{draw}\0{target}".encode()).digest()
    return (int.from_bytes(digest[:8], "big") + 0.5) / 2.0**64


def format_value(value: Value) -> str:
    """The ``--set`` text of a value (floats round-trip exactly through ``repr``)."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, int):
        return str(value)
    return repr(float(value))


def case_id(label: str, scenario_sha: str, experiment: Mapping[str, float],
            overrides: Sequence[str]) -> str:
    """The stable id of a case: 16 hex digits of a SHA-256 over what defines it."""
    text = json.dumps({"scenario": label, "sha256": scenario_sha,
                       "experiment": dict(sorted(experiment.items())),
                       "overrides": list(overrides)}, sort_keys=True)
    return hashlib.sha256(text.encode()).hexdigest()[:16]


def _is_number(value: object) -> bool:
    return isinstance(value, int | float) and not isinstance(value, bool)


def _target(file, entry: str, text: object) -> str:
    if not isinstance(text, str) or "." not in text or "=" in text:
        raise SweepError(file, entry, f"expected \"instance.variable\", got {text!r}")
    return text


def _values(file, entry: str, raw: object) -> tuple[Value, ...]:
    if not isinstance(raw, list) or not raw:
        raise SweepError(file, entry, "expected a non-empty list of values")
    for v in raw:
        if not isinstance(v, bool | int | float) or (_is_number(v) and not math.isfinite(v)):
            raise SweepError(file, entry, f"expected numbers or booleans, got {v!r}")
    return tuple(raw)


def _grid(file, entry: str, raw: object) -> dict[str, tuple[Value, ...]]:
    if not isinstance(raw, dict):
        raise SweepError(file, entry, "expected a table of \"instance.variable\" = [values]")
    return {_target(file, f"{entry}.{k}", k): _values(file, f"{entry}.\"{k}\"", v)
            for k, v in raw.items()}


def _fixed(file, entry: str, raw: object) -> tuple[str, ...]:
    if not isinstance(raw, dict):
        raise SweepError(file, entry, "expected a table of \"instance.variable\" = value")
    out = []
    for k, v in raw.items():
        _target(file, f"{entry}.{k}", k)
        if not isinstance(v, bool | int | float):
            raise SweepError(file, f"{entry}.\"{k}\"", f"expected a number or boolean, "
                             f"got {v!r}")
        out.append(f"{k}={format_value(v)}")
    return tuple(out)


def _scenarios(file, folder: Path, raw: object) -> tuple[ScenarioEntry, ...]:
    if not isinstance(raw, dict) or not raw:
        raise SweepError(file, "scenarios", "expected a table of label = \"scenario.toml\" "
                         "(or label = { file = ..., set = {...}, grid = {...} })")
    out = []
    for label, item in raw.items():
        entry = f"scenarios.{label}"
        fixed: tuple[str, ...] = ()
        grid: dict[str, tuple[Value, ...]] = {}
        if isinstance(item, dict):
            check_keys(file, entry, item, _SCENARIO_KEYS, SweepError)
            name = item.get("file")
            fixed = _fixed(file, f"{entry}.set", item.get("set", {}))
            grid = _grid(file, f"{entry}.grid", item.get("grid", {}))
        else:
            name = item
        if not isinstance(name, str) or not name:
            raise SweepError(file, entry, "expected the path of a scenario file")
        path = (folder / name).resolve()
        if not path.is_file():
            raise SweepError(file, entry, f"no scenario file '{name}' (looked for {path})")
        out.append(ScenarioEntry(str(label), path, fixed, grid))
    return tuple(out)


def _seeds(file, raw: object) -> tuple[tuple[str, ...], tuple[int, ...]]:
    if not isinstance(raw, dict):
        raise SweepError(file, "seeds", "expected a table with count (and first) or values")
    check_keys(file, "seeds", raw, _SEED_KEYS, SweepError)
    if "target" in raw and "targets" in raw:
        raise SweepError(file, "seeds", "give either target or targets")
    targets = raw.get("targets", [raw.get("target", "plant.seed")])
    if not isinstance(targets, list) or not targets:
        raise SweepError(file, "seeds.targets", "expected a list of \"instance.variable\"")
    targets = tuple(_target(file, "seeds.targets", t) for t in targets)
    if "values" in raw:
        if "count" in raw or "first" in raw:
            raise SweepError(file, "seeds", "give either values or count (and first)")
        values = raw["values"]
        if (not isinstance(values, list) or not values
                or not all(isinstance(v, int) and not isinstance(v, bool) for v in values)):
            raise SweepError(file, "seeds.values", "expected a non-empty list of integers")
        seeds = tuple(values)
    else:
        count, first = raw.get("count"), raw.get("first", 1)
        if not isinstance(count, int) or isinstance(count, bool) or count < 1:
            raise SweepError(file, "seeds.count", f"expected an integer >= 1, got {count!r}")
        if not isinstance(first, int) or isinstance(first, bool):
            raise SweepError(file, "seeds.first", f"expected an integer, got {first!r}")
        seeds = tuple(range(first, first + count))
    if len(set(seeds)) != len(seeds):
        raise SweepError(file, "seeds.values", "the seeds repeat")
    return targets, seeds


def _perturbations(file, raw: object) -> tuple[Perturbation, ...]:
    if isinstance(raw, dict):
        raw = [raw]
    if not isinstance(raw, list):
        raise SweepError(file, "perturb", "expected [[perturb]] tables")
    out = []
    for k, item in enumerate(raw, 1):
        entry = f"perturb #{k}"
        if not isinstance(item, dict):
            raise SweepError(file, entry, "expected a table")
        check_keys(file, entry, item, _PERTURB_KEYS, SweepError)
        targets = item.get("targets")
        if not isinstance(targets, list) or not targets:
            raise SweepError(file, f"{entry}.targets", "expected a non-empty list of "
                             "\"instance.variable\"")
        targets = tuple(_target(file, f"{entry}.targets", t) for t in targets)
        relative = item.get("relative")
        if not _is_number(relative) or not 0 < relative < 1:
            raise SweepError(file, f"{entry}.relative", "expected a number in (0, 1) (0.2 is "
                             f"+-20 %), got {relative!r}")
        distribution = item.get("distribution", "uniform")
        if distribution not in _DISTRIBUTIONS:
            raise SweepError(file, f"{entry}.distribution", "expected one of "
                             + ", ".join(_DISTRIBUTIONS) + f", got {distribution!r}")
        draws, seed = item.get("draws"), item.get("seed")
        for key, v, low in (("draws", draws, 1), ("seed", seed, 0)):
            if not isinstance(v, int) or isinstance(v, bool) or v < low:
                raise SweepError(file, f"{entry}.{key}", f"expected an integer >= {low}, "
                                 f"got {v!r}")
        name = item.get("name", f"perturb{k}")
        if not isinstance(name, str) or not name:
            raise SweepError(file, f"{entry}.name", f"expected a string, got {name!r}")
        out.append(Perturbation(name, targets, float(relative), distribution, draws, seed))
    return tuple(out)


def _experiment(file, raw: object) -> dict[str, float]:
    if not isinstance(raw, dict):
        raise SweepError(file, "experiment", "expected a table of start, stop, step")
    check_keys(file, "experiment", raw, _EXPERIMENT_KEYS, SweepError)
    for k, v in raw.items():
        if not _is_number(v) or not math.isfinite(v):
            raise SweepError(file, f"experiment.{k}", f"expected a number (s), got {v!r}")
    return {k: float(v) for k, v in raw.items()}


def load_sweep(path: str | Path) -> SweepSpec:
    """Read and check a sweep file (its scenarios are checked by :func:`expand_cases`).

    Raises
    ------
    SweepError
        For a missing file, invalid TOML or a malformed entry.
    """
    file = str(path)
    path = Path(path)
    try:
        data = tomllib.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise SweepError(file, None, "no such sweep file") from None
    except tomllib.TOMLDecodeError as exc:
        raise SweepError(file, None, f"invalid TOML: {exc}") from None
    check_keys(file, "", data, _TOP_KEYS, SweepError)
    name = data.get("name", path.stem)
    description = data.get("description", "")
    if not isinstance(name, str) or not name or not isinstance(description, str):
        raise SweepError(file, "name", "name and description are strings")
    if "scenarios" not in data:
        raise SweepError(file, "scenarios", "missing; expected [scenarios] label = file")
    scenarios = _scenarios(file, path.parent.resolve(), data["scenarios"])
    seed_targets, seeds = _seeds(file, data["seeds"]) if "seeds" in data else ((), ())
    grid = _grid(file, "grid", data.get("grid", {}))
    perturbations = _perturbations(file, data.get("perturb", []))
    experiment = _experiment(file, data.get("experiment", {}))
    worst = data.get("worst", DEFAULT_WORST)
    summary = data.get("summary", list(DEFAULT_SUMMARY))
    if not isinstance(worst, str):
        raise SweepError(file, "worst", f"expected a metric name, got {worst!r}")
    if not isinstance(summary, list) or not all(isinstance(s, str) for s in summary):
        raise SweepError(file, "summary", "expected a list of metric names")
    # One dimension per target: a variable set by two of them would make the later
    # one silently win and the table lie about the other.
    for entry in scenarios:
        dims = [("seeds", t) for t in seed_targets]
        dims += [("grid", t) for t in grid]
        dims += [(f"scenarios.{entry.label}.grid", t) for t in entry.grid]
        dims += [(f"scenarios.{entry.label}.set", t.partition("=")[0]) for t in entry.fixed]
        dims += [(f"perturb '{p.name}'", t) for p in perturbations for t in p.targets]
        seen: set[str] = set()
        for where, t in dims:
            if t in seen:
                raise SweepError(file, where, f"'{t}' is varied by more than one entry")
            seen.add(t)
    return SweepSpec(path, name, description, scenarios, experiment, seed_targets, seeds,
                     grid, perturbations, worst, tuple(summary))


# --------------------------------------------------------------------------- cases
def _file_sha(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def _models_without_fmus(scenario: Scenario) -> dict[str, ModelInfo]:
    """Model infos for checking overrides: from the declarations for built-ins."""
    return {inst: builtin_model_info(s.builtin) if s.builtin else read_model_info(s.path)
            for inst, s in scenario.components.items()}


def _nominal(system, target: str, file, entry: str) -> float:
    inst, var, _ = parse_override(f"{target}=0")
    model = system.models[inst]
    variable = model.variables.get(var)
    if variable is None or variable.type != "Real":
        raise SweepError(file, entry, f"'{target}' is not a Real parameter of "
                         f"{model.model_name}; only Real values can be perturbed")
    value = system.values[inst].get(var, variable.start)
    if value is None:
        raise SweepError(file, entry, f"'{target}' has no nominal value to perturb")
    return float(value)


def expand_cases(spec: SweepSpec) -> list[Case]:
    """Every case of a sweep, in a fixed order: scenario, grid point, draw, seed.

    Each override is checked against the scenario's variables here (with the model
    descriptions of the declarations, no FMU needed), so a misspelt name fails the
    sweep before anything runs instead of failing every case.

    Raises
    ------
    SweepError
        For an override that does not fit a scenario, or a perturbation of a
        variable that has no Real nominal value.
    """
    cases: list[Case] = []
    for entry in spec.scenarios:
        try:
            scenario = _with_experiment(load_scenario(entry.path), spec.experiment)
            models = _models_without_fmus(scenario)
        except (ScenarioError, ValueError) as exc:
            raise SweepError(spec.file, f"scenarios.{entry.label}", str(exc)) from None
        sha = _file_sha(entry.path)
        grid = {**spec.grid, **entry.grid}
        for point in itertools.product(*grid.values()):
            base = list(entry.fixed) + [f"{t}={format_value(v)}"
                                        for t, v in zip(grid, point)]
            try:
                system = resolve(scenario, models, base)
            except ScenarioError as exc:
                raise SweepError(spec.file, f"scenarios.{entry.label}", str(exc)) from None
            nominal = {t: _nominal(system, t, spec.file, f"perturb '{p.name}'")
                       for p in spec.perturbations for t in p.targets}
            draws = itertools.product(*(range(p.draws) for p in spec.perturbations))
            for draw in draws:
                perturbed = [f"{t}={format_value(nominal[t] * p.factor(k, t))}"
                             for p, k in zip(spec.perturbations, draw) for t in p.targets]
                seeds = spec.seeds or (None,)
                for seed in seeds:
                    seeded = ([] if seed is None
                              else [f"{t}={seed}" for t in spec.seed_targets])
                    overrides = tuple(base + perturbed + seeded)
                    if seed == seeds[0]:
                        # Seeds differ only in value: checking the first one of each
                        # draw catches a bad seed target or perturbed value.
                        try:
                            resolve(scenario, models, overrides)
                        except ScenarioError as exc:
                            raise SweepError(spec.file, f"scenarios.{entry.label}",
                                             str(exc)) from None
                    params: dict[str, Value] = {}
                    for text in overrides:
                        inst, var, raw = parse_override(text)
                        params[f"{inst}.{var}"] = override_value(raw)
                    for p, k in zip(spec.perturbations, draw):
                        params[f"draw.{p.name}"] = k
                    cases.append(Case(case_id(entry.label, sha, spec.experiment, overrides),
                                      len(cases), entry.label, str(entry.path), sha,
                                      dict(spec.experiment), overrides, params))
    ids = [c.case_id for c in cases]
    if len(set(ids)) != len(ids):
        raise SweepError(spec.file, None, "two cases are identical: a grid list repeats "
                         "a value")
    return cases


# --------------------------------------------------------------------------- one case
class CaseError(RuntimeError):
    """A case that ran but did not finish (an FMU failed during stepping)."""


def _with_experiment(scenario: Scenario, experiment: Mapping[str, float]) -> Scenario:
    if not experiment:
        return scenario
    exp = dataclasses.replace(scenario.experiment, **experiment)
    n = round((exp.stop - exp.start) / exp.step)
    if not (exp.step > 0 and exp.stop > exp.start and n >= 1
            and math.isclose(n * exp.step, exp.stop - exp.start, rel_tol=1e-9,
                             abs_tol=1e-12)):
        raise ScenarioError(scenario.file, "experiment", f"the sweep's experiment "
                            f"{dict(experiment)} gives no whole number of steps of "
                            f"{exp.step} s from {exp.start} s to {exp.stop} s")
    return dataclasses.replace(scenario, experiment=exp)


def _is_metric(value: object) -> bool:
    if isinstance(value, list):
        return all(v is None or _is_number(v) for v in value)
    return value is None or _is_number(value)


def run_case(scenario_path: str | Path, overrides: Sequence[str], fmu_dir: str | Path,
             experiment: Mapping[str, float] | None = None) -> dict:
    """Co-simulate one case through the FMUs and return its metrics.

    The same steps as ``uvms-cosim run SCENARIO --set ...`` (the CLI's
    ``Prepared``, the master's ``run`` and the CLI's ``run_metrics``), so that a
    case gives the metrics.json numbers of that command.

    Parameters
    ----------
    scenario_path : the base scenario file.
    overrides : ``INSTANCE.VAR=VALUE`` texts, as ``uvms-cosim run --set``.
    fmu_dir : folder of the built-in FMUs (``<Name>.fmu``), already built.
    experiment : start/stop/step replacing the scenario's, if any.

    Returns
    -------
    dict
        The numeric entries of metrics.json (``docs/interface.md``): per-joint lists
        and scalars, None for a metric the scenario has no signals for.

    Raises
    ------
    ScenarioError
        For a scenario or override that does not fit the FMUs.
    uvms_cosim.cosim.master.InitializationError
        If an FMU fails to load or initialize (the text quotes the FMU's message).
    CaseError
        If an FMU fails while stepping (the text quotes the master's reason).
    """
    from ..cosim.master import run
    from ..cosim.service import Prepared
    from .run_metrics import run_metrics

    scenario = _with_experiment(load_scenario(scenario_path), experiment or {})
    system = resolve(scenario, load_models(scenario, fmu_dir), overrides)
    prepared = Prepared(system, scenario.experiment.algorithm, False)
    result = run(system, None, prepared.algorithm)
    if result.partial is not None:
        reason = str(result.partial.get("reason"))
        # The master's reason may quote only the last of the FMU's messages ("see the
        # messages before this one"); the earlier ones hold the cause.
        said = [m.message.strip() for m in result.log
                if m.instance == result.partial.get("instance")
                and m.status not in ("OK", "Pending") and m.message.strip() not in reason]
        extra = f" [FMU log: {'; '.join(dict.fromkeys(said))}]" if said else ""
        raise CaseError(f"stopped at t = {result.partial.get('time')} s: {reason}{extra}")
    metrics = run_metrics(prepared, result, list(overrides))
    return {k: v for k, v in metrics.items() if _is_metric(v)}


# --------------------------------------------------------------------------- workers
_SHIPMENT_ROOT = "uvms-cosim-sweep"


def worker_fmu_dir(digest: str) -> Path:
    """Where a worker keeps the FMUs of shipment ``digest`` (a local temporary folder)."""
    return Path(tempfile.gettempdir()) / _SHIPMENT_ROOT / f"fmus-{digest[:16]}"


def _write_once(target: Path, data: bytes) -> None:
    # Several workers of one host share the folder: write aside, then rename, so
    # that no reader ever sees a half-written FMU.
    if target.is_file() and target.stat().st_size == len(data):
        return
    target.parent.mkdir(parents=True, exist_ok=True)
    part = target.with_name(f".{target.name}.{os.getpid()}.part")
    part.write_bytes(data)
    part.replace(target)


def _shipment_class() -> type:
    """Define the worker plugin class (see :func:`shipment_type`)."""
    from distributed.diagnostics.plugin import WorkerPlugin

    class FmuShipment(WorkerPlugin):
        """A Dask worker plugin that puts the client's built-in FMUs on every worker.

        Shipping the client's files, instead of building on each worker, makes every
        worker run byte for byte the FMUs that a local ``uvms-cosim run`` uses; the
        scheduler hands the plugin to workers that join later, or restart, as well.

        Parameters
        ----------
        fmus : model name -> the bytes of its ``.fmu`` file.
        """

        def __init__(self, fmus: Mapping[str, bytes]) -> None:
            self.fmus = dict(fmus)
            h = hashlib.sha256()
            for name in sorted(self.fmus):
                h.update(name.encode() + b"\0" + hashlib.sha256(self.fmus[name]).digest())
            self.digest = h.hexdigest()
            self.name = f"uvms-cosim-fmus-{self.digest[:16]}"

        def setup(self, worker=None) -> None:
            """Write the FMUs into :func:`worker_fmu_dir` (Dask calls it on each worker)."""
            folder = worker_fmu_dir(self.digest)
            for name, data in self.fmus.items():
                _write_once(folder / f"{name}.fmu", data)

    FmuShipment.__module__ = __name__
    FmuShipment.__qualname__ = "FmuShipment"
    return FmuShipment


_LAZY: dict[str, type] = {}


def shipment_type() -> type:
    """The ``FmuShipment`` worker plugin class.

    It must subclass Dask's WorkerPlugin, but importing distributed costs about a
    second that every other command of the CLI would pay: the class is made on first
    use, and the module's ``__getattr__`` lets pickle find it on the workers by its
    name ``uvms_cosim.studies.sweep.FmuShipment``.
    """
    if "FmuShipment" not in _LAZY:
        _LAZY["FmuShipment"] = _shipment_class()
    return _LAZY["FmuShipment"]


def __getattr__(name: str) -> type:
    if name == "FmuShipment":
        return shipment_type()
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def _local_scenario(payload: Mapping) -> Path:
    """The scenario file on this machine: the original when it is there unchanged."""
    original = Path(payload["scenario_file"])
    text: bytes = payload["scenario_text"]
    if original.is_file() and _file_sha(original) == payload["scenario_sha"]:
        return original
    copy = (Path(tempfile.gettempdir()) / _SHIPMENT_ROOT / "scenarios"
            / payload["scenario_sha"][:16] / original.name)
    _write_once(copy, text)
    return copy


def execute_case(payload: Mapping) -> dict:
    """Run one case on a worker and return its result; never raises for a case error.

    A failing case is data, not an exception: its message travels back intact (a
    Dask error would carry a traceback that the client may be unable to unpickle)
    and the sweep goes on.

    Parameters
    ----------
    payload : from :func:`case_payload`.

    Returns
    -------
    dict
        ``case_id``, ``status`` ("done" or "failed"), ``metrics``, ``error``,
        ``worker`` ("host:pid") and ``run_time`` (s).
    """
    t0 = time.perf_counter()
    out = {"case_id": payload["case_id"], "worker": f"{socket.gethostname()}:{os.getpid()}",
           "metrics": None, "error": None}
    try:
        out["metrics"] = run_case(_local_scenario(payload), list(payload["overrides"]),
                                  worker_fmu_dir(payload["fmu_digest"]),
                                  dict(payload["experiment"]))
        out["status"] = "done"
    except Exception as exc:  # any failure of a case is recorded, never fatal
        out["status"] = "failed"
        out["error"] = _error_text(exc)
    out["run_time"] = time.perf_counter() - t0
    return out


def _error_text(exc: BaseException) -> str:
    from ..cosim.master import InitializationError

    text = str(exc).strip()
    if isinstance(exc, ScenarioError | InitializationError | CaseError) and text:
        return text
    return f"{type(exc).__name__}: {text}" if text else type(exc).__name__


def case_payload(case: Case, fmu_digest: str) -> dict:
    """What a worker needs for one case: everything but the FMUs, by value."""
    return {"case_id": case.case_id, "scenario_file": case.scenario_file,
            "scenario_sha": case.scenario_sha,
            "scenario_text": Path(case.scenario_file).read_bytes(),
            "overrides": list(case.overrides), "experiment": dict(case.experiment),
            "fmu_digest": fmu_digest}


# --------------------------------------------------------------------------- cluster
def default_workers() -> int:
    """The cores this process may use (the CPU affinity mask where there is one)."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # not on Linux
        return max(1, os.cpu_count() or 1)


def tls_security(ca_file: str | None, cert: str | None, key: str | None):
    """A Dask ``Security`` for a TLS scheduler from certificate files, or None.

    With no file given, None lets Dask take ``distributed.comm.tls.*`` from its
    configuration (``~/.config/dask/*.yaml`` or ``DASK_DISTRIBUTED__COMM__TLS__...``).

    Raises
    ------
    ValueError
        If only some of the three files are given.
    """
    given = [ca_file, cert, key]
    if not any(given):
        return None
    if not all(given):
        raise ValueError("TLS needs --tls-ca-file, --tls-cert and --tls-key together")
    from distributed.security import Security

    return Security(tls_ca_file=ca_file, tls_client_cert=cert, tls_client_key=key,
                    require_encryption=True)


@contextlib.contextmanager
def dask_client(workers: int | None = None, scheduler: str | None = None,
                security=None) -> Iterator:
    """A Dask client: of an existing scheduler, or of a new loopback ``LocalCluster``.

    The local cluster's scheduler, nannies and workers listen on 127.0.0.1 only and
    its dashboard is off: a Dask scheduler runs any code its clients send, so it
    must not be reachable from the network by default.

    Parameters
    ----------
    workers : worker processes of the local cluster (default: the usable cores).
    scheduler : address of an existing scheduler ("tcp://host:8786", "tls://...").
    security : a ``distributed.security.Security`` for the scheduler's TLS, or None.
    """
    from distributed import Client, LocalCluster

    if scheduler is not None:
        kwargs = {} if security is None else {"security": security}
        with Client(scheduler, **kwargs) as client:
            yield client
        return
    # dashboard_address=None turns the dashboard off, but the scheduler still serves
    # its HTTP routes (health, metrics), by default on port 8787 of every interface
    # it finds; pin them to loopback on a free port.
    cluster = LocalCluster(n_workers=workers or default_workers(), threads_per_worker=1,
                           processes=True, host="127.0.0.1", protocol="tcp://",
                           dashboard_address=None,
                           scheduler_kwargs={"dashboard_address": "127.0.0.1:0"},
                           worker_dashboard_address=None,
                           preload=[f"{__package__}.sweep_worker"])
    try:
        with Client(cluster) as client:
            yield client
    finally:
        cluster.close()


# --------------------------------------------------------------------------- progress
class Progress:
    """A one-line progress bar on a stream: cases done/total, failures and ETA.

    Parameters
    ----------
    total : cases in the sweep.
    done : cases finished before this run (resume).
    failed : of those, the failed ones.
    stream : where to draw; nothing is drawn when None.
    """

    def __init__(self, total: int, done: int = 0, failed: int = 0, stream=None) -> None:
        self.total, self.done, self.failed = total, done, failed
        self.stream = stream
        self._start_done = done
        self._t0 = time.monotonic()
        self._last = 0.0
        self._drawn = ""

    def update(self, failed: bool) -> None:
        """Count one finished case and redraw (at most 10 times a second)."""
        self.done += 1
        self.failed += int(failed)
        now = time.monotonic()
        if now - self._last >= 0.1 or self.done == self.total:
            self._last = now
            self.draw()

    def eta(self) -> float | None:
        """Seconds left at this run's rate so far; None before the first result."""
        ran = self.done - self._start_done
        if ran <= 0:
            return None
        return (time.monotonic() - self._t0) / ran * (self.total - self.done)

    def line(self) -> str:
        """The text of the bar."""
        width = 30
        filled = width * self.done // self.total if self.total else width
        eta = self.eta()
        eta_text = "--:--" if eta is None else _clock(eta)
        return (f"[{'#' * filled}{'.' * (width - filled)}] {self.done}/{self.total} cases, "
                f"{self.failed} failed, ETA {eta_text}")

    def draw(self) -> None:
        """Write the bar over the previous one."""
        if self.stream is not None:
            self._drawn = self.line()
            self.stream.write("\r" + self._drawn)
            self.stream.flush()

    def close(self) -> None:
        """Draw the final state, if not drawn yet, and end the bar's line."""
        if self.stream is not None:
            if self._drawn != self.line():
                self.draw()
            self.stream.write("\n")
            self.stream.flush()


def _clock(seconds: float) -> str:
    s = int(round(seconds))
    return f"{s // 3600}:{s // 60 % 60:02d}:{s % 60:02d}" if s >= 3600 else \
        f"{s // 60:02d}:{s % 60:02d}"


# --------------------------------------------------------------------------- the sweep
@dataclass
class SweepOutcome:
    """What :func:`run_sweep` did.

    Attributes
    ----------
    store : the SQLite file.
    total : cases of the sweep.
    ran : cases run now (the others were finished before).
    done, failed, pending : cases per status after the run.
    outputs : the report files written.
    """

    store: Path
    total: int
    ran: int
    done: int
    failed: int
    pending: int
    outputs: list[Path] = field(default_factory=list)


def builtin_names(spec: SweepSpec) -> list[str]:
    """The built-in FMU names the sweep's scenarios use, sorted."""
    from ..cosim.service import builtin_names as scenario_builtins

    return sorted({n for entry in spec.scenarios
                   for n in scenario_builtins(load_scenario(entry.path))})


def builtin_fmus(spec: SweepSpec, fmu_dir: str | Path, rebuild: bool = True
                 ) -> dict[str, bytes]:
    """The bytes of the built-in FMUs the sweep's scenarios use.

    Missing ones are built, stale ones rebuilt (or refused with ``rebuild=False``),
    see :func:`uvms_cosim.cosim.service.ready_fmus`.
    """
    from ..cosim.service import ready_fmus

    fmu_dir = Path(fmu_dir)
    names = builtin_names(spec)
    ready_fmus(names, fmu_dir, rebuild)
    return {n: (fmu_dir / f"{n}.fmu").read_bytes() for n in sorted(names)}


def run_sweep(spec: SweepSpec, out_dir: str | Path, *, workers: int | None = None,
              scheduler: str | None = None, security=None, resume: bool = False,
              retry_failed: bool = False, fmu_dir: str | Path = "build/fmus",
              rebuild: bool = True, client=None, progress_stream="stderr",
              report: bool = True, limit: int | None = None) -> SweepOutcome:
    """Run every unfinished case of a sweep on Dask and record each result at once.

    Parameters
    ----------
    spec : from :func:`load_sweep`.
    out_dir : folder of the store and the reports.
    workers : worker processes of the local cluster (ignored with ``scheduler``).
    scheduler : address of an existing Dask scheduler; None starts a LocalCluster.
    security : ``distributed.security.Security`` for a TLS scheduler.
    resume : continue the store in ``out_dir``: finished cases are not run again.
    retry_failed : with ``resume``, run the failed cases again too.
    fmu_dir : folder of the client's built-in FMUs (built there when missing).
    rebuild : rebuild stale built-in FMUs; False makes a stale one an error.
    client : an existing ``distributed.Client`` to use instead (not closed).
    progress_stream : where the progress bar goes ("stderr": sys.stderr when it is a
        terminal, else nowhere); None for none.
    report : write the CSV, summaries, plots and worst cases at the end.
    limit : run (and report) only the first ``limit`` cases of the sweep.

    Returns
    -------
    SweepOutcome

    Raises
    ------
    SweepError
        For a sweep whose cases do not fit their scenarios.
    uvms_cosim.studies.sweep_store.StoreError
        If ``out_dir`` already holds a sweep and ``resume`` is false.
    SweepInterruptedError
        On Ctrl-C; every result received so far is in the store.
    """
    if progress_stream == "stderr":
        # A redrawn line is for a person watching; in a log it is noise.
        progress_stream = sys.stderr if sys.stderr.isatty() else None
    out_dir = Path(out_dir)
    cases = expand_cases(spec)[:limit]
    by_id = {c.case_id: c for c in cases}
    store = SweepStore.open(out_dir / STORE_NAME, resume=resume)
    try:
        store.add_cases(cases)
        store.set_meta("sweep_file", str(spec.file))
        store.set_meta("sweep_text", spec.file.read_text(encoding="utf-8"))
        status = {k: v for k, v in store.statuses().items() if k in by_id}
        if retry_failed:
            store.reset([k for k, v in status.items() if v == "failed"])
            status = {k: ("pending" if v == "failed" else v) for k, v in status.items()}
        todo = [c for c in cases if status[c.case_id] == "pending"]
        bar = Progress(len(cases), len(cases) - len(todo),
                       sum(1 for v in status.values() if v == "failed"), progress_stream)
        ran = 0
        if todo:
            shipment = shipment_type()(builtin_fmus(spec, fmu_dir, rebuild))
            with contextlib.ExitStack() as stack:
                if client is None:
                    client = stack.enter_context(dask_client(workers, scheduler, security))
                ran = _drive(client, shipment, todo, store, bar)
        if progress_stream is not None:
            bar.close()
        final = {k: v for k, v in store.statuses().items() if k in by_id}
        outcome = SweepOutcome(store.path, len(cases), ran,
                               sum(v == "done" for v in final.values()),
                               sum(v == "failed" for v in final.values()),
                               sum(v == "pending" for v in final.values()))
        if report:
            from .sweep_report import write_reports

            outcome.outputs = write_reports(spec, store.rows(list(by_id)), out_dir)
        return outcome
    finally:
        store.close()


def _drive(client, shipment, todo: Sequence[Case], store: SweepStore,
           bar: Progress) -> int:
    """Submit the cases, record each result as it completes; return how many ran.

    A case that the scheduler gave up on because the workers running it died (a
    crashing FMU) runs once more at the end, with no other case of the sweep
    running: a worker that dies takes down every case queued on it, so a case may
    have been condemned only for sharing workers with a crashing one. Alone, only a
    crashing case dies again.
    """
    from distributed import as_completed, wait
    from distributed.scheduler import KilledWorker

    client.register_plugin(shipment, name=shipment.name)
    # Keys unique to this run: a key of a run that was just cancelled (Ctrl-C, then
    # --resume on the same cluster) may still be held by the scheduler.
    run = os.urandom(4).hex()
    cases = {c.case_id: c for c in todo}

    def submit(cid: str, suffix: str = ""):
        return client.submit(execute_case, case_payload(cases[cid], shipment.digest),
                             key=f"uvms-case-{cid}-{run}{suffix}", pure=False)

    ran = 0
    suspects: list[str] = []

    def record(cid: str, future, final: bool) -> None:
        nonlocal ran
        try:
            result = future.result()
        except KilledWorker as exc:
            if not final:
                suspects.append(cid)
                return
            store.record(cid, "failed", error="the worker process died while running "
                         f"this case, several times (a crashing FMU?): {exc}")
            bar.update(True)
            ran += 1
            return
        except Exception:  # lost with the cluster: stays pending for --resume
            return
        finally:
            future.release()
        store.record(cid, result["status"], result["metrics"], result["error"],
                     result["worker"], result["run_time"])
        ran += 1
        bar.update(result["status"] == "failed")

    futures = {submit(cid): cid for cid in cases}
    try:
        for future in as_completed(futures):
            record(futures[future], future, final=False)
        for cid in suspects:
            future = submit(cid, "-alone")
            futures = {future: cid}
            wait(future)  # does not raise: record() reads the outcome
            record(cid, future, final=True)
    except KeyboardInterrupt:
        client.cancel(list(futures))
        raise SweepInterruptedError(f"interrupted after {ran} cases; every finished case "
                                    f"is in {store.path}; continue with --resume") from None
    return ran
