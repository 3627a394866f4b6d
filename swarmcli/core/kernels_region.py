"""Compiled lookups on the grid (numba): point location, interpolation, the exact inside test.

Also the status, cell and cap codes that every kernel shares.

Kernels take arrays, scalars and the named tuples of ``tables``, allocate nothing, do no I/O
and never raise: they write a status code per particle and the engine turns codes into
outcomes. All quantities are SI.

Grids are regular: node (iy, ix) sits at (x0 + ix * h, y0 + iy * h); a cell (iy, ix) spans
nodes iy..iy+1, ix..ix+1. Cell kinds: CELL_INSIDE and CELL_OUTSIDE lie entirely on one side of
every wall; a CELL_WALL is crossed by exactly one straight wall and nothing else comes near it,
so the half-plane of that wall decides exactly; a CELL_CORNER holds a corner of the region, and
the exact test against the region's convex pieces decides.
"""

from __future__ import annotations

import numpy as np
from numba import njit, prange

ACTIVE = 0  # status: still in the network
INLET = 1  # status: left through the inlet cap
FIRST_OUTLET = 2  # status: FIRST_OUTLET + j left through outlet j

CELL_INSIDE = 0
CELL_CORNER = 1
CELL_OUTSIDE = 2
CELL_WALL = 3

CAP_NONE = -1  # cell_cap: no cap strip near this cell
CAP_SEVERAL = -2  # cell_cap: more than one cap strip near this cell


@njit(inline="always", cache=True, nogil=True)
def locate(px, py, x0, y0, inv_h, nx, ny):
    """Cell (ix, iy) holding a point and the fractions (tx, ty) within it; ix = -1 off the grid."""
    fx = (px - x0) * inv_h
    fy = (py - y0) * inv_h
    if not (fx >= 0.0 and fx < nx - 1 and fy >= 0.0 and fy < ny - 1):  # also catches NaN
        return -1, -1, 0.0, 0.0
    ix = int(fx)
    iy = int(fy)
    return ix, iy, fx - ix, fy - iy


@njit(inline="always", cache=True, nogil=True)
def bilinear(a, ix, iy, tx, ty, c):
    """Bilinear interpolation of component c of a (ny, nx, k) node array inside cell (ix, iy)."""
    lo = a[iy, ix, c] * (1.0 - tx) + a[iy, ix + 1, c] * tx
    hi = a[iy + 1, ix, c] * (1.0 - tx) + a[iy + 1, ix + 1, c] * tx
    return lo * (1.0 - ty) + hi * ty


@njit(inline="always", cache=True, nogil=True)
def bilinear2(a, ix, iy, tx, ty):
    """Bilinear interpolation of a (ny, nx) node array inside cell (ix, iy)."""
    lo = a[iy, ix] * (1.0 - tx) + a[iy, ix + 1] * tx
    hi = a[iy + 1, ix] * (1.0 - tx) + a[iy + 1, ix + 1] * tx
    return lo * (1.0 - ty) + hi * ty


@njit(inline="always", cache=True, nogil=True)
def flow_at(flow, b0, b1, tx, ty):
    """Bilinear flow velocity (u, v) inside a cell: ``flow`` is the flattened (ny, nx, 2) array,
    b0 / b1 the (uint64) offsets of the cell's lower-left and upper-left nodes, (tx, ty) the
    position in the cell. One expression for the wall path and the fast path keeps them
    bit-identical."""
    two = np.uint64(2)
    one = np.uint64(1)
    wx = 1.0 - tx
    wy = 1.0 - ty
    u = (flow[b0] * wx + flow[b0 + two] * tx) * wy + (flow[b1] * wx + flow[b1 + two] * tx) * ty
    v = ((flow[b0 + one] * wx + flow[b0 + one + two] * tx) * wy
         + (flow[b1 + one] * wx + flow[b1 + one + two] * tx) * ty)
    return u, v


@njit(inline="always", cache=True, nogil=True)
def in_convex(pieces, p, px, py):
    """Whether a point lies in the closed convex quad pieces[p] (counter-clockwise)."""
    for e in range(4):
        ax = pieces[p, e, 0]
        ay = pieces[p, e, 1]
        bx = pieces[p, (e + 1) % 4, 0]
        by = pieces[p, (e + 1) % 4, 1]
        if (bx - ax) * (py - ay) - (by - ay) * (px - ax) < 0.0:
            return False
    return True


@njit(inline="always", cache=True, nogil=True)
def inside_cell(px, py, ix, iy, region):
    """Exact test of a point known to lie in cell (ix, iy): is it in the closed region?
    region: a tables.Region."""
    cell_kind = region.cell_kind
    kind = cell_kind[iy, ix]
    if kind == CELL_INSIDE:
        return True
    if kind == CELL_OUTSIDE:
        return False
    if kind == CELL_WALL:
        lines = region.lines
        li = region.cell_line[iy * cell_kind.shape[1] + ix]
        return lines[li, 0] * px + lines[li, 1] * py + lines[li, 2] >= 0.0
    m = region.cell_corner[iy, ix]
    corner_ptr = region.corner_ptr
    for j in range(corner_ptr[m], corner_ptr[m + 1]):
        if in_convex(region.pieces, region.corner_pieces[j], px, py):
            return True
    return False


@njit(inline="always", cache=True, nogil=True)
def inside(px, py, grid, region):
    """Exact test: is the point in the closed vessel region? (tables.GridScalars, Region)"""
    ix, iy, _, _ = locate(px, py, grid.x0, grid.y0, grid.inv_h, grid.nx, grid.ny)
    if ix < 0:
        return False
    return inside_cell(px, py, ix, iy, region)


@njit(parallel=True, cache=True, nogil=True)
def points_inside(points, out, grid, region):
    """out[i] = whether points[i] lies in the closed vessel region."""
    for i in prange(points.shape[0]):
        out[i] = inside(points[i, 0], points[i, 1], grid, region)
