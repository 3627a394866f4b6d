"""Flow fields on the simulation grid: the type the engine and kernels read and how it is built
(``field``), the finite element solve (``fem``; its Newton steps' matrices in ``fem_forms``),
the analytic fields (``analytic``), and CFD exports read as their tools write them
(``cfd_tables``, ``cfd_field``) and resampled onto a network's grid (``imported``); and the
flow of a 3-D network of tubes, Hagen-Poiseuille per vessel in a resistance network
(``tube_network``).

May import ``grid``, ``network`` and ``kernels``; never the engine or the autopilots.
"""
