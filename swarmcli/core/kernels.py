"""Compiled kernels (numba): the minor loop, and the rasterisation helpers it relies on.

Kernels take arrays and scalars, allocate nothing, do no I/O and never raise: they write a
status code per particle and the engine turns codes into outcomes. All quantities are SI.

Grids are regular: node (iy, ix) sits at (x0 + ix * h, y0 + iy * h); a cell (iy, ix) spans
nodes iy..iy+1, ix..ix+1. Cell kinds: CELL_INSIDE and CELL_OUTSIDE lie entirely on one side of
every wall; a CELL_WALL is crossed by exactly one straight wall and nothing else comes near it,
so the half-plane of that wall decides exactly; a CELL_CORNER holds a corner of the region, and
the exact test against the region's convex pieces decides.
"""

from __future__ import annotations

import math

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

CHUNK = 64  # particles advanced in lockstep by one thread (independent chains overlap in the CPU)

_opts = dict(cache=True, nogil=True)


@njit(inline="always", **_opts)
def locate(px, py, x0, y0, inv_h, nx, ny):
    """Cell (ix, iy) holding a point and the fractions (tx, ty) within it; ix = -1 off the grid."""
    fx = (px - x0) * inv_h
    fy = (py - y0) * inv_h
    if not (fx >= 0.0 and fx < nx - 1 and fy >= 0.0 and fy < ny - 1):  # also catches NaN
        return -1, -1, 0.0, 0.0
    ix = int(fx)
    iy = int(fy)
    return ix, iy, fx - ix, fy - iy


@njit(inline="always", **_opts)
def bilinear(a, ix, iy, tx, ty, c):
    """Bilinear interpolation of component c of a (ny, nx, k) node array inside cell (ix, iy)."""
    lo = a[iy, ix, c] * (1.0 - tx) + a[iy, ix + 1, c] * tx
    hi = a[iy + 1, ix, c] * (1.0 - tx) + a[iy + 1, ix + 1, c] * tx
    return lo * (1.0 - ty) + hi * ty


@njit(inline="always", **_opts)
def bilinear2(a, ix, iy, tx, ty):
    """Bilinear interpolation of a (ny, nx) node array inside cell (ix, iy)."""
    lo = a[iy, ix] * (1.0 - tx) + a[iy, ix + 1] * tx
    hi = a[iy + 1, ix] * (1.0 - tx) + a[iy + 1, ix + 1] * tx
    return lo * (1.0 - ty) + hi * ty


@njit(inline="always", **_opts)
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


@njit(inline="always", **_opts)
def inside_cell(px, py, ix, iy, region):
    """Exact test of a point known to lie in cell (ix, iy): is it in the closed region?

    region = (cell_kind, cell_mixed, mixed_ptr, mixed_pieces, pieces, cell_line), see Raster.
    """
    cell_kind, cell_mixed, mixed_ptr, mixed_pieces, pieces, cell_line = region
    kind = cell_kind[iy, ix]
    if kind == CELL_INSIDE:
        return True
    if kind == CELL_OUTSIDE:
        return False
    m = cell_mixed[iy, ix]
    if kind == CELL_WALL:
        return cell_line[m, 0] * px + cell_line[m, 1] * py + cell_line[m, 2] >= 0.0
    for j in range(mixed_ptr[m], mixed_ptr[m + 1]):
        if in_convex(pieces, mixed_pieces[j], px, py):
            return True
    return False


@njit(inline="always", **_opts)
def inside(px, py, grid, region):
    """Exact test: is the point in the closed vessel region? grid = (x0, y0, 1/h, nx, ny)."""
    ix, iy, _, _ = locate(px, py, grid[0], grid[1], grid[2], grid[3], grid[4])
    if ix < 0:
        return False
    return inside_cell(px, py, ix, iy, region)


@njit(inline="always", **_opts)
def crossed_cap(x, y, qx, qy, first, last, cap_ends, cap_out):
    """The cap among first..last that the step (x, y) -> (qx, qy) crosses, and where (0..1)."""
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


