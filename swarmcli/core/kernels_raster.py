"""Compiled kernels (numba) that rasterise a network, run once per trial setup.

Same conventions as ``kernels``: arrays and scalars in, results written in place, SI units.
"""

from __future__ import annotations

import math

from numba import njit

from swarmcli.core.kernels import in_convex

_opts = dict(cache=True, nogil=True)


@njit(**_opts)
def _window(ax, ay, bx, by, pad, x0, y0, h, nx, ny):
    i0 = max(0, int(math.floor((min(ax, bx) - pad - x0) / h)))
    i1 = min(nx - 1, int(math.ceil((max(ax, bx) + pad - x0) / h)))
    j0 = max(0, int(math.floor((min(ay, by) - pad - y0) / h)))
    j1 = min(ny - 1, int(math.ceil((max(ay, by) + pad - y0) / h)))
    return i0, i1, j0, j1


@njit(**_opts)
def raster_inside(pieces, x0, y0, h, out):
    """Mark out[iy, ix] for every node inside any of the convex pieces (closed)."""
    ny, nx = out.shape
    for p in range(pieces.shape[0]):
        lo_x = pieces[p, :, 0].min()
        hi_x = pieces[p, :, 0].max()
        lo_y = pieces[p, :, 1].min()
        hi_y = pieces[p, :, 1].max()
        i0, i1, j0, j1 = _window(lo_x, lo_y, hi_x, hi_y, 0.0, x0, y0, h, nx, ny)
        for iy in range(j0, j1 + 1):
            for ix in range(i0, i1 + 1):
                if not out[iy, ix] and in_convex(pieces, p, x0 + ix * h, y0 + iy * h):
                    out[iy, ix] = True


@njit(**_opts)
def raster_wall_distance(segs, band, x0, y0, h, dist, away, nearest):
    """Distance from every node to the nearest boundary segment, capped at band.

    away[iy, ix] is the unit vector from that nearest point to the node (for a node on the
    boundary: the segment's left normal, which points into the vessel), nearest[iy, ix] the
    segment's index. dist is pre-filled with band, away with zeros, nearest with -1.
    """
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


@njit(**_opts)
def locate_nodes(points, triangles, x0, y0, h, mask, tind, ref):
    """For every node with mask[iy, ix], the triangle that holds it and its coordinates there.

    Triangle t has vertices points[triangles[t]]; ref[iy, ix] = (X, Y) are the reference
    coordinates of the node (vertex 0 at (0, 0), vertex 1 at (1, 0), vertex 2 at (0, 1)). tind is
    pre-filled with -1; nodes in no triangle (up to round-off on the boundary) keep -1.
    """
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
