"""The UvmsArm FMU: RRR arm, DC motors, interaction torque and end-effector pulse.

A thin adapter: the variables come from the declaration table and the physics from
the uvms_cosim copy that the build ships next to this file (see
``uvms_cosim/fmu/embed.py`` for why it is loaded under a private name).
"""

import runpy
from pathlib import Path

# pythonfmu 0.7.0 re-executes this module's code in the module's namespace at every
# instantiation and then releases a reference to that namespace which it never took
# (Py_DECREF of the borrowed PyModule_GetDict result). Take one each time here, or
# the namespace is freed under the live slaves and the host crashes.
globals().setdefault("_NAMESPACE_REFS", []).append(globals())

# The folder this module was first imported from may be gone by a later
# instantiation (hosts delete extracted FMUs): load the package only the first time.
if "_slaves" not in globals():
    _PACKAGE = Path(__file__).resolve().with_name("uvms_cosim")
    _slaves = runpy.run_path(str(_PACKAGE / "fmu" / "embed.py"))["load"](_PACKAGE)


class UvmsArm(_slaves.PlantSlave):
    """The UvmsArm FMU."""
