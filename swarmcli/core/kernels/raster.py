"""Compiled kernels (numba) of trial setup: rasterising a network, the fast path's table, and
the cell order in which the engine keeps its particles.

Same conventions as ``region``: arrays, scalars and the named tuples of ``tables`` in,
results written in place, SI units. The setup kernels take their inputs through Python
functions that pass them read-only (region.readonly): one compiled signature each.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from swarmcli.core.kernels.region import (
    ACTIVE,
    CELL_INSIDE,
    HELPER,
    INLINE,
    KERNEL,
    in_convex,
    locate,
    readonly,
)
from swarmcli.core.kernels.stamp import tie_caches


@njit(**HELPER)
def _window(ax, ay, bx, by, pad, x0, y0, h, nx, ny):
    i0 = max(0, int(math.floor((min(ax, bx) - pad - x0) / h)))
    i1 = min(nx - 1, int(math.ceil((max(ax, bx) + pad - x0) / h)))
    j0 = max(0, int(math.floor((min(ay, by) - pad - y0) / h)))
    j1 = min(ny - 1, int(math.ceil((max(ay, by) + pad - y0) / h)))
    return i0, i1, j0, j1


def raster_inside(pieces: np.ndarray, x0: float, y0: float, h: float, out: np.ndarray) -> None:
    """Mark out[iy, ix] for every node inside any of the convex pieces (closed)."""
    _raster_inside(readonly(pieces), float(x0), float(y0), float(h), out)


@njit(**KERNEL)
def _raster_inside(pieces, x0, y0, h, out):
    ny, nx = out.shape
    for p in range(pieces.shape[0]):
        lo_x = hi_x = pieces[p, 0, 0]
        lo_y = hi_y = pieces[p, 0, 1]
        for e in range(1, pieces.shape[1]):  # loops, not numpy's min and max: less to compile
            lo_x = min(lo_x, pieces[p, e, 0])
            hi_x = max(hi_x, pieces[p, e, 0])
            lo_y = min(lo_y, pieces[p, e, 1])
            hi_y = max(hi_y, pieces[p, e, 1])
        i0, i1, j0, j1 = _window(lo_x, lo_y, hi_x, hi_y, 0.0, x0, y0, h, nx, ny)
        q = np.int32(p)  # the type inside_cell passes: one compiled in_convex serves both
        for iy in range(j0, j1 + 1):
            for ix in range(i0, i1 + 1):
                if not out[iy, ix] and in_convex(pieces, q, x0 + ix * h, y0 + iy * h):
                    out[iy, ix] = True


def raster_wall_distance(segs: np.ndarray, band: float, x0: float, y0: float, h: float,
                         dist: np.ndarray, away: np.ndarray, nearest: np.ndarray) -> None:
    """Distance from every node to the nearest boundary segment, capped at band.

    away[iy, ix] is the unit vector from that nearest point to the node (for a node on the
    boundary: the segment's left normal, which points into the vessel), nearest[iy, ix] the
    segment's index. dist is pre-filled with band, away with zeros, nearest with -1.
    """
    _raster_wall_distance(readonly(segs), float(band), float(x0), float(y0), float(h), dist,
                          away, nearest)


@njit(**KERNEL)
def _raster_wall_distance(segs, band, x0, y0, h, dist, away, nearest):
    ny, nx = dist.shape
    for s in range(segs.shape[0]):
        ax = segs[s, 0, 0]
        ay = segs[s, 0, 1]
        bx = segs[s, 1, 0]
        by = segs[s, 1, 1]
        ex = bx - ax
        ey = by - ay
        e2 = ex * ex + ey * ey
        el = math.sqrt(e2)
        i0, i1, j0, j1 = _window(ax, ay, bx, by, band, x0, y0, h, nx, ny)
        for iy in range(j0, j1 + 1):
            py = y0 + iy * h
            for ix in range(i0, i1 + 1):
                px = x0 + ix * h
                t = ((px - ax) * ex + (py - ay) * ey) / e2
                t = min(1.0, max(0.0, t))
                wx = px - (ax + t * ex)
                wy = py - (ay + t * ey)
                d = math.hypot(wx, wy)
                if d < dist[iy, ix]:
                    dist[iy, ix] = d
                    nearest[iy, ix] = s
                    if d > 0.0:
                        away[iy, ix, 0] = wx / d
                        away[iy, ix, 1] = wy / d
                    else:
                        away[iy, ix, 0] = -ey / el
                        away[iy, ix, 1] = ex / el


def locate_nodes(points: np.ndarray, triangles: np.ndarray, x0: float, y0: float, h: float,
                 mask: np.ndarray, tind: np.ndarray, ref: np.ndarray) -> None:
    """For every node with mask[iy, ix], the triangle that holds it and its coordinates there.

    Triangle t has vertices points[triangles[t]]; ref[iy, ix] = (X, Y) are the reference
    coordinates of the node (vertex 0 at (0, 0), vertex 1 at (1, 0), vertex 2 at (0, 1)). tind is
    pre-filled with -1; nodes in no triangle (up to round-off on the boundary) keep -1.
    """
    _locate_nodes(readonly(points), readonly(triangles), float(x0), float(y0), float(h),
                  readonly(mask), tind, ref)


@njit(**KERNEL)
def _locate_nodes(points, triangles, x0, y0, h, mask, tind, ref):
    ny, nx = mask.shape
    eps = 1e-9
    for t in range(triangles.shape[0]):
        a = triangles[t, 0]
        b = triangles[t, 1]
        c = triangles[t, 2]
        ax = points[a, 0]
        ay = points[a, 1]
        ex = points[b, 0] - ax
        ey = points[b, 1] - ay
        fx = points[c, 0] - ax
        fy = points[c, 1] - ay
        det = ex * fy - fx * ey
        lo_x = min(ax, ax + ex, ax + fx)
        hi_x = max(ax, ax + ex, ax + fx)
        lo_y = min(ay, ay + ey, ay + fy)
        hi_y = max(ay, ay + ey, ay + fy)
        i0, i1, j0, j1 = _window(lo_x, lo_y, hi_x, hi_y, 0.0, x0, y0, h, nx, ny)
        for iy in range(j0, j1 + 1):
            py = y0 + iy * h - ay
            for ix in range(i0, i1 + 1):
                if not mask[iy, ix] or tind[iy, ix] >= 0:
                    continue
                px = x0 + ix * h - ax
                u = (px * fy - fx * py) / det
                v = (ex * py - px * ey) / det
                if u >= -eps and v >= -eps and u + v <= 1.0 + eps:
                    tind[iy, ix] = t
                    ref[iy, ix, 0] = min(1.0, max(0.0, u))
                    ref[iy, ix, 1] = min(1.0, max(0.0, v))


def free_cells(cell_kind: np.ndarray) -> np.ndarray:
    """kernels.fast_step's table: ((ny-1) (nx-1),) int8, 1 where a cell and its eight
    neighbours are all CELL_INSIDE (cells on the grid's edge have missing neighbours: 0)."""
    ny, nx = cell_kind.shape
    inside = np.zeros((ny + 2, nx + 2), dtype=np.bool_)
    inside[1:-1, 1:-1] = cell_kind == CELL_INSIDE
    free = np.ones((ny, nx), dtype=np.bool_)
    for dy in range(3):
        for dx in range(3):
            free &= inside[dy:dy + ny, dx:dx + nx]
    out = free.astype(np.int8).reshape(-1)
    out.setflags(write=False)
    return out


@njit(**KERNEL)
def cell_order(pos, status, grid, count, order):
    """order: the particle indices, active particles by grid cell (row-major), then the rest;
    stable. grid: a tables.GridScalars; count is scratch of (nx - 1) * (ny - 1) + 2 int64 (a
    counting sort)."""
    _count_keys(pos, status, grid, count)
    cells = (grid.nx - 1) * (grid.ny - 1)
    for i in range(pos.shape[0]):
        key = _sort_key(pos, status, i, grid, cells)
        order[count[key]] = i
        count[key] += 1


@njit(**KERNEL)
def sort_state(pos, status, exit_time, perm, grid, count, pos_out, status_out, exit_out,
               perm_out):
    """The state (pos, status, exit_time, perm) reordered as cell_order orders it, written to
    the *_out arrays (count: scratch as for cell_order)."""
    _count_keys(pos, status, grid, count)
    cells = (grid.nx - 1) * (grid.ny - 1)
    for i in range(pos.shape[0]):
        key = _sort_key(pos, status, i, grid, cells)
        s = count[key]
        count[key] += 1
        pos_out[s, 0] = pos[i, 0]
        pos_out[s, 1] = pos[i, 1]
        status_out[s] = status[i]
        exit_out[s] = exit_time[i]
        perm_out[s] = perm[i]


@njit(**KERNEL)
def unsort_state(pos, status, exit_time, perm, pos_out, status_out, exit_out, part, parts):
    """The state back in particle order: *_out[perm[s]] = state[s], for the slots s of part
    ``part`` of ``parts`` (region.in_parts)."""
    n = pos.shape[0]
    for s in range(part * n // parts, (part + 1) * n // parts):
        i = perm[s]
        pos_out[i, 0] = pos[s, 0]
        pos_out[i, 1] = pos[s, 1]
        status_out[i] = status[s]
        exit_out[i] = exit_time[s]


@njit(**INLINE)
def _count_keys(pos, status, grid, count):
    """count[k] = how many particles have a sort key below k."""
    cells = (grid.nx - 1) * (grid.ny - 1)
    count[:] = 0
    for i in range(pos.shape[0]):
        count[_sort_key(pos, status, i, grid, cells) + 1] += 1
    for c in range(1, cells + 2):
        count[c] += count[c - 1]


@njit(**INLINE)
def _sort_key(pos, status, i, grid, cells):
    if status[i] != ACTIVE:
        return cells
    ix, iy, _, _ = locate(pos[i, 0], pos[i, 1], grid.x0, grid.y0, grid.inv_h, grid.nx, grid.ny)
    return cells if ix < 0 else iy * (grid.nx - 1) + ix


tie_caches(globals(), __name__)  # last: before any kernel here is compiled or loaded
