"""Speed of the in-process paper loop: UvmsPlant (RK4 at 1 ms) + NNController +
the sinusoidal reference, through ``closed_loop.simulate``, over the paper's 5 s.

Prints the cost per 1 ms communication step (best of N repeats) and its ratio to the
100 us target, then a breakdown from an instrumented copy of the same loop: plant
step, NN output, NN weight step, recording (the row of signals and the final array)
and the reference. The breakdown's timers cost a little; their overhead is measured
and subtracted.

Usage: python benchmarks/bench_core.py [--stop 5.0] [--step 1e-3] [--repeats 3]
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from uvms_cosim.model.closed_loop import simulate
from uvms_cosim.model.controllers import NNController, PDController
from uvms_cosim.model.plant import UvmsPlant
from uvms_cosim.model.trajectory import SinusoidalTrajectory

TARGET_US = 100.0
PHASES = ("plant step", "NN output", "NN weight step", "recording", "reference")


def time_simulate(controller_type, stop: float, step: float, repeats: int,
                  plant_type=UvmsPlant, clock=time.perf_counter) -> float:
    """Best time of ``simulate`` over ``repeats`` runs, s.

    ``plant_type`` and ``controller_type`` are called without arguments to make fresh
    components for each run; ``clock`` is the timer (wall by default; pass
    ``time.process_time`` for CPU time, steadier on a shared machine).
    """
    best = float("inf")
    for _ in range(repeats):
        plant, trajectory, controller = plant_type(), SinusoidalTrajectory(), controller_type()
        t0 = clock()
        simulate(plant, trajectory, controller, 0.0, stop, step)
        best = min(best, clock() - t0)
    return best


def _timer_overhead(samples: int = 100_000) -> float:
    """Cost of one perf_counter() call and a subtraction, s."""
    clock = time.perf_counter
    t0 = clock()
    for _ in range(samples):
        a = clock()
        _ = clock() - a
    return (clock() - t0) / samples / 2.0


def instrumented_loop(stop: float, step: float) -> dict[str, float]:
    """The loop of ``simulate`` with the NN controller, timed phase by phase.

    Returns
    -------
    Total seconds spent in each of :data:`PHASES`, timer overhead not removed.
    """
    plant, trajectory, controller = UvmsPlant(), SinusoidalTrajectory(), NNController()
    n = round(stop / step)
    plant.reset(0.0)
    controller.reset()
    spent = dict.fromkeys(PHASES, 0.0)
    clock = time.perf_counter
    rows = []
    for k in range(n + 1):
        t = k * step
        a = clock()
        q_d, dq_d, ddq_d = trajectory.evaluate(t)
        b = clock()
        x = plant.x
        u = controller.output(x[0:3], x[3:6], x[6:9], q_d, dq_d, ddq_d)
        c = clock()
        rows.append((t, *x, *plant.end_effector(), *plant.external_torque(), *q_d, *dq_d,
                     *ddq_d, *trajectory.end_effector(q_d), *u, *controller.xi,
                     *controller.eta, controller.V1_value, controller.W1_norm,
                     controller.W2_norm))
        d = clock()
        spent["reference"] += b - a
        spent["NN output"] += c - b
        spent["recording"] += d - c
        if k == n:
            break
        a = clock()
        plant.step(t, step, u)
        b = clock()
        controller.step(step)
        c = clock()
        spent["plant step"] += b - a
        spent["NN weight step"] += c - b
    a = clock()
    np.array(rows)
    spent["recording"] += clock() - a
    return spent


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--stop", type=float, default=5.0, help="simulated time, s")
    parser.add_argument("--step", type=float, default=1e-3, help="communication step, s")
    parser.add_argument("--repeats", type=int, default=3, help="best of this many runs")
    args = parser.parse_args(argv)
    n = round(args.stop / args.step)
    per_step = 1e6 / n

    nn = time_simulate(NNController, args.stop, args.step, args.repeats) * per_step
    pd = time_simulate(PDController, args.stop, args.step, args.repeats) * per_step
    print(f"in-process paper loop: {args.stop:g} s at {args.step * 1e3:g} ms ({n} steps), "
          f"best of {args.repeats}")
    print(f"  NN loop (simulate)   {nn:8.1f} us/step   {nn / TARGET_US:5.2f} x the "
          f"{TARGET_US:.0f} us target")
    print(f"  PD loop (simulate)   {pd:8.1f} us/step   {pd / TARGET_US:5.2f} x the target")

    overhead = _timer_overhead()
    # Timers per step: 3 around the output phases (on n + 1 rows), 3 around the steps.
    corrections = {"reference": n + 1, "NN output": n + 1, "recording": n + 2,
                   "plant step": n, "NN weight step": n}
    best = dict.fromkeys(PHASES, float("inf"))
    for _ in range(args.repeats):
        spent = instrumented_loop(args.stop, args.step)
        for name in PHASES:
            net = spent[name] - corrections[name] * overhead
            best[name] = min(best[name], net)
    total = sum(best.values()) * per_step
    print(f"  NN loop breakdown (instrumented, timer overhead {overhead * 1e9:.0f} ns "
          "removed):")
    for name in PHASES:
        us = best[name] * per_step
        print(f"    {name:<18} {us:8.1f} us/step   {100.0 * us / total:5.1f} %")
    print(f"    {'sum':<18} {total:8.1f} us/step")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
