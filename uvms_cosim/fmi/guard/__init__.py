"""FMI 2.0 contract layer compiled in front of pythonfmu's binary.

`install` turns an unzipped pythonfmu FMU into one whose ``binaries/linux64/<model>.so``
is a small C library (``guard.c`` plus tables generated from the declarations) that
checks every FMI call, answers violations with fmi2Error and a log message naming the
variable and what is allowed, and forwards valid calls to pythonfmu's library. It also
makes the FMU loadable by hosts without Python: it depends on the builder's libpython
(rpath), promotes it to global scope before pythonfmu's library is loaded, and points
the embedded interpreter at the builder's Python where the host has not chosen one.

Environment variables read by the FMU when its host process has no Python running:

``UVMS_COSIM_PYTHONHOME``
    Used as PYTHONHOME, overriding everything else.
``UVMS_COSIM_PYTHONPATH``
    Used as PYTHONPATH (must provide numpy), overriding everything else.
``PYTHONHOME``, ``PYTHONPATH``
    Honoured as set; each one unset gets the builder's value baked in at build time
    (``sys.base_prefix``; the builder environment's site-packages).

Inside a Python process (fmpy, libcosimpy) none of these is touched: the running
interpreter is used, and it must be the same Python build as the builder's.
"""

from .build import FORWARD_SUFFIX, PythonEnvironment, compile_guard, generate_header, install

__all__ = ["FORWARD_SUFFIX", "PythonEnvironment", "compile_guard", "generate_header", "install"]
