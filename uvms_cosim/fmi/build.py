"""Build the four FMUs: pythonfmu packs them, then the model description is completed.

For each FMU of ``declarations.COMPONENTS``:

1. stage ``fmus/<Name>/<name>_slave.py`` next to a copy of the part of the
   ``uvms_cosim`` package its slave imports (no master, CLI, plots or build code);
2. build with pythonfmu's ``FmuBuilder.build_FMU``, which embeds pythonfmu itself,
   its binaries and the GUID;
3. unzip, rewrite modelDescription.xml from the declaration table
   (``uvms_cosim.fmi.model_description.finalize``), install the FMI guard layer when
   ``uvms_cosim.fmi.guard`` exists (:func:`install_guard`), and zip again
   deterministically (sorted entries, fixed time stamps), with a record of what the
   FMU was built from (:data:`BUILD_RECORD`, :func:`source_digest`).

``fmi_version=3`` builds the FMI 3.0 variants with pythonfmu3 from the same table:
the slave ``fmus/<Name>/<name>_fmi3_slave.py``, the modelDescription of
``uvms_cosim.fmi.model_description3`` (vectors as arrays), and the FMI 3.0 guard
``uvms_cosim.fmi.guard3`` when it is available.

The FMUs need, at run time, a Python with numpy; not uvms_cosim.
"""

from __future__ import annotations

import ast
import hashlib
import json
import os
import shutil
import subprocess
import sys
import tempfile
import zipfile
import zlib
from collections.abc import Iterable, Mapping
from pathlib import Path

from .declarations import COMPONENTS, Component
from .documentation import write_documentation
from .folders import FMUS_DIR
from .model_description import COSIMULATION_OPTIONS, finalize
from .model_description3 import model_description
from .runtime import PACKED, Runtime

PACKAGE_DIR = Path(__file__).resolve().parents[1]
"""The uvms_cosim package folder whose modules are copied into the FMUs."""

EMBEDDED_PACKAGE = "uvms_cosim_embedded"
"""The folder of the FMU's resources that holds its copy of the package. Not named
``uvms_cosim``: pythonfmu puts the resources folder on the host's ``sys.path``, where a
folder of that name would shadow the installed package for every later import of it,
in the host and in the processes it starts."""

SLAVE_ENTRY = "fmi/slave_base.py"
"""The module of the package that each FMU's slave imports."""

SLAVE_ENTRIES = {2: SLAVE_ENTRY, 3: "fmi/slave3.py"}
"""The module of the package that each FMU's slave imports, by FMI version."""

FMI_VERSIONS = (2, 3)
"""The FMI versions the FMUs are built for; 2 is the default."""

_ZIP_DATE = (1980, 1, 1, 0, 0, 0)


def slave_module(name: str, fmi_version: int = 2) -> Path:
    """The slave module of FMU ``name``: ``fmus/<Name>/<name lower case>_slave.py``
    (``..._fmi3_slave.py`` for FMI 3.0).

    Its file name differs for each FMU because pythonfmu imports the slave module by
    name, and a second FMU with the same module name in one process would silently
    get the first one's class.
    """
    suffix = "_fmi3_slave.py" if fmi_version == 3 else "_slave.py"
    return FMUS_DIR / name / f"{name.lower()}{suffix}"


def embedded_modules(entry: str = SLAVE_ENTRY) -> list[str]:
    """Package-relative paths of the modules an FMU needs, found from its imports.

    Starting from ``entry`` (and ``fmi/embed.py``), follows every relative import
    (``from .x import y``, ``from .. import x``) through the package, and adds the
    ``__init__.py`` of every package on the way. Absolute imports (numpy, pythonfmu,
    the standard library) are the host's or pythonfmu's business.
    """
    needed: set[str] = set()
    todo = [entry, "fmi/embed.py", "__init__.py"]
    while todo:
        rel = todo.pop()
        if rel in needed:
            continue
        path = PACKAGE_DIR / rel
        if not path.is_file():
            raise FileNotFoundError(f"uvms_cosim/{rel} is imported by the FMU slave but missing")
        needed.add(rel)
        package = Path(rel).parent
        for parent in (package, *package.parents):
            todo.append(str(parent / "__init__.py") if str(parent) != "." else "__init__.py")
        todo.extend(_imported_modules(rel))
    return sorted(str(Path(r)) for r in needed)


