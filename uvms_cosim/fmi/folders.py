"""The per-FMU folders of the repository: ``fmus/<Name>/`` holds each FMU's slave
module, readme and reference results."""

from __future__ import annotations

from collections.abc import Iterable, Iterator
from pathlib import Path

from .declarations import COMPONENTS

FMUS_DIR = Path(__file__).resolve().parents[2] / "fmus"
"""The per-FMU folders (slave module, readme, reference results)."""


def fmu_folders(root: Path | None = None, names: Iterable[str] | None = None
                ) -> Iterator[tuple[str, Path]]:
    """(name, folder) of the per-FMU folders ``<root>/<Name>``, created if missing.

    ``root`` defaults to the repository's ``fmus`` folder, ``names`` to every FMU.
    """
    for name in COMPONENTS if names is None else names:
        folder = Path(FMUS_DIR if root is None else root) / name
        folder.mkdir(parents=True, exist_ok=True)
        yield name, folder
