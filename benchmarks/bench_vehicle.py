"""Speed of the coupled vehicle-arm NN run through the FMUs, and where its time goes.

Runs ``uvms-cosim run scenarios/uvms-rexrov-nn.toml --no-figures --quiet`` (10 s at
1 ms through the five FMUs) ``--repeats`` times after one untimed run that builds the
FMUs into the ``--fmu-dir`` folder, and prints the best real-time factor of the run
(``metrics.json``: simulated time over the master's wall time) and of the whole
command (start-up included; in wall and in CPU time), with their ratios to the
target 2.

Then the per-model breakdown: the scenario's cores (``uvms_cosim.fmi.components``,
without FMI) driven in process in the master's Gauss-Seidel order, each call timed:
the arm's step, its mount interface and outputs, its momentum interface, the
vehicle's momentum exchange (its balanced nu), acceleration and step, the station
keeping and the NN controller with its reference. The arm's outputs are read twice
per step, as the master does. The timers' own cost is measured and subtracted; best
of ``--repeats``.

Usage: python benchmarks/bench_vehicle.py [--repeats 3] [--fmu-dir DIR] [--stop 2.0]
"""

from __future__ import annotations

import argparse
import json
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from bench_core import _timer_overhead

from uvms_cosim.cosim.service import prepare
from uvms_cosim.fmi.components import build

REPO = Path(__file__).resolve().parents[1]
SCENARIO = REPO / "scenarios" / "uvms-rexrov-nn.toml"
TARGET = 2.0
PHASES = ("arm step", "mount interface", "momentum interface", "momentum exchange",
          "vehicle acceleration", "vehicle step", "station keeping", "controller")


def run_command(fmu_dir: Path, out: Path) -> tuple[float, float, float]:
    """(real-time factor of the run from metrics.json, wall and CPU time of the whole
    command in s)."""
    command = [sys.executable, "-m", "uvms_cosim", "run", str(SCENARIO), "--no-figures",
               "--quiet", "--fmu-dir", str(fmu_dir), "--out", str(out), "--force"]
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    t0 = time.perf_counter()
    subprocess.run(command, check=True, capture_output=True)
    wall = time.perf_counter() - t0
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    cpu = (after.ru_utime + after.ru_stime) - (before.ru_utime + before.ru_stime)
    metrics = json.loads((out / "metrics.json").read_text())
    return float(metrics["realtime_factor"]), wall, cpu


def scenario_cores(fmu_dir: Path) -> dict:
    """The scenario's instances as plain model objects with its parameter values."""
    system = prepare(SCENARIO, fmu_dir=fmu_dir, build=False).system
    cores = {}
    for inst, model in system.models.items():
        params = {n: v for n, v in system.values[inst].items()
                  if model.variables[n].causality == "parameter"}
        cores[inst] = build(model.model_name, params)
    return cores


