"""Cost of the co-simulation against its floor, measured in one run on one machine.

(a) the in-process paper loop (``closed_loop.simulate``, no FMI), us per 1 ms step;
(b) the FMU path through the ``uvms-cosim`` master on ``scenarios/paper-nn.toml``:
    the stepping loop alone, and the total of ``master.run`` (unzipping,
    instantiation, initialization, loop, result), both per step; the FMU build is
    not timed;
(c) the floor: trivial pythonfmu FMUs with the same numbers of inputs and outputs as
    ours, instantiated as the master instantiates (its logger, logging on), driven
    by exactly the FMI calls that the master makes per step (the same grouping, the
    same call path), and nothing else; also with logging off, which pythonfmu makes
    cheaper per call;
(d) OSP libcosim (libcosimpy) on the SSP export of the same scenario, next to the
    master with libcosim's algorithm (``--algorithm jacobi``);
(e) the in-process loop of (a) making the floor's calls of (c) at every step: what
    an FMU path costs at the least, with the cost of interleaving the physics with
    FMI calls (the caches and branch predictors that each evicts for the other);
(f) a plain C host (``tests/c_host/threads.c``, no Python of its own) calling
    set+doStep+getReal on PDController, per step, next to the same three calls on
    the slave's Python object in-process: the difference is what the FMUs' C layer
    and pythonfmu's binary cost per step.

Then the ratios (b)/(a), ((b) - (a))/(c), ((e) - (a))/(c), (d)/(b), the real-time
factor of the paper run through FMUs, and how the cost grows with the simulated time
and with the number of drag strips. ``--instructions`` adds instruction counts per
step of (a), (b), (c) and (e) under valgrind, which the machine's load does not move.

Every figure is the best of ``--repeats`` runs. Each FMU run is a fresh process
(pythonfmu 0.7.0 cannot instantiate one FMU twice in a process), timed inside it.
The machine may be shared: ratios within one run are meaningful, absolute figures
less so. CPU time (process time) is printed next to wall time; it is steadier when
other processes compete for the cores.

Usage: python benchmarks/bench_cosim.py [--repeats 5] [--stop 5.0] [--no-scaling]
       [--instructions]
"""

from __future__ import annotations

import argparse
import ctypes
import dataclasses
import json
import os
import platform
import shutil
import subprocess
import sys
import tempfile
import textwrap
import time
import zipfile
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from bench_core import time_simulate  # noqa: E402

from uvms_cosim.fmi.declarations import COMPONENTS  # noqa: E402
from uvms_cosim.model.controllers import NNController  # noqa: E402
from uvms_cosim.model.parameters import PlantParameters  # noqa: E402
from uvms_cosim.model.plant import UvmsPlant  # noqa: E402

ROOT = Path(__file__).resolve().parent.parent
SCENARIO = ROOT / "scenarios" / "paper-nn.toml"
STEP = 1e-3
TARGETS = {"in-process us/step": 100.0, "overhead / floor": 1.5, "real-time factor": 5.0}


# --------------------------------------------------------------------------- machine
def machine() -> str:
    """nproc, CPU model and the versions that matter, one line each."""
    model = "?"
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                model = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    versions = [f"Python {platform.python_version()}", f"numpy {np.__version__}"]
    for name in ("fmpy", "pythonfmu", "libcosimpy"):
        try:
            from importlib.metadata import version

            versions.append(f"{name} {version(name)}")
        except Exception:
            versions.append(f"{name} ?")
    usable = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else "?"
    return (f"machine: {os.cpu_count()} CPUs (nproc {usable}), {model}\n"
            f"         {platform.platform()}; " + ", ".join(versions))


# --------------------------------------------------------------------------- floor FMUs
_FLOOR_SLAVE = '''
from pythonfmu import Fmi2Causality, Fmi2Slave, Real

globals().setdefault("_NAMESPACE_REFS", []).append(globals())  # pythonfmu 0.7.0


class {name}(Fmi2Slave):
    """{n_in} Real inputs, {n_out} Real outputs, nothing computed."""

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.values = [0.0] * {total}
        for vr in range({total}):
            is_input = vr < {n_in}
            causality = Fmi2Causality.input if is_input else Fmi2Causality.output
            self.register_variable(Real(f"v{{vr}}", causality=causality,
                                        start=0.0 if is_input else None,
                                        getter=lambda vr=vr: self.values[vr]))

    # The least a slave can do: pythonfmu hands over and takes back Python lists.
    def get_real(self, vrs):
        values = self.values
        return [values[vr] for vr in vrs]

    def set_real(self, vrs, new):
        values = self.values
        for vr, value in zip(vrs, new):
            values[vr] = value

    def do_step(self, current_time, step_size):
        return True
'''


