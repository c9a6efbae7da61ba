"""The paper run through the standalone FMUs against the normal build, whole command.

Builds the standalone FMUs (or takes them from ``--standalone DIR``), then runs
``uvms-cosim run scenarios/paper-nn.toml --no-figures --fmu-dir DIR`` with the normal
and with the standalone FMUs in alternation, ``--repeats`` times each, and prints the
wall time of each command (start-up included: unzipping and instantiating are where the
two builds differ), the ratio of the best times (goal: at most 1.10) and the time fmpy
takes to unzip one FMU of each build.

    python benchmarks/bench_standalone.py [--repeats N] [--standalone DIR]
"""

from __future__ import annotations

import argparse
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from fmpy import extract

from uvms_cosim.fmi.declarations import COMPONENTS
from uvms_cosim.fmi.stale import ensure_fmus

REPO = Path(__file__).resolve().parents[1]
SCENARIO = REPO / "scenarios" / "paper-nn.toml"


def run_wall(fmu_dir: Path, out: Path) -> float:
    """Wall time of one ``uvms-cosim run`` through the FMUs of ``fmu_dir``, s."""
    command = [sys.executable, "-m", "uvms_cosim", "run", str(SCENARIO), "--no-figures",
               "--quiet", "--fmu-dir", str(fmu_dir), "--out", str(out), "--force"]
    t0 = time.perf_counter()
    subprocess.run(command, check=True, capture_output=True)
    return time.perf_counter() - t0


def unzip_time(fmu: Path, repeats: int) -> float:
    """Best time fmpy takes to unzip ``fmu``, s."""
    best = float("inf")
    for _ in range(repeats):
        t0 = time.perf_counter()
        folder = extract(str(fmu))
        best = min(best, time.perf_counter() - t0)
        shutil.rmtree(folder)
    return best


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--standalone", type=Path, help="standalone FMUs already built")
    args = parser.parse_args()
    normal = REPO / "build" / "fmus"
    ensure_fmus(list(COMPONENTS), normal)
    with tempfile.TemporaryDirectory(prefix="bench_standalone_") as tmp:
        standalone = args.standalone
        if standalone is None:
            standalone = Path(tmp) / "standalone"
            subprocess.run([sys.executable, "-m", "uvms_cosim", "build", "--standalone",
                            "--out", str(standalone)], check=True, capture_output=True)
        walls: dict[str, list[float]] = {"normal": [], "standalone": []}
        for _ in range(args.repeats):
            for label, folder in (("normal", normal), ("standalone", standalone)):
                walls[label].append(run_wall(folder, Path(tmp) / label))
        for label, times in walls.items():
            print(f"{label:10s} run: best {min(times):.3f} s, median "
                  f"{statistics.median(times):.3f} s  ({', '.join(f'{t:.2f}' for t in times)})")
        ratio = min(walls["standalone"]) / min(walls["normal"])
        print(f"standalone / normal (best) = {ratio:.2f}   (goal <= 1.10)")
        for label, folder in (("normal", normal), ("standalone", standalone)):
            print(f"unzipping {label} UvmsArm.fmu: "
                  f"{unzip_time(folder / 'UvmsArm.fmu', args.repeats) * 1e3:.0f} ms")


if __name__ == "__main__":
    main()
