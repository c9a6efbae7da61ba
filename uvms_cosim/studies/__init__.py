"""Studies on top of the runs: metrics, figures and sweeps (store, report, Dask
driver). Imports the model, fmi and cosim packages.
"""