def floor_name(model: str) -> str:
    """Name of the trivial FMU that stands in for ``model``."""
    return f"Floor{model}"


def build_floor_fmus(models: list[str], out: Path) -> dict[str, Path]:
    """Build one trivial pythonfmu FMU per model, with its numbers of inputs/outputs."""
    from pythonfmu import FmuBuilder

    built = {}
    for model in models:
        decl = COMPONENTS[model]
        n_in, n_out = len(decl.names("input")), len(decl.names("output"))
        name = floor_name(model)
        with tempfile.TemporaryDirectory() as tmp:
            script = Path(tmp) / f"{name.lower()}.py"
            script.write_text(textwrap.dedent(_FLOOR_SLAVE).format(
                name=name, n_in=n_in, n_out=n_out, total=n_in + n_out))
            modules = set(sys.modules)
            built[model] = Path(FmuBuilder.build_FMU(script, dest=out))
            for mod in set(sys.modules) - modules:  # the builder imported the slave
                if mod == script.stem:
                    del sys.modules[mod]
    return built


# --------------------------------------------------------------------------- call plan
def call_plan(system) -> dict:
    """The FMI calls ``master.run`` makes per step (``master.step_plan``), as counts.

    reads: [instance, values read, [[destination, values set], ...]], in call order;
    late: [instance, values read]; order: the doStep order.
    """
    from uvms_cosim.cosim.master import step_plan

    plan = step_plan(system)
    return {
        "order": list(plan.steps),
        "models": {i: system.models[i].model_name for i in plan.steps},
        "reads": [[r.instance, len(r.variables), [[s.dst, len(s.inputs)] for s in r.sends]]
                  for r in plan.reads],
        "late": [[r.instance, len(r.variables)] for r in plan.late],
    }


def describe_plan(plan: dict) -> str:
    reads, late = plan["reads"], plan["late"]
    sets = [(src, dst, k) for src, _, sends in reads for dst, k in sends]
    gets = len(reads) + len(late)
    calls = gets + len(sets) + len(plan["order"])
    return (f"{calls} FMI calls per step: {gets} getReal "
            f"({', '.join(f'{i} {k}' for i, k, _ in reads + [[*x, []] for x in late])}), "
            f"{len(sets)} setReal ({', '.join(f'{s}->{d} {k}' for s, d, k in sets)}), "
            f"{len(plan['order'])} doStep")


# --------------------------------------------------------------------------- children
def child_fmu(args) -> dict:
    """One run of the scenario through ``master.run``; timings of the loop and total."""
    from uvms_cosim.cosim.master import run
    from uvms_cosim.cosim.service import prepare

    prepared = prepare(str(args.scenario), args.set or [], algorithm=args.algorithm,
                       fmu_dir=Path(args.fmu_dir), build=False)
    system = prepared.system
    scenario = dataclasses.replace(
        system.scenario, experiment=dataclasses.replace(system.experiment, stop=args.stop))
    system = dataclasses.replace(system, scenario=scenario)
    marks: list[tuple[int, float, float]] = []

    def progress(k: int, n: int) -> None:
        marks.append((k, time.perf_counter(), time.thread_time()))

    t0, c0 = time.perf_counter(), time.thread_time()
    result = run(system, progress)
    t1, c1 = time.perf_counter(), time.thread_time()
    if result.partial is not None:
        raise RuntimeError(result.partial["reason"])
    (k0, w0, p0), (k1, w1, p1) = marks[0], marks[-1]
    # Wall time per step within each simulated second, from the progress marks.
    per_second = round(1.0 / STEP)
    at = {k: w for k, w, _ in marks}
    edges = sorted({min(at, key=lambda k, s=s: abs(k - s))
                    for s in range(0, result.steps + 1, per_second)})
    seconds = [(at[b] - at[a]) / (b - a) for a, b in zip(edges, edges[1:])]
    return {"steps": result.steps, "seconds": seconds, "loop_wall": (w1 - w0) / (k1 - k0),
            "loop_cpu": (p1 - p0) / (k1 - k0), "total_wall": (t1 - t0) / result.steps,
            "total_cpu": (c1 - c0) / result.steps, "run_wall": t1 - t0}


