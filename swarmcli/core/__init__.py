"""The model, the bottom layer: numpy, numba, scipy, shapely and FEM in SI units.

Parameters, networks and their raster, flow fields (analytic, FEM, imported), the kernels of
the minor loop, the engine that owns a trial's state and time, routes and autopilots. No
terminal, log or device is touched here.
"""
