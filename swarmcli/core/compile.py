"""Compiling the simulation kernels ahead of a trial: ``warm_kernels`` and its report.

numba compiles a kernel on its first call (a few seconds for ``kernels.advance`` on the 2-core
machine) and keeps it in its on-disk cache (``cache=True``), from which later processes load
it in milliseconds. ``warm_kernels`` makes those first calls on a tiny trial of the
``straight`` network, so that the first real major step compiles nothing; the live view
calls it in a background thread while it waits for the operator (the kernels release the
GIL, numba compiles under its own lock, and no kernel uses numba's parallel threading layer,
whose workqueue layer terminates the process when two threads launch parallel kernels at
once: kernels_region.in_parts). The kernels are compiled for one signature whatever network,
flow field or size a trial has (kernels_region.readonly), so that the tiny trial compiles
what every trial runs. The counts are numba's per process: kernels another thread compiles
meanwhile count too.

Where the cache goes is numba's choice, made per function when its module is imported: the
folder given by ``NUMBA_CACHE_DIR`` if set, else ``__pycache__`` beside the kernels' sources
if that is writable, else (a read-only install) numba's user-wide cache folder,
``$XDG_CACHE_HOME/numba`` or ``~/.cache/numba``. ``CompileReport.cache_dir`` says which.

Whether everything is cached cannot be known without trying: numba has no public way to look
a signature up in its cache without loading it, so there is no ``kernels_cached``; a warm-up
with everything cached costs a load (``CompileReport.seconds``, a fraction of a second).
"""

from __future__ import annotations

import time
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np


@dataclass(frozen=True)
class CompileReport:
    """What a warm-up did."""

    backend: str  # "cpu" or "cuda"
    seconds: float  # wall time of the warm-up
    compiled: int  # functions compiled now (numba cache misses; helpers count too)
    loaded: int  # functions loaded from numba's on-disk cache
    cache_dir: str  # where numba keeps these kernels' cache files ("" under NUMBA_DISABLE_JIT)

    def to_dict(self) -> dict:
        return asdict(self)


def warm_kernels(backend: str = "cpu", *, autopilot: bool = True,
                 sort: bool = True) -> CompileReport:
    """Compile, or load from numba's cache, every kernel a trial of this backend runs.

    That is the raster and start-position kernels and the minor loop (kernels.advance, or on
    cuda kernels_cuda.advance), plus, if ``autopilot``, the passes of every autopilot and, if
    ``sort``, the kernels that keep large cpu swarms (swarm.SORT_MIN_PARTICLES chains and
    more) sorted by cell. Safe to call from a background thread. The cuda kernel is compiled
    again in every process (numba's cache is not enabled for it: it was never tried on a GPU
    here); raises ParameterError where the backend cannot run (backend.check_backend).
    """
    from swarmcli.core.backend import check_backend

    check_backend(backend)
    start = time.perf_counter()
    before = _cache_counts(backend)
    _tiny_trial(backend, autopilot, sort)
    hits, misses = (a - b for a, b in zip(_cache_counts(backend), before, strict=True))
    return CompileReport(backend, time.perf_counter() - start, misses, hits, cache_dir())


def cache_dir() -> str:
    """The folder in which numba keeps the cache files of the cpu kernels (one folder for all:
    they share their sources' folder); "" when numba does not compile (NUMBA_DISABLE_JIT)."""
    from swarmcli.core import kernels

    stats = getattr(kernels.advance, "stats", None)
    return str(stats.cache_path) if stats is not None and stats.cache_path else ""


def kernel_dispatchers(backend: str = "cpu") -> list[Any]:
    """numba's dispatchers of the cpu kernels and their helpers (and of the cuda kernel on
    cuda): what warm_kernels counts, and what a test compares before and after a step."""
    from numba.core.dispatcher import Dispatcher

    from swarmcli.core import (
        control_kernel,
        kernels,
        kernels_raster,
        kernels_region,
        kernels_walls,
    )

    modules: list[Any] = [kernels_region, kernels_walls, kernels, kernels_raster, control_kernel]
    if backend == "cuda":
        from swarmcli.core import kernels_cuda

        modules.append(kernels_cuda)
    found: dict[int, Any] = {}
    for m in modules:
        for value in vars(m).values():
            # under the cuda simulator a cuda kernel is no Dispatcher: nothing to count
            if isinstance(value, Dispatcher) and value.py_func.__module__ == m.__name__:
                found[id(value)] = value
    return list(found.values())


def _cache_counts(backend: str) -> tuple[int, int]:
    """(cache hits, cache misses) summed over every signature of every kernel dispatcher."""
    hits = misses = 0
    for d in kernel_dispatchers(backend):
        stats = d.stats
        hits += sum(stats.cache_hits.values())
        misses += sum(stats.cache_misses.values())
    return hits, misses


def _tiny_trial(backend: str, autopilot: bool, sort: bool) -> None:
    """One major step of a few chains in ``straight`` (and what the options add): the same
    kernels and signatures as any trial of that backend."""
    from swarmcli.core.engine import Simulation
    from swarmcli.core.flow import analytic_flow
    from swarmcli.core.grid import rasterise
    from swarmcli.core.network import load_network
    from swarmcli.core.params import Params

    params = Params(particles=16)
    raster = rasterise(load_network("straight"), params.grid_spacing_m)
    flow = analytic_flow(raster, "poiseuille", params.flow_m_per_s)
    sim = Simulation(params, raster, flow, backend=backend)
    if autopilot:
        from swarmcli.core.control import controller_names, make_controller

        for name in controller_names():
            pilot = make_controller(name)
            pilot.reset(raster, sim.goal, params.gradient_limit_T_per_m)
            sim.major_step(pilot.command(sim.time_s, sim.positions, sim.status))
    sim.major_step((params.gradient_limit_T_per_m, 0.0))
    if sort and backend == "cpu":
        from swarmcli.core.swarm import HostSwarm
        from swarmcli.core.tables import kernel_tables

        host = HostSwarm(kernel_tables(raster, flow), np.array(sim.positions))
        host.sort()
        host.positions(0)  # back in the chains' order: unsort_state