@njit(inline="always", **_opts)
def reflect(x, y, dx, dy, nxv, nyv, z0, friction, local_sq, grid, region):
    """Where a particle at (x, y), z0 from a wall of inward unit normal n, ends when its step
    (dx, dy) would take it through that wall.

    The step's normal component is mirrored at the wall (an elastic bounce, as in the paper);
    its tangential component loses friction * |normal component| (Coulomb friction in the
    overdamped limit: the wall's normal reaction is the drag of the blocked normal motion),
    never reversing. If the mirrored point is not inside (near corners) the particle slides
    along the wall instead, and if that fails too it stays where it was.

    local_sq > 0 says that within sqrt(local_sq) of the step's end the wall is this straight
    line and nothing else, so a point there on the inner side needs no further test.
    """
    dn = dx * nxv + dy * nyv
    if not dn < 0.0:
        return x, y
    tx = dx - dn * nxv
    ty = dy - dn * nyv
    tl = math.sqrt(tx * tx + ty * ty)
    if tl > 0.0:
        keep = max(0.0, 1.0 + friction * dn / tl)
        tx *= keep
        ty *= keep
    if not z0 >= 0.0:
        z0 = 0.0
        local_sq = -1.0  # x is not on the line's inner side: the line says nothing here
    back = -dn - 2.0 * z0  # normal travel after mirroring the overshoot
    rx = x + tx + back * nxv
    ry = y + ty + back * nyv
    ex = rx - x - dx
    ey = ry - y - dy
    if ex * ex + ey * ey <= local_sq or inside(rx, ry, grid, region):
        return rx, ry
    ex = tx - dx
    ey = ty - dy
    if ex * ex + ey * ey <= local_sq or inside(x + tx, y + ty, grid, region):
        return x + tx, y + ty
    return x, y


@njit(**_opts)
def _grid_normal(normal, px, py, grid):
    ix, iy, tx, ty = locate(px, py, grid[0], grid[1], grid[2], grid[3], grid[4])
    if ix < 0:
        return 0.0, 0.0
    nxv = bilinear(normal, ix, iy, tx, ty, 0)
    nyv = bilinear(normal, ix, iy, tx, ty, 1)
    ln = math.hypot(nxv, nyv)
    if ln < 1e-12:
        return 0.0, 0.0
    return nxv / ln, nyv / ln


@njit(**_opts)
def bounce_near_corner(x, y, dx, dy, friction, grid, walls, region):
    """reflect() with the wall normal and distance read from the rasterised wall fields."""
    sdf, normal = walls
    nxv, nyv = _grid_normal(normal, x + dx, y + dy, grid)
    if not dx * nxv + dy * nyv < 0.0:
        nxv, nyv = _grid_normal(normal, x, y, grid)
    ix, iy, tx, ty = locate(x, y, grid[0], grid[1], grid[2], grid[3], grid[4])
    z0 = bilinear2(sdf, ix, iy, tx, ty) if ix >= 0 else 0.0
    return reflect(x, y, dx, dy, nxv, nyv, z0, friction, -1.0, grid, region)


@njit(inline="always", **_opts)
def minor_step(i, k, pos, status, exit_time, vmx, vmy, t0, dt, friction, grid, flow, walls,
               region, caps):
    """One minor step of particle i (step k of the call)."""
    x0, y0, inv_h, nx, ny = grid
    cell_kind, cell_mixed, _, _, _, cell_line = region
    x = pos[i, 0]
    y = pos[i, 1]
    ix, iy, tx, ty = locate(x, y, x0, y0, inv_h, nx, ny)
    if ix < 0:
        return  # unreachable for a particle inside the region; never move it off the grid
    dx = (bilinear(flow, ix, iy, tx, ty, 0) + vmx) * dt
    dy = (bilinear(flow, ix, iy, tx, ty, 1) + vmy) * dt
    qx = x + dx
    qy = y + dy
    jx, jy, _, _ = locate(qx, qy, x0, y0, inv_h, nx, ny)
    kind = CELL_OUTSIDE
    if jx >= 0:
        kind = cell_kind[jy, jx]
        if kind == CELL_INSIDE:
            pos[i, 0] = qx
            pos[i, 1] = qy
            return
        if kind == CELL_WALL:
            m = cell_mixed[jy, jx]
            lx = cell_line[m, 0]
            ly = cell_line[m, 1]
            lc = cell_line[m, 2]
            if lx * qx + ly * qy + lc >= 0.0:
                pos[i, 0] = qx
                pos[i, 1] = qy
                return
            # A wall cell lies near no cap strip (those are corner cells), so this step hits
            # the wall and no cap.
            h = 1.0 / inv_h
            x, y = reflect(x, y, dx, dy, lx, ly, lx * x + ly * y + lc, friction, h * h, grid,
                           region)
            pos[i, 0] = x
            pos[i, 1] = y
            return
        elif kind == CELL_CORNER and inside_cell(qx, qy, jx, jy, region):
            pos[i, 0] = qx
            pos[i, 1] = qy
            return
    # The step leaves the region: through a cap, or into a wall near a corner.
    cell_cap, cap_ends, cap_out, cap_status = caps
    first, last = 0, cap_ends.shape[0] - 1
    if jx >= 0:
        near = cell_cap[jy, jx]
        if near == CAP_NONE:
            last = -1
        elif near >= 0:
            first = last = near
    c, f = crossed_cap(x, y, qx, qy, first, last, cap_ends, cap_out)
    if c >= 0:
        pos[i, 0] = x + f * dx
        pos[i, 1] = y + f * dy
        status[i] = cap_status[c]
        exit_time[i] = t0 + (k + f) * dt
        return
    x, y = bounce_near_corner(x, y, dx, dy, friction, grid, walls, region)
    pos[i, 0] = x
    pos[i, 1] = y


