"""Load the uvms_cosim copy shipped inside an FMU under a private module name.

An FMU's slave runs this file with ``runpy.run_path`` and calls :func:`load`. The
copy in the FMU's resources folder is imported as ``_uvms_cosim_<hash of its path>``,
never as ``uvms_cosim``, because

- an installed ``uvms_cosim`` (or the copy of another FMU, or another version) may
  already be imported in the host process under that name, and Python would silently
  reuse it instead of the code the FMU was built and validated with;
- every module of the package imports its siblings relatively, so the package works
  under any name.

Only the standard library is used here: nothing else is importable yet.

Each slave module starts with two statements that work around pythonfmu 0.7.0,
which re-executes the slave module's code in the module's namespace at every
instantiation:

- ``globals().setdefault("_NAMESPACE_REFS", []).append(globals())``: after that
  re-execution pythonfmu releases a reference to the namespace that it never took
  (a Py_DECREF of the borrowed ``PyModule_GetDict`` result); one reference taken
  per run keeps the namespace alive under the live slaves;
- ``if "_slaves" not in globals():`` around the loading: the folder the module was
  first imported from may be gone by a later instantiation (hosts delete extracted
  FMUs), so the package is loaded only the first time.
"""

from __future__ import annotations

import hashlib
import importlib
import importlib.util
import sys
from pathlib import Path
from types import ModuleType

PREFIX = "_uvms_cosim_"


def private_name(package_dir: Path) -> str:
    """The module name under which the copy in ``package_dir`` is imported."""
    digest = hashlib.sha1(str(Path(package_dir).resolve()).encode("utf-8")).hexdigest()
    return PREFIX + digest[:16]


def load(package_dir: Path, slave: str = "fmi.slave_base") -> ModuleType:
    """Import the uvms_cosim copy in ``package_dir`` and return its FMU slave module.

    Parameters
    ----------
    package_dir : the ``uvms_cosim_embedded`` folder inside the FMU's resources folder.
    slave : the slave module inside the package: ``fmi.slave_base`` (FMI 2.0) or
        ``fmi.slave3`` (FMI 3.0).

    Returns
    -------
    The copy's slave module (which holds the slave base classes).
    """
    package_dir = Path(package_dir).resolve()
    name = private_name(package_dir)
    if name not in sys.modules:
        spec = importlib.util.spec_from_file_location(
            name, package_dir / "__init__.py", submodule_search_locations=[str(package_dir)]
        )
        if spec is None or spec.loader is None:
            raise ImportError(f"no uvms_cosim package in {package_dir}")
        module = importlib.util.module_from_spec(spec)
        sys.modules[name] = module
        try:
            spec.loader.exec_module(module)
        except BaseException:
            del sys.modules[name]
            raise
    return importlib.import_module(f"{name}.{slave}")