def child_floor(args) -> dict:
    """The master's per-step FMI calls on the trivial FMUs, and nothing else."""
    from fmpy import extract, read_model_description
    from fmpy.fmi2 import FMU2Slave

    from uvms_cosim.cosim.master import host_callbacks

    plan = json.loads(args.plan)
    n = round(args.stop / STEP)
    fmus = {}
    vrs_in, vrs_out = {}, {}
    for inst in plan["order"]:
        path = Path(args.fmu_dir) / f"{floor_name(plan['models'][inst])}.fmu"
        md = read_model_description(str(path))
        unzipped = extract(str(path))
        fmu = FMU2Slave(guid=md.guid, unzipDirectory=unzipped,
                        modelIdentifier=md.coSimulation.modelIdentifier, instanceName=inst)
        if args.quiet:
            fmu.instantiate()
        else:  # as the master instantiates: its logger, logging on
            fmu.instantiate(callbacks=host_callbacks(), loggingOn=True)
        fmu.setupExperiment(startTime=0.0)
        fmu.enterInitializationMode()
        fmu.exitInitializationMode()
        fmus[inst] = fmu
        vrs_in[inst] = [v.valueReference for v in md.modelVariables if v.causality == "input"]
        vrs_out[inst] = [v.valueReference for v in md.modelVariables
                         if v.causality == "output"]
    reads, late, steppers = floor_calls(plan, fmus, vrs_in, vrs_out)
    t0, c0 = time.perf_counter(), time.thread_time()
    if args.interleaved:
        # The in-process loop, with the floor's calls of each step made just before
        # the plant steps: what an FMU path costs at the least, interleaving included.
        from uvms_cosim.model.closed_loop import simulate
        from uvms_cosim.model.trajectory import SinusoidalTrajectory

        plant = UvmsPlant()
        plant_step = plant.step

        def step_with_calls(t: float, h: float, u) -> None:
            floor_step(reads, late, steppers, t, False)
            plant_step(t, h, u)

        plant.step = step_with_calls
        simulate(plant, SinusoidalTrajectory(), NNController(), 0.0, args.stop, STEP)
    else:
        for k in range(n + 1):
            floor_step(reads, late, steppers, k * STEP, k == n)
    t1, c1 = time.perf_counter(), time.thread_time()
    for fmu in fmus.values():
        fmu.terminate()
        fmu.freeInstance()
    return {"loop_wall": (t1 - t0) / n, "loop_cpu": (c1 - c0) / n}


def floor_calls(plan: dict, fmus: dict, vrs_in: dict, vrs_out: dict):
    """The plan's calls on the trivial FMUs: (reads, late, steppers).

    Each read takes the first outputs of its FMU, each set the next unused inputs of
    its destination, through the functions the master calls (``master.fmi_calls``).
    """
    from uvms_cosim.cosim.master import fmi_calls

    calls = {inst: fmi_calls(fmu) for inst, fmu in fmus.items()}
    used_in = {inst: 0 for inst in fmus}
    reads = []
    for inst, count, sends in plan["reads"]:
        buf = (ctypes.c_double * count)()
        targets = []
        for dst, k in sends:
            dvr = vrs_in[dst][used_in[dst]:used_in[dst] + k]
            used_in[dst] += k
            targets.append((calls[dst]["setReal"], fmus[dst].component, _vr(dvr), k,
                            (ctypes.c_double * k)()))
        reads.append((calls[inst]["getReal"], fmus[inst].component,
                      _vr(vrs_out[inst][:count]), count, buf, targets))
    late = [(calls[inst]["getReal"], fmus[inst].component, _vr(vrs_out[inst][:count]),
             count, (ctypes.c_double * count)(), []) for inst, count in plan["late"]]
    steppers = [(calls[i]["doStep"], fmus[i].component) for i in plan["order"]]
    return reads, late, steppers


def floor_step(reads, late, steppers, t: float, last: bool) -> None:
    """One communication point of the floor: the gets and sets, then the doSteps."""
    for get, c, vr, nv, buf, sends in reads:
        get(c, vr, nv, buf)
        for set_, dc, dvr, dn, dbuf in sends:
            set_(dc, dvr, dn, dbuf)
    for get, c, vr, nv, buf, _ in late:
        get(c, vr, nv, buf)
    if not last:
        for do_step, c in steppers:
            do_step(c, t, STEP, 1)


