"""Compiling the simulation kernels ahead of a trial: ``warm_kernels`` and its report.

numba compiles a kernel on its first call (a few seconds for ``kernels.advance`` on the 2-core
machine) and keeps it in its on-disk cache (``cache=True``), from which later processes load
it in milliseconds. ``warm_kernels`` makes those first calls on a tiny trial of the
``straight`` network, so that the first real major step compiles nothing; the live view
calls it in a background thread while it waits for the operator (the kernels release the
GIL, numba compiles under its own lock, and no kernel uses numba's parallel threading layer,
whose workqueue layer terminates the process when two threads launch parallel kernels at
once: kernels.region.in_parts). The kernels are compiled for one signature whatever network,
flow field or size a trial has (kernels.region.readonly), so that the tiny trial compiles
what every trial runs. The counts are numba's per process: kernels another thread compiles
meanwhile count too.

Where the cache goes is numba's choice, made per function when its module is imported: the
folder given by ``NUMBA_CACHE_DIR`` if set, else ``__pycache__`` beside the kernels' sources
if that is writable, else (a read-only install) numba's user-wide cache folder,
``$XDG_CACHE_HOME/numba`` or ``~/.cache/numba``. ``CompileReport.cache_dir`` says which.

Whether everything is cached cannot be known without trying: numba has no public way to look
a signature up in its cache without loading it, so there is no ``kernels_cached``; a warm-up
with everything cached costs a load (``CompileReport.seconds``, a fraction of a second).

numba compiles under one lock per process, so one process compiles serially (8 s on the 2-core
machine). When the cache looks cold (``kernels.advance`` neither compiled here nor in a current
index file of the cache folder, read through numba's internals: ``_cached``) and this process
may use two CPUs or more, a helper process compiles the raster and start-position kernels, the
autopilots' passes and the sort kernels (``_helper_main``) while this one compiles the minor
loop (``advance`` and its helpers, half of the whole) on empty tables of the real tables' types
(``_minor_loop``: no raster needed first); then this process runs the whole tiny trial, which
loads the helper's kernels from the cache. On the quiet 2-core machine a cold warm-up then
takes about 4.8 s instead of 8: this process's part (numba's start-up, then the minor loop) is
the longer, the helper's takes about 4 s. The helper imports the modules this process imported
(its ``sys.path`` is this one's, its environment the same), so numba picks the same cache
folder; that is checked. A helper that fails, outlasts HELPER_TIMEOUT_S or caches elsewhere
costs only its time: this process compiles what is missing, as it would alone.
"""

from __future__ import annotations

import contextlib
import json
import os
import subprocess
import sys
import time
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np


@dataclass(frozen=True)
class CompileReport:
    """What a warm-up did."""

    backend: str  # "cpu" or "cuda"
    seconds: float  # wall time of the warm-up
    compiled: int  # functions compiled now, here or in the helper process (numba cache
    # misses; helpers count too; one that both processes compiled counts once)
    loaded: int  # functions loaded from numba's on-disk cache (not those the helper compiled)
    cache_dir: str  # where numba keeps these kernels' cache files ("" under NUMBA_DISABLE_JIT)
    helper_process: bool = False  # a second process compiled part of them (counted above)

    def to_dict(self) -> dict:
        return asdict(self)


