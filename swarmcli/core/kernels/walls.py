"""Compiled wall handling of the minor loop (numba): bounces with friction, slides, exits.

For a step that would leave the vessel: the wall it crosses, the bounce off it with Coulomb
friction, sliding round corners, and the cap it leaves through.

Same conventions as ``region``; the tables are the named tuples of ``tables``
(grid: GridScalars, walls: Walls, region: Region, caps: Caps).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from swarmcli.core.kernels.region import (
    HELPER,
    INLINE,
    ONCE,
    bilinear2,
    bilinear_vector,
    inside,
    locate,
)
from swarmcli.core.kernels.stamp import tie_caches


@njit(**INLINE)
def crossed_cap(x, y, qx, qy, first, last, cap_ends, cap_out):
    """The cap among first..last that the step (x, y) -> (qx, qy) crosses, and where (0..1).
    cap_ends, cap_out: Caps.ends and Caps.outward."""
    for c in range(first, last + 1):
        ax = cap_ends[c, 0, 0]
        ay = cap_ends[c, 0, 1]
        ux = cap_out[c, 0]
        uy = cap_out[c, 1]
        s0 = (x - ax) * ux + (y - ay) * uy
        s1 = (qx - ax) * ux + (qy - ay) * uy
        if s0 <= 0.0 and s1 > 0.0:
            f = s0 / (s0 - s1)
            lx = cap_ends[c, 1, 0] - ax
            ly = cap_ends[c, 1, 1] - ay
            lam = ((x + f * (qx - x) - ax) * lx + (y + f * (qy - y) - ay) * ly) / (
                lx * lx + ly * ly)
            if lam >= 0.0 and lam <= 1.0:
                return c, f
    return -1, 0.0


@njit(**INLINE)
def slide(dx, dy, dn, nxv, nyv, friction):
    """The tangential part of a step (dx, dy) whose normal part dn < 0 a wall blocks, less
    Coulomb friction: friction * |dn| comes off it, never reversing it."""
    tx = dx - dn * nxv
    ty = dy - dn * nyv
    tl = math.sqrt(tx * tx + ty * ty)
    if tl > 0.0:
        keep = max(0.0, 1.0 + friction * dn / tl)
        tx *= keep
        ty *= keep
    return tx, ty


@njit(**INLINE)
def segment_normal(segs, s, x, y):
    """Inward unit normal of boundary segment s (the vessel lies on its left) and the distance
    of (x, y) from its line."""
    ax = segs[s, 0, 0]
    ay = segs[s, 0, 1]
    ex = segs[s, 1, 0] - ax
    ey = segs[s, 1, 1] - ay
    el = math.sqrt(ex * ex + ey * ey)
    nxv = -ey / el
    nyv = ex / el
    return nxv, nyv, (x - ax) * nxv + (y - ay) * nyv


@njit(**INLINE)
def reflect(x, y, dx, dy, nxv, nyv, z0, friction, local_sq, grid, region, caps, walls):
    """Where a particle at (x, y), z0 from a wall of inward unit normal n, ends when its step
    (dx, dy) would take it through that wall: (px, py, c, f).

    The step's normal component is mirrored at the wall (an elastic bounce, as in the paper);
    its tangential component loses friction * |normal component| (Coulomb friction in the
    overdamped limit: the wall's normal reaction is the drag of the blocked normal motion),
    never reversing. If the mirrored point is not inside (near corners) the particle slides
    along the wall instead. If neither is inside because the wall ends at a cap and the
    particle passes it (sliding out of an outlet), c >= 0 names the cap and (px, py) is the
    crossing point, at fraction f of the way; otherwise c = -1, and a slide that runs into the
    next wall bounces off that one (round_corner); if nothing works the particle stays.

    local_sq > 0 says that within sqrt(local_sq) of the step's end the wall is this straight
    line and nothing else (no corner, no cap), so a point there on the inner side needs no
    further test.
    """
    dn = dx * nxv + dy * nyv
    if not dn < 0.0:
        return x, y, -1, 0.0
    tx, ty = slide(dx, dy, dn, nxv, nyv, friction)
    if not z0 >= 0.0:
        z0 = 0.0
        local_sq = -1.0  # x is not on the line's inner side: the line says nothing here
    back = -dn - 2.0 * z0  # normal travel after mirroring the overshoot
    rx = x + tx + back * nxv
    ry = y + ty + back * nyv
    ex = rx - x - dx
    ey = ry - y - dy
    if ex * ex + ey * ey <= local_sq or inside(rx, ry, grid, region):
        return rx, ry, -1, 0.0
    ex = tx - dx
    ey = ty - dy
    sx = x + tx
    sy = y + ty
    if ex * ex + ey * ey <= local_sq or inside(sx, sy, grid, region):
        return sx, sy, -1, 0.0
    cap_ends = caps.ends
    cap_out = caps.outward
    first = np.int64(0)  # not the constant 0: numba would compile crossed_cap again for it
    last = cap_ends.shape[0] - 1
    c, f = crossed_cap(x, y, rx, ry, first, last, cap_ends, cap_out)
    if c >= 0:
        return x + f * (rx - x), y + f * (ry - y), c, f
    c, f = crossed_cap(x, y, sx, sy, first, last, cap_ends, cap_out)
    if c >= 0:
        return x + f * tx, y + f * ty, c, f
    px, py = round_corner(x, y, tx, ty, friction, grid, walls, region)
    return px, py, -1, 0.0


@njit(**ONCE)
def round_corner(x, y, tx, ty, friction, grid, walls, region):
    """A slide along one wall that runs into the next one (an obtuse outer corner of the
    region): bounce the slide off that next wall, so the particle goes round the corner."""
    s = first_wall_crossed(x, y, tx, ty, grid, walls)
    if s < 0:
        return x, y
    nxv, nyv, z0 = segment_normal(walls.segments, s, x, y)
    dn = tx * nxv + ty * nyv
    if not dn < 0.0:
        return x, y
    ux, uy = slide(tx, ty, dn, nxv, nyv, friction)
    back = -dn - 2.0 * max(0.0, z0)
    if inside(x + ux + back * nxv, y + uy + back * nyv, grid, region):
        return x + ux + back * nxv, y + uy + back * nyv
    if inside(x + ux, y + uy, grid, region):
        return x + ux, y + uy
    return x, y


@njit(**HELPER)
def _grid_normal(normal, px, py, grid):
    ix, iy, tx, ty = locate(px, py, grid.x0, grid.y0, grid.inv_h, grid.nx, grid.ny)
    if ix < 0:
        return 0.0, 0.0
    nxv, nyv = bilinear_vector(normal, ix, iy, tx, ty)
    ln = math.hypot(nxv, nyv)
    if ln < 1e-12:
        return 0.0, 0.0
    return nxv / ln, nyv / ln


@njit(**HELPER)
def first_wall_crossed(x, y, dx, dy, grid, walls):
    """The wall segment that the step (x, y) + t (dx, dy), 0 <= t <= 1, crosses first, or -1.

    The candidates are the boundary segments listed for the cell of (x, y) (Walls.cell_walls),
    which hold every segment a step up to the engine's longest step can reach; caps are not
    walls.
    """
    ix, iy, _, _ = locate(x, y, grid.x0, grid.y0, grid.inv_h, grid.nx, grid.ny)
    if ix < 0:
        return -1
    m = walls.cell_walls[iy, ix]
    if m < 0:
        return -1

    wall_ptr = walls.wall_ptr
    wall_ids = walls.wall_ids
    segs = walls.segments
    on_cap = walls.seg_on_cap
    best_t = 2.0
    best = -1
    for j in range(wall_ptr[m], wall_ptr[m + 1]):
        s = wall_ids[j]
        if on_cap[s]:
            continue
        ax = segs[s, 0, 0]
        ay = segs[s, 0, 1]
        ex = segs[s, 1, 0] - ax
        ey = segs[s, 1, 1] - ay
        den = dx * ey - dy * ex
        if den == 0.0:
            continue
        wx = ax - x
        wy = ay - y
        t = (wx * ey - wy * ex) / den
        u = (wx * dy - wy * dx) / den
        if 0.0 <= t <= 1.0 and 0.0 <= u <= 1.0 and t < best_t:
            best_t = t
            best = s
    return best


@njit(**ONCE)
def bounce_exact(x, y, dx, dy, friction, grid, walls, region, caps):
    """reflect() off the wall that the step crosses first, found exactly among the walls near
    the particle; near corners, near caps and for long steps. If no listed wall is crossed
    (an end point on a wall, rounding), the rasterised wall normal and distance stand in."""
    s = first_wall_crossed(x, y, dx, dy, grid, walls)
    if s >= 0:
        nxv, nyv, z0 = segment_normal(walls.segments, s, x, y)
        return reflect(x, y, dx, dy, nxv, nyv, z0, friction, -1.0, grid, region, caps, walls)
    normal = walls.normal
    nxv, nyv = _grid_normal(normal, x + dx, y + dy, grid)
    if not dx * nxv + dy * nyv < 0.0:
        nxv, nyv = _grid_normal(normal, x, y, grid)
    ix, iy, tx, ty = locate(x, y, grid.x0, grid.y0, grid.inv_h, grid.nx, grid.ny)
    z0 = bilinear2(walls.sdf, ix, iy, tx, ty) if ix >= 0 else 0.0
    return reflect(x, y, dx, dy, nxv, nyv, z0, friction, -1.0, grid, region, caps, walls)


tie_caches(globals(), __name__)  # last: before any kernel here is compiled or loaded
