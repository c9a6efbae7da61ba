"""The Python runtime a standalone FMU carries, as ``resources/python-runtime.zip``.

A standalone FMU runs where no Python is installed: its FMI guard unpacks that archive
into ``resources/python/``, loads the bundled ``libpython`` and starts it with that
folder as its home (see ``guard/embedded_python.c``). The archive is stored in the FMU
without compression (its members are deflated inside it), so a host unzipping the FMU
only copies it; it is inflated only where the FMU starts its own interpreter, not
where the host's Python of the same version runs the FMU. The folder holds

``libpython3.11.so.1.0``
    the builder's shared libpython, stripped;
``python311.zip``
    the standard-library modules the FMU's Python code imports, as ``.pyc`` in an
    uncompressed zip (a compressed one would need zlib before zipimport could read it);
``lib-dynload/``
    the standard library's extension modules among them;
``site-packages/``
    numpy (its Python files as ``.pyc``, without tests and build-time parts) and the
    shared libraries its wheel bundles.
``preload.txt``
    the names of those modules, which the guard imports as the interpreter starts.

What the code imports is found by running it: a child interpreter, as isolated as the
embedded one, loads the FMUs' slave classes, takes an instance of each through the
calls pythonfmu (FMI 2.0) or pythonfmu3 (FMI 3.0) makes (including FMU state and an
exception report), and lists the modules it ended up with. Every FMU of one build
gets the runtime of all of them: in one process the FMUs share the interpreter the
first one started.

The licences of what is bundled go to ``documentation/licenses/``.
"""

from __future__ import annotations

import importlib.util
import json
import marshal
import shutil
import subprocess
import sys
import sysconfig
import zipfile
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

RUNTIME_DIR = "python"
"""The runtime's folder inside ``resources/``: the embedded interpreter's home."""
PACKED = "python-runtime.zip"
"""The archive of that folder inside ``resources/``, which the FMU carries instead."""

VERSION = f"{sys.version_info.major}.{sys.version_info.minor}"
STDLIB_ZIP = f"python{sys.version_info.major}{sys.version_info.minor}.zip"
LIB_DYNLOAD = "lib-dynload"
SITE_PACKAGES = "site-packages"
HOME_PATHS = (STDLIB_ZIP, LIB_DYNLOAD, SITE_PACKAGES)
"""The embedded interpreter's module search path, relative to its home."""
PRELOAD = "preload.txt"
"""The bundled modules the FMUs import, one a line: imported as the interpreter starts,
so that FMUs sharing it never need the files of the FMU that started it."""

_ZIP_DATE = (1980, 1, 1, 0, 0, 0)
_NUMPY_LEFT_OUT = ("numpy/f2py", "numpy/_pyinstaller", "numpy/_core/include",
                   "numpy/_core/lib", "numpy/doc")
"""Build-time and packaging parts of numpy that the FMUs never import."""
_STARTUP = ("encodings", "encodings.aliases", "encodings.utf_8", "encodings.latin_1",
            "encodings.ascii")
"""Loaded by the interpreter before any code of the FMU runs."""
_FALLBACKS = ("_md5", "_sha1", "_sha256")
"""hashlib's own digests, used where the target has no OpenSSL for ``_hashlib``."""

_TRACE = r"""
import importlib, json, sys, traceback
fmi_version, site, resources, names = sys.argv[1], sys.argv[2], sys.argv[3], sys.argv[4:]
sys.path.insert(0, resources)
sys.path.append(site)
if fmi_version == "3":
    from pythonfmu3 import Fmi3Slave as Slave
    from pythonfmu3.enums import Fmi3Causality as Causality
    setup = (0.0,)
else:
    from pythonfmu import Fmi2Slave as Slave
    from pythonfmu.enums import Fmi2Causality as Causality
    setup = (0.0, 1.0, None)
for name in names:
    module = importlib.import_module(name)
    cls = next(v for v in vars(module).values()
               if isinstance(v, type) and issubclass(v, Slave) and v.__module__ == name)
    slave = cls(instance_name="trace", resources=resources, logger=0, visible=0)
    slave._get_log_queue()
    by_type = {}  # real, integer, boolean (FMI 2.0); float64, int32, boolean (3.0)
    for vr, var in slave.vars.items():
        by_type.setdefault(type(var).__name__.lower(), []).append((vr, var))
    slave.setup_experiment(*setup)
    slave.enter_initialization_mode()
    for kind, variables in by_type.items():
        getattr(slave, "get_" + kind)([vr for vr, _ in variables])
        inputs = [vr for vr, var in variables if var.causality == Causality.input]
        if inputs:
            getattr(slave, "set_" + kind)(inputs, getattr(slave, "get_" + kind)(inputs))
    slave.exit_initialization_mode()
    for k in range(3):
        slave.do_step(k * 1e-3, 1e-3)
    for kind, variables in by_type.items():
        getattr(slave, "get_" + kind)([vr for vr, _ in variables])
    state = slave._get_fmu_state()
    slave._set_fmu_state(cls._fmu_state_from_bytes(cls._fmu_state_to_bytes(state)))
    slave.terminate()
try:
    raise ValueError("traced")
except ValueError:
    traceback.format_exc()
found = {}
for name, mod in sorted(sys.modules.items()):
    origin = getattr(getattr(mod, "__spec__", None), "origin", None)
    found[name] = origin if origin and origin.startswith("/") else None
print(json.dumps(found))
"""
"""Runs the slave classes through the calls pythonfmu (FMI 2.0) or pythonfmu3 (FMI 3.0)
makes: both name their value accessors after the variable types (``get_real``,
``get_float64`` ...), so one script covers both; an FMI 3.0 array is one variable of
several values."""


