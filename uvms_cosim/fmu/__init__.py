"""FMI 2.0 co-simulation adapters of the core components, and their build.

This package is shipped (in part) inside every FMU, so this file imports nothing:
the FMU carries only the modules its slave needs (see ``uvms_cosim.fmu_build``).
"""
