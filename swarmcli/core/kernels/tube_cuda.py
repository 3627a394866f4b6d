"""CUDA kernel (numba.cuda) of the 3-D minor loop: ``tube_loop``'s physics, one thread a chain.

One source of the physics, as for 2-D (``kernels.cuda``): every scalar helper of
``tube_walls`` and ``tube_loop`` (capsule_d2 ... fast_step, zone_move, minor_step) is compiled
a second time from its Python source as a CUDA device function, with every product rounded
on its own (``kernels.cuda.rounded_copy``: no fused multiply-adds, as on the CPU) and the
names of the other helpers bound to their device copies. Only ``advance_tubes``, whose loop
over chunks of chains is a CPU idea, is written again here, with one thread per chain taking
the same path per step as the CPU (zone, cells' fast path or the general step), so that the
results are the CPU's bit for bit.

Importing this module imports numba.cuda; ``engine.tubes`` imports it only for a trial on the
cuda backend. ``NUMBA_ENABLE_CUDASIM=1`` runs it in numba's simulator, without a GPU.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numba import cuda

from swarmcli.core.kernels import cuda as kernels_cuda
from swarmcli.core.kernels import tube_loop, tube_walls
from swarmcli.core.kernels.stamp import tie_caches
from swarmcli.core.kernels.tube_tables import Discs, TubeCells

ACTIVE = tube_loop.ACTIVE
THREADS_PER_BLOCK = 128

SHARED_HELPERS = {
    tube_walls: ("capsule_d2", "candidate", "inside_or_nearest", "crossed_disc",
                 "reflect_off"),
    tube_loop: ("cell_of", "flow_at", "take_step", "minor_step", "zone_move", "fast_move",
                "wall_move", "fast_step"),
}


def _device_copies() -> dict[str, Any]:
    namespace: dict[str, Any] = {}
    for module in SHARED_HELPERS:
        namespace.update(vars(module))
    # numba's CUDA target fails to type the builtins max and min of two numbers
    namespace.update(max=kernels_cuda._max2, min=kernels_cuda._min2,
                     mul_rn=kernels_cuda.mul_rn)
    names = [(m, n) for m, ns in SHARED_HELPERS.items() for n in ns]
    for module, name in names:
        f = getattr(module, name).py_func
        namespace[name] = cuda.jit(device=True)(kernels_cuda.rounded_copy(f, namespace))
    return {name: namespace[name] for _, name in names}


DEVICE = _device_copies()
fast_step = DEVICE["fast_step"]
minor_step = DEVICE["minor_step"]


@cuda.jit(cache=True)
def advance_tubes(pos, xyz, status, exit_time, home, drift, kicks, per_trial, t0, dt, n_steps,
                  friction, x0, y0, z0, inv_h, nx, ny, nz, margin, ptr, ids, cap, fast, lone,
                  rows, centre, outward, radius, disc_status, speed):
    """Advance chain i (one thread each) by n_steps minor steps of dt from time t0:
    tube_loop.advance_tubes on the GPU. xyz is pos's memory flattened; the arguments after
    ``friction`` are the fields of tube_tables.TubeCells and Discs spelt out (plain arrays
    and scalars: what the GPU target and its simulator prepare alike), gathered into the
    named tuples again here."""
    # numba types an @intrinsic's call as its typing function's, typing context first
    i: int = cuda.grid(1)  # type: ignore[call-arg]
    if i >= pos.shape[0] or status[i] != ACTIVE:
        return
    trial = i // per_trial
    cells = TubeCells(x0, y0, z0, inv_h, nx, ny, nz, margin, ptr, ids, cap, fast, lone)
    discs = Discs(centre, outward, radius, disc_status)
    ends = (float(nx), float(ny), float(nz))
    unx = np.uint64(nx)
    uny = np.uint64(ny)
    fast_sq = margin * margin
    ui = np.uint64(i)
    j = ui * np.uint64(3)
    noisy = kicks.shape[0] > 0
    for k in range(n_steps):
        vx = drift[trial, 0]
        vy = drift[trial, 1]
        vz = drift[trial, 2]
        if noisy:
            vx += kicks[k, i, 0]
            vy += kicks[k, i, 1]
            vz += kicks[k, i, 2]
        if not fast_step(xyz, ui, j, vx, vy, vz, dt, friction, x0, y0, z0, inv_h, ends, unx,
                         uny, fast_sq, fast, lone, home, rows, speed):
            minor_step(i, k, pos, status, exit_time, vx, vy, vz, t0, dt, friction, cells,
                       rows, discs, speed)
            if status[i] != ACTIVE:
                return


def launch(n: int, *args: Any) -> None:
    """Launch ``advance_tubes`` over n chains (args as it takes them, device arrays)."""
    if n == 0:
        return
    blocks = (n + THREADS_PER_BLOCK - 1) // THREADS_PER_BLOCK
    advance_tubes[blocks, THREADS_PER_BLOCK](*args)


tie_caches(globals(), __name__)