_IMPORTS: dict[str, tuple[tuple[int, int], list[str]]] = {}
"""The package modules each module imports, with the file's (mtime, size) they were
read at: every command checks its FMUs against the sources (``source_digest``), and
parsing the package once per FMU cost more than half a second."""


def _imported_modules(rel: str) -> list[str]:
    """Package-relative paths of the modules and packages that ``rel`` imports relatively."""
    path = PACKAGE_DIR / rel
    info = path.stat()
    stamp = (info.st_mtime_ns, info.st_size)
    known = _IMPORTS.get(str(path))
    if known is not None and known[0] == stamp:
        return known[1]
    package = Path(rel).parent
    found = []
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
        if not isinstance(node, ast.ImportFrom) or node.level == 0:
            continue
        base = package
        for _ in range(node.level - 1):
            base = base.parent
        parts = node.module.split(".") if node.module else []
        target = base.joinpath(*parts)
        candidates = [target] if parts else []
        candidates += [target / alias.name for alias in node.names]
        for cand in candidates:
            if (PACKAGE_DIR / cand).with_suffix(".py").is_file():
                found.append(str(cand.with_suffix(".py")))
            elif (PACKAGE_DIR / cand / "__init__.py").is_file():
                found.append(str(cand / "__init__.py"))
    _IMPORTS[str(path)] = (stamp, found)
    return found


def _stage(name: str, stage: Path, fmi_version: int = 2) -> Path:
    """Copy the slave and the embedded package into ``stage``; return the slave path."""
    source = slave_module(name, fmi_version)
    if not source.is_file():
        raise FileNotFoundError(f"no FMI {fmi_version}.0 slave module for {name}: {source}")
    script = stage / source.name
    shutil.copy2(source, script)
    for rel in embedded_modules(SLAVE_ENTRIES[fmi_version]):
        target = stage / EMBEDDED_PACKAGE / rel
        target.parent.mkdir(parents=True, exist_ok=True)
        shutil.copy2(PACKAGE_DIR / rel, target)
    return script


def install_guard(fmu_dir: Path, component: Component, guid: str, *,
                  standalone: bool = False) -> bool:
    """Install the compiled FMI guard layer into an unzipped FMU, if it is available.

    The guard (``uvms_cosim.fmi.guard.install``) renames pythonfmu's
    ``binaries/linux64/<model>.so`` and puts its own ``<model>.so`` in its place;
    ``standalone`` compiles it for the runtime bundled in the FMU.

    Returns
    -------
    True if the guard was installed, False if the package ``uvms_cosim.fmi.guard``
    does not exist.
    """
    # A folder without __init__.py (sources only, not built yet) is not a guard; a
    # guard package that fails to import is an error, never a silent unguarded FMU.
    if not (PACKAGE_DIR / "fmi" / "guard" / "__init__.py").is_file():
        return False
    try:
        from . import guard
    except ImportError as err:
        if err.name != f"{__package__}.guard":
            raise
        return False
    guard.install(fmu_dir, component, guid, standalone=standalone)
    return True


def _packed_files(folder: Path) -> list[Path]:
    """The files of an unzipped FMU that go into its archive, sorted."""
    return sorted(p for p in folder.rglob("*")
                  if p.is_file() and "__pycache__" not in p.relative_to(folder).parts)


def _zip_dir(folder: Path, target: Path) -> None:
    """Zip ``folder`` into ``target`` byte for byte reproducibly."""
    files = _packed_files(folder)
    # One part file per process: commands that rebuild a stale FMU at the same time
    # must not write into each other's file; the last complete one wins.
    tmp = target.with_name(f".{target.name}.{os.getpid()}.part")
    try:
        with zipfile.ZipFile(tmp, "w", compression=zipfile.ZIP_DEFLATED) as zf:
            for path in files:
                info = zipfile.ZipInfo(path.relative_to(folder).as_posix(), date_time=_ZIP_DATE)
                # The packed runtime is deflated inside: stored, a host unzipping the FMU
                # copies it instead of inflating it again for nothing.
                stored = info.filename == f"resources/{PACKED}"
                info.compress_type = zipfile.ZIP_STORED if stored else zipfile.ZIP_DEFLATED
                mode = 0o755 if path.suffix in (".so", ".dll", ".dylib") else 0o644
                info.external_attr = (0o100000 | mode) << 16
                zf.writestr(info, path.read_bytes())
        tmp.replace(target)
    except BaseException:  # failed or interrupted: no part file left in the folder
        tmp.unlink(missing_ok=True)
        raise


