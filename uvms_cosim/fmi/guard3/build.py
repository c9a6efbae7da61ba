"""Generate the FMI 3.0 guard's variable table and compile it into an unzipped FMU."""

from __future__ import annotations

import os
import shutil
import xml.etree.ElementTree as ET
from pathlib import Path

from ..arrays import fmi3_variables
from ..declarations import Component
from ..guard.build import PythonEnvironment, c_string, compile_library, python_defines

HERE = Path(__file__).parent
EMBEDDED_PYTHON = ("embedded_python.c", "embedded_python.h", "unpack.c", "unpack.h")
"""The interpreter start-up shared with the FMI 2.0 guard (in ``guard/``)."""
FMI3_HEADERS = ("fmi3Functions.h", "fmi3FunctionTypes.h", "fmi3PlatformTypes.h")
FORWARD_SUFFIX3 = "_pythonfmu3"
"""pythonfmu3's library is kept as ``binaries/x86_64-linux/<model>_pythonfmu3.so``."""
PLATFORM = "x86_64-linux"

_TYPES = {"Float64": "GUARD_FLOAT64", "Int32": "GUARD_INT32", "Boolean": "GUARD_BOOLEAN"}
_CAUSALITIES = {"parameter": "GUARD_PARAMETER", "input": "GUARD_INPUT",
                "output": "GUARD_OUTPUT", "independent": "GUARD_INDEPENDENT"}


def fmi3_header_dir() -> Path:
    """The standard FMI 3.0 headers, as the installed pythonfmu3 ships them with its
    sources (found through its distribution: once an FMI 3.0 FMU has run in a process,
    ``import pythonfmu3`` there finds the copy in the FMU's resources, without them)."""
    from importlib.metadata import distribution

    return Path(distribution("pythonfmu3").locate_file("pythonfmu3/pythonfmu-export/src/fmi"))


def generate_header3(component: Component, model_identifier: str, token: str,
                     python: PythonEnvironment, log_categories: tuple[str, ...]) -> str:
    """The C header ``guard3_model.h``: everything model-specific ``guard3.c`` needs.

    Value reference k is ``arrays.fmi3_variables(component)[k]``; the result is a
    function of the arguments only, so builds are reproducible.
    """
    rows = []
    for k, a in enumerate(fmi3_variables(component)):
        rows.append(f"    /* {k:4d} */ {{{c_string(a.name)}, {_TYPES[a.fmi3_type]}, "
                    f"{_CAUSALITIES[a.causality]}, {a.dimension or 1}}},")
    categories = ", ".join(c_string(c) for c in log_categories)
    lines = [
        f"/* Generated from uvms_cosim.fmi.declarations for {component.name}; do not edit. */",
        f"#define GUARD_MODEL_IDENTIFIER {c_string(model_identifier)}",
        f"#define GUARD_TOKEN {c_string(token)}",
        f"#define GUARD_FORWARD_LIBRARY {c_string(model_identifier + FORWARD_SUFFIX3 + '.so')}",
        *python_defines(python),
        f"#define GUARD_N_VARIABLES {len(rows)}",
        f"#define GUARD_N_LOG_CATEGORIES {len(log_categories)}",
        "",
        "static const guard_variable GUARD_VARIABLES[GUARD_N_VARIABLES] = {",
        *rows,
        "};",
        f"static const char *const GUARD_LOG_CATEGORIES[] = {{{categories}}};",
        "",
    ]
    return "\n".join(lines)


def compile_guard3(header: str, output: Path, python: PythonEnvironment,
                   compiler: str = "gcc") -> None:
    """Compile ``guard3.c`` with the generated header into the shared library ``output``
    (linked to the builder's libpython through an rpath, or to none for a standalone
    FMU's runtime: see ``guard.build.compile_library``).
    """
    sources = {"guard3.c": HERE / "guard3.c",
               **{name: HERE.parent / "guard" / name for name in EMBEDDED_PYTHON},
               **{name: fmi3_header_dir() / name for name in FMI3_HEADERS}}
    compile_library("FMI 3.0 guard", sources, ("guard3_model.h", header), output, python,
                    compiler)


def install(fmu_dir: Path, component: Component, *, standalone: bool = False) -> None:
    """Put the FMI 3.0 guard in front of pythonfmu3's binary in an unzipped FMU.

    ``binaries/x86_64-linux/<model>.so`` (pythonfmu3's) becomes
    ``<model>_pythonfmu3.so`` and the guard takes its name; the binaries of other
    platforms, which no guard covers, are removed. Installing again rebuilds the guard
    and keeps the forwarded library. ``standalone`` compiles it for the runtime bundled
    under ``resources/python`` (see `uvms_cosim.fmi.runtime`) instead of the builder's
    Python, as for the FMI 2.0 guard.

    Raises
    ------
    ValueError
        When modelDescription.xml does not hold the declared variables.
    FileNotFoundError
        When the FMU has no x86_64-linux binary.
    RuntimeError
        When compiling fails or libpython is not shared.
    """
    fmu_dir = Path(fmu_dir)
    root = ET.parse(fmu_dir / "modelDescription.xml").getroot()
    found = [(n.tag, n.get("name"), n.get("causality")) for n in root.find("ModelVariables")]
    declared = [(a.fmi3_type, a.name, a.causality) for a in fmi3_variables(component)]
    if found != declared:
        raise ValueError(f"{component.name}: the declarations do not match the FMU's "
                         f"variables: declared {declared}, modelDescription.xml has {found}")
    identifier = root.find("CoSimulation").get("modelIdentifier")
    categories = tuple(c.get("name") for c in root.iter("Category"))
    binaries = fmu_dir / "binaries" / PLATFORM
    library = binaries / f"{identifier}.so"
    forwarded = binaries / f"{identifier}{FORWARD_SUFFIX3}.so"
    if not forwarded.exists() and not library.exists():
        raise FileNotFoundError(f"{library} does not exist")
    python = PythonEnvironment.bundled() if standalone else PythonEnvironment.current()
    header = generate_header3(component, identifier, root.get("instantiationToken"), python,
                              categories)
    staged = binaries / f".{identifier}.guard.so"
    compile_guard3(header, staged, python)
    if not forwarded.exists():
        os.replace(library, forwarded)
    os.chmod(staged, 0o755)
    os.replace(staged, library)
    for other in (fmu_dir / "binaries").iterdir():
        if other.name != PLATFORM:
            shutil.rmtree(other)
