"""Compiled kernels (numba) of the 3-D minor loop with a CFD table's flow on a regular grid.

``advance_tubes_grid`` is ``tube_loop.advance_tubes`` with the flow of a grid
(``tube_tables.FlowGrid``, interpolated trilinearly and clamped to its box: grid_flow_at,
times the pulse's factor) in place of the capsules' Poiseuille profiles: the same chunks,
parts, drift, kicks, walls and discs. Its step (grid_step) takes the cells' fast path where
one capsule alone meets the chain's cell and no disc is near (``TubeCells.fast``: the step
ends in that capsule, or leaves it where it alone is within reach and is reflected off its
wall), else minor_step's tests after the flow (``tube_loop.take_step``). A kernel of its own,
so that the Poiseuille kernels keep no branch for it.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from swarmcli.core.kernels.minor_loop import BLOCK, CHUNK, _coprime_stride
from swarmcli.core.kernels.region import ACTIVE, INLINE, KERNEL
from swarmcli.core.kernels.stamp import tie_caches
from swarmcli.core.kernels.tube_loop import cell_of, take_step
from swarmcli.core.kernels.tube_walls import capsule_d2, reflect_off

__all__ = ["advance_tubes_grid", "grid_flow_at", "grid_flow_points"]


@njit(**INLINE)
def grid_flow_at(x, y, z, flow):
    """The velocity (m/s) at (x, y, z) of a field on a regular grid (tube_tables.FlowGrid):
    trilinear, clamped to the grid's box."""
    fx = min(max((x - flow.x0) * flow.inv_hx, 0.0), flow.nx - 1.0)
    fy = min(max((y - flow.y0) * flow.inv_hy, 0.0), flow.ny - 1.0)
    fz = min(max((z - flow.z0) * flow.inv_hz, 0.0), flow.nz - 1.0)
    ix = min(np.int64(fx), flow.nx - 2)
    iy = min(np.int64(fy), flow.ny - 2)
    iz = min(np.int64(fz), flow.nz - 2)
    tx = fx - ix
    ty = fy - iy
    tz = fz - iz
    g = flow.velocity
    out0 = 0.0
    out1 = 0.0
    out2 = 0.0
    for cz in range(2):
        wz = tz if cz == 1 else 1.0 - tz
        for cy in range(2):
            wy = wz * (ty if cy == 1 else 1.0 - ty)
            for cx in range(2):
                wgt = wy * (tx if cx == 1 else 1.0 - tx)
                out0 += wgt * g[iz + cz, iy + cy, ix + cx, 0]
                out1 += wgt * g[iz + cz, iy + cy, ix + cx, 1]
                out2 += wgt * g[iz + cz, iy + cy, ix + cx, 2]
    return out0, out1, out2


@njit(**INLINE)
def grid_step(i, k, pos, status, exit_time, vx, vy, vz, t0, dt, friction, cells, rows, discs,
              flow, scale):
    """minor_step with the flow of a grid (scaled by ``scale``: the pulse's factor) instead
    of the capsules' Poiseuille profiles: a step that ends in the one capsule of a cell's
    fast path (or leaves it where it alone is within reach) moves at once, as in fast_step;
    every other takes minor_step's tests (take_step)."""
    x = pos[i, 0]
    y = pos[i, 1]
    z = pos[i, 2]
    u, v, w = grid_flow_at(x, y, z, flow)
    dx = (scale * u + vx) * dt
    dy = (scale * v + vy) * dt
    dz = (scale * w + vz) * dt
    c = cell_of(x, y, z, cells)
    every = c < 0
    lo = 0
    hi = rows.shape[0]
    if not every:
        lo = cells.ptr[c]
        hi = cells.ptr[c + 1]
        kf = cells.fast[c]
        if kf >= 0 and dx * dx + dy * dy + dz * dz <= cells.margin * cells.margin:
            s = np.int64(kf)
            qx = x + dx
            qy = y + dy
            qz = z + dz
            q2, tq = capsule_d2(rows, s, qx, qy, qz)
            if q2 <= rows[s, 7] * rows[s, 7] or cells.lone[c] != 0:
                if not q2 <= rows[s, 7] * rows[s, 7]:
                    qx, qy, qz = reflect_off(x, y, z, dx, dy, dz, friction, s, rows, q2, tq)
                pos[i, 0] = qx
                pos[i, 1] = qy
                pos[i, 2] = qz
                return
    take_step(i, k, pos, status, exit_time, x, y, z, c, every, lo, hi, dx, dy, dz, t0, dt,
              friction, cells, rows, discs, -1)


@njit(**KERNEL)
def advance_tubes_grid(pos, status, exit_time, drift, per_trial, t0, dt, n_steps, friction,
                       cells, rows, discs, flow, scale, kicks, part, parts):
    """advance_tubes with the flow of a grid (tube_tables.FlowGrid, times ``scale``) in place
    of the capsules' speeds: the same chunks, parts, drift, kicks, walls and discs."""
    n = pos.shape[0]
    noisy = kicks.shape[0] > 0
    trials = n // per_trial if per_trial > 0 else 0
    per_chunks = (per_trial + CHUNK - 1) // CHUNK
    chunks = trials * per_chunks
    blocks = (chunks + BLOCK - 1) // BLOCK
    stride = _coprime_stride(blocks)
    total = blocks * BLOCK
    for b in range(part * total // parts, (part + 1) * total // parts):
        chunk = ((b // BLOCK) * stride) % blocks * BLOCK + b % BLOCK
        if chunk >= chunks:
            continue
        trial = chunk // per_chunks
        first = trial * per_trial + (chunk - trial * per_chunks) * CHUNK
        hi = min((trial + 1) * per_trial, first + CHUNK)
        gx = drift[trial, 0]
        gy = drift[trial, 1]
        gz = drift[trial, 2]
        for k in range(n_steps):
            for i in range(first, hi):
                if status[i] != ACTIVE:
                    continue
                vx = gx
                vy = gy
                vz = gz
                if noisy:
                    vx += kicks[k, i, 0]
                    vy += kicks[k, i, 1]
                    vz += kicks[k, i, 2]
                grid_step(i, k, pos, status, exit_time, vx, vy, vz, t0, dt, friction, cells,
                          rows, discs, flow, scale)


@njit(**KERNEL)
def grid_flow_points(points, out, flow):
    """out[i] = the grid's field at points[i] (m/s): what grid_step moves a chain with."""
    for i in range(points.shape[0]):
        u, v, w = grid_flow_at(points[i, 0], points[i, 1], points[i, 2], flow)
        out[i, 0] = u
        out[i, 1] = v
        out[i, 2] = w



tie_caches(globals(), __name__)  # last: before any kernel here is compiled or loaded