def traced_modules(resources: Path, slaves: Sequence[str], site: Path,
                   fmi_version: int = 2) -> dict[str, str | None]:
    """{module name: file it was loaded from, or None} after running the slave modules
    ``slaves`` of the folder ``resources`` (laid out as an FMU's resources folder) with
    numpy from ``site``, through the calls of pythonfmu (``fmi_version`` 2) or
    pythonfmu3 (3).

    Raises
    ------
    RuntimeError
        When the Python code fails in the child interpreter (its output is in the
        message).
    """
    done = subprocess.run([sys.executable, "-I", "-S", "-c", _TRACE, str(fmi_version),
                           str(site), str(resources), *slaves],
                          capture_output=True, text=True, timeout=300)
    if done.returncode != 0:
        raise RuntimeError(f"running the Python code of {list(slaves)} in {resources} to "
                           f"find its imports failed:\n{done.stderr.strip()}")
    return json.loads(done.stdout.splitlines()[-1])


def _pyc(source: Path, shown_as: str) -> bytes:
    """``.pyc`` bytes of ``source``: unchecked-hash, so the same for every build."""
    code = compile(source.read_bytes(), shown_as, "exec", dont_inherit=True)
    source_hash = importlib.util.source_hash(source.read_bytes())
    return (importlib.util.MAGIC_NUMBER + (1).to_bytes(4, "little") + source_hash
            + marshal.dumps(code))