def child_libcosim(args) -> dict:
    """libcosim on the SSP: the loop (after a first step that initializes) and total.

    CPU time here is the process's: libcosim may step its slaves on worker threads.
    """
    from libcosimpy.CosimExecution import CosimExecution
    from libcosimpy.CosimLogging import CosimLogLevel, log_output_level

    from uvms_cosim.export.libcosim_run import run_libcosim

    log_output_level(CosimLogLevel.WARNING)
    n = round(args.stop / STEP)
    if args.total:
        t0, c0 = time.perf_counter(), time.process_time()
        run_libcosim(args.ssp, stop=args.stop)
        t1, c1 = time.perf_counter(), time.process_time()
        return {"total_wall": (t1 - t0) / n, "total_cpu": (c1 - c0) / n}
    execution = CosimExecution.from_ssp_file(str(args.ssp))
    if not execution.step(1):
        raise RuntimeError("libcosim failed the first step")
    t0, c0 = time.perf_counter(), time.process_time()
    if not execution.step(n - 1):
        raise RuntimeError("libcosim failed to step")
    t1, c1 = time.perf_counter(), time.process_time()
    return {"loop_wall": (t1 - t0) / (n - 1), "loop_cpu": (c1 - c0) / (n - 1)}


def _vr(vrs: list[int]):
    return (ctypes.c_uint * len(vrs))(*vrs)


def child_inprocess(args) -> dict:
    """One in-process paper loop, in a fresh process as every other figure."""
    from uvms_cosim.model.closed_loop import simulate
    from uvms_cosim.model.trajectory import SinusoidalTrajectory

    n = round(args.stop / STEP)
    plant, trajectory, controller = UvmsPlant(), SinusoidalTrajectory(), NNController()
    t0, c0 = time.perf_counter(), time.thread_time()
    simulate(plant, trajectory, controller, 0.0, args.stop, STEP)
    t1, c1 = time.perf_counter(), time.thread_time()
    return {"loop_wall": (t1 - t0) / n, "loop_cpu": (c1 - c0) / n}


# --------------------------------------------------------------------------- C host
C_HOST_FMU = "PDController"
C_HOST_SETTINGS = {"q[1]": 0.3, "q_d[1]": 0.1, "dq_d[2]": -0.2}
C_HOST_OUTPUTS = ("u_e[1]", "u_e[2]", "u_e[3]")


def _c_host_vrs() -> tuple[list[int], list[float], list[int]]:
    vr = {v.name: k for k, v in enumerate(COMPONENTS[C_HOST_FMU].variables)}
    return ([vr[k] for k in C_HOST_SETTINGS], list(C_HOST_SETTINGS.values()),
            [vr[k] for k in C_HOST_OUTPUTS])


def c_host_per_step(unzipped: Path, host: Path, stop: float) -> float:
    """Seconds per set+doStep+getReal of the C host's bench mode on the unzipped FMU."""
    import xml.etree.ElementTree as ET

    settings, values, outputs = _c_host_vrs()
    guid = ET.parse(unzipped / "modelDescription.xml").getroot().get("guid")
    done = subprocess.run(
        ["env", "-i", "PATH=/usr/bin:/bin", str(host),
         str(unzipped / "binaries" / "linux64" / f"{C_HOST_FMU}.so"),
         (unzipped / "resources").as_uri(), guid, "bench", "1", str(STEP), str(stop),
         ",".join(map(str, outputs)), *[f"{k}={v!r}" for k, v in zip(settings, values)]],
        capture_output=True, text=True)
    found = [line for line in done.stdout.splitlines() if line.startswith("per-step-us ")]
    if done.returncode != 0 or not found:
        raise RuntimeError((done.stderr.strip().splitlines() or ["?"])[-1])
    return float(found[0].split()[1]) * 1e-6


def child_slave(args) -> dict:
    """The C host's calls of (f) on the FMU's Python slave object, in this process."""
    import importlib

    resources = Path(args.fmu_dir) / "resources"
    sys.path.insert(0, str(resources))
    from pythonfmu import Fmi2Slave

    name = (resources / "slavemodule.txt").read_text().splitlines()[0].strip()
    module = importlib.import_module(name)
    cls = next(v for v in vars(module).values() if isinstance(v, type)
               and issubclass(v, Fmi2Slave) and v.__module__ == name)
    slave = cls(instance_name="bench", resources=str(resources), logger=0, visible=0)
    settings, values, outputs = _c_host_vrs()
    slave.setup_experiment(0.0, args.stop, None)
    slave.enter_initialization_mode()
    slave.set_real(settings, values)
    slave.exit_initialization_mode()
    n = round(args.stop / STEP)
    first, value = [settings[0]], [values[0]]
    t0 = time.perf_counter()
    for k in range(n):
        slave.set_real(first, value)
        slave.do_step(k * STEP, STEP)
        slave.get_real(outputs)
    return {"loop_wall": (time.perf_counter() - t0) / n}


