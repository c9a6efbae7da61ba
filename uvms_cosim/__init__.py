"""uvms-cosim: FMI 2.0 (and FMI 3.0) co-simulation components for the robust NN control
of the manipulator of an underwater vehicle-manipulator system."""

__version__ = "0.1.0"
