"""Compiled wall handling and geometry of the 3-D minor loop (numba): capsules and discs.

The distance of a point from a capsule's segment, the inside test against a list of
capsules, the end disc a step crosses, and the reflection of a step that leaves the lumen
off the nearest capsule's wall, with Coulomb friction (see ``tube_loop``, whose minor steps
call them). Same conventions as ``region``; the tables are ``tube_tables``'.
"""

from __future__ import annotations

import math

from numba import njit

from swarmcli.core.kernels.region import INLINE
from swarmcli.core.kernels.stamp import tie_caches


@njit(**INLINE)
def capsule_d2(rows, s, x, y, z):
    """Squared distance of (x, y, z) from capsule s's segment, and the position along it."""
    rx = x - rows[s, 0]
    ry = y - rows[s, 1]
    rz = z - rows[s, 2]
    ux = rows[s, 3]
    uy = rows[s, 4]
    uz = rows[s, 5]
    t = min(max(rx * ux + ry * uy + rz * uz, 0.0), rows[s, 6])
    px = rx - t * ux
    py = ry - t * uy
    pz = rz - t * uz
    return px * px + py * py + pz * pz, t


@njit(**INLINE)
def candidate(ids, j, every):
    return j if every else ids[j]


@njit(**INLINE)
def inside_or_nearest(x, y, z, lo, hi, ids, every, rows, hint):
    """The inside test of a step's end (x, y, z) against a list of capsules and, where it
    fails, the capsule to reflect the step off, in one pass: -2 where the point lies in a
    capsule of the list, else the capsule whose surface is nearest it (-1: an empty list),
    with capsule_d2 of the point from it. Capsule ``hint`` (-1: none; one of the list,
    the likeliest to hold the point) is tested first, so that a point inside it costs one
    test and no square root; the list's order decides nothing else (a tie of gaps aside)."""
    best = -1
    gap = 1e300
    q2 = 0.0
    tq = 0.0
    if hint >= 0:
        d2, t = capsule_d2(rows, hint, x, y, z)
        r = rows[hint, 7]
        if d2 <= r * r:
            return -2, d2, t
        best = hint
        gap = math.sqrt(d2) - r
        q2 = d2
        tq = t
    for j in range(lo, hi):
        s = candidate(ids, j, every)
        if s == hint:
            continue
        d2, t = capsule_d2(rows, s, x, y, z)
        r = rows[s, 7]
        if d2 <= r * r:
            return -2, d2, t
        g = math.sqrt(d2) - r
        if g < gap:
            gap = g
            best = s
            q2 = d2
            tq = t
    return best, q2, tq


@njit(**INLINE)
def crossed_disc(x, y, z, qx, qy, qz, first, last, discs):
    """The end disc among first..last that the step (x, y, z) -> (qx, qy, qz) crosses, and
    where along it (0..1); -1 none."""
    for c in range(first, last + 1):
        ex = discs.centre[c, 0]
        ey = discs.centre[c, 1]
        ez = discs.centre[c, 2]
        nx = discs.outward[c, 0]
        ny = discs.outward[c, 1]
        nz = discs.outward[c, 2]
        s0 = (x - ex) * nx + (y - ey) * ny + (z - ez) * nz
        s1 = (qx - ex) * nx + (qy - ey) * ny + (qz - ez) * nz
        if s0 <= 0.0 and s1 > 0.0:
            f = s0 / (s0 - s1)
            px = x + f * (qx - x) - ex
            py = y + f * (qy - y) - ey
            pz = z + f * (qz - z) - ez
            r = discs.radius[c]
            if px * px + py * py + pz * pz <= r * r:
                return c, f
    return -1, 0.0


@njit(**INLINE)
def reflect_off(x, y, z, dx, dy, dz, friction, s, rows, q2, tq):
    """The end of a step (dx, dy, dz) from (x, y, z) inside capsule s that ends outside it,
    q2 and tq from it (capsule_d2 of the end), reflected off s's wall: the step's normal
    component there (radial from the segment at the end) mirrored at the wall, its
    tangential component less friction x the normal one (Coulomb, never reversing). The
    result lies in capsule s (its distance from the segment at most r (1 - 1e-12): rounding
    never puts it outside); where the normal is undefined, the chain stays."""
    r = rows[s, 7]
    ux = rows[s, 3]
    uy = rows[s, 4]
    uz = rows[s, 5]
    if not q2 > 0.0:  # the end on the axis: no normal
        return x, y, z
    # e: the end from its foot on the axis (length sqrt(q2), along the normal n); the step's
    # normal component dn = d.n = de / sqrt(q2), dn n = (de / q2) e, and the tangential
    # one's length |t| = |d x e| / sqrt(q2): friction's hold and keep need no division by
    # q2 (they run beside it) and a square root only where the chain slides
    ex = x + dx - (rows[s, 0] + tq * ux)
    ey = y + dy - (rows[s, 1] + tq * uy)
    ez = z + dz - (rows[s, 2] + tq * uz)
    de = dx * ex + dy * ey + dz * ez  # > 0: into the wall
    if not de > 0.0:
        return x, y, z
    c = de / q2  # dn / sqrt(q2)
    nx = c * ex  # the normal component, dn n
    ny = c * ey
    nz = c * ez
    tx = dx - nx
    ty = dy - ny
    tz = dz - nz
    wx = dy * ez - dz * ey  # d x e: |t| sqrt(q2)
    wy = dz * ex - dx * ez
    wz = dx * ey - dy * ex
    w2 = wx * wx + wy * wy + wz * wz
    if w2 > 0.0:
        hold = friction * de
        if hold * hold >= w2:  # friction * dn >= |t|: it stops
            tx = 0.0
            ty = 0.0
            tz = 0.0
        else:  # keep 1 - friction dn / |t| = 1 - friction de / |d x e|
            keep = max(0.0, 1.0 - hold / math.sqrt(w2))
            tx *= keep
            ty *= keep
            tz *= keep
    mx = x + tx + nx
    my = y + ty + ny
    mz = z + tz + nz
    m2, tm = capsule_d2(rows, s, mx, my, mz)
    if m2 <= r * r:
        return mx, my, mz  # friction alone kept it inside
    dist = math.sqrt(m2)
    back = min(2.0 * r - dist, r * (1.0 - 1e-12))  # the overshoot mirrored at the wall
    if not back >= 0.0:
        return x, y, z
    fx = rows[s, 0] + tm * ux
    fy = rows[s, 1] + tm * uy
    fz = rows[s, 2] + tm * uz
    k = back / dist
    return fx + (mx - fx) * k, fy + (my - fy) * k, fz + (mz - fz) * k


tie_caches(globals(), __name__)  # last: before any kernel here is compiled or loaded