@dataclass
class Runtime:
    """Builds the runtime folder of each standalone FMU; caches the compiled files, so
    that the four FMUs of one build compile each module once.

    Attributes
    ----------
    stdlib : the builder's standard-library folder.
    dynload : its folder of extension modules.
    site : the site-packages folder numpy is taken from.
    libpython : the builder's shared libpython.
    fmi_version : the FMI version of the FMUs (2: pythonfmu, 3: pythonfmu3), whose
        calls the tracer makes.
    """

    stdlib: Path = field(default_factory=lambda: Path(sysconfig.get_paths()["stdlib"]))
    dynload: Path = field(default_factory=lambda: Path(
        sysconfig.get_config_var("DESTSHARED") or ""))
    site: Path = field(default_factory=lambda: Path(sysconfig.get_paths()["platlib"]))
    libpython: Path = field(default_factory=lambda: Path(
        sysconfig.get_config_var("LIBDIR") or "") / (sysconfig.get_config_var("INSTSONAME")
                                                     or ""))
    fmi_version: int = 2
    _modules: dict[str, str | None] = field(default_factory=dict, repr=False)
    _pyc_cache: dict[Path, bytes] = field(default_factory=dict, repr=False)
    _stripped: dict[Path, bytes] = field(default_factory=dict, repr=False)
    _packed: bytes | None = field(default=None, repr=False)

    def trace(self, resources: Path, slaves: Sequence[str]) -> None:
        """Bundle what the slave modules ``slaves`` of folder ``resources`` import.

        The FMUs of one process share the interpreter that the first one started, from
        its own runtime: so that any of them may come first, every FMU of one build
        gets the runtime of all of them, traced together before the first install.
        """
        self._modules.update(traced_modules(resources, slaves, self.site,
                                            self.fmi_version))
        self._packed = None

    def install(self, fmu_dir: Path) -> Path:
        """Put the runtime into the resources of the unzipped FMU ``fmu_dir``, packed:
        what `trace` found, or else what this FMU's own slave imports.

        Returns the archive (``resources/python-runtime.zip``).
        """
        fmu_dir = Path(fmu_dir)
        packed = fmu_dir / "resources" / PACKED
        if self._modules and self._packed is not None:
            # Traced once for the whole build: every FMU's archive is the same bytes.
            packed.write_bytes(self._packed)
            self._write_licenses(fmu_dir / "documentation" / "licenses")
            return packed
        home = self._write_home(fmu_dir)
        _pack(home, packed)
        shutil.rmtree(home)
        if self._modules:
            self._packed = packed.read_bytes()
        return packed

    def _write_home(self, fmu_dir: Path) -> Path:
        home = fmu_dir / "resources" / RUNTIME_DIR
        if home.exists():
            shutil.rmtree(home)
        (home / LIB_DYNLOAD).mkdir(parents=True)
        resources = fmu_dir / "resources"
        slave = (resources / "slavemodule.txt").read_text().splitlines()[0].strip()
        modules = dict(self._modules
                       or traced_modules(resources, [slave], self.site, self.fmi_version))
        for name in _STARTUP:
            modules.setdefault(name, str(self.stdlib / (name.replace(".", "/")
                                                        + ("/__init__.py" if "." not in name
                                                           else ".py"))))
        (home / self.libpython.name).write_bytes(self._strip(self.libpython))
        self._write_stdlib(home / STDLIB_ZIP, modules)
        bundled = sorted(name for name, origin in modules.items() if origin
                         and self._bundles(Path(origin)))
        (home / PRELOAD).write_text("".join(f"{name}\n" for name in bundled))
        fallbacks = {str(p) for name in _FALLBACKS for p in self.dynload.glob(f"{name}.*.so")}
        for origin in sorted({o for o in modules.values() if o} | fallbacks):
            path = Path(origin)
            if path.parent == self.dynload:
                (home / LIB_DYNLOAD / path.name).write_bytes(self._strip(path))
        if any(name == "numpy" for name in modules):
            self._write_numpy(home / SITE_PACKAGES)
        self._write_licenses(fmu_dir / "documentation" / "licenses")
        return home

    def _bundles(self, origin: Path) -> bool:
        """Whether the module file ``origin`` is one the runtime carries."""
        numpy = self.site / "numpy"
        return ((self.stdlib in origin.parents and "site-packages" not in origin.parts)
                or origin.parent == self.dynload or numpy in origin.parents)

    def _strip(self, library: Path) -> bytes:
        if library not in self._stripped:
            target = Path(self._scratch()) / library.name
            shutil.copyfile(library, target)
            subprocess.run(["strip", "--strip-unneeded", str(target)], check=True,
                           capture_output=True)
            self._stripped[library] = target.read_bytes()
        return self._stripped[library]

    def _scratch(self) -> str:
        import tempfile

        if not hasattr(self, "_tmp"):
            self._tmp = tempfile.TemporaryDirectory(prefix="uvms_runtime_")
        return self._tmp.name

    def _compiled(self, source: Path, shown_as: str) -> bytes:
        if source not in self._pyc_cache:
            self._pyc_cache[source] = _pyc(source, shown_as)
        return self._pyc_cache[source]

    def _write_stdlib(self, target: Path, modules: dict[str, str | None]) -> None:
        entries = {}
        for origin in modules.values():
            if not origin or not origin.endswith(".py"):
                continue
            path = Path(origin)
            if self.stdlib not in path.parents or "site-packages" in path.parts:
                continue
            rel = path.relative_to(self.stdlib).with_suffix(".pyc").as_posix()
            entries[rel] = self._compiled(path, f"{STDLIB_ZIP}/{rel[:-1]}")
        with zipfile.ZipFile(target, "w", compression=zipfile.ZIP_STORED) as zf:
            for rel in sorted(entries):
                info = zipfile.ZipInfo(rel, date_time=_ZIP_DATE)
                info.external_attr = 0o100644 << 16
                zf.writestr(info, entries[rel])

    def _write_numpy(self, target: Path) -> None:
        for top in ("numpy", "numpy.libs"):
            root = self.site / top
            for path in sorted(root.rglob("*")):
                rel = path.relative_to(self.site)
                if (path.is_dir() or "__pycache__" in rel.parts or "tests" in rel.parts
                        or rel.as_posix().startswith(_NUMPY_LEFT_OUT)):
                    continue
                if path.suffix == ".py":
                    out = target / rel.with_suffix(".pyc")
                    data = self._compiled(path, f"{SITE_PACKAGES}/{rel.as_posix()}")
                elif ".so" in path.name:
                    out, data = target / rel, path.read_bytes()
                else:
                    continue
                out.parent.mkdir(parents=True, exist_ok=True)
                out.write_bytes(data)

    def _write_licenses(self, target: Path) -> None:
        (target / "CPython").mkdir(parents=True, exist_ok=True)
        shutil.copyfile(self.stdlib / "LICENSE.txt", target / "CPython" / "LICENSE.txt")
        dist = next(self.site.glob("numpy-*.dist-info"), None)
        if dist is not None and (dist / "licenses").is_dir():
            shutil.copytree(dist / "licenses", target / "numpy", dirs_exist_ok=True)


def _pack(home: Path, target: Path) -> None:
    """Zip the folder ``home`` into ``target``, deflated, byte for byte reproducibly."""
    with zipfile.ZipFile(target, "w", compression=zipfile.ZIP_DEFLATED) as zf:
        for path in sorted(p for p in home.rglob("*") if p.is_file()):
            info = zipfile.ZipInfo(path.relative_to(home).as_posix(), date_time=_ZIP_DATE)
            info.compress_type = zipfile.ZIP_DEFLATED
            info.external_attr = (0o100000 | (path.stat().st_mode & 0o777)) << 16
            zf.writestr(info, path.read_bytes())