@njit(parallel=True, **_opts)
def advance(pos, status, exit_time, vmx, vmy, t0, dt, n_steps, friction, grid, flow, walls,
            region, caps):
    """Advance every active particle by n_steps minor steps of dt, starting at time t0.

    pos (N, 2) m, status (N,) int8 and exit_time (N,) s are updated in place. (vmx, vmy) is
    the magnetic drift velocity (m/s), constant over the call; a particle moves with the
    interpolated flow plus that drift (quasi-static drag balance, design.md 3). A particle that
    crosses cap c gets status cap_status[c], its crossing point and time, and stops.
    grid = (x0, y0, 1/h, nx, ny); walls = (sdf, normal); region: see inside_cell;
    caps = (cell_cap, cap_ends, cap_out, cap_status).

    Each thread advances CHUNK particles in lockstep, step by step: one particle's steps form
    a chain of dependent operations, and interleaving independent chains lets the CPU overlap
    them. Particles do not interact, so the order changes nothing in the results.
    """
    n = pos.shape[0]
    for chunk in prange((n + CHUNK - 1) // CHUNK):
        lo = chunk * CHUNK
        hi = min(n, lo + CHUNK)
        for k in range(n_steps):
            for i in range(lo, hi):
                if status[i] == ACTIVE:
                    minor_step(i, k, pos, status, exit_time, vmx, vmy, t0, dt, friction, grid,
                               flow, walls, region, caps)


@njit(parallel=True, **_opts)
def points_inside(points, out, grid, region):
    """out[i] = whether points[i] lies in the closed vessel region."""
    for i in prange(points.shape[0]):
        out[i] = inside(points[i, 0], points[i, 1], grid, region)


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
def raster_wall_distance(segs, band, x0, y0, h, dist, away):
    """Distance from every node to the nearest wall segment, capped at band.

    away[iy, ix] is the unit vector from that nearest wall point to the node (for a node on
    the wall: the wall's left normal, which points into the vessel). dist is pre-filled with
    band, away with zeros.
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
                    if d > 0.0:
                        away[iy, ix, 0] = wx / d
                        away[iy, ix, 1] = wy / d
                    else:
                        away[iy, ix, 0] = -ey / el
                        away[iy, ix, 1] = ex / el


@njit(**_opts)
def raster_vessel_profiles(inside_mask, starts, ends, half_widths, speeds, x0, y0, h, best,
                           out):
    """Analytic flow: each inside node takes the Poiseuille profile of its nearest vessel.

    Vessel v runs starts[v] -> ends[v] (downstream), half width half_widths[v], centre-line
    speed speeds[v]; u = speed * (1 - (r / half_width)^2) along the vessel, r the distance to
    its centre line. out (ny, nx, 2) is pre-filled with zeros, best (ny, nx) with infinity.
    """
    ny, nx = inside_mask.shape
    for v in range(starts.shape[0]):
        ax = starts[v, 0]
        ay = starts[v, 1]
        ex = ends[v, 0] - ax
        ey = ends[v, 1] - ay
        e2 = ex * ex + ey * ey
        el = math.sqrt(e2)
        hw = half_widths[v]
        i0, i1, j0, j1 = _window(ax, ay, ends[v, 0], ends[v, 1], hw + 2 * h, x0, y0, h, nx, ny)
        for iy in range(j0, j1 + 1):
            py = y0 + iy * h
            for ix in range(i0, i1 + 1):
                if not inside_mask[iy, ix]:
                    continue
                px = x0 + ix * h
                t = min(1.0, max(0.0, ((px - ax) * ex + (py - ay) * ey) / e2))
                r = math.hypot(px - ax - t * ex, py - ay - t * ey)
                if r < best[iy, ix]:
                    best[iy, ix] = r
                    s = speeds[v] * max(0.0, 1.0 - (r / hw) ** 2)
                    out[iy, ix, 0] = s * ex / el
                    out[iy, ix, 1] = s * ey / el
