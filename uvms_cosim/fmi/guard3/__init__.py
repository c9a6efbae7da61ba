"""FMI 3.0 contract layer compiled in front of pythonfmu3's binary (``guard3.c``).

The FMI 3.0 counterpart of `uvms_cosim.fmi.guard`: generated from the same
declaration table (through ``arrays.fmi3_variables``), it refuses a wrong
instantiation token, calls in the wrong state, sets of outputs, of the independent
variable and of fixed parameters after initialization, unknown value references, a
number of values that does not match the arrays, and non-finite Float64 values; it
answers a failure of the Python model with fmi3Error instead of pythonfmu3's
fmi3Fatal, and lets the instance be reset or freed without touching pythonfmu3's
released objects. It also starts the builder's Python, or for a standalone FMU
(``install(..., standalone=True)``) the runtime bundled under ``resources/python``, in
a host that runs none (``guard/embedded_python.c``, as for the FMI 2.0 guard: the same
link-map namespace beside a host Python of another version), so that plain C hosts
load the FMU without ``LD_PRELOAD``; ``UVMS_COSIM_PYTHONHOME`` and
``UVMS_COSIM_PYTHONPATH`` are read as for the FMI 2.0 guard.
"""

from .build import FORWARD_SUFFIX3, compile_guard3, generate_header3, install

__all__ = ["FORWARD_SUFFIX3", "compile_guard3", "generate_header3", "install"]
