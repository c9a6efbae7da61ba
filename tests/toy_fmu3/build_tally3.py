"""Build the Tally3 toy FMU (FMI 3.0, pythonfmu3) and complete its model description."""

from __future__ import annotations

import subprocess
import sys
import zipfile
from pathlib import Path

SOURCE = Path(__file__).resolve().with_name("Tally3.py")
UNITS = '<UnitDefinitions><Unit name="m"><BaseUnit m="1"/></Unit></UnitDefinitions>'


def build_tally3(out_dir: Path) -> Path:
    """Build ``out_dir/Tally3.fmu``; returns its path."""
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    # A subprocess: pythonfmu3's builder imports the model into the builder's process.
    subprocess.run([sys.executable, "-m", "pythonfmu3", "build", "-f", str(SOURCE), "-d",
                    str(out_dir)], check=True, capture_output=True)
    fmu = out_dir / "Tally3.fmu"
    with zipfile.ZipFile(fmu) as z:
        entries = {n: z.read(n) for n in z.namelist()}
    # pythonfmu3 writes no UnitDefinitions for the unit of "level".
    xml = entries["modelDescription.xml"].decode("utf-8")
    entries["modelDescription.xml"] = xml.replace("<LogCategories>",
                                                  UNITS + "<LogCategories>", 1).encode("utf-8")
    with zipfile.ZipFile(fmu, "w", zipfile.ZIP_DEFLATED) as z:
        for name, data in entries.items():
            z.writestr(name, data)
    return fmu
