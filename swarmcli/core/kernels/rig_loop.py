"""The minor loop under a rig's field (``swarm steer --rig``): each chain drifts with the
magnetic drift where it is, read bilinearly from a coarse table, instead of one drift for all.

The engine tabulates the drift (m/s) over the network's plane once per major step, from the
field and gradient the coils realise (engine.coils); ``advance_rig`` then moves every active
chain as ``minor_loop.advance`` does (the same ``fast_step`` and ``minor_step``, walls, caps
and exits), with the drift looked up at the chain's position before each minor step. The
lookup is four loads and a few multiplications: no spline is evaluated per chain. A chain
beyond the table's edge (it covers the network with a node to spare) reads the edge's value.
``minor_loop.advance``, the path of every trial without a rig, is not touched.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from numba import njit

from swarmcli.core.kernels.minor_loop import (
    CHUNK,
    FAST_STEP,
    _coprime_stride,
    fast_step,
    minor_step,
)
from swarmcli.core.kernels.region import ACTIVE, INLINE, KERNEL
from swarmcli.core.kernels.stamp import tie_caches

__all__ = ["DriftTable", "advance_rig", "drift_at", "node_drift"]

class DriftTable(NamedTuple):
    """The magnetic drift over the plane: node (iy, ix) at (x0 + ix h, y0 + iy h), m."""

    x0: float  # m
    y0: float  # m
    inv_h: float  # 1/m
    nx: int
    ny: int
    drift: np.ndarray  # (ny * nx * 2,) float64, m/s: (vx, vy) of node (iy, ix) at 2 (iy nx + ix)


@njit(**INLINE)
def drift_at(x, y, table):
    """The drift (m/s) at (x, y) m, bilinear between the table's nodes, clamped to its edge."""
    fx = (x - table.x0) * table.inv_h
    fy = (y - table.y0) * table.inv_h
    fx = min(max(fx, 0.0), table.nx - 1.000001)
    fy = min(max(fy, 0.0), table.ny - 1.000001)
    ix = np.int64(fx)
    iy = np.int64(fy)
    tx = fx - ix
    ty = fy - iy
    d = table.drift
    b0 = np.uint64((iy * table.nx + ix) * 2)
    b1 = b0 + np.uint64(2 * table.nx)
    # along x on the two rows, then along y
    x0 = d[b0] + tx * (d[b0 + 2] - d[b0])
    x1 = d[b1] + tx * (d[b1 + 2] - d[b1])
    y0 = d[b0 + 1] + tx * (d[b0 + 3] - d[b0 + 1])
    y1 = d[b1 + 1] + tx * (d[b1 + 3] - d[b1 + 1])
    return x0 + ty * (x1 - x0), y0 + ty * (y1 - y0)


