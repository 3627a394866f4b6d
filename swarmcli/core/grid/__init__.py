"""The simulation grid and a network rasterised onto it (``raster``): mask, wall distance and
normal, caps, cell kinds, and the tables the kernels read of them.

May import ``network`` and ``kernels`` (the set-up kernels and the tables' types); never the
flow, the engine or the autopilots.
"""
