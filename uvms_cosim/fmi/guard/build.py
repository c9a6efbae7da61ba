"""Generate the guard's variable tables and compile it into an unzipped FMU."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import sysconfig
import tempfile
import xml.etree.ElementTree as ET
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path

from ..declarations import Component

HERE = Path(__file__).parent
SOURCES = ("guard.c", "fmi2_abi.h", "embedded_python.c", "embedded_python.h", "unpack.c",
           "unpack.h")
FORWARD_SUFFIX = "_pythonfmu"
"""pythonfmu's library is kept as ``binaries/linux64/<model>_pythonfmu.so``."""

PYTHON_VERSION = f"{sys.version_info.major}.{sys.version_info.minor}"
"""The Python version pythonfmu's binary and the guard are built for."""

CFLAGS = ("-std=gnu11", "-O2", "-fPIC", "-shared", "-fvisibility=hidden",
          "-Wall", "-Wextra", "-Werror")

_TYPES = {"Real": "GUARD_REAL", "Integer": "GUARD_INTEGER", "Boolean": "GUARD_BOOLEAN",
          "String": "GUARD_STRING"}
_CAUSALITIES = {"parameter": "GUARD_PARAMETER", "input": "GUARD_INPUT",
                "output": "GUARD_OUTPUT"}
_VARIABILITIES = {"fixed": "GUARD_FIXED", "tunable": "GUARD_TUNABLE"}


@dataclass(frozen=True)
class PythonEnvironment:
    """The Python the FMU starts when its host runs none (``embedded_python.c``).

    Attributes
    ----------
    home : the interpreter's home (sys.prefix): absolute, or for a standalone FMU
        relative to its resources folder.
    path : absolute module search path entries after the home's (numpy's site-packages).
    libpython : the shared libpython: absolute, or relative to the home when standalone.
    soname : its SONAME.
    home_paths : the module search path entries inside the home, in order.
    stdlib_probe : a file inside the home that only a complete standard library has,
        checked before the interpreter is started.
    standalone : True when the runtime is the FMU's own (then the guard does not link
        libpython: it loads the bundled one by path).
    preload : inside the home, the list of modules imported when the interpreter
        starts, or "".
    packed : beside the home, the archive the home is unpacked from when the
        interpreter is started from it and the home does not exist yet, or "".
    """

    home: str
    path: tuple[str, ...]
    libpython: Path
    soname: str
    home_paths: tuple[str, ...]
    stdlib_probe: str
    standalone: bool = False
    preload: str = ""
    packed: str = ""

    @classmethod
    def current(cls) -> PythonEnvironment:
        """Describe the running (builder's) interpreter.

        Raises
        ------
        RuntimeError
            When the interpreter has no shared libpython (built without --enable-shared).
        """
        libdir = Path(sysconfig.get_config_var("LIBDIR") or "")
        soname = sysconfig.get_config_var("INSTSONAME") or ""
        ldlibrary = sysconfig.get_config_var("LDLIBRARY") or ""
        libpython = libdir / soname
        if ".so" not in soname or not libpython.is_file():
            raise RuntimeError(
                f"the FMI guard needs a shared libpython, but {libdir} holds {ldlibrary!r}: "
                "use a Python built with --enable-shared")
        paths = sysconfig.get_paths()
        site = tuple(dict.fromkeys(paths[k] for k in ("purelib", "platlib")))
        home = Path(sys.base_prefix)

        def inside(path: str | None) -> str:
            return Path(path or "").relative_to(home).as_posix()

        stdlib = inside(paths["stdlib"])
        version = f"{sys.version_info.major}{sys.version_info.minor}"
        home_paths = (f"{Path(stdlib).parent.as_posix()}/python{version}.zip", stdlib,
                      inside(sysconfig.get_config_var("DESTSHARED")))
        return cls(str(home), site, libpython, soname, home_paths,
                   f"{stdlib}/encodings/__init__.py")

    @classmethod
    def bundled(cls) -> PythonEnvironment:
        """The runtime a standalone FMU carries (see `uvms_cosim.fmi.runtime`)."""
        from .. import runtime

        current = cls.current()
        return cls(runtime.RUNTIME_DIR, (), Path(current.soname), current.soname,
                   runtime.HOME_PATHS, runtime.STDLIB_ZIP, standalone=True,
                   preload=runtime.PRELOAD, packed=runtime.PACKED)


def c_string(text: str) -> str:
    """A C string literal for any text (octal escapes, so no digit can follow one)."""
    out = []
    for byte in text.encode("utf-8"):
        ch = chr(byte)
        if ch in '"\\' or not 32 <= byte < 127 or ch == "?":
            out.append(f"\\{byte:03o}")
        else:
            out.append(ch)
    return '"' + "".join(out) + '"'


@dataclass(frozen=True)
class _ModelDescription:
    model_identifier: str
    guid: str
    can_get_and_set_state: bool
    can_serialize_state: bool
    log_categories: tuple[str, ...]
    variables: tuple[tuple[str, int, str, str], ...]  # name, value reference, type, causality


