"""Parametric sweeps: a grid of trial settings run by an autopilot, serially, in a process pool
or on a Dask cluster, with one summary row per trial (``swarm sweep``, schemas/sweep-v1.md).

One way through: ``grid`` and ``plan`` say what to run, ``flows`` which flow fields are missing,
``study`` drives the order, ``worker`` says how one job runs and ``executor`` where (the only
importer of dask). May import session, view, plots, replay, device, importers and core; never
the report or the command line.
"""
