"""Build the FirstOrder toy FMU and complete its model description."""

from __future__ import annotations

import re
import subprocess
import sys
import zipfile
from pathlib import Path

SOURCE = Path(__file__).resolve().with_name("FirstOrder.py")
UNITS = {"u": "V", "y": "V", "tau": "s", "y0": "V"}


def _complete(xml: str) -> str:
    """Add units to the Real variables and ``dependencies=""`` to output y."""
    for name, unit in UNITS.items():
        xml = re.sub(rf'(<ScalarVariable name="{name}"[^>]*>\s*<Real)', rf'\1 unit="{unit}"',
                     xml)
    names = re.findall(r'<ScalarVariable name="([^"]+)"', xml)
    index = names.index("y") + 1
    xml = xml.replace(f'<Unknown index="{index}"/>', f'<Unknown index="{index}" dependencies=""/>')
    unit_defs = "".join(f'<Unit name="{u}"/>' for u in sorted(set(UNITS.values())))
    return xml.replace("<LogCategories>", f"<UnitDefinitions>{unit_defs}</UnitDefinitions>"
                       "<LogCategories>", 1)


def build_toy(out_dir: Path) -> Path:
    """Build ``out_dir/FirstOrder.fmu``; returns its path."""
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    # A subprocess, because pythonfmu's builder imports the model into the builder's
    # process and edits sys.path.
    subprocess.run([sys.executable, "-m", "pythonfmu", "build", "-f", str(SOURCE), "-d",
                    str(out_dir)], check=True, capture_output=True)
    fmu = out_dir / "FirstOrder.fmu"
    with zipfile.ZipFile(fmu) as z:
        entries = {n: z.read(n) for n in z.namelist()}
    entries["modelDescription.xml"] = _complete(
        entries["modelDescription.xml"].decode("utf-8")).encode("utf-8")
    with zipfile.ZipFile(fmu, "w", zipfile.ZIP_DEFLATED) as z:
        for name, data in entries.items():
            z.writestr(name, data)
    return fmu
