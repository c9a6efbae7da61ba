"""The paper run through the standalone FMUs against the normal build, whole command.

Builds the standalone FMUs (or takes them from ``--standalone DIR``), then runs
``uvms-cosim run scenarios/paper-nn.toml --no-figures --fmu-dir DIR`` with the normal
and with the standalone FMUs in alternation, ``--repeats`` times each, and prints the
wall time of each command (start-up included: unzipping and instantiating are where the
two builds differ), the ratio of the best times (goal: at most 1.10) and the time fmpy
takes to unzip one FMU of each build. Then, in a host of each other Python version
installed under pyenv (where the FMU runs its runtime in a link-map namespace of its
own), the cost of PDController's fmi2DoStep from the host's main thread and from a
second thread (each thread keeps its Python thread state, so both should be alike).

    python benchmarks/bench_standalone.py [--repeats N] [--standalone DIR]
"""

from __future__ import annotations

import argparse
import glob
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


_THREADS_HOST = r"""
import ctypes, sys, threading, time, xml.etree.ElementTree as ET
fmu = sys.argv[1]
guid = ET.parse(fmu + "/modelDescription.xml").getroot().get("guid")
D = ctypes.c_double
Logger = ctypes.CFUNCTYPE(None, ctypes.c_void_p, ctypes.c_char_p, ctypes.c_int,
                          ctypes.c_char_p, ctypes.c_char_p, ctypes.c_char_p)
class Callbacks(ctypes.Structure):
    _fields_ = [("logger", Logger), ("allocate", ctypes.c_void_p), ("free", ctypes.c_void_p),
                ("step", ctypes.c_void_p), ("environment", ctypes.c_void_p)]
callbacks = Callbacks(Logger(lambda *a: None), None, None, None, None)
lib = ctypes.CDLL(fmu + "/binaries/linux64/PDController.so")
lib.fmi2Instantiate.restype = ctypes.c_void_p
lib.fmi2SetupExperiment.argtypes = [ctypes.c_void_p, ctypes.c_int, D, D, ctypes.c_int, D]
lib.fmi2DoStep.argtypes = [ctypes.c_void_p, D, D, ctypes.c_int]
c = ctypes.c_void_p(lib.fmi2Instantiate(b"b", 1, guid.encode(),
                                        ("file://" + fmu + "/resources").encode(),
                                        ctypes.byref(callbacks), 0, 0))
assert c.value
lib.fmi2SetupExperiment(c, 0, 0.0, 0.0, 0, 0.0)
lib.fmi2EnterInitializationMode(c)
lib.fmi2ExitInitializationMode(c)
steps, costs = [0], []
def work(n):
    t = time.perf_counter()
    for _ in range(n):
        assert lib.fmi2DoStep(c, steps[0] * 1e-3, 1e-3, 1) == 0
        steps[0] += 1
    costs.append((time.perf_counter() - t) / n * 1e6)
work(3000)
thread = threading.Thread(target=work, args=(3000,))
thread.start()
thread.join()
print(f"{costs[0]:.1f} {costs[1]:.1f}")
"""


def other_pythons() -> list[str]:
    """The pyenv interpreters of a newer minor version than this one."""
    found = []
    for path in sorted(glob.glob(str(Path.home() / ".pyenv/versions/3.*/bin/python3"))):
        minor = Path(path).parents[1].name.split(".")[1]
        if minor.isdigit() and int(minor) > sys.version_info.minor:
            found.append(path)
    return found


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
        unzipped = Path(tmp) / "PDController"
        shutil.unpack_archive(standalone / "PDController.fmu", unzipped, "zip")
        for python in other_pythons():
            done = subprocess.run([python, "-I", "-c", _THREADS_HOST, str(unzipped)],
                                  capture_output=True, text=True, check=True, timeout=300)
            first, second = done.stdout.split()
            print(f"{python}: fmi2DoStep {first} us from the main thread, {second} us "
                  "from a second thread")


if __name__ == "__main__":
    main()
