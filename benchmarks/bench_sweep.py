"""Speed-up of a sweep from 1 to 2 Dask workers on this machine.

The sweep: 16 cases (NN and PD x 8 disturbance seeds) of STOP seconds of the paper
scenarios, through the FMUs, on a loopback LocalCluster of 1 and then 2 worker
processes. Each cluster is started and warmed up (every worker runs one case, so
that imports and the FMU shipment are not timed), then the 16 cases are timed from
submission to the last result in the store, reports excluded. The cluster start is
printed apart: it is paid once per sweep whatever its size. Before that, two plain
CPU-bound processes measure, at each repeat, how much of a second core the machine
gives: on a shared machine that, not 2, is the ceiling of the speed-up.

The 1- and 2-worker runs alternate ``--repeats`` times and the best of each is kept.

Usage: python benchmarks/bench_sweep.py [--stop 1.0] [--cases 16] [--repeats 3]
       [--fmu-dir DIR]
"""

from __future__ import annotations

import argparse
import tempfile
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

from uvms_cosim.studies.sweep import dask_client, load_sweep, run_sweep
from uvms_cosim.studies.sweep_store import SweepStore

REPO = Path(__file__).resolve().parents[1]


def sweep_file(folder: Path, stop: float, seeds: int, first: int) -> Path:
    """A sweep of NN and PD over ``seeds`` seeds from ``first``, ``stop`` s long."""
    path = folder / f"bench-{first}.toml"
    path.write_text(
        f'[scenarios]\nNN = "{REPO / "scenarios" / "paper-nn.toml"}"\n'
        f'PD = "{REPO / "scenarios" / "paper-pd.toml"}"\n'
        f"[experiment]\nstop = {stop}\n[seeds]\ncount = {seeds}\nfirst = {first}\n",
        encoding="utf-8")
    return path


def time_sweep(workers: int, folder: Path, stop: float, cases: int, fmu_dir: Path
               ) -> tuple[float, float, float, float]:
    """(cluster start, sweep, sum of the cases' run times, client CPU) with ``workers``, s.

    The client's CPU time includes the scheduler's, which runs in this process.
    """
    t0 = time.perf_counter()
    with dask_client(workers=workers) as client:
        client.wait_for_workers(workers)
        start = time.perf_counter() - t0
        warm = load_sweep(sweep_file(folder, 0.05, workers, 10_000))
        run_sweep(warm, Path(tempfile.mkdtemp(dir=folder)), client=client, fmu_dir=fmu_dir,
                  progress_stream=None, report=False)
        spec = load_sweep(sweep_file(folder, stop, cases // 2, 1))
        t1, c1 = time.perf_counter(), time.process_time()
        outcome = run_sweep(spec, Path(tempfile.mkdtemp(dir=folder)), client=client,
                            fmu_dir=fmu_dir, progress_stream=None, report=False)
        elapsed, client_cpu = time.perf_counter() - t1, time.process_time() - c1
    if outcome.done != cases:
        raise RuntimeError(f"{outcome.failed} of {cases} cases failed; see "
                           f"{outcome.store}")
    with SweepStore.open(outcome.store, resume=True) as store:
        busy = sum(r.run_time for r in store.rows())
    return start, elapsed, busy, client_cpu


def _burn(n: int) -> float:
    t0 = time.perf_counter()
    x = 0
    for i in range(n):
        x += i * i
    return time.perf_counter() - t0


def machine_ceiling(n: int = 5_000_000) -> float:
    """The speed-up this machine gives right now to 2 CPU-bound processes over 1.

    A shared machine busy with other work gives less than 2; the sweep's speed-up
    is to be read against this figure, measured just before it.
    """
    with ProcessPoolExecutor(2) as pool:
        pool.submit(_burn, 1000).result()  # start both processes before timing
        pool.submit(_burn, 1000).result()
        alone = pool.submit(_burn, n).result()
        pair = max(f.result() for f in [pool.submit(_burn, n), pool.submit(_burn, n)])
    return 2 * alone / pair


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--stop", type=float, default=1.0, help="simulated time per case, s")
    parser.add_argument("--cases", type=int, default=16, help="cases (even)")
    parser.add_argument("--repeats", type=int, default=3,
                        help="alternate 1 and 2 workers this many times, keep the best")
    parser.add_argument("--fmu-dir", type=Path, default=None,
                        help="built FMUs (default: build them in a temporary folder)")
    args = parser.parse_args()
    ceiling = 0.0
    with tempfile.TemporaryDirectory(prefix="bench-sweep-") as tmp:
        folder = Path(tmp)
        fmu_dir = args.fmu_dir or folder / "fmus"
        times: dict[int, tuple[float, float, float, float]] = {}
        # Alternating and keeping the best run of each: on a shared machine the load
        # of others comes and goes, and the best run is the one it disturbed least.
        for _ in range(args.repeats):
            ceiling = max(ceiling, machine_ceiling())
            for n in (1, 2):
                run = time_sweep(n, folder, args.stop, args.cases, fmu_dir)
                if n not in times or run[1] < times[n][1]:
                    times[n] = run
    print(f"{args.cases} cases of {args.stop} s (NN and PD through the FMUs), best of "
          f"{args.repeats}")
    for n, (start, elapsed, busy, cpu) in times.items():
        # Utilisation: the share of the workers' time spent inside cases; below 1
        # it is scheduling and result handling, a low value with a slow case is a
        # machine busy with something else.
        print(f"  {n} worker{'s' if n > 1 else ' '}: {elapsed:6.2f} s, "
              f"{busy / args.cases:.3f} s per case on its worker, utilisation "
              f"{busy / (n * elapsed):.2f}, client and scheduler CPU {cpu:.2f} s "
              f"(cluster start {start:.2f} s)")
    print(f"speed-up 2 workers / 1 worker: {times[1][1] / times[2][1]:.2f} (target >= 1.7); "
          f"this machine's ceiling: {ceiling:.2f} (2 plain CPU-bound processes, best)")


if __name__ == "__main__":
    main()
