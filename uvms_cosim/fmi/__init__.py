"""The FMU side: the declaration table, the pythonfmu slaves over the core, the
modelDescription completion, readmes and reference results, the compiled guard
layer, the build and ``validate``. Imports :mod:`uvms_cosim.model`.

This package is shipped (in part) inside every FMU, so this file imports nothing:
the FMU carries only the modules its slave needs (see :mod:`uvms_cosim.fmi.build`).
"""
