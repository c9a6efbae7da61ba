"""Cost of the figures against the run they show, in one process.

Runs ``scenarios/paper-nn.toml`` through the FMUs (as ``uvms-cosim run`` does), then
draws its figures, each ``--repeats`` times, and prints the best times and the ratio
(run + figures) / run, the figure of merit for ``uvms-cosim run`` against
``uvms-cosim run --no-figures`` (goal: at most 1.5).

    python benchmarks/bench_figures.py [--repeats N] [--scenario FILE]
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

from uvms_cosim.cosim.output import write_csv, write_json
from uvms_cosim.cosim.service import execute, prepare
from uvms_cosim.studies.figures import Curves, write_figures
from uvms_cosim.studies.run_metrics import controller_of, pulse_of, run_metrics

REPO = Path(__file__).resolve().parents[1]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--scenario", default=str(REPO / "scenarios" / "paper-nn.toml"))
    args = parser.parse_args()
    prepared = prepare(args.scenario)
    system = prepared.system
    runs, draws = [], []
    for _ in range(args.repeats):
        with tempfile.TemporaryDirectory() as tmp:
            t0 = time.perf_counter()
            result = execute(prepared, progress=False)
            write_csv(Path(tmp) / "results.csv", result)
            write_json(Path(tmp) / "metrics.json", run_metrics(prepared, result, []))
            t1 = time.perf_counter()
            write_figures(tmp, [Curves(system.scenario.name, result.time, result.signals(),
                                       system.roles, pulse_of(system), controller_of(system))])
            t2 = time.perf_counter()
        runs.append(t1 - t0)
        draws.append(t2 - t1)
    run, draw = min(runs), min(draws)
    print(f"run (simulation, results.csv, metrics.json): {run:.3f} s")
    print(f"figures: {draw:.3f} s")
    print(f"(run + figures) / run = {(run + draw) / run:.2f}   (goal <= 1.5)")


if __name__ == "__main__":
    main()
