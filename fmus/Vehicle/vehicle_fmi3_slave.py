"""The Vehicle FMU for FMI 3.0 (pythonfmu3).

A thin adapter over the copy of uvms_cosim shipped next to this file. pythonfmu3
finds the slave class by a pattern on this file's text, which needs the name
``Fmi3Slave`` among its bases: hence the second, redundant one.
"""

import runpy
from pathlib import Path

_PACKAGE = Path(__file__).resolve().with_name("uvms_cosim_embedded")
_slaves = runpy.run_path(str(_PACKAGE / "fmi" / "embed.py"))["load"](_PACKAGE, "fmi.slave3")


class Vehicle(_slaves.VehicleSlave3, _slaves.Fmi3Slave):
    """The Vehicle FMU (FMI 3.0)."""
