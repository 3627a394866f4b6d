"""Parametric sweeps: a grid of trial settings run by an autopilot, serially, in a process pool
or on a Dask cluster, with one summary row per trial (``swarm sweep``, schemas/sweep-v1.md)."""
