"""Co-simulation: scenarios, the master, the in-process runner and the service that
runs one scenario. Imports :mod:`uvms_cosim.model` and :mod:`uvms_cosim.fmi`; the
master itself imports neither, so it runs any FMI 2.0 or 3.0 FMUs.
"""
