"""Export to other toolchains: SSP 1.0 / OSP system structures and the libcosim
runner. Imports the fmi and cosim packages.
"""
