"""Keep the built-in FMUs in step with the checkout: build missing, rebuild stale.

Every FMU the tool builds records what it was built from
(:data:`~uvms_cosim.fmi.build.BUILD_RECORD`: a digest of its sources, the
declaration table, the guard, the build options and the builder's Python). An FMU
whose record differs from the checkout, or has none, is stale: running it would
silently simulate other code than the checkout's. A file with a built-in FMU's name
that is not as the tool built it (another tool's FMU, one changed by hand) is not the
tool's to replace: it is used as it is.
"""

from __future__ import annotations

import json
import sys
import xml.etree.ElementTree as ET
import zipfile
from collections.abc import Callable, Iterable
from pathlib import Path

from .build import build_fmus, changed_since_built, recorded_build, source_digest

DEFAULT_OPTIONS = {"guard": True}
"""The options of ``uvms-cosim build``, used for an FMU that records none."""


class FmuDirError(Exception):
    """A folder of FMUs that cannot be used, or a stale FMU the user chose not to rebuild."""


def stale_reason(name: str, fmu: Path) -> str | None:
    """Why the built-in FMU file ``fmu`` of model ``name`` is stale; None if it is not."""
    record = recorded_build(fmu)
    options = DEFAULT_OPTIONS if record is None else record["options"]
    expected = source_digest(name, options)
    if expected is None:
        return None
    if record is None:
        return "built by an older version, no build digest recorded"
    if record.get("digest") != expected:
        return "built from other sources or another Python than this checkout's"
    return None


def built_by_us(fmu: Path) -> bool:
    """Whether the FMU file ``fmu`` is as uvms-cosim built it: it records its build
    and is unchanged since, or (built by a version that recorded none) its
    modelDescription names uvms-cosim as its generation tool."""
    record = recorded_build(fmu)
    if record is not None:
        try:
            return not changed_since_built(fmu, record)
        except (OSError, zipfile.BadZipFile):  # replaced or truncated meanwhile
            return False
    try:
        with zipfile.ZipFile(fmu) as zf:
            root = ET.fromstring(zf.read("modelDescription.xml"))
    except (OSError, KeyError, ValueError, zipfile.BadZipFile, ET.ParseError):
        return False
    # What model_description.finalize writes: "uvms-cosim <version>".
    return root.get("generationTool", "").startswith("uvms-cosim ")


def folder_fmi_version(fmu_dir: Path) -> int:
    """3 when every built-in FMU in ``fmu_dir`` that records its build is an FMI 3.0
    build (and there is one), else 2: the version to build a missing one for."""
    versions = set()
    for path in sorted(Path(fmu_dir).glob("*.fmu")):
        record = recorded_build(path)
        if record is not None and record.get("model") == path.stem:
            versions.add(record["options"].get("fmi_version", 2))
    return 3 if versions == {3} else 2


def check_fmu_dir(fmu_dir: Path, *, must_exist: bool = True,
                  option: str = "--fmu-dir") -> None:
    """Refuse a folder of FMUs that is a file, or (``must_exist``) that does not exist.

    ``must_exist=False``: a missing folder is made, with its parents, when the FMUs
    are built into it (the default folder, ``uvms-cosim build --out``).

    Raises
    ------
    FmuDirError
        With one line naming the path and what was expected.
    """
    fmu_dir = Path(fmu_dir)
    for folder in (fmu_dir, *fmu_dir.parents):
        if folder.exists():
            if folder == fmu_dir and not folder.is_dir():
                raise FmuDirError(f"{option} {fmu_dir}: is a file; expected a folder of FMUs")
            if not folder.is_dir():
                raise FmuDirError(f"{option} {fmu_dir}: {folder} is a file, not a folder")
            break
    if must_exist and not fmu_dir.is_dir():
        raise FmuDirError(f"{option} {fmu_dir}: no such folder; build the FMUs there with "
                          f"'uvms-cosim build --out {fmu_dir}', or leave out {option} for "
                          "the default folder")


def ensure_fmus(names: Iterable[str], fmu_dir: Path, *, rebuild: bool = True,
                say: Callable[[str], None] | None = None) -> list[Path]:
    """The files of the built-in FMUs ``names`` in ``fmu_dir``, built or rebuilt as needed.

    Missing FMUs are built (for FMI 3.0 when the folder's other built-in FMUs are FMI
    3.0 builds); stale ones are rebuilt with the options they were built with, each
    case said in one line. With ``rebuild=False`` a stale FMU is an error. A file the
    tool did not build, or not as it is now, is used as it is, never rebuilt, and said in
    one line.

    Raises
    ------
    FmuDirError
        For a stale FMU with ``rebuild=False``.
    """
    if say is None:
        def say(text: str) -> None:
            print(text, file=sys.stderr)
    fmu_dir = Path(fmu_dir)
    names = sorted(set(names))
    missing, stale, foreign = [], {}, []
    for name in names:
        path = fmu_dir / f"{name}.fmu"
        if not path.is_file():
            missing.append(name)
        elif not built_by_us(path):
            foreign.append(name)
        elif (reason := stale_reason(name, path)) is not None:
            stale[name] = reason
    if foreign:
        files = ", ".join(f"{name}.fmu" for name in foreign)
        one = len(foreign) == 1
        say(f"using {files} in {fmu_dir} as {'it is' if one else 'they are'}: not as "
            f"uvms-cosim built {'it' if one else 'them'}, so not checked against the "
            "sources nor rebuilt")
    if stale and not rebuild:
        reasons = "; ".join(sorted(set(stale.values())))
        raise FmuDirError(f"stale FMUs in {fmu_dir}: {', '.join(stale)} ({reasons}); rebuild "
                          f"them with 'uvms-cosim build --out {fmu_dir}', or leave out "
                          "--no-rebuild")
    if missing:
        version = folder_fmi_version(fmu_dir)
        said = " for FMI 3.0" if version == 3 else ""
        say(f"building {', '.join(missing)}{said} into {fmu_dir}")
        fmu_dir.mkdir(parents=True, exist_ok=True)
        build_fmus(fmu_dir, missing, fmi_version=version)
    groups: dict[str, tuple[dict, list[str]]] = {}
    for name in stale:
        record = recorded_build(fmu_dir / f"{name}.fmu")
        options = dict(DEFAULT_OPTIONS if record is None else record["options"])
        groups.setdefault(json.dumps(options, sort_keys=True), (options, []))[1].append(name)
    for options, group in groups.values():
        reasons = sorted({stale[n] for n in group})
        say(f"rebuilding {', '.join(group)} in {fmu_dir}: {'; '.join(reasons)}")
        build_fmus(fmu_dir, group, **options)
    return [fmu_dir / f"{name}.fmu" for name in names]