def _forget_staged_modules(slave: str, before_modules: set[str], before_path: list[str]
                           ) -> None:
    # pythonfmu's builder imports the staged slave (and through it the staged package
    # copy) into this process and leaves the staging folder on sys.path. A later load
    # of the FMU in this process would reuse those modules instead of the FMU's own.
    for name in set(sys.modules) - before_modules:
        if name == slave or name.startswith("_uvms_cosim_"):
            del sys.modules[name]
    sys.path[:] = before_path


def build_fmu(name: str, out_dir: Path = Path("build/fmus"), *, guard: bool = True,
              runtime: Runtime | None = None, fmi_version: int = 2) -> Path:
    """Build FMU ``name`` into ``out_dir`` and return the path of ``<name>.fmu``.

    ``guard=False`` leaves pythonfmu's binary unwrapped even when the FMI guard layer
    is available (to tell a problem of the guard from one of the slave). With a
    ``runtime``, the FMU is standalone: it carries that Python runtime and its guard
    starts it (see `uvms_cosim.fmi.runtime`). ``fmi_version=3`` builds the FMI 3.0
    variant (see the module's docstring).

    Raises
    ------
    KeyError
        For a name that is not in ``declarations.COMPONENTS``.
    ValueError
        For a standalone FMU without the guard, which is what starts its runtime, or
        with a runtime traced for another FMI version, or an FMI version other than 2
        and 3.
    """
    if fmi_version not in FMI_VERSIONS:
        raise ValueError(f"FMI version {fmi_version!r}: expected 2 or 3")
    if runtime is not None and not guard:
        raise ValueError(f"{name}: a standalone FMU needs the FMI guard")
    if runtime is not None and runtime.fmi_version != fmi_version:
        raise ValueError(f"{name}: the runtime is traced for FMI {runtime.fmi_version}.0, "
                         f"the FMU is built for FMI {fmi_version}.0")
    if fmi_version == 3:
        return _build_fmu3(name, Path(out_dir), guard=guard, runtime=runtime)
    from pythonfmu import FmuBuilder  # imported here: the FMUs never need the builder

    component = COMPONENTS[name]
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    before_modules, before_path = set(sys.modules), list(sys.path)
    with tempfile.TemporaryDirectory(prefix=f"uvms_{name}_") as tmp:
        tmp = Path(tmp)
        stage = tmp / "stage"
        stage.mkdir()
        script = _stage(name, stage)
        try:
            built = FmuBuilder.build_FMU(
                script, dest=tmp / f"{name}.fmu", project_files=[stage / EMBEDDED_PACKAGE],
                **{k: v == "true" for k, v in COSIMULATION_OPTIONS.items()
                   if k not in ("canNotUseMemoryManagementFunctions",
                                "providesDirectionalDerivative")},
            )
        finally:
            _forget_staged_modules(script.stem, before_modules, before_path)
        unzipped = tmp / "fmu"
        with zipfile.ZipFile(built) as zf:
            zf.extractall(unzipped)
        md_path = unzipped / "modelDescription.xml"
        xml = finalize(md_path.read_bytes(), component)
        md_path.write_bytes(xml)
        guid = _guid(xml)
        # The FMI guard hook: the only place where the unzipped FMU is modified after
        # the model description is final and before it is zipped again.
        guarded = guard and install_guard(unzipped, component, guid,
                                          standalone=runtime is not None)
        return _complete(unzipped, name, out_dir, guarded, runtime, 2)


