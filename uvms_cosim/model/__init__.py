"""The physics and control core: parameters, arm, motors, plant, disturbance,
trajectory, controllers and the plain-Python closed loop; the vehicle, the arm on a
moving base and the two coupled (vehicle, moving_base, coupled, spatial). Imports
numpy only.

This package is shipped inside every FMU, so this file imports nothing.
"""