def _read_model_description(path: Path) -> _ModelDescription:
    root = ET.parse(path).getroot()
    cs = root.find("CoSimulation")
    if cs is None:
        raise ValueError(f"{path}: no CoSimulation element")
    variables = []
    for sv in root.iter("ScalarVariable"):
        kind = next(child.tag for child in sv if child.tag in _TYPES)
        variables.append((sv.get("name"), int(sv.get("valueReference")), kind,
                          sv.get("causality", "local")))
    return _ModelDescription(
        model_identifier=cs.get("modelIdentifier"),
        guid=root.get("guid"),
        can_get_and_set_state=cs.get("canGetAndSetFMUstate") == "true",
        can_serialize_state=cs.get("canSerializeFMUstate") == "true",
        log_categories=tuple(c.get("name") for c in root.iter("Category")),
        variables=tuple(variables),
    )


def _check_matches(component: Component, md: _ModelDescription) -> None:
    """The guard's tables come from the declarations; the binary behind them follows
    modelDescription.xml. Refuse to build when the two disagree on any variable."""
    declared = [(v.name, k, v.type, v.causality) for k, v in enumerate(component.variables)]
    problems = [f"declared {d}, modelDescription.xml has {m}"
                for d, m in zip(declared, md.variables) if d != m]
    if len(declared) != len(md.variables):
        problems.append(f"{len(declared)} declared variables, {len(md.variables)} in "
                        "modelDescription.xml")
    if problems:
        raise ValueError(f"{component.name}: the declarations do not match the FMU "
                         "(name, value reference, type, causality):\n  "
                         + "\n  ".join(problems))


def generate_header(component: Component, model_identifier: str, guid: str,
                    python: PythonEnvironment, *, log_categories: tuple[str, ...] = (),
                    can_get_and_set_state: bool = False,
                    can_serialize_state: bool = False) -> str:
    """The C header ``guard_model.h`` with everything model-specific the guard needs.

    Parameters
    ----------
    component : the declarations; value reference k is ``component.variables[k]``.
    model_identifier : the FMU's modelIdentifier (names the forwarded library).
    guid : the GUID ``fmi2Instantiate`` must receive.
    python : the interpreter to start in hosts without Python.
    log_categories : the LogCategories of modelDescription.xml.
    can_get_and_set_state, can_serialize_state : the FMU-state capability flags.

    Returns
    -------
    str
        C source; a function of its arguments only, so builds are reproducible.
    """
    rows = []
    for k, v in enumerate(component.variables):
        causality = _CAUSALITIES.get(v.causality, "GUARD_OTHER")
        variability = _VARIABILITIES.get(v.variability, "GUARD_CHANGING")
        rows.append(f"    /* {k:4d} */ {{{c_string(v.name)}, {_TYPES[v.type]}, {causality}, "
                    f"{variability}}},")
    categories = ", ".join(c_string(c) for c in log_categories) or "NULL"
    lines = [
        f"/* Generated from uvms_cosim.fmi.declarations for {component.name}; do not edit. */",
        f"#define GUARD_MODEL_IDENTIFIER {c_string(model_identifier)}",
        f"#define GUARD_GUID {c_string(guid)}",
        f"#define GUARD_FORWARD_LIBRARY {c_string(model_identifier + FORWARD_SUFFIX + '.so')}",
        *python_defines(python),
        f"#define GUARD_CAN_GET_AND_SET_FMU_STATE {int(can_get_and_set_state)}",
        f"#define GUARD_CAN_SERIALIZE_FMU_STATE {int(can_serialize_state)}",
        f"#define GUARD_N_VARIABLES {len(component.variables)}",
        f"#define GUARD_N_LOG_CATEGORIES {len(log_categories)}",
        "",
        "static const guard_variable GUARD_VARIABLES[GUARD_N_VARIABLES] = {",
        *rows,
        "};",
        f"static const char *const GUARD_LOG_CATEGORIES[] = {{{categories}}};",
        "",
    ]
    return "\n".join(lines)


def python_defines(python: PythonEnvironment) -> list[str]:
    """The lines of a generated guard header that say where the interpreter is (the
    same for the FMI 2.0 and the FMI 3.0 guard)."""
    return [
        f"#define GUARD_PYTHON_VERSION {c_string(PYTHON_VERSION)}",
        f"#define GUARD_PYTHONHOME {c_string(python.home)}",
        f"#define GUARD_PYTHONPATH {c_string(os.pathsep.join(python.path))}",
        f"#define GUARD_LIBPYTHON_PATH {c_string(str(python.libpython))}",
        f"#define GUARD_HOME_PATHS {', '.join(c_string(p) for p in python.home_paths)}",
        f"#define GUARD_STDLIB_PROBE {c_string(python.stdlib_probe)}",
        f"#define GUARD_STANDALONE {int(python.standalone)}",
        f"#define GUARD_PRELOAD {c_string(python.preload)}",
        f"#define GUARD_PACKED {c_string(python.packed)}",
    ]