CHILDREN = {"fmu": child_fmu, "floor": child_floor, "libcosim": child_libcosim,
            "inprocess": child_inprocess, "slave": child_slave}


def instructions_per_step(kind: str, short: float, long: float, **options) -> float:
    """Instructions per step of child ``kind`` under valgrind (callgrind).

    The difference between a ``long`` and a ``short`` run, divided by the steps
    between them, cancels the start (imports, loading, instantiation). The count does
    not depend on the machine's load, unlike every time measured here; it misses what
    costs time without instructions (cache misses, mispredicted branches).
    """
    counts = []
    for stop in (short, long):
        cmd = ["valgrind", "--tool=callgrind", "--callgrind-out-file=/dev/null",
               sys.executable, __file__, "--child", kind, "--stop", str(stop)]
        for key, value in options.items():
            cmd += [f"--{key}"] if value is True else [f"--{key}", str(value)]
        env = {**os.environ, "PYTHONHASHSEED": "0"}  # the same dict layouts in both runs
        done = subprocess.run(cmd, capture_output=True, text=True, env=env)
        found = [line for line in done.stderr.splitlines() if "Collected :" in line]
        if done.returncode != 0 or not found:
            raise RuntimeError(f"valgrind on the {kind} child failed: "
                               + (done.stderr.strip().splitlines() or ["?"])[-1])
        counts.append(int(found[-1].split(":")[-1]))
    return (counts[1] - counts[0]) / round((long - short) / STEP)


def spawn(kind: str, repeats: int, **options) -> dict:
    """Best (smallest) of each timing over ``repeats`` fresh processes."""
    cmd = [sys.executable, __file__, "--child", kind]
    for key, value in options.items():
        if value is True:
            cmd.append(f"--{key}")
        elif isinstance(value, list):
            for v in value:
                cmd += [f"--{key}", str(v)]
        elif value is not None:
            cmd += [f"--{key}", str(value)]
    best: dict = {}
    for _ in range(repeats):
        done = subprocess.run(cmd, capture_output=True, text=True)
        if done.returncode != 0:
            raise RuntimeError((done.stderr.strip().splitlines() or ["?"])[-1])
        _keep_best(best, json.loads(done.stdout.strip().splitlines()[-1]))
    return best


def _keep_best(best: dict, found: dict) -> None:
    for key, value in found.items():
        if isinstance(value, list):
            old = best.get(key, [float("inf")] * len(value))
            best[key] = [min(a, b) for a, b in zip(old, value)]
        else:
            best[key] = min(best.get(key, float("inf")), value)


# --------------------------------------------------------------------------- main
def us(seconds: float) -> str:
    return f"{seconds * 1e6:8.1f}"


def linear_fit(x: list[float], y: list[float]) -> tuple[float, float, float]:
    """Slope, intercept and the largest residual relative to y of a least-squares line."""
    slope, intercept = np.polyfit(x, y, 1)
    fitted = slope * np.asarray(x) + intercept
    return float(slope), float(intercept), float(np.max(np.abs(fitted - y) / np.asarray(y)))


def strip_usage(strips: int, stop: float) -> float:
    """Fraction of link-3 drag evaluations of the paper loop that use the strip rule."""
    from uvms_cosim.model.closed_loop import simulate
    from uvms_cosim.model.trajectory import SinusoidalTrajectory

    plant = UvmsPlant(_plant_params(strips))
    controller = NNController()
    counts = {"strips": 0}
    calls = {"all": 0}
    for arm in (plant.arm,):  # the controller's nominal model keeps its own strips
        gauss, drag = arm._gauss_moments, arm._drag

        def counted_gauss(*a, _f=gauss):
            counts["strips"] += 1
            return _f(*a)

        def counted_drag(*a, _f=drag):
            calls["all"] += 1
            return _f(*a)

        arm._gauss_moments, arm._drag = counted_gauss, counted_drag
    simulate(plant, SinusoidalTrajectory(), controller, 0.0, stop, STEP)
    return counts["strips"] / max(1, calls["all"])


