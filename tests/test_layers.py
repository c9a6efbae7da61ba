"""The layer rule of docs/architecture.md, checked on the real imports of the package.

Every ``import`` and ``from ... import`` of every module under ``uvms_cosim`` is read
with ``ast`` (imports inside functions included), resolved to the module it names,
and checked: each import must exist, stay within the layers the importer may use, name
no private ``_x`` of another module, and the modules must import each other without a
cycle.
"""

from __future__ import annotations

import ast
import subprocess
import sys
from pathlib import Path

import pytest

PACKAGE = Path(__file__).resolve().parents[1] / "uvms_cosim"

MAY_IMPORT = {
    "model": set(),
    "fmi": {"model"},
    "cosim": {"model", "fmi"},
    "studies": {"model", "fmi", "cosim"},
    "export": {"fmi", "cosim"},
}
"""Layer -> the other layers it may import (besides itself and the package root)."""

TOP_LEVEL = {"__init__", "__main__", "cli"}
"""Modules of the package root: ``cli`` and ``__main__`` may import every layer."""

THIRD_PARTY = {
    "model": {"numpy"},
}
"""Layers whose imports from outside the package are restricted (besides the standard
library, which is always allowed)."""


def module_name(path: Path) -> str:
    rel = path.relative_to(PACKAGE.parent).with_suffix("")
    parts = list(rel.parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


def modules() -> dict[str, Path]:
    return {module_name(p): p for p in sorted(PACKAGE.rglob("*.py"))}


MODULES = modules()


def is_package(name: str) -> bool:
    return MODULES[name].name == "__init__.py"


def imports_of(name: str) -> list[tuple[str, str | None, int]]:
    """(imported module, imported name or None, line) of every import in ``name``."""
    tree = ast.parse(MODULES[name].read_text(encoding="utf-8"))
    package = name if is_package(name) else name.rpartition(".")[0]
    found = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            found += [(alias.name, None, node.lineno) for alias in node.names]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")
                base = base[:len(base) - (node.level - 1)]
                target = ".".join(base + ([node.module] if node.module else []))
            else:
                target = node.module or ""
            for alias in node.names:
                sub = f"{target}.{alias.name}"
                if sub in MODULES:  # "from . import x" names a module
                    found.append((sub, None, node.lineno))
                else:
                    found.append((target, alias.name, node.lineno))
    return found


def layer_of(name: str) -> str | None:
    parts = name.split(".")
    return parts[1] if len(parts) > 1 and parts[1] in MAY_IMPORT else None


def internal_edges() -> dict[str, set[str]]:
    return {name: {t for t, _, _ in imports_of(name) if t.startswith("uvms_cosim")}
            for name in MODULES}


def test_every_layer_and_module_is_there():
    assert set(MAY_IMPORT) <= {layer_of(n) for n in MODULES}
    assert "uvms_cosim.cosim.master" in MODULES and "uvms_cosim.cli" in MODULES


@pytest.mark.parametrize("name", sorted(MODULES))
def test_imports_resolve_and_follow_the_layer_rule(name):
    own = layer_of(name)
    problems = []
    for target, attr, line in imports_of(name):
        where = f"{MODULES[name].relative_to(PACKAGE.parent)}:{line}"
        if target.startswith("uvms_cosim"):
            if target not in MODULES:
                problems.append(f"{where}: {target} does not exist")
                continue
            theirs = layer_of(target)
            if own is not None and theirs not in (None, own) and theirs not in MAY_IMPORT[own]:
                problems.append(f"{where}: the {own} layer may not import {target}")
            if own is not None and theirs is None and target.split(".")[-1] in TOP_LEVEL - {
                    "__init__"} and target != "uvms_cosim":
                problems.append(f"{where}: the {own} layer may not import {target}")
            if attr is not None and attr.startswith("_") and not attr.startswith("__") \
                    and target != name:
                problems.append(f"{where}: imports the private name {attr} of {target}")
        elif own in THIRD_PARTY:
            root = target.split(".")[0]
            if root not in sys.stdlib_module_names and root not in THIRD_PARTY[own]:
                problems.append(f"{where}: the {own} layer may not import {target}")
    assert not problems, "\n".join(problems)


def test_the_master_never_imports_the_model():
    direct = {t for t, _, _ in imports_of("uvms_cosim.cosim.master")}
    assert not [t for t in direct if layer_of(t) == "model"]
    # Nor does anything the master imports when it is loaded: it runs any FMUs.
    code = ("import sys, uvms_cosim.cosim.master; "
            "print(sorted(m for m in sys.modules if m.startswith('uvms_cosim.')))")
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                          check=True)
    loaded = ast.literal_eval(done.stdout)
    assert "uvms_cosim.cosim.master" in loaded
    assert not [m for m in loaded if layer_of(m) in ("model", "fmi")]


def test_no_import_cycle():
    edges = internal_edges()
    # A package's __init__ is imported on the way to any of its modules; the edges
    # above are the explicit imports, which is what a reader follows.
    state: dict[str, int] = {}
    stack: list[str] = []

    def visit(name: str) -> list[str] | None:
        state[name] = 1
        stack.append(name)
        for nxt in sorted(edges[name]):
            if state.get(nxt) == 1:
                return stack[stack.index(nxt):] + [nxt]
            if nxt not in state:
                cycle = visit(nxt)
                if cycle:
                    return cycle
        stack.pop()
        state[name] = 2
        return None

    for name in sorted(MODULES):
        if name not in state:
            cycle = visit(name)
            assert cycle is None, " -> ".join(cycle)