def _build_fmu3(name: str, out_dir: Path, *, guard: bool, runtime: Runtime | None) -> Path:
    """The FMI 3.0 part of :func:`build_fmu`."""
    from pythonfmu3 import FmuBuilder  # imported here: the FMUs never need the builder

    component = COMPONENTS[name]
    out_dir.mkdir(parents=True, exist_ok=True)
    before_modules, before_path = set(sys.modules), list(sys.path)
    with tempfile.TemporaryDirectory(prefix=f"uvms_{name}_fmi3_") as tmp:
        tmp = Path(tmp)
        stage = tmp / "stage"
        stage.mkdir()
        script = _stage(name, stage, 3)
        try:
            built = FmuBuilder.build_FMU(script, dest=tmp / "built",
                                         project_files=[stage / EMBEDDED_PACKAGE])
        finally:
            _forget_staged_modules(script.stem, before_modules, before_path)
        unzipped = tmp / "fmu"
        with zipfile.ZipFile(built) as zf:
            zf.extractall(unzipped)
        md_path = unzipped / "modelDescription.xml"
        md_path.write_bytes(model_description(component, md_path.read_bytes()))
        guarded = guard and install_guard3(unzipped, component,
                                           standalone=runtime is not None)
        return _complete(unzipped, name, out_dir, guarded, runtime, 3)


def _complete(unzipped: Path, name: str, out_dir: Path, guarded: bool,
              runtime: Runtime | None, fmi_version: int) -> Path:
    """The last steps of both builds, on the unzipped FMU with its final model
    description and guard: the runtime, the documentation, the build record, the zip
    into ``out_dir``; returns the FMU's path."""
    if runtime is not None:
        runtime.install(unzipped)
    write_documentation(unzipped, name, standalone=runtime is not None,
                        fmi_version=fmi_version)
    options: dict[str, object] = {"guard": guarded}
    if fmi_version == 3:
        options["fmi_version"] = 3
    if runtime is not None:
        options["standalone"] = True
    _write_record(unzipped, name, options)
    target = out_dir / f"{name}.fmu"
    _zip_dir(unzipped, target)
    return target


def install_guard3(fmu_dir: Path, component: Component, *, standalone: bool = False
                   ) -> bool:
    """Install the compiled FMI 3.0 guard into an unzipped FMI 3.0 FMU, if available
    (``standalone``: compiled for the runtime bundled in the FMU).

    Returns
    -------
    True if the guard was installed, False if ``uvms_cosim.fmi.guard3`` does not exist.
    """
    if not (PACKAGE_DIR / "fmi" / "guard3" / "__init__.py").is_file():
        return False
    from . import guard3

    guard3.install(fmu_dir, component, standalone=standalone)
    return True


def _guid(xml: bytes) -> str:
    import xml.etree.ElementTree as ET

    return ET.fromstring(xml).get("guid")


def buildable(fmi_version: int = 2) -> list[str]:
    """The FMUs that can be built for ``fmi_version``: those with a slave module for it."""
    return [n for n in COMPONENTS if slave_module(n, fmi_version).is_file()]


def build_fmus(out_dir: Path = Path("build/fmus"), names: Iterable[str] | None = None,
               *, guard: bool = True, standalone: bool = False,
               fmi_version: int = 2) -> list[Path]:
    """Build the FMUs ``names`` (default: all four) into ``out_dir``.

    Parameters
    ----------
    out_dir : destination folder, created if missing.
    names : model names from ``declarations.COMPONENTS``; None builds every FMU (for
        FMI 3.0: every FMU that has an FMI 3.0 slave module).
    guard : install the FMI guard layer when it is available (see :func:`build_fmu`).
    standalone : give each FMU its own Python runtime (see :func:`build_fmu`).
    fmi_version : 2 or 3 (see :func:`build_fmu`).

    Returns
    -------
    The paths of the built ``<Name>.fmu`` files, in the order of ``names``.
    """
    if fmi_version not in FMI_VERSIONS:
        raise ValueError(f"FMI version {fmi_version!r}: expected 2 or 3")
    selected = buildable(fmi_version) if names is None else list(names)
    unknown = [n for n in selected if n not in COMPONENTS]
    if unknown:
        raise KeyError(f"unknown FMU(s) {unknown}; known: {list(COMPONENTS)}")
    if not _builder_has_binaries(fmi_version):
        return _build_in_subprocess(Path(out_dir), selected, guard, standalone, fmi_version)
    bundled = None
    if standalone:  # one runtime for all, traced together, each module compiled once
        bundled = Runtime(fmi_version=fmi_version)
        with tempfile.TemporaryDirectory(prefix="uvms_trace_") as tmp:
            slaves = [_stage(name, Path(tmp), fmi_version).stem for name in COMPONENTS
                      if slave_module(name, fmi_version).is_file()]
            bundled.trace(Path(tmp), slaves)
    return [build_fmu(name, out_dir, guard=guard, runtime=bundled, fmi_version=fmi_version)
            for name in selected]