def compile_library(what: str, sources: Mapping[str, Path], header: tuple[str, str],
                    output: Path, python: PythonEnvironment, compiler: str = "gcc") -> None:
    """Compile a guard into the shared library ``output``.

    Parameters
    ----------
    what : the guard's name in messages ("FMI guard", "FMI 3.0 guard").
    sources : file name -> file to copy in; the ``.c`` files are compiled, in order.
    header : (file name, text) of the generated header.
    python : the interpreter; a library for the builder's Python depends on its
        libpython through an rpath, a standalone one on no libpython.
    compiler : the C compiler to run.

    Raises
    ------
    RuntimeError
        When the compiler is missing or fails (its output is in the message).
    """
    if shutil.which(compiler) is None:
        raise RuntimeError(f"the {what} needs a C compiler, and {compiler!r} is not found")
    with tempfile.TemporaryDirectory(prefix="fmi_guard_") as tmp:
        work = Path(tmp)
        for name, source in sources.items():
            shutil.copyfile(source, work / name)
        (work / header[0]).write_text(header[1], encoding="utf-8")
        # Relative names and a fixed working directory keep the temporary folder's
        # random name out of the binary.
        include = sysconfig.get_paths()["include"]
        command = [compiler, *CFLAGS, "-I.", f"-I{include}",
                   *(name for name in sources if name.endswith(".c")), "-o", "guard.so",
                   "-Wl,-z,defs", "-Wl,--build-id=sha1", "-ldl", "-lpthread", "-lm"]
        if not python.standalone:
            # Linked by name although only reached through dlsym, so that the loader
            # finds the builder's libpython as this library's dependency.
            command += ["-Wl,--no-as-needed", str(python.libpython),
                        f"-Wl,-rpath,{python.libpython.parent}"]
        done = subprocess.run(command, cwd=work, capture_output=True, text=True,
                              env={**os.environ, "LC_ALL": "C"})
        if done.returncode != 0 or done.stderr.strip():
            raise RuntimeError(f"compiling the {what} failed:\n{' '.join(command)}\n"
                               f"{done.stdout}{done.stderr}")
        shutil.copyfile(work / "guard.so", output)


def compile_guard(header: str, output: Path, python: PythonEnvironment,
                  compiler: str = "gcc") -> None:
    """Compile ``guard.c`` with the generated header into the shared library ``output``
    (see `compile_library`; ``header`` is the text of ``guard_model.h``, see
    `generate_header`)."""
    compile_library("FMI guard", {name: HERE / name for name in SOURCES},
                    ("guard_model.h", header), output, python, compiler)


def install(fmu_dir: Path, component: Component, guid: str, *,
            standalone: bool = False) -> None:
    """Put the FMI guard in front of pythonfmu's binary in an unzipped FMU.

    ``binaries/linux64/<model>.so`` (pythonfmu's) becomes ``<model>_pythonfmu.so``, and
    the guard, compiled for `component`, takes its name. The binaries of other
    platforms (pythonfmu's win64 one, which no guard covers and nothing tests) are
    removed. Installing again rebuilds the guard and keeps the forwarded library. The
    result depends only on the arguments, the installed package and the building
    interpreter.

    Parameters
    ----------
    fmu_dir : folder of an FMU built by pythonfmu, unzipped.
    component : the FMU's declarations, in value-reference order.
    guid : the GUID pythonfmu wrote into modelDescription.xml.
    standalone : compile for the runtime bundled under ``resources/python`` (see
        `uvms_cosim.fmi.runtime`, which puts it there) instead of the builder's Python.

    Raises
    ------
    ValueError
        When `guid` or `component` disagree with modelDescription.xml.
    FileNotFoundError
        When the FMU has no linux64 binary.
    RuntimeError
        When compiling fails or libpython is not shared.
    """
    fmu_dir = Path(fmu_dir)
    md = _read_model_description(fmu_dir / "modelDescription.xml")
    if md.guid != guid:
        raise ValueError(f"{fmu_dir}: guid {guid!r} is not the GUID {md.guid!r} of "
                         "modelDescription.xml")
    _check_matches(component, md)
    binaries = fmu_dir / "binaries" / "linux64"
    library = binaries / f"{md.model_identifier}.so"
    forwarded = binaries / f"{md.model_identifier}{FORWARD_SUFFIX}.so"
    if not forwarded.exists() and not library.exists():
        raise FileNotFoundError(f"{library} does not exist")
    python = PythonEnvironment.bundled() if standalone else PythonEnvironment.current()
    header = generate_header(component, md.model_identifier, guid, python,
                             log_categories=md.log_categories,
                             can_get_and_set_state=md.can_get_and_set_state,
                             can_serialize_state=md.can_serialize_state)
    staged = binaries / f".{md.model_identifier}.guard.so"
    compile_guard(header, staged, python)
    if not forwarded.exists():
        os.replace(library, forwarded)
    os.chmod(staged, 0o755)
    os.replace(staged, library)
    for other in (fmu_dir / "binaries").iterdir():
        if other.name != "linux64":
            shutil.rmtree(other)