@njit(**KERNEL)
def advance_rig(pos, status, exit_time, table, t0, dt, n_steps, friction, grid, flow, walls,
                region, caps, free, kicks, part, parts):
    """Advance the active chains of part ``part`` of ``parts`` of one trial by n_steps minor
    steps of dt from t0, each under the drift of ``table`` (a DriftTable) where it is, plus
    kicks[k, i] (m/s, (n_steps, N, 2); shape (0, 0, 2): none). Arguments otherwise as
    minor_loop.advance's (one trial: no per-trial drift)."""
    n = pos.shape[0]
    xy = pos.reshape(2 * n)
    x0 = grid.x0
    y0 = grid.y0
    inv_h = grid.inv_h
    h = 1.0 / inv_h
    fast_sq = FAST_STEP * FAST_STEP * (h * h)
    x_end = float(grid.nx - 1)
    y_end = float(grid.ny - 1)
    cells_x = np.uint64(grid.nx - 1)
    noisy = kicks.shape[0] > 0
    chunks = (n + CHUNK - 1) // CHUNK
    stride = _coprime_stride(max(chunks, 1))
    for b in range(part * chunks // parts, (part + 1) * chunks // parts):
        chunk = (b * stride) % chunks  # deals neighbouring chunks out over the parts
        lo = np.uint64(chunk * CHUNK)
        hi = np.uint64(min(n, (chunk + 1) * CHUNK))
        for k in range(n_steps):
            for i in range(lo, hi):
                if status[i] != ACTIVE:
                    continue
                vx, vy = drift_at(xy[i + i], xy[i + i + 1], table)
                if noisy:
                    vx += kicks[k, i, 0]
                    vy += kicks[k, i, 1]
                if fast_step(xy, i + i, vx, vy, dt, x0, y0, inv_h, x_end, y_end, cells_x,
                             fast_sq, flow, free):
                    continue
                minor_step(i, k, pos, status, exit_time, vx, vy, t0, dt, friction, grid,
                           flow, walls, region, caps)


@njit(**KERNEL)
def node_drift(b, g, b0, g0, currents, nodes, law_step, law_m, per_m, weight, floor_mu, drag,
               drag_across, rod, out):
    """The magnetic drift (m/s) at the kept nodes of a rig's plane table under the currents
    (A), into out[2 nodes[j]], out[2 nodes[j] + 1] (engine.coils.CoilDrive.drift_of is the
    same in numpy, kept as the reference).

    b (m 3, k) T/A and g (m 9, k) T/(A m): each coil's field and gradient per ampere at node
    j (rows 3 j + i, 9 j + 3 i + c: G[i, c] = dB_i/dx_c); b0, g0 the current-free part. The
    force F = per_m M(|B|) G b_hat, M read linearly from law_m (A m^2/kg at |B| = i law_step
    T; its last value beyond), per_m = V rho (kg); floor friction floor_mu against the
    submerged weight (N) minus Fz; drag along and (rod) across the field's in-plane
    direction (N s/m)."""
    k = currents.shape[0]
    last = law_m.shape[0] - 1
    for j in range(nodes.shape[0]):
        r = 3 * j
        q = 9 * j
        bx = b0[r]
        by = b0[r + 1]
        bz = b0[r + 2]
        for c in range(k):
            i_c = currents[c]
            bx += b[r, c] * i_c
            by += b[r + 1, c] * i_c
            bz += b[r + 2, c] * i_c
        size = np.sqrt(bx * bx + by * by + bz * bz)
        n = nodes[j]
        if size == 0.0:
            out[2 * n] = 0.0
            out[2 * n + 1] = 0.0
            continue
        ux = bx / size
        uy = by / size
        uz = bz / size
        # the pull (b . grad) B = G b_hat, each row of G summed over the coils first
        p0 = _pull_row(g, g0, q, currents, k, ux, uy, uz)
        p1 = _pull_row(g, g0, q + 3, currents, k, ux, uy, uz)
        p2 = _pull_row(g, g0, q + 6, currents, k, ux, uy, uz)
        at = size / law_step
        if at >= last:
            m_m = law_m[last]
        else:
            i0 = np.int64(at)
            t = at - i0
            m_m = law_m[i0] * (1.0 - t) + law_m[i0 + 1] * t
        f = per_m * m_m
        fx = f * p0
        fy = f * p1
        if floor_mu > 0.0:
            resist = floor_mu * max(weight - f * p2, 0.0)
            inplane = np.sqrt(fx * fx + fy * fy)
            if inplane <= resist:
                fx = 0.0
                fy = 0.0
            else:
                keep = (inplane - resist) / inplane
                fx *= keep
                fy *= keep
        if rod:
            bxy = np.sqrt(bx * bx + by * by)
            tx = bx / bxy if bxy > 0.0 else 1.0
            ty = by / bxy if bxy > 0.0 else 0.0
            along = fx * tx + fy * ty
            px = along * tx
            py = along * ty
            out[2 * n] = px / drag + (fx - px) / drag_across
            out[2 * n + 1] = py / drag + (fy - py) / drag_across
        else:
            out[2 * n] = fx / drag
            out[2 * n + 1] = fy / drag


@njit(**INLINE)
def _pull_row(g, g0, row, currents, k, ux, uy, uz):
    """One row of the realised gradient (rows row .. row + 2 of g and g0: dB_i/dx, dB_i/dy,
    dB_i/dz) under the currents, dotted with the field's direction."""
    gx = g0[row]
    gy = g0[row + 1]
    gz = g0[row + 2]
    for c in range(k):
        i_c = currents[c]
        gx += g[row, c] * i_c
        gy += g[row + 1, c] * i_c
        gz += g[row + 2, c] * i_c
    return gx * ux + gy * uy + gz * uz


tie_caches(globals(), __name__)  # last: before any kernel here is compiled or loaded
