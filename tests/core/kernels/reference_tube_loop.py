"""The 3-D minor loop's chunk loop as it was before its lanes (tube_lanes), kept as the
reference that tests/core/kernels/test_tube_lanes.py compares ``tube_loop.advance_tubes``
with, bit for bit. It calls the kernels' own helpers (fast_move, wall_move, minor_step):
what the lanes replaced is this loop, which took each chain's fast step one by one."""

from __future__ import annotations

import numpy as np
from numba import njit

from swarmcli.core.kernels.minor_loop import BLOCK, CHUNK, _coprime_stride
from swarmcli.core.kernels.region import ACTIVE
from swarmcli.core.kernels.tube_loop import GENERAL, WALL, fast_move, minor_step, wall_move


@njit(nogil=True)
def advance_tubes(pos, status, exit_time, home, drift, per_trial, t0, dt, n_steps, friction,
                  cells, rows, discs, speed, kicks, part, parts):
    """Advance every active chain of part ``part`` of ``parts`` by n_steps minor steps of dt
    from time t0: ``minor_loop.advance`` in 3-D.

    pos (N, 3) m, status (N,) int16, exit_time (N,) s and home (N,) int32 (a hint: the
    capsule of chain i's last fast step, -1 none; any value in -1 .. S - 1 gives the same
    steps) are updated in place; chain i
    belongs to trial i // per_trial and moves with the flow plus drift[trial] (m/s,
    (trials, 3)) plus kicks[k, i] (m/s, (n_steps, N, 3); shape (0, 0, 3): none). cells,
    discs: tube_tables.TubeCells and Discs; rows: Capsules.rows; speed: (S,) m/s, each
    capsule's mean speed along its axis (the pulse's factor already in it). Chunks of
    neighbouring chains advance in lockstep and the parts share the blocks as in 2-D.
    """
    n = pos.shape[0]
    xyz = pos.reshape(3 * n)
    noisy = kicks.shape[0] > 0
    trials = n // per_trial if per_trial > 0 else 0
    per_chunks = (per_trial + CHUNK - 1) // CHUNK
    chunks = trials * per_chunks
    blocks = (chunks + BLOCK - 1) // BLOCK
    stride = _coprime_stride(blocks)
    total = blocks * BLOCK
    x0 = cells.x0
    y0 = cells.y0
    z0 = cells.z0
    inv_h = cells.inv_h
    ends = (float(cells.nx), float(cells.ny), float(cells.nz))
    nx = np.uint64(cells.nx)
    ny = np.uint64(cells.ny)
    fast_sq = cells.margin * cells.margin
    fast = cells.fast
    lone = cells.lone
    wall_chain = np.empty(CHUNK, np.uint64)  # a chunk's steps that end at a wall, and
    wall_seg = np.empty(CHUNK, np.uint64)  # their capsules,
    wall_f = np.empty((CHUNK, 5), np.float64)  # dx, dy, dz, q2, tq
    rest_chain = np.empty(CHUNK, np.uint64)  # those for minor_step, and their velocities
    rest_v = np.empty((CHUNK, 3), np.float64)
    for b in range(part * total // parts, (part + 1) * total // parts):
        chunk = ((b // BLOCK) * stride) % blocks * BLOCK + b % BLOCK
        if chunk >= chunks:
            continue
        trial = chunk // per_chunks
        first = trial * per_trial + (chunk - trial * per_chunks) * CHUNK
        lo = np.uint64(first)
        hi = np.uint64(min((trial + 1) * per_trial, first + CHUNK))
        gx = drift[trial, 0]
        gy = drift[trial, 1]
        gz = drift[trial, 2]
        for k in range(n_steps):
            walls = 0
            rest = 0
            for i in range(lo, hi):
                if status[i] != ACTIVE:
                    continue
                vx = gx
                vy = gy
                vz = gz
                if noisy:
                    vx += kicks[k, i, 0]
                    vy += kicks[k, i, 1]
                    vz += kicks[k, i, 2]
                code, s, dx, dy, dz, q2, tq = fast_move(
                    xyz, i, i * np.uint64(3), vx, vy, vz, dt, x0, y0, z0, inv_h, ends, nx, ny,
                    fast_sq, fast, lone, home, rows, speed)
                if code == WALL:  # reflected below, with the chunk's other reflections
                    wall_chain[walls] = i
                    wall_seg[walls] = s
                    wall_f[walls, 0] = dx
                    wall_f[walls, 1] = dy
                    wall_f[walls, 2] = dz
                    wall_f[walls, 3] = q2
                    wall_f[walls, 4] = tq
                    walls += 1
                elif code == GENERAL:
                    rest_chain[rest] = i
                    rest_v[rest, 0] = vx
                    rest_v[rest, 1] = vy
                    rest_v[rest, 2] = vz
                    rest += 1
            # the chains are independent: the same steps as fast_step's, each chain's in
            # its order, but loops of one kind of work the CPU overlaps chain with chain
            for m in range(walls):
                wall_move(xyz, wall_chain[m] * np.uint64(3), wall_f[m, 0], wall_f[m, 1],
                          wall_f[m, 2], friction, wall_seg[m], rows, wall_f[m, 3],
                          wall_f[m, 4])
            for m in range(rest):
                minor_step(rest_chain[m], k, pos, status, exit_time, rest_v[m, 0],
                           rest_v[m, 1], rest_v[m, 2], t0, dt, friction, cells, rows, discs,
                           speed)
