"""Result files of a run, and where they go: only over what the tool wrote, atomically.

Every results folder gets a manifest, :data:`MANIFEST`, naming the command and the
version that wrote it and every file it holds. A later command replaces such a
folder (or an empty one) without asking; anything else -- a file, a folder with
other files, a results folder holding a file added since -- is refused with one
line unless the user passes ``--force``. The working folder and its parents are
never replaced, ``--force`` or not.

A new folder (or file) is written next to its target under a hidden name and put
in place by renames once it is complete, so a command that fails or is interrupted
midway leaves the previous results as they were. Everything written gets the
user's umask.
"""

from __future__ import annotations

import json
import os
import shutil
import tempfile
import zipfile
from collections.abc import Sequence
from datetime import UTC, datetime
from pathlib import Path

import numpy as np

from .. import __version__
from .master import RunResult
from .scenario import System

MANIFEST = ".uvms-cosim.json"
"""The manifest file of every results folder."""

WRITER = "uvms-cosim"
ZIP_COMMENT = f"written by {WRITER}".encode()
"""The archive comment of every .ssp and .zip file the tool writes."""

DATABASE_COMPANIONS = ("-wal", "-shm", "-journal")
"""Suffixes of the files SQLite keeps beside a database while a connection to it is
open (a sweep's store): part of that database, there one moment and gone the next,
so a manifest neither lists them nor counts them as another's files."""


def write_csv(path: Path, result: RunResult) -> None:
    """results.csv: ``time`` then one column per recorded variable, full precision."""
    table = np.column_stack([result.time, result.data]) if result.data.size else \
        result.time[:, None]
    header = ",".join(["time", *result.columns])
    np.savetxt(path, table, delimiter=",", header=header, comments="", fmt="%.17g")


def column_units(result: RunResult, system: System) -> dict[str, str]:
    """results.units.json: the unit of each results.csv column ("" when it has none)."""
    units = {"time": "s"}
    for column in result.columns:
        inst, _, var = column.partition(".")
        variable = system.models[inst].variables.get(var)
        units[column] = (variable.unit or "") if variable is not None else ""
    return units


def read_csv(path: Path) -> tuple[np.ndarray, list[str], np.ndarray]:
    """(time, columns, data) of a results.csv."""
    with open(path, encoding="utf-8") as f:
        columns = f.readline().strip().split(",")
    table = np.loadtxt(path, delimiter=",", skiprows=1, ndmin=2)
    return table[:, 0], columns[1:], table[:, 1:]


def write_json(path: Path, data: object) -> None:
    """``data`` as indented JSON (NaN and infinities allowed)."""
    path.write_text(json.dumps(data, indent=2, allow_nan=True) + "\n", encoding="utf-8")


class OutputError(Exception):
    """An output path the command refuses to write (exit code 2)."""


def umask() -> int:
    """The process's umask."""
    try:  # Linux says it; setting it to read it would race with other threads
        with open("/proc/self/status", encoding="ascii") as status:
            for line in status:
                if line.startswith("Umask:"):
                    return int(line.split()[1], 8)
    except (OSError, ValueError):
        pass
    mask = os.umask(0o022)
    os.umask(mask)
    return mask


def _way_out(option: str) -> str:
    return f"choose another {option}, or add --force to replace it"


def foreign_entries(folder: Path) -> list[str]:
    """The paths inside ``folder`` that its manifest does not list, sorted.

    A folder without a valid manifest: the names of its entries (not walked: one is
    enough to refuse it, and it may be large). An empty folder: none.
    """
    listed = _manifest_files(folder / MANIFEST)
    if listed is None:
        return sorted(entry.name for entry in os.scandir(folder))
    return [p for p in _files(folder)
            if p != MANIFEST and p not in listed and not _companion(p, listed)]


def _companion(name: str, files: set[str]) -> bool:
    """True for a database's companion file (see :data:`DATABASE_COMPANIONS`) of one of
    ``files``."""
    return any(name.endswith(s) and name[:-len(s)] in files for s in DATABASE_COMPANIONS)


def _files(folder: Path) -> list[str]:
    """Relative paths of everything in ``folder`` but its sub-folders, sorted."""
    return sorted(p.relative_to(folder).as_posix() for p in folder.rglob("*")
                  if p.is_symlink() or not p.is_dir())


def _manifest_files(path: Path) -> set[str] | None:
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, ValueError):
        return None
    if not isinstance(data, dict) or data.get("written_by") != WRITER:
        return None
    files = data.get("files")
    if not isinstance(files, list) or not all(isinstance(f, str) for f in files):
        return None
    return set(files)


def written_by_us(path: Path) -> bool:
    """True for an archive (.ssp, .zip) this tool wrote, from its archive comment."""
    try:
        with zipfile.ZipFile(path) as zf:
            return zf.comment.startswith(ZIP_COMMENT)
    except (OSError, zipfile.BadZipFile):
        return False


