"""The Vehicle FMU: the 6-DOF underwater vehicle carrying the arm.

A thin adapter over the copy of uvms_cosim shipped next to this file; the two
statements below work around pythonfmu 0.7.0 (see ``uvms_cosim/fmi/embed.py``).
"""

import runpy
from pathlib import Path

globals().setdefault("_NAMESPACE_REFS", []).append(globals())
if "_slaves" not in globals():
    _PACKAGE = Path(__file__).resolve().with_name("uvms_cosim_embedded")
    _slaves = runpy.run_path(str(_PACKAGE / "fmi" / "embed.py"))["load"](_PACKAGE)


class Vehicle(_slaves.VehicleSlave):
    """The Vehicle FMU."""
