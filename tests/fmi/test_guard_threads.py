"""The guard's Python thread states in a C host that calls from several threads: kept
across calls for each thread, released when the thread ends, the GIL free between
calls, and the results those of a single-threaded host."""

from __future__ import annotations

import subprocess
import xml.etree.ElementTree as ET
import zipfile
from pathlib import Path

import pytest

from uvms_cosim.fmi.declarations import COMPONENTS

pytestmark = [pytest.mark.fmi, pytest.mark.slow]

REPO = Path(__file__).resolve().parents[2]
C_HOST = REPO / "tests" / "c_host"
GUARD_DIR = REPO / "uvms_cosim" / "fmi" / "guard"

NAME = "PDController"
SETTINGS = {"q[1]": 0.3, "q_d[1]": 0.1, "dq_d[2]": -0.2}
OUTPUTS = ("u_e[1]", "u_e[2]", "u_e[3]")


def compile_host(source: str, out: Path) -> Path:
    subprocess.run(["gcc", "-std=gnu11", "-O2", "-Wall", "-Wextra", "-Werror",
                    f"-I{GUARD_DIR}", str(C_HOST / source), "-o", str(out), "-ldl", "-lm",
                    "-lpthread"], check=True, capture_output=True, text=True)
    return out


@pytest.fixture(scope="module")
def hosts(tmp_path_factory) -> dict[str, Path]:
    out = tmp_path_factory.mktemp("c_hosts")
    return {"host": compile_host("host.c", out / "host"),
            "threads": compile_host("threads.c", out / "threads")}


@pytest.fixture(scope="module")
def fmu(fmus, tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("pd") / NAME
    with zipfile.ZipFile(fmus[NAME]) as z:
        z.extractall(out)
    return out


def _vr() -> dict[str, int]:
    return {v.name: k for k, v in enumerate(COMPONENTS[NAME].variables)}


def run(command: list[str]) -> subprocess.CompletedProcess:
    done = subprocess.run(["env", "-i", "PATH=/usr/bin:/bin", *command],
                          capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr
    return done


def common(fmu: Path) -> tuple[str, str, str]:
    guid = ET.parse(fmu / "modelDescription.xml").getroot().get("guid")
    return str(fmu / "binaries" / "linux64" / f"{NAME}.so"), (fmu / "resources").as_uri(), guid


def threads(hosts, fmu, mode: str, count: int = 1, stop: float = 1.0) -> list[str]:
    vr = _vr()
    return run([str(hosts["threads"]), *common(fmu), mode, str(count), "0.001", str(stop),
                ",".join(str(vr[o]) for o in OUTPUTS),
                *[f"{vr[k]}={v!r}" for k, v in SETTINGS.items()]]).stdout.splitlines()


def single_threaded_rows(hosts, fmu, stop: float = 1.0) -> list[str]:
    vr = _vr()
    settings = [a for k, v in SETTINGS.items() for a in ("-r", f"{vr[k]}={v!r}")]
    out = run([str(hosts["host"]), *common(fmu), *settings, "-h", "0.001", "-T", str(stop),
               "-o", ",".join(str(vr[o]) for o in OUTPUTS)]).stdout.splitlines()
    return out[1:]  # without the header


def blocks(lines: list[str]) -> dict[str, list[str]]:
    found, current = {}, None
    for line in lines:
        if line.startswith("instance "):
            current = found.setdefault(line, [])
        elif line.startswith("thread-states"):
            current = None
        elif current is not None:
            current.append(line)
    return found


def test_one_instance_called_from_a_new_thread_each_step(hosts, fmu):
    lines = threads(hosts, fmu, "hop")
    # The calling thread keeps its Python thread state after the call (the host's
    # main thread has the interpreter's own), and loses it when it ends.
    assert "thread-states-between-calls 2" in lines
    assert "thread-states-after-thread-end 1" in lines
    assert lines[-1] == "thread-states 1"  # 1000 threads came and went
    reference = single_threaded_rows(hosts, fmu)
    assert blocks(lines) == {"instance 0": reference}
    assert len(reference) == 1001 and any(row.split(",")[1] != "0" for row in reference)


def test_instances_stepped_concurrently_from_their_own_threads(hosts, fmu):
    lines = threads(hosts, fmu, "parallel", count=4)
    reference = single_threaded_rows(hosts, fmu)
    assert blocks(lines) == {f"instance {k}": reference for k in range(4)}
    assert lines[-1] == "thread-states 1"