def warm_kernels(backend: str = "cpu", *, autopilot: bool = True,
                 sort: bool = True, load: bool = True, rig: bool = False, plane: bool = True,
                 tubes: bool = False) -> CompileReport:
    """Compile, or load from numba's cache, every kernel a trial of this backend runs.

    That is the raster and start-position kernels and the minor loop (kernels.advance, or on
    cuda kernels.cuda.advance), plus, if ``autopilot``, the passes of every autopilot and, if
    ``sort``, the kernels that keep large cpu swarms (swarm.SORT_MIN_PARTICLES chains and
    more) sorted by cell; on a cold cache with two CPUs, partly in a helper process (see the
    module's docstring). Safe to call from a background thread. The cuda kernel is compiled
    again in every process (numba's cache is not enabled for it: it was never tried on a GPU
    here); raises ParameterError where the backend cannot run (backend.check_backend).

    ``load=False``: only fill numba's cache, for a process that runs no trial (``swarm
    warmup``): when the helper process compiled its part, this process does not load it
    afterwards (the last tiny trial, a load of a fifth of a second), since it would only drop it.
    ``rig``: also the minor loop under a rig's coils (kernels.rig_loop: swarm steer --rig).
    ``tubes``: also the 3-D minor loop, in the tubes' Poiseuille flow and in a 3-D CFD
    table's grid (kernels.tube_loop, tube_grid: a trial in a 3-D network, cpu only);
    ``plane=False``: none of the 2-D kernels (a 3-D session needs only the 3-D ones).
    """
    from swarmcli.core.engine.backend import check_backend

    check_backend(backend)
    start = time.perf_counter()
    before = _cache_counts(backend)
    helper = (_start_helper(autopilot, sort)
              if plane and _helper_pays(backend, autopilot, sort) else None)
    theirs: dict[str, int] | None = None
    minor_loop = False
    if helper is not None:
        try:
            _minor_loop()
            minor_loop = True
        except Exception:  # the whole tiny trial below compiles it (and says what is wrong)
            pass
        except BaseException:
            _stop(helper)
            raise
        theirs = _helper_result(helper, start + HELPER_TIMEOUT_S - time.perf_counter())
    if plane and (load or theirs is None or not minor_loop):  # else both parts are cached
        _tiny_trial(backend, autopilot, sort)
    if rig and backend == "cpu":
        _rig_step()
    if tubes and backend == "cpu":
        _tube_steps()
    after = _cache_counts(backend)
    hits = {k: h - before.get(k, (0, 0))[0] for k, (h, _) in after.items()}
    compiled = {k: m - before.get(k, (0, 0))[1] for k, (_, m) in after.items()}
    for k, m in (theirs or {}).items():
        compiled[k] = max(compiled.get(k, 0), m)
    # loading what the helper has just compiled is no load from an earlier run's cache
    loaded = sum(n for k, n in hits.items() if not compiled.get(k))
    return CompileReport(backend, time.perf_counter() - start, sum(compiled.values()), loaded,
                         cache_dir(), theirs is not None)


def cache_dir() -> str:
    """The folder in which numba keeps the cache files of the cpu minor loop; "" when numba
    does not compile (NUMBA_DISABLE_JIT). numba keeps one folder per source folder, so the
    autopilots' pass (core/control) is cached beside it, under the same root."""
    from swarmcli.core.kernels import minor_loop as kernels

    stats = getattr(kernels.advance, "stats", None)
    return str(stats.cache_path) if stats is not None and stats.cache_path else ""


def kernel_dispatchers(backend: str = "cpu") -> list[Any]:
    """numba's dispatchers of the cpu kernels and their helpers (and of the cuda kernel on
    cuda): what warm_kernels counts, and what a test compares before and after a step."""
    from numba.core.dispatcher import Dispatcher

    from swarmcli.core.control import expert_pass as control_kernel
    from swarmcli.core.kernels import minor_loop as kernels
    from swarmcli.core.kernels import raster as kernels_raster
    from swarmcli.core.kernels import region as kernels_region
    from swarmcli.core.kernels import tube_grid, tube_loop, tube_walls
    from swarmcli.core.kernels import walls as kernels_walls

    modules: list[Any] = [kernels_region, kernels_walls, kernels, kernels_raster, control_kernel,
                          tube_walls, tube_loop, tube_grid]
    if backend == "cuda":
        from swarmcli.core.kernels import cuda as kernels_cuda

        modules.append(kernels_cuda)
    found: dict[int, Any] = {}
    for m in modules:
        for value in vars(m).values():
            # under the cuda simulator a cuda kernel is no Dispatcher: nothing to count
            if isinstance(value, Dispatcher) and value.py_func.__module__ == m.__name__:
                found[id(value)] = value
    return list(found.values())