def _builder_has_binaries(fmi_version: int = 2) -> bool:
    """False when ``pythonfmu`` in this process is a copy embedded in a loaded FMU.

    Each FMU ships pythonfmu's Python files (without its binaries) in its resources
    folder, which pythonfmu puts first on sys.path when the FMU is instantiated. A
    process that loaded one of our FMUs before importing pythonfmu itself therefore
    imports that copy, which cannot build FMUs.
    """
    if fmi_version == 3:
        from pythonfmu3 import FmuBuilder as FmuBuilder3

        return FmuBuilder3.has_binary()
    from pythonfmu import FmuBuilder

    return FmuBuilder.has_binary()


def _build_in_subprocess(out_dir: Path, names: list[str], guard: bool,
                         standalone: bool = False, fmi_version: int = 2) -> list[Path]:
    """Run :func:`build_fmus` in a fresh interpreter, where the installed pythonfmu loads."""
    code = (
        "import sys; from pathlib import Path; from uvms_cosim.fmi.build import build_fmus; "
        "build_fmus(Path(sys.argv[1]), sys.argv[4:], guard=sys.argv[2] != 'no-guard', "
        "standalone=sys.argv[2] == 'standalone', fmi_version=int(sys.argv[3]))"
    )
    mode = "standalone" if standalone else "guard" if guard else "no-guard"
    args = [sys.executable, "-c", code, str(out_dir), mode, str(fmi_version), *names]
    done = subprocess.run(args, capture_output=True, text=True)
    if done.returncode != 0:
        raise RuntimeError(f"building {names} failed:\n{done.stderr.strip()}")
    return [out_dir / f"{name}.fmu" for name in names]


# --------------------------------------------------------------------------- build digest
BUILD_RECORD = "resources/uvms_cosim_build.json"
"""The file inside each built FMU that records what it was built from."""

GENERATOR_SOURCES = ("fmi/build.py", "fmi/model_description.py", "fmi/documentation.py",
                     "fmi/readme.py")
"""Modules that shape an FMU without being embedded in it."""

GENERATOR_SOURCES3 = ("fmi/model_description3.py",)
"""Modules that shape an FMI 3.0 FMU, in addition to :data:`GENERATOR_SOURCES`."""


def _environment(fmi_version: int = 2) -> dict[str, object]:
    """The builder's Python, which the FMU's compiled layer links and points at."""
    import sysconfig
    from importlib.metadata import version

    paths = sysconfig.get_paths()
    return {"python": sys.version, "prefix": sys.base_prefix,
            "site": sorted({paths["purelib"], paths["platlib"]}),
            **({"pythonfmu3": version("pythonfmu3")} if fmi_version == 3 else
               {"pythonfmu": version("pythonfmu")})}


