"""The compiled minor loop (numba): the tables the kernels read (``tables``), lookups on the
grid (``region``), wall handling (``walls``), the minor steps (``minor_loop``), the set-up
kernels of a raster (``raster``) and the same physics for a GPU (``cuda``).

Kernels take arrays and scalars, allocate nothing, do no I/O and write a status per chain.
They import only numpy, numba and each other: no network, grid, flow solver or engine (the
engine decides what their statuses mean). ``tables`` imports numpy alone.
"""
