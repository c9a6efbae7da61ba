"""Compile the Tank test FMU (Tank.c and modelDescription.xml) into an .fmu with gcc."""

from __future__ import annotations

import subprocess
import zipfile
from pathlib import Path

HERE = Path(__file__).resolve().parent


def build_tank(out_dir: Path) -> Path:
    """Build ``out_dir/Tank.fmu`` (linux64 binary and its C source); returns its path."""
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    library = out_dir / "Tank.so"
    subprocess.run(["gcc", "-std=gnu11", "-shared", "-fPIC", "-O2", "-Wall", "-Wextra",
                    "-Werror", "-fvisibility=hidden", "-o", str(library), str(HERE / "Tank.c")],
                   check=True, capture_output=True, timeout=120)
    fmu = out_dir / "Tank.fmu"
    with zipfile.ZipFile(fmu, "w", zipfile.ZIP_DEFLATED) as z:
        z.write(HERE / "modelDescription.xml", "modelDescription.xml")
        z.write(library, "binaries/linux64/Tank.so")
        z.write(HERE / "Tank.c", "sources/Tank.c")
    library.unlink()
    return fmu