def check_target(out: Path, *, kind: str = "folder", force: bool = False,
                 option: str = "--out") -> None:
    """Refuse ``out`` as a destination unless replacing it cannot lose a user's file.

    Parameters
    ----------
    out : the folder (``kind="folder"``) or file (``kind="file"``) to write.
    force : allow replacing a file or folder the tool did not write.
    option : the command-line option that named ``out``, for the message.

    Raises
    ------
    OutputError
        With one line naming ``out`` and the way out.
    """
    out = Path(out)
    target = Path(os.path.abspath(out))
    cwd = Path.cwd().resolve()
    if target.resolve() == cwd or target.resolve() in cwd.parents or target.parent == target:
        raise OutputError(f"{option} {out}: is the working folder or one of its parents, "
                          f"which is never replaced; choose another {option}")
    for parent in target.parents:
        if os.path.lexists(parent):
            if not parent.is_dir():
                raise OutputError(f"{option} {out}: {parent} is a file, not a folder; "
                                  f"choose another {option}")
            break
    if not os.path.lexists(out) or force:
        return
    if kind == "folder":
        if out.is_symlink() or not out.is_dir():
            raise OutputError(f"{option} {out}: is a file, not a results folder; "
                              + _way_out(option))
        foreign = foreign_entries(out)
        if foreign:
            raise OutputError(f"{option} {out}: holds files that uvms-cosim did not write "
                              f"({_listing(foreign)}); " + _way_out(option))
    else:
        if out.is_dir() and not out.is_symlink():
            raise OutputError(f"{option} {out}: is a folder; " + _way_out(option))
        if not written_by_us(out):
            raise OutputError(f"{option} {out}: exists and was not written by uvms-cosim; "
                              + _way_out(option))


def _listing(names: Sequence[str]) -> str:
    shown = ", ".join(names[:3])
    return shown + (f" and {len(names) - 3} more" if len(names) > 3 else "")


class Staging:
    """A hidden folder next to ``out`` that replaces ``out`` on :meth:`commit`.

    ``kind="folder"``: :attr:`path` is the folder to fill; :meth:`commit` writes its
    manifest, then puts it in place of ``out``. ``kind="file"``: :attr:`path` is the
    file to write (inside a hidden folder), put in place of ``out``.

    Used as a context manager, it commits when the block ends normally and discards
    everything otherwise.
    """

    def __init__(self, out: str | Path, command: Sequence[str], *, kind: str = "folder",
                 force: bool = False, option: str = "--out") -> None:
        self.out = Path(out)
        self.command = list(command)
        self.kind = kind
        self.force = force
        self.option = option
        check_target(self.out, kind=kind, force=force, option=option)
        try:
            self.out.parent.mkdir(parents=True, exist_ok=True)
            self.folder = Path(tempfile.mkdtemp(prefix=f".{self.out.name}.",
                                                dir=self.out.parent))
        except OSError as exc:
            raise OutputError(f"{option} {self.out}: cannot write there: "
                              f"{exc.strerror or exc}") from None
        # mkdtemp makes the folder private (0700) whatever the umask.
        os.chmod(self.folder, 0o777 & ~umask())
        self.path = self.folder if kind == "folder" else self.folder / self.out.name

    def __enter__(self) -> Staging:
        return self

    def __exit__(self, kind, value, traceback) -> None:
        if kind is None:
            self.commit()
        else:
            self.discard()

    def commit(self) -> None:
        """Put the staged folder (or file) in place of ``out``, the old one removed."""
        # Checked again: the target may have appeared while the command ran.
        check_target(self.out, kind=self.kind, force=self.force, option=self.option)
        if self.kind == "folder":
            write_manifest(self.path, self.command)
        old = None
        if os.path.lexists(self.out):
            old = Path(tempfile.mkdtemp(prefix=f".{self.out.name}.old.", dir=self.out.parent))
            os.replace(self.out, old / "previous")
        try:
            os.replace(self.path, self.out)
        except BaseException:
            if old is not None:
                os.replace(old / "previous", self.out)
                shutil.rmtree(old, ignore_errors=True)
            raise
        if old is not None:
            shutil.rmtree(old, ignore_errors=True)
        if self.kind == "file":
            shutil.rmtree(self.folder, ignore_errors=True)

    def discard(self) -> None:
        shutil.rmtree(self.folder, ignore_errors=True)


def write_manifest(folder: Path, command: Sequence[str]) -> None:
    """Write ``folder``'s manifest, listing every file in it now (a database's
    companions aside)."""
    present = [name for name in _files(folder) if name != MANIFEST]
    everything = set(present)
    files = [name for name in present if not _companion(name, everything)]
    data = {"written_by": WRITER, "version": __version__, "command": list(command),
            "written": datetime.now(UTC).isoformat(timespec="seconds"), "files": files}
    # Rewritten in place at the end of a sweep: a half-written manifest would make the
    # folder someone else's, so it is written aside and renamed.
    part = folder / f"{MANIFEST}.{os.getpid()}.part"
    try:
        part.write_text(json.dumps(data, indent=2) + "\n", encoding="utf-8")
        os.replace(part, folder / MANIFEST)
    except BaseException:
        part.unlink(missing_ok=True)
        raise


def claim_folder(out: str | Path, command: Sequence[str], *, force: bool = False,
                 keep: bool = False, option: str = "--out") -> bool:
    """Make ``out`` a folder that a command fills in place (a sweep's), with a manifest.

    The same refusals as :func:`check_target`. ``force``: a file or folder in the
    way is removed first. ``keep``: an existing folder is continued as it is
    (``--resume``), refused only if it is the working folder or one of its parents.

    Returns
    -------
    True if the folder is this tool's (its manifest can be rewritten at the end with
    :func:`write_manifest`), False for a kept folder without a manifest.
    """
    out = Path(out)
    if keep and out.is_dir() and not out.is_symlink():
        check_target(out, force=True, option=option)
        return _manifest_files(out / MANIFEST) is not None
    check_target(out, force=force, option=option)
    if os.path.lexists(out) and (force or not out.is_dir()):
        aside = Path(tempfile.mkdtemp(prefix=f".{out.name}.old.", dir=out.parent))
        os.replace(out, aside / "previous")
        shutil.rmtree(aside, ignore_errors=True)
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise OutputError(f"{option} {out}: cannot write there: {exc.strerror or exc}") from None
    write_manifest(out, command)
    return True