def _cache_counts(backend: str) -> dict[str, tuple[int, int]]:
    """module.qualname -> (cache hits, cache misses) summed over its signatures, for every
    kernel dispatcher (the same names in the helper process)."""
    counts = {}
    for d in kernel_dispatchers(backend):
        stats = d.stats
        counts[f"{d.py_func.__module__}.{d.py_func.__qualname__}"] = (
            sum(stats.cache_hits.values()), sum(stats.cache_misses.values()))
    return counts


def _minor_loop() -> None:
    """The cpu minor loop (kernels.advance and its helpers) compiled before any other kernel:
    one major step of a swarm of no chains on empty tables of the real tables' types
    (tables.empty_tables), as ``Simulation.major_step`` steps a swarm, so that no raster (and
    none of the raster kernels, which the helper process compiles meanwhile) comes first."""
    from swarmcli.core.engine.swarm import HostSwarm
    from swarmcli.core.kernels.tables import empty_tables
    from swarmcli.core.model.params import Params

    params = Params()
    swarm = HostSwarm(empty_tables(), np.zeros((0, 2)))
    swarm.advance(np.zeros((1, 2)), 0.0, params.dt_s, params.minor_steps, params.friction)


def _rig_step() -> None:
    """One major step of a few chains in ``straight`` through the coils of a tiny rig (one
    coil, one dipole: engine.coils, kernels.rig_loop): the signatures of every rig's."""
    from swarmcli.core.engine.coils import CoilDrive, RigOptions
    from swarmcli.core.engine.simulation import Simulation
    from swarmcli.core.field.mpem import Multipole, Sources
    from swarmcli.core.flow.field import analytic_flow
    from swarmcli.core.grid.raster import rasterise
    from swarmcli.core.model.params import Params
    from swarmcli.core.network.vessels import load_network

    params = Params(particles=16)
    raster = rasterise(load_network("straight"), params.grid_spacing_m)
    flow = analytic_flow(raster, "poiseuille", params.flow_m_per_s)
    dipole = Sources(np.array([[-0.05, 0.0, 0.0]]), np.array([[1.0, 0.0, 0.0]]),
                     np.array([1e-7]))
    rig = Multipole("warm-up", ["coil"], np.array([[-0.01, 0.01]] * 3), "mpem", True,
                    [dipole])
    drive = CoilDrive(rig, RigOptions(max_current_A=1000.0), params, raster.network.polygon)
    Simulation(params, raster, flow, drive=drive).major_step((0.1, 0.0))


# The 3-D warm-up's network: one tube 2 mm long, 1 mm across, along x (swarm-network v2)
TINY_TUBE = {"format": "swarm-network", "version": 2, "units": "mm", "name": "warm-up-tube",
             "nodes": {"in": [0, 0, 0], "out": [2, 0, 0]},
             "vessels": [{"from": "in", "to": "out", "radius": 0.5}],
             "inlet": "in", "outlets": ["out"]}


def _tube_steps() -> None:
    """One major step of a few chains in a tiny tube, in its Poiseuille flow and in a CFD
    table of it (a COMSOL-style lattice made here: core.flow.cfd_grid3d): the signatures of
    every 3-D trial's minor loop (engine.tubes)."""
    from swarmcli.core.engine.tubes import TubeTrial
    from swarmcli.core.flow.cfd_grid3d import grid_field, parse_table_3d
    from swarmcli.core.model.params import Params
    from swarmcli.core.network.tubes import parse_tubes

    net = parse_tubes(json.dumps(TINY_TUBE), "builtin:warm-up-tube")
    params = Params(particles=16)
    TubeTrial(params, net).major_step((0.1, 0.0, 0.0))
    h = 0.1  # mm: a lattice over the tube, Poiseuille's profile at the trial's flow
    z, y, x = (a.ravel() for a in np.meshgrid(np.arange(-0.6, 0.61, h), np.arange(-0.6, 0.61, h),
                                              np.arange(0.0, 2.01, h), indexing="ij"))
    u = params.flow_m_per_s * 1e3 * np.clip(1 - (y ** 2 + z ** 2) / 0.25, 0.0, None)
    rows = "\n".join(f"{a:.3f} {b:.3f} {c:.3f} {d:.6g} 0 0" for a, b, c, d in
                     zip(x, y, z, u, strict=True))
    text = f"% Length unit: mm\n% x  y  z  u (mm/s)  v (mm/s)  w (mm/s)\n{rows}\n"
    field = grid_field(net, parse_table_3d(text, "warm-up.txt"), "warm-up.txt")
    TubeTrial(params, net, field=field).major_step((0.1, 0.0, 0.0))


