"""The model, the bottom layer: numpy, numba, scipy, shapely and FEM in SI units, no I/O.

Its rooms, each a layer that imports only the layers below it (import-linter checks it):

    compile            warm-up of every kernel ahead of a trial (uses all below)
    engine | control   one trial's state, time and outcomes | the autopilots that steer it
    flow               flow fields on the grid: FEM, analytic, imported from CFD tables
    grid               the simulation grid and a network rasterised onto it
    network | kernels | model | field
                       vessel networks and their geometry | the compiled minor loop and the
                       tables it reads | the physical and numerical parameters | the rig's
                       magnetic field: coil maps, multipole models, currents for a request

No terminal, log, device or cluster library is imported here.
"""
