"""The physics and control core: parameters, arm, motors, plant, disturbance,
trajectory, controllers and the plain-Python closed loop. Imports numpy only.

This package is shipped inside every FMU, so this file imports nothing.
"""