def _tiny_trial(backend: str, autopilot: bool, sort: bool, minor_loop: bool = True) -> None:
    """One major step of a few chains in ``straight`` (and what the options add): the same
    kernels and signatures as any trial of that backend. Without ``minor_loop``, no major step
    (the helper process): the autopilots command and the swarm is sorted, but nothing moves."""
    from swarmcli.core.engine.simulation import Simulation
    from swarmcli.core.flow.field import analytic_flow
    from swarmcli.core.grid.raster import rasterise
    from swarmcli.core.model.params import Params
    from swarmcli.core.network.vessels import load_network

    params = Params(particles=16)
    raster = rasterise(load_network("straight"), params.grid_spacing_m)
    flow = analytic_flow(raster, "poiseuille", params.flow_m_per_s)
    sim = Simulation(params, raster, flow, backend=backend)
    if autopilot:
        from swarmcli.core.control.autopilots import controller_names, make_controller

        for name in controller_names():
            pilot = make_controller(name)
            pilot.reset(raster, sim.goal, params.gradient_limit_T_per_m)
            command = pilot.command(sim.time_s, sim.positions, sim.status)
            if minor_loop:
                sim.major_step(command)
        # the expert's pass for when only chains in wrong branches are left, which a tiny
        # trial does not reach
        from swarmcli.core.control.expert_pass import gather_at_nodes
        from swarmcli.core.control.maps import goal_map

        gmap = goal_map(raster, sim.goal)
        n = len(sim.status)
        gather_at_nodes(sim.positions, sim.status, raster.grid.scalars(), gmap.direction,
                        gmap.distance, np.empty((n, 2)), np.empty(n))
    if minor_loop:
        sim.major_step((params.gradient_limit_T_per_m, 0.0))
    if sort and backend == "cpu":
        from swarmcli.core.engine.swarm import HostSwarm, kernel_tables

        host = HostSwarm(kernel_tables(raster, flow), np.array(sim.positions))
        host.sort()
        host.positions(0)  # back in the chains' order: unsort_state


# A helper still compiling after this long (from the warm-up's start) is stopped and this
# process compiles the rest itself: its part takes 3-4 s on the quiet 2-core machine.
HELPER_TIMEOUT_S = 60.0
HELPER_NICE = 5  # the helper's priority below this process's (os.nice)
# The helper's program: this process's sys.path, exactly (-P: not its working folder first),
# so that it imports these very modules and numba gives their kernels the same cache files.
_HELPER_CODE = ("import json, sys; sys.path[:] = json.loads(sys.argv[1]); "
                "from swarmcli.core.compile import _helper_main; _helper_main(sys.argv[2])")


def _helper_pays(backend: str, autopilot: bool, sort: bool) -> bool:
    """A helper process would compile for real beside this one: a cpu warm-up, two usable
    CPUs, and a cold cache for the minor loop and for some of the helper's part (the raster,
    start-position and sort kernels, and the autopilots' passes if ``autopilot``). On any
    doubt (numba's internals not as expected): no."""
    if backend != "cpu" or _usable_cpus() < 2:
        return False
    try:
        from numba.core.dispatcher import Dispatcher

        from swarmcli.core.control import expert_pass as control_kernel
        from swarmcli.core.kernels import minor_loop as kernels
        from swarmcli.core.kernels import raster as kernels_raster
        from swarmcli.core.kernels import region as kernels_region

        # under NUMBA_DISABLE_JIT a kernel is its Python function: nothing to compile
        if not isinstance(kernels.advance, Dispatcher) or _cached(kernels.advance):
            return False
        theirs = {kernels_raster.__name__, kernels_region.__name__}
        if autopilot:
            theirs.add(control_kernel.__name__)
        return any(not _cached(d) for d in kernel_dispatchers(backend)
                   if d.py_func.__module__ in theirs)
    except Exception:  # a numba without these internals: the serial warm-up, as before
        return False