def _plant_params(strips: int) -> PlantParameters:
    p = PlantParameters()
    return dataclasses.replace(p, arm=dataclasses.replace(p.arm, strips=strips))


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=5, help="best of this many runs")
    parser.add_argument("--stop", type=float, default=5.0, help="simulated time, s")
    parser.add_argument("--no-scaling", action="store_true",
                        help="skip the growth with simulated time and strips")
    parser.add_argument("--instructions", action="store_true",
                        help="also count instructions per step under valgrind (a few "
                             "minutes): the figures without the machine's noise")
    parser.add_argument("--child", choices=sorted(CHILDREN), help=argparse.SUPPRESS)
    parser.add_argument("--fmu-dir", help=argparse.SUPPRESS)
    parser.add_argument("--scenario", default=str(SCENARIO), help=argparse.SUPPRESS)
    parser.add_argument("--set", action="append", help=argparse.SUPPRESS)
    parser.add_argument("--plan", help=argparse.SUPPRESS)
    parser.add_argument("--ssp", help=argparse.SUPPRESS)
    parser.add_argument("--total", action="store_true", help=argparse.SUPPRESS)
    parser.add_argument("--quiet", action="store_true", help=argparse.SUPPRESS)
    parser.add_argument("--interleaved", action="store_true", help=argparse.SUPPRESS)
    parser.add_argument("--algorithm", help=argparse.SUPPRESS)
    args = parser.parse_args(argv)
    if args.child:
        print(json.dumps(CHILDREN[args.child](args)), flush=True)
        # Skip the interpreter's finalization: stock pythonfmu 0.7.0 FMUs (the floor's)
        # free their interpreter state twice there and abort now and then; the
        # measurement is done and printed.
        sys.stderr.flush()
        os._exit(0)

    from uvms_cosim.cosim.service import prepare
    from uvms_cosim.fmi.build import build_fmus

    print(machine())
    n = round(args.stop / STEP)
    print(f"paper run: {args.stop:g} s at {STEP * 1e3:g} ms ({n} steps), best of "
          f"{args.repeats}; us per step, wall (CPU)")
    with tempfile.TemporaryDirectory(prefix="bench-cosim-") as tmp:
        tmp = Path(tmp)
        fmu_dir = tmp / "fmus"
        t0 = time.perf_counter()
        models = [m for m in ("UvmsArm", "JointTrajectory", "NNController")]
        build_fmus(fmu_dir, models)
        floor_dir = tmp / "floor"
        build_floor_fmus(models, floor_dir)
        c_host_fmu = tmp / C_HOST_FMU
        with zipfile.ZipFile(build_fmus(tmp / "pd", [C_HOST_FMU])[0]) as z:
            z.extractall(c_host_fmu)
        c_host = tmp / "threads"
        subprocess.run(["gcc", "-std=gnu11", "-O2", f"-I{ROOT / 'uvms_cosim' / 'fmi' / 'guard'}",
                        str(ROOT / "tests" / "c_host" / "threads.c"), "-o", str(c_host),
                        "-ldl", "-lm", "-lpthread"], check=True)
        print(f"built the FMUs and the floor FMUs in {time.perf_counter() - t0:.1f} s "
              "(not timed below)")
        system = prepare(str(SCENARIO), fmu_dir=fmu_dir, build=False).system
        plan = call_plan(system)
        print(f"master, per step: {describe_plan(plan)}")

        ssp: Path | None = None
        d: dict | str = {}
        try:
            from uvms_cosim.export.ssp import export

            ssp = export(SCENARIO, tmp / "paper-nn.ssp", fmu_dir=fmu_dir)
        except Exception as exc:  # the SSP export may not be usable here
            d = f"{type(exc).__name__}: {exc}"
        # Rounds of one run of each kind, so that a slow minute of a shared machine
        # hits all of them alike; the best of each over the rounds is kept.
        a: dict = {}
        b: dict = {}
        b_jacobi: dict = {}
        c: dict = {}
        c_quiet: dict = {}
        e: dict = {}
        f_c_host, f_slave = float("inf"), float("inf")
        per_round = []  # ((b) - (a))/(c) of each round, wall
        b_over_e = []  # (b)/(e) of each round, wall
        for _ in range(args.repeats):
            a_round = spawn("inprocess", 1, stop=args.stop)
            _keep_best(a, a_round)
            b_round = spawn("fmu", 1, **{"fmu-dir": fmu_dir, "stop": args.stop})
            e_round = spawn("floor", 1, **{"fmu-dir": floor_dir, "stop": args.stop,
                                           "plan": json.dumps(plan), "interleaved": True})
            b_over_e.append(b_round["loop_wall"] / e_round["loop_wall"])
            _keep_best(e, e_round)
            c_round = spawn("floor", 1, **{"fmu-dir": floor_dir, "stop": args.stop,
                                           "plan": json.dumps(plan)})
            per_round.append((b_round["loop_wall"] - a_round["loop_wall"])
                             / c_round["loop_wall"])
            _keep_best(b, b_round)
            _keep_best(b_jacobi, spawn("fmu", 1, **{"fmu-dir": fmu_dir, "stop": args.stop,
                                                    "algorithm": "jacobi"}))
            _keep_best(c, c_round)
            _keep_best(c_quiet, spawn("floor", 1, **{"fmu-dir": floor_dir, "stop": args.stop,
                                                     "plan": json.dumps(plan), "quiet": True}))
            f_c_host = min(f_c_host, c_host_per_step(c_host_fmu, c_host, args.stop))
            f_slave = min(f_slave, spawn("slave", 1, **{"fmu-dir": c_host_fmu,
                                                         "stop": args.stop})["loop_wall"])
            if isinstance(d, dict) and ssp is not None:
                try:
                    _keep_best(d, spawn("libcosim", 1, ssp=ssp, stop=args.stop))
                    _keep_best(d, spawn("libcosim", 1, ssp=ssp, stop=args.stop, total=True))
                except Exception as exc:  # libcosim may fail on this system
                    d = f"{type(exc).__name__}: {exc}"
        a_wall, a_cpu = a["loop_wall"], a["loop_cpu"]

        print(f"(a) in-process paper loop        {us(a_wall)} ({us(a_cpu).strip()})   "
              f"target <= {TARGETS['in-process us/step']:.0f}")
        print(f"(b) FMUs through the master loop {us(b['loop_wall'])} "
              f"({us(b['loop_cpu']).strip()})")
        print(f"    the same, --algorithm jacobi {us(b_jacobi['loop_wall'])} "
              f"({us(b_jacobi['loop_cpu']).strip()})   libcosim's algorithm")
        print(f"    total of master.run          {us(b['total_wall'])} "
              f"({us(b['total_cpu']).strip()})   unzip + instantiate + initialize + loop, "
              f"over {n} steps")
        print(f"(c) floor: the same FMI calls    {us(c['loop_wall'])} "
              f"({us(c['loop_cpu']).strip()})   trivial pythonfmu FMUs, instantiated as the "
              "master does (logging on)")
        print(f"    the same, logging off        {us(c_quiet['loop_wall'])} "
              f"({us(c_quiet['loop_cpu']).strip()})   (pythonfmu's price of logging: "
              f"{us(c['loop_cpu'] - c_quiet['loop_cpu']).strip()} us/step)")
        print(f"(e) (a) with the calls of (c)    {us(e['loop_wall'])} "
              f"({us(e['loop_cpu']).strip()})   the in-process loop making the floor's "
              "calls each step: the least an FMU path can cost")
        if isinstance(d, dict):
            print(f"(d) libcosim on the SSP, loop    {us(d['loop_wall'])} "
                  f"({us(d['loop_cpu']).strip()})")
            print(f"    total of run_libcosim        {us(d['total_wall'])} "
                  f"({us(d['total_cpu']).strip()})   loop against the jacobi master's: "
                  f"{d['loop_wall'] / b_jacobi['loop_wall']:.2f} wall (target <= 1)")
        else:
            print(f"(d) unavailable: {d}")
        print(f"(f) C host, {C_HOST_FMU} set+doStep+getReal {us(f_c_host)}   the same calls "
              f"on its Python object in-process {us(f_slave).strip()}: the C layer and "
              f"pythonfmu add {us(f_c_host - f_slave).strip()} us (target <= 5)")
        for label, key_b, a in (("wall", "loop_wall", a_wall), ("CPU", "loop_cpu", a_cpu)):
            over = (b[key_b] - a) / c[key_b]
            line = (f"ratios ({label}): (b)/(a) = {b[key_b] / a:.2f}, ((b) - (a))/(c) = "
                    f"{over:.2f} (target <= {TARGETS['overhead / floor']})")
            if isinstance(d, dict):
                line += f", (d)/(b) = {d[key_b] / b[key_b]:.2f}"
            print(line)
        print(f"    ((e) - (a))/(c) = {(e['loop_wall'] - a_wall) / c['loop_wall']:.2f} wall, "
              f"{(e['loop_cpu'] - a_cpu) / c['loop_cpu']:.2f} CPU: the share of the ratio "
              "that interleaving the physics with FMI calls costs by itself")
        print(f"    ((b) - (a))/(c) within each round (wall): median "
              f"{float(np.median(per_round)):.2f}, range {min(per_round):.2f}-"
              f"{max(per_round):.2f} over {len(per_round)} rounds")
        print(f"    (b)/(e) within each round (wall): median {float(np.median(b_over_e)):.3f}, "
              f"range {min(b_over_e):.3f}-{max(b_over_e):.3f}: the master's and the slaves' "
              "own cost")
        rtf_loop = STEP / b["loop_wall"]
        rtf_total = args.stop / b["run_wall"]
        print(f"real-time factor of the paper run through FMUs: {rtf_total:.2f} "
              f"(whole run), {rtf_loop:.2f} (loop)   target >= {TARGETS['real-time factor']:g}")

        if args.instructions:
            if shutil.which("valgrind") is None:
                print("instructions: valgrind is not installed")
            else:
                print("instructions per step (valgrind, 0.5 s against 2 s runs):")
                plan_arg = {"fmu-dir": floor_dir, "plan": json.dumps(plan)}
                count = {
                    "a": instructions_per_step("inprocess", 0.5, 2.0),
                    "b": instructions_per_step("fmu", 0.5, 2.0, **{"fmu-dir": fmu_dir}),
                    "c": instructions_per_step("floor", 0.5, 2.0, **plan_arg),
                    "e": instructions_per_step("floor", 0.5, 2.0, interleaved=True,
                                               **plan_arg),
                }
                for key, label in (("a", "in-process paper loop"), ("b", "FMUs through the "
                                   "master"), ("c", "floor"), ("e", "(a) with the calls of (c)")):
                    print(f"    ({key}) {label:28s} {count[key] / 1e3:8.1f} k")
                print(f"    ((b) - (a))/(c) = {(count['b'] - count['a']) / count['c']:.3f}, "
                      f"((e) - (a))/(c) = {(count['e'] - count['a']) / count['c']:.3f}, "
                      f"(b)/(e) = {count['b'] / count['e']:.3f}")

        if args.no_scaling:
            return 0
        print("growth with simulated time, best of the rounds (wall s; CPU s):")
        spans = [1.0, 5.0, 20.0]
        runs: dict[float, dict] = {span: {} for span in spans}
        inproc = {span: float("inf") for span in spans}
        for _ in range(args.repeats):
            for span in spans:
                _keep_best(runs[span], spawn("fmu", 1, **{"fmu-dir": fmu_dir, "stop": span}))
                inproc[span] = min(inproc[span], time_simulate(NNController, span, STEP, 1))
        for span in spans:
            r, steps = runs[span], round(span / STEP)
            print(f"    {span:5.1f} s   FMUs: run {r['run_wall']:6.3f} "
                  f"({r['total_cpu'] * steps:6.3f}), loop {r['loop_wall'] * steps:6.3f}, "
                  f"{us(r['total_wall']).strip()} us/step in all   "
                  f"in-process: {inproc[span]:6.3f}, {us(inproc[span] / steps).strip()} us/step")
        series = (("FMUs, whole run (wall)", [runs[s]["run_wall"] for s in spans]),
                  ("FMUs, loop only (wall)", [runs[s]["loop_wall"] * round(s / STEP)
                                              for s in spans]),
                  ("in-process (wall)", [inproc[s] for s in spans]))
        for label, ys in series:
            slope, intercept, resid = linear_fit(spans, ys)
            print(f"    linear fit, {label}: {slope:.4f} s per simulated s "
                  f"{intercept:+.3f} s, largest residual {100 * resid:.1f} %")
        seconds = runs[spans[-1]].get("seconds", [])
        if seconds:
            print(f"    FMU loop, us per step in each simulated second of the {spans[-1]:g} s "
                  "run (best of the rounds): "
                  + " ".join(f"{1e6 * s:.0f}" for s in seconds))
        print(f"growth with drag strips (in-process loop, {args.stop:g} s, best of the "
              "rounds):")
        all_strips = (5, 20, 80)
        cost = {s: {"wall": float("inf"), "cpu": float("inf")} for s in all_strips}
        for _ in range(args.repeats):
            for s in all_strips:
                def make(s=s) -> UvmsPlant:
                    return UvmsPlant(_plant_params(s))

                for key, clock in (("wall", time.perf_counter), ("cpu", time.thread_time)):
                    cost[s][key] = min(cost[s][key], time_simulate(
                        NNController, args.stop, STEP, 1, plant_type=make, clock=clock) / n)
        for s in all_strips:
            share = strip_usage(s, args.stop)
            print(f"    strips {s:3d}   {us(cost[s]['wall'])} ({us(cost[s]['cpu']).strip()}) "
                  f"us/step   the strip rule takes {100 * share:.2f} % of the plant's link-3 "
                  "drag evaluations")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
