"""FMI 2.0 contract layer compiled in front of pythonfmu's binary.

`install` turns an unzipped pythonfmu FMU into one whose ``binaries/linux64/<model>.so``
is a small C library (``guard.c`` plus tables generated from the declarations) that
checks every FMI call, answers violations with fmi2Error and a log message naming the
variable and what is allowed, and forwards valid calls to pythonfmu's library.

It also makes the FMU usable by hosts without Python (``embedded_python.c``): at the
first instantiation it starts an interpreter from an explicit configuration (PyConfig:
isolated, no site, no signal handlers, no locale change, nothing written), after
checking that the home holds a standard library, so that a bad runtime makes
fmi2Instantiate return NULL with a message instead of ending the host. The home is the
builder's Python, or for a standalone FMU (``install(..., standalone=True)``) the
runtime bundled under ``resources/python``. The host's environment is never changed,
and its ``PYTHONHOME`` / ``PYTHONPATH`` are ignored. Two variables are read:

``UVMS_COSIM_PYTHONHOME``
    Replaces the home (a Python of the builder's version).
``UVMS_COSIM_PYTHONPATH``
    Entries searched first (':'-separated).

Inside a Python process (fmpy, libcosimpy) the running interpreter is used when it is
the builder's Python version. Beside another version, a standalone FMU loads its
runtime and pythonfmu's binary into a link-map namespace of their own (``dlmopen``),
which the next FMUs of the process find again; the normal build returns NULL from
fmi2Instantiate and says why. Each host thread that calls in gets a Python thread
state kept across calls (released when the thread ends, or when it frees the last
instance), and the GIL is released between calls.
"""

from .build import FORWARD_SUFFIX, PythonEnvironment, compile_guard, generate_header, install

__all__ = ["FORWARD_SUFFIX", "PythonEnvironment", "compile_guard", "generate_header", "install"]