def kernels_look_cached(tubes: bool = False) -> bool:
    """Whether numba's cache holds the cpu minor loop (a current index file for
    kernels.advance, or compiled in this process; ``tubes``: the 3-D one,
    tube_loop.advance_tubes): a warm-up would then load rather than compile. False on any
    doubt (numba's internals not as expected, NUMBA_DISABLE_JIT)."""
    try:
        from numba.core.dispatcher import Dispatcher

        if tubes:
            from swarmcli.core.kernels.tube_loop import advance_tubes as loop
        else:
            from swarmcli.core.kernels.minor_loop import advance as loop
        return isinstance(loop, Dispatcher) and _cached(loop)
    except Exception:
        return False


def _usable_cpus() -> int:
    """The CPUs this process may run on (its affinity, where the system has one)."""
    try:
        return len(os.sched_getaffinity(0))
    except (AttributeError, OSError):
        return os.cpu_count() or 1


def _cached(dispatcher: Any) -> bool:
    """Compiled in this process, or a current index of cached signatures in numba's cache
    folder (its version, this source): what numba would load instead of compiling."""
    return bool(dispatcher.signatures) or bool(dispatcher._cache._cache_file._load_index())


_helpers: set[subprocess.Popen] = set()  # the helper processes started and not yet waited for


def _start_helper(autopilot: bool, sort: bool) -> subprocess.Popen | None:
    """The helper process, started (None if it cannot be)."""
    if not sys.executable:
        return None
    options = json.dumps({"autopilot": autopilot, "sort": sort})
    try:
        helper = subprocess.Popen([sys.executable, "-P", "-c", _HELPER_CODE,
                                   json.dumps(sys.path), options],
                                  stdin=subprocess.DEVNULL, stdout=subprocess.PIPE,
                                  stderr=subprocess.DEVNULL, text=True)
    except OSError:
        return None
    _helpers.add(helper)
    return helper


def stop_helpers() -> None:
    """Kill the helper processes still compiling (the process ends before its warm-up does:
    ``session.warm.exit_now``), so that none outlives it. Safe from another thread than the
    warm-up's; waits for nothing."""
    for helper in list(_helpers):
        with contextlib.suppress(OSError):
            helper.kill()


def _helper_result(helper: subprocess.Popen, timeout_s: float) -> dict[str, int] | None:
    """module.qualname -> functions the helper compiled, once it has ended; None if it
    failed, outlasted ``timeout_s`` (then it is stopped) or cached in another folder."""
    try:
        out, _ = helper.communicate(timeout=max(0.0, timeout_s))
    except subprocess.TimeoutExpired:
        _stop(helper)
        return None
    except BaseException:
        _stop(helper)
        raise
    finally:
        _helpers.discard(helper)
    if helper.returncode != 0:
        return None
    try:
        report = json.loads(out.splitlines()[-1])
        if report["cache_dir"] != cache_dir():
            return None
        return {str(k): int(v) for k, v in report["compiled"].items()}
    except (ValueError, LookupError, TypeError, AttributeError):
        return None


def _stop(helper: subprocess.Popen) -> None:
    helper.kill()
    helper.communicate()
    _helpers.discard(helper)


def _helper_main(options: str) -> None:
    """The helper process: the tiny trial without its minor loop; prints one JSON line with
    what it compiled (module.qualname -> count) and its cache folder. It runs at a lower
    priority (HELPER_NICE): its part is the shorter, and where other work holds a core the
    minor loop, which decides when the warm-up ends, keeps the CPU it needs."""
    kw = json.loads(options)
    with contextlib.suppress(AttributeError, OSError):  # no nice() on this system: as is
        os.nice(HELPER_NICE)
    before = _cache_counts("cpu")
    _tiny_trial("cpu", bool(kw["autopilot"]), bool(kw["sort"]), minor_loop=False)
    compiled = {k: m - before.get(k, (0, 0))[1] for k, (_, m) in _cache_counts("cpu").items()}
    print(json.dumps({"compiled": {k: n for k, n in compiled.items() if n},
                      "cache_dir": cache_dir()}), flush=True)
