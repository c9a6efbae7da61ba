"""Fixtures shared by the FMU test files."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

GUARD = os.environ.get("UVMS_COSIM_NO_GUARD") != "1"
"""Build with the FMI guard layer when it exists (set UVMS_COSIM_NO_GUARD=1 to test
pythonfmu's bare binary)."""

_BUILD = ("import sys; from pathlib import Path; from uvms_cosim.fmi.build import build_fmus; "
          "build_fmus(Path(sys.argv[1]), guard=sys.argv[2] == '1')")


def build_in_child(out: Path, guard: bool = GUARD) -> dict[str, Path]:
    """Build every FMU into ``out`` in a child process; {model name: .fmu path}.

    In a child, because once an FMU has run in a process, "pythonfmu" there names the
    copy embedded in that FMU's resources, which has no binaries to pack.
    """
    from uvms_cosim.fmi.declarations import COMPONENTS

    subprocess.run([sys.executable, "-c", _BUILD, str(out), "1" if guard else "0"],
                   check=True, capture_output=True, timeout=900)
    return {name: Path(out) / f"{name}.fmu" for name in COMPONENTS}


@pytest.fixture(scope="session")
def fmus(tmp_path_factory) -> dict[str, Path]:
    """Every FMU, built once per session."""
    return build_in_child(tmp_path_factory.mktemp("fmus"))


_BUILD3 = ("import sys; from pathlib import Path; from uvms_cosim.fmi.build import build_fmus; "
           "build_fmus(Path(sys.argv[1]), fmi_version=3)")


@pytest.fixture(scope="session")
def fmus3(tmp_path_factory) -> dict[str, Path]:
    """Every FMU built for FMI 3.0 (``uvms-cosim build --fmi-version 3``), once per
    session, in a child process (see :func:`build_in_child`)."""
    from uvms_cosim.fmi.declarations import COMPONENTS

    out = tmp_path_factory.mktemp("fmus3")
    subprocess.run([sys.executable, "-c", _BUILD3, str(out)], check=True,
                   capture_output=True, timeout=900)
    return {name: out / f"{name}.fmu" for name in COMPONENTS}


@pytest.fixture(scope="session")
def standalone3_build(tmp_path_factory) -> tuple[subprocess.CompletedProcess, Path]:
    """``uvms-cosim build --fmi-version 3 --standalone --out DIR``, run once per
    session: (the finished command, DIR)."""
    out = tmp_path_factory.mktemp("standalone3") / "fmus"
    done = subprocess.run([sys.executable, "-m", "uvms_cosim", "build", "--fmi-version",
                           "3", "--standalone", "--out", str(out)],
                          capture_output=True, text=True, timeout=900)
    return done, out


@pytest.fixture(scope="session")
def standalone3(standalone3_build, tmp_path_factory) -> dict[str, Path]:
    """The standalone FMI 3.0 FMUs of the session's ``uvms-cosim build``, each unzipped:
    {name: unzipped folder}."""
    import zipfile

    from uvms_cosim.fmi.declarations import COMPONENTS

    done, out = standalone3_build
    assert done.returncode == 0, done.stderr
    unzipped = tmp_path_factory.mktemp("standalone3")
    for name in COMPONENTS:
        with zipfile.ZipFile(out / f"{name}.fmu") as z:
            z.extractall(unzipped / name)
    return {name: unzipped / name for name in COMPONENTS}


_BUILD_STANDALONE = ("import sys; from pathlib import Path; "
                     "from uvms_cosim.fmi.build import build_fmus; "
                     "build_fmus(Path(sys.argv[1]), standalone=True)")


@pytest.fixture(scope="session")
def standalone(tmp_path_factory) -> dict[str, Path]:
    """Every standalone FMI 2.0 FMU, built once per session in a child process into
    ``DIR/fmus``, each unzipped into ``DIR/<name>``: {name: unzipped folder}."""
    import zipfile

    from uvms_cosim.fmi.declarations import COMPONENTS

    out = tmp_path_factory.mktemp("standalone")
    subprocess.run([sys.executable, "-c", _BUILD_STANDALONE, str(out / "fmus")], check=True,
                   capture_output=True, timeout=900)
    unzipped = {}
    for name in COMPONENTS:
        unzipped[name] = out / name
        with zipfile.ZipFile(out / "fmus" / f"{name}.fmu") as z:
            z.extractall(unzipped[name])
    return unzipped


@pytest.fixture(scope="session")
def tank_fmu(tmp_path_factory) -> Path:
    """tests/c_fmu/Tank.c compiled into an FMU: a third-party FMU, independent of
    pythonfmu and of this project."""
    sys.path.insert(0, str(Path(__file__).resolve().parent / "c_fmu"))
    try:
        from build_tank import build_tank
    finally:
        sys.path.pop(0)
    return build_tank(tmp_path_factory.mktemp("tank"))


_EXIT_STATUS: list[int] = []


def pytest_sessionfinish(session: pytest.Session, exitstatus: int) -> None:
    _EXIT_STATUS.append(int(exitstatus))


@pytest.hookimpl(trylast=True)
def pytest_unconfigure(config: pytest.Config) -> None:
    """End the test process without its C-level teardown, once pytest has reported.

    This one process loads dozens of FMUs (ours, FMI 2.0 and 3.0, the unguarded
    pythonfmu toy FMU, the C Tank FMU). After a full run in which every test passed,
    glibc once aborted its teardown ("corrupted double-linked list"), which made the
    run's exit status 134. The cause is not found: a mixed FMI 2.0/3.0 run in its own
    process (12 times) and the toy FMU's tests in their own pytest (6 times) exited
    cleanly.
    """
    sys.stdout.flush()
    sys.stderr.flush()
    os._exit(_EXIT_STATUS[-1] if _EXIT_STATUS else 0)
