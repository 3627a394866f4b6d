"""Compiled kernels (numba) of the minor loop: minor steps of every chain, one call a major step.

``advance`` moves every active chain through n_steps minor steps of the flow plus the
magnetic drift; ``minor_step`` is one step of one chain with wall handling and exits
(``walls``), ``fast_step`` the same step where no wall is near. The lookups and the
status and cell codes are in ``region`` (re-exported here, where callers look for
them); the tables are the named tuples of ``tables``. Same conventions as ``region``.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from swarmcli.core.kernels.region import (
    ACTIVE,
    CAP_NONE,
    CELL_CORNER,
    CELL_INSIDE,
    CELL_OUTSIDE,
    CELL_WALL,
    FIRST_OUTLET,
    INLET,
    INLINE,
    KERNEL,
    flow_at,
    inside_cell,
    locate,
)
from swarmcli.core.kernels.stamp import tie_caches
from swarmcli.core.kernels.walls import bounce_exact, crossed_cap, first_wall_crossed, reflect

__all__ = ["ACTIVE", "BLOCK", "CAP_NONE", "CELL_CORNER", "CELL_INSIDE",
           "CELL_OUTSIDE", "CELL_WALL", "CHUNK", "FAST_STEP", "FIRST_OUTLET", "INLET", "advance",
           "fast_step", "minor_step"]

CHUNK = 16  # particles advanced in lockstep by one thread (independent chains overlap in the CPU)
BLOCK = 64  # chunks of neighbouring particles that one thread advances together (see advance)
FAST_STEP = 0.99  # fast_step takes steps up to this many cells long (margin for rounding)


@njit(**INLINE)
def minor_step(i, k, pos, status, exit_time, vmx, vmy, t0, dt, friction, grid, flow, walls,
               region, caps):
    """One minor step of particle i (step k of the call)."""
    x0 = grid.x0
    y0 = grid.y0
    inv_h = grid.inv_h
    nx = grid.nx
    ny = grid.ny
    cell_line = region.cell_line
    lines = region.lines
    x = pos[i, 0]
    y = pos[i, 1]
    ix, iy, tx, ty = locate(x, y, x0, y0, inv_h, nx, ny)
    if ix < 0:
        return  # unreachable for a particle inside the region; never move it off the grid
    # flow is the (ny, nx, 2) velocity array flattened; unsigned indices spare numba's
    # negative-index handling on these eight loads of the hot path.
    b0 = np.uint64(iy * nx + ix) * np.uint64(2)
    b1 = b0 + np.uint64(2 * nx)
    u, v = flow_at(flow, b0, b1, tx, ty)
    dx = (u + vmx) * dt
    dy = (v + vmy) * dt
    qx = x + dx
    qy = y + dy
    jx, jy, _, _ = locate(qx, qy, x0, y0, inv_h, nx, ny)
    h = 1.0 / inv_h
    short = dx * dx + dy * dy <= h * h
    li = cell_line[np.uint64(jy * (nx - 1) + jx)] if (jx >= 0 and short) else -1
    if li >= 0:
        li = np.uint64(li)
        # The common case: a step no longer than a cell ends in an inside cell (line (0, 0, 1):
        # never hit) or in a cell crossed by one straight wall, the only wall within h of the
        # cell (grid._classify_cells), so that the step can only have crossed that wall and a
        # reflection landing within h needs no more tests.
        lx = lines[li, 0]
        ly = lines[li, 1]
        lc = lines[li, 2]
        if lx * qx + ly * qy + lc >= 0.0:
            pos[i, 0] = qx
            pos[i, 1] = qy
            return
        x, y, c, f = reflect(x, y, dx, dy, lx, ly, lx * x + ly * y + lc, friction, h * h,
                             grid, region, caps, walls)
    elif not short and walls.cell_walls[iy, ix] < 0:
        # A long step from a cell farther than the longest step from any wall or cap.
        pos[i, 0] = qx
        pos[i, 1] = qy
        return
    elif (not short and jx >= 0 and inside_cell(qx, qy, jx, jy, region)
          and first_wall_crossed(x, y, dx, dy, grid, walls) < 0):
        pos[i, 0] = qx
        pos[i, 1] = qy
        return
    else:
        # Near a corner the end point can be inside while the step cut through a wall (the
        # tip of a bifurcation's crotch): accept it only if it crossed none.
        if (jx >= 0 and region.cell_kind[jy, jx] == CELL_CORNER
                and inside_cell(qx, qy, jx, jy, region)
                and first_wall_crossed(x, y, dx, dy, grid, walls) < 0):
            pos[i, 0] = qx
            pos[i, 1] = qy
            return
        # The step leaves the region: through a cap, or into a wall near a corner.
        cap_ends = caps.ends
        first, last = 0, cap_ends.shape[0] - 1
        if jx >= 0:
            near = caps.cell_cap[jy, jx]
            if near == CAP_NONE:
                last = -1
            elif near >= 0:
                first = last = near
        c, f = crossed_cap(x, y, qx, qy, first, last, cap_ends, caps.outward)
        if c >= 0:
            x += f * dx
            y += f * dy
        else:
            x, y, c, f = bounce_exact(x, y, dx, dy, friction, grid, walls, region, caps)
    pos[i, 0] = x
    pos[i, 1] = y
    if c >= 0:
        status[i] = caps.status[c]
        exit_time[i] = t0 + (k + f) * dt


@njit(**KERNEL)
def advance(pos, status, exit_time, drift, per_trial, t0, dt, n_steps, friction, grid, flow,
            walls, region, caps, free, kicks, part, parts):
    """Advance every active particle of part ``part`` of ``parts`` by n_steps minor steps of
    dt, starting at time t0 (the parts together hold every particle once).

    pos (N, 2) m, status (N,) int16 and exit_time (N,) s are updated in place. The particles
    are those of a batch of independent trials, one trial after the other, per_trial each:
    particle i belongs to trial i // per_trial and has the magnetic drift velocity
    drift[trial] (m/s, (trials, 2)), constant over the call (a single trial is a batch of
    one). A particle moves with the interpolated flow plus that drift (quasi-static drag
    balance, design.md 3). A particle that crosses cap c gets status caps.status[c], its
    crossing point and time, and stops. grid, flow, walls, region, caps, free: the fields of
    a tables.KernelTables. kicks: (n_steps, N, 2) m/s, a random velocity added to particle
    i's drift in step k (Brownian motion, engine.brownian_kicks), or of shape (0, 0, 2): none
    (the drift alone, exactly as without the argument).

    A call advances CHUNK particles of one trial in lockstep, step by step: one particle's
    steps form a chain of dependent operations, and interleaving independent chains lets the
    CPU overlap them. Particles do not interact, so the order changes nothing in the
    results; the engine keeps large trials sorted by grid cell, so that neighbours in memory
    read the same table rows. Most steps take fast_step; the others take minor_step, with the
    same results. The parts run at once on several threads (region.in_parts): numba's
    parallel=True compiled the whole minor step into four more libraries (its gufunc and
    wrappers), most of the compile time of this kernel. A batch of small trials is one call,
    so that the per-call cost is paid once per major step of the batch, not once per trial.
    """
    n = pos.shape[0]
    xy = pos.reshape(2 * n)  # the same memory, flat: fast_step's loads need no row stride
    x0 = grid.x0
    y0 = grid.y0
    inv_h = grid.inv_h
    h = 1.0 / inv_h
    fast_sq = FAST_STEP * FAST_STEP * (h * h)
    x_end = float(grid.nx - 1)
    y_end = float(grid.ny - 1)
    cells_x = np.uint64(grid.nx - 1)
    noisy = kicks.shape[0] > 0
    trials = n // per_trial if per_trial > 0 else 0
    per_chunks = (per_trial + CHUNK - 1) // CHUNK  # chunks of one trial
    chunks = trials * per_chunks
    blocks = (chunks + BLOCK - 1) // BLOCK
    stride = _coprime_stride(blocks)
    total = blocks * BLOCK
    for b in range(part * total // parts, (part + 1) * total // parts):
        # Parts take contiguous ranges of b; block (b // BLOCK) * stride mod blocks deals
        # the blocks of neighbouring particles out over all of them, so that the threads
        # share the costly parts of the swarm (chains on walls) evenly.
        chunk = ((b // BLOCK) * stride) % blocks * BLOCK + b % BLOCK
        if chunk >= chunks:
            continue
        trial = chunk // per_chunks
        first = trial * per_trial + (chunk - trial * per_chunks) * CHUNK
        lo = np.uint64(first)  # unsigned indices: no negative-index handling
        hi = np.uint64(min((trial + 1) * per_trial, first + CHUNK))
        vmx = drift[trial, 0]
        vmy = drift[trial, 1]
        for k in range(n_steps):
            for i in range(lo, hi):
                if status[i] != ACTIVE:
                    continue
                vx = vmx
                vy = vmy
                if noisy:
                    vx += kicks[k, i, 0]
                    vy += kicks[k, i, 1]
                if fast_step(xy, i + i, vx, vy, dt, x0, y0, inv_h, x_end, y_end, cells_x,
                             fast_sq, flow, free):
                    continue
                minor_step(i, k, pos, status, exit_time, vx, vy, t0, dt, friction, grid,
                           flow, walls, region, caps)


@njit(**INLINE)
def _coprime_stride(m):
    """A stride near m times the golden ratio's fractional part with no factor in common
    with m (so that b -> b * stride mod m permutes 0..m-1)."""
    s = max(1, int(0.618034 * m))
    while True:
        a, c = s, m
        while c:
            a, c = c, a % c
        if a == 1:
            return s
        s += 1


@njit(**INLINE)
def fast_step(xy, j, vmx, vmy, dt, x0, y0, inv_h, x_end, y_end, cells_x, fast_sq, flow, free):
    """minor_step of the particle at xy[j], xy[j + 1] (the positions flattened, j = 2 i) where
    no wall is near: move it and return True, or return False (and move nothing) where
    minor_step must decide.

    free[c] (raster.free_cells) says that cell c and its eight neighbours are
    CELL_INSIDE cells, so that a step shorter than FAST_STEP cells from cell c ends in an
    inside cell, where minor_step accepts it without a test: the same arithmetic and the same
    result, without minor_step's end-cell lookups and branches.
    """
    j1 = j + np.uint64(1)  # y's index, unsigned: no negative-index handling
    x = xy[j]
    y = xy[j1]
    fx = (x - x0) * inv_h
    fy = (y - y0) * inv_h
    if not (fx >= 0.0 and fx < x_end and fy >= 0.0 and fy < y_end):
        return False
    # fx, fy >= 0: the signed conversions give the same integers and fractions as unsigned
    # ones, in one instruction each (x86 has no unsigned 64-bit conversion below AVX-512)
    sx = np.int64(fx)
    sy = np.int64(fy)
    ix = np.uint64(sx)
    iy = np.uint64(sy)
    c = iy * cells_x + ix
    if not free[c]:
        return False
    tx = fx - np.float64(sx)
    ty = fy - np.float64(sy)
    b0 = (c + iy) * np.uint64(2)  # node (iy, ix) of the flattened (ny, nx, 2) flow
    b1 = b0 + (cells_x + np.uint64(1)) * np.uint64(2)
    u, v = flow_at(flow, b0, b1, tx, ty)
    dx = (u + vmx) * dt
    dy = (v + vmy) * dt
    if not dx * dx + dy * dy <= fast_sq:
        return False
    xy[j] = x + dx
    xy[j1] = y + dy
    return True


tie_caches(globals(), __name__)  # last: before any kernel here is compiled or loaded