def instrumented_loop(cores: dict, stop: float, step: float) -> dict[str, float]:
    """The coupled loop in the master's order, timed per model; seconds per phase."""
    plant, vehicle, station = cores["plant"], cores["vehicle"], cores["station"]
    trajectory, controller = cores["traj"], cores["ctrl"]
    plant.reset(0.0)
    vehicle.reset(0.0)
    station.reset()
    controller.reset()
    spent = dict.fromkeys(PHASES, 0.0)
    clock = time.perf_counter
    x = vehicle.x
    quaternion, nu = [float(v) for v in x[3:7]], [float(v) for v in x[7:13]]
    for k in range(round(stop / step)):
        t = k * step
        a = clock()
        interface = plant.mount_interface(quaternion, nu)
        b = clock()
        momentum = plant.momentum_interface()
        c = clock()
        tau = station.output()
        d = clock()
        x = vehicle.exchanged_state(momentum[:21], momentum[21:27], momentum[27:])
        e = clock()
        nu_dot = [float(v) for v in vehicle.acceleration(tau, interface[:21], interface[21:],
                                                         state=x)]
        position, quaternion, nu = ([float(v) for v in x[0:3]], [float(v) for v in x[3:7]],
                                    [float(v) for v in x[7:13]])
        f = clock()
        # The arm's outputs once more, now with the vehicle's (as the master reads them).
        plant.mount_interface(quaternion, nu)
        plant.interaction_wrench(quaternion, nu, nu_dot)
        plant.end_effector()
        plant.end_effector_world(position, quaternion)
        g = clock()
        plant.momentum_interface()
        i = clock()
        q_d, dq_d, ddq_d = trajectory.evaluate(t)
        s = plant.x
        u = controller.output(s[0:3], s[3:6], s[6:9], q_d, dq_d, ddq_d)
        j = clock()
        plant.step(t, step, u, quaternion, nu, nu_dot, position)
        m = clock()
        vehicle.step(t, step, tau, interface[:21], interface[21:], momentum[:21],
                     momentum[21:27], momentum[27:])
        n = clock()
        station.step(step, position, quaternion, nu)
        o = clock()
        controller.step(step)
        r = clock()
        spent["mount interface"] += (b - a) + (g - f)
        spent["momentum interface"] += (c - b) + (i - g)
        spent["station keeping"] += (d - c) + (o - n)
        spent["momentum exchange"] += e - d
        spent["vehicle acceleration"] += f - e
        spent["controller"] += (j - i) + (r - o)
        spent["arm step"] += m - j
        spent["vehicle step"] += n - m
    return spent


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=3, help="best of this many runs")
    parser.add_argument("--fmu-dir", type=Path, default=None,
                        help="folder of the FMUs, built there when missing or stale "
                             "(default: a temporary folder)")
    parser.add_argument("--stop", type=float, default=2.0,
                        help="simulated time of the in-process breakdown, s")
    args = parser.parse_args(argv)
    with tempfile.TemporaryDirectory(prefix="bench-vehicle-") as tmp:
        fmu_dir = args.fmu_dir or Path(tmp) / "fmus"
        fmu_dir.mkdir(parents=True, exist_ok=True)
        out = Path(tmp) / "run"
        run_command(fmu_dir, out)  # builds the FMUs; not timed
        runs = [run_command(fmu_dir, out) for _ in range(args.repeats)]
        factor = max(r for r, _, _ in runs)
        wall = min(w for _, w, _ in runs)
        cpu = min(c for _, _, c in runs)
        print(f"coupled NN run through the FMUs ({SCENARIO.name}, 10 s at 1 ms), "
              f"best of {args.repeats}")
        print(f"  real-time factor (run)      {factor:6.2f}   {factor / TARGET:5.2f} x the "
              f"target {TARGET:g}")
        print(f"  whole command, wall         {wall:6.2f} s  real-time factor "
              f"{10.0 / wall:5.2f}   {10.0 / wall / TARGET:5.2f} x the target")
        # CPU time moves less with the load of a shared machine than wall time.
        print(f"  whole command, CPU          {cpu:6.2f} s  real-time factor "
              f"{10.0 / cpu:5.2f}   {10.0 / cpu / TARGET:5.2f} x the target")

        cores = scenario_cores(fmu_dir)
    step = 1e-3
    n = round(args.stop / step)
    overhead = _timer_overhead()
    # Timer pairs per step and phase (each pair's overhead counted once).
    pairs = {"mount interface": 2, "momentum interface": 2, "momentum exchange": 1,
             "station keeping": 2, "vehicle acceleration": 1, "controller": 2, "arm step": 1,
             "vehicle step": 1}
    best = dict.fromkeys(PHASES, float("inf"))
    for _ in range(args.repeats):
        spent = instrumented_loop(cores, args.stop, step)
        for name in PHASES:
            best[name] = min(best[name], spent[name] - pairs[name] * n * overhead)
    total = sum(best.values()) / n * 1e6
    print(f"  in process, per 1 ms step ({args.stop:g} s, timer overhead "
          f"{overhead * 1e9:.0f} ns removed):")
    for name in PHASES:
        us = best[name] / n * 1e6
        print(f"    {name:<22} {us:8.1f} us   {100.0 * us / total:5.1f} %")
    print(f"    {'sum':<22} {total:8.1f} us   (real-time factor {1e3 / total:.2f} without "
          "FMI)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