def source_digest(name: str, options: Mapping[str, object]) -> str | None:
    """SHA-256 of everything FMU ``name`` built with ``options`` embeds or depends on.

    The slave module, the embedded package modules, the declaration table, the
    modules that generate the FMU, the guard's sources (when ``options["guard"]``),
    the build options and the builder's Python. None when this installation has no
    slave module for ``name`` (it cannot build the FMU, so nothing can be stale).
    """
    fmi_version = options.get("fmi_version", 2)
    if fmi_version not in FMI_VERSIONS:
        return None
    slave = slave_module(name, fmi_version)
    if not slave.is_file():
        return None
    digest = hashlib.sha256()

    def add(label: str, data: bytes) -> None:
        digest.update(f"{label}\0{len(data)}\0".encode())
        digest.update(data)

    add("name", name.encode())
    add("options", json.dumps(dict(options), sort_keys=True).encode())
    add("environment", json.dumps(_environment(fmi_version), sort_keys=True).encode())
    add("declarations", repr(COMPONENTS[name]).encode())
    add(f"fmus/{name}/{slave.name}", slave.read_bytes())
    generators = GENERATOR_SOURCES + (GENERATOR_SOURCES3 if fmi_version == 3 else ())
    for rel in sorted({*embedded_modules(SLAVE_ENTRIES[fmi_version]), *generators}):
        add(f"uvms_cosim/{rel}", (PACKAGE_DIR / rel).read_bytes())
    if options.get("standalone"):
        add("uvms_cosim/fmi/runtime.py", (PACKAGE_DIR / "fmi" / "runtime.py").read_bytes())
    if options.get("guard"):
        for path in guard_sources(fmi_version):
            add(path.relative_to(PACKAGE_DIR / "fmi").as_posix(), path.read_bytes())
    return digest.hexdigest()


def guard_sources(fmi_version: int = 2) -> list[Path]:
    """The files the guard of an FMI ``fmi_version`` FMU is generated and compiled from:
    ``fmi/guard/`` for FMI 2.0; ``fmi/guard3/`` and the parts of ``fmi/guard/`` it
    uses (the interpreter start-up and the Python environment) for FMI 3.0."""
    def sources(folder: Path) -> list[Path]:
        return sorted(p for p in folder.glob("*") if p.suffix in (".py", ".c", ".h"))

    guard = PACKAGE_DIR / "fmi" / "guard"
    if fmi_version == 2:
        return sources(guard)
    shared = [guard / name for name in ("__init__.py", "build.py", "embedded_python.c",
                                         "embedded_python.h", "unpack.c", "unpack.h")]
    return sources(PACKAGE_DIR / "fmi" / "guard3") + shared


def recorded_build(fmu: str | Path) -> dict | None:
    """The build record of a built FMU file, or None if it has none (or is unreadable)."""
    try:
        with zipfile.ZipFile(fmu) as zf:
            data = json.loads(zf.read(BUILD_RECORD).decode("utf-8"))
    except (OSError, KeyError, ValueError, zipfile.BadZipFile):
        return None
    return data if isinstance(data, dict) and isinstance(data.get("options"), dict) else None


def content_digest(members: Iterable[tuple[str, int, int]]) -> str:
    """The digest of an FMU's members (archive name, CRC-32, size), its build record
    aside: what the record's ``content`` holds, so that an FMU changed after its build
    (by hand, by another tool) is told from the tool's own. The CRCs are those of the
    archive's directory: checking needs no member inflated."""
    digest = hashlib.sha256()
    for name, crc, size in sorted(m for m in members if m[0] != BUILD_RECORD):
        digest.update(f"{name}\0{crc}\0{size}\0".encode())
    return digest.hexdigest()


def changed_since_built(fmu: str | Path, record: dict | None = None) -> bool:
    """Whether the FMU file ``fmu`` differs from what its build record (``record``, when
    the caller has read it already) says was built (False for an FMU without a record
    or whose record predates the ``content`` digest)."""
    if record is None:
        record = recorded_build(fmu)
    if record is None or "content" not in record:
        return False
    with zipfile.ZipFile(fmu) as zf:
        members = [(i.filename, i.CRC, i.file_size) for i in zf.infolist() if not i.is_dir()]
    return content_digest(members) != record["content"]


def _write_record(unzipped: Path, name: str, options: Mapping[str, object]) -> None:
    content = content_digest(
        (p.relative_to(unzipped).as_posix(), zlib.crc32(data), len(data))
        for p in _packed_files(unzipped) for data in (p.read_bytes(),))
    record = {"model": name, "options": dict(options),
              "digest": source_digest(name, options), "content": content}
    path = unzipped / BUILD_RECORD
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(record, indent=2, sort_keys=True) + "\n", encoding="utf-8")
