"""The minor-loop kernels as they were before issue 9's CPU optimisation, kept unchanged as the
reference that tests/core/test_kernel_reference.py compares the optimised kernel with.

(The rest of this docstring is the original module's.) Kernels take arrays and scalars,
allocate nothing, do no I/O and never raise: they write a status code per particle and the
engine turns codes into outcomes. All quantities are SI.

Grids are regular: node (iy, ix) sits at (x0 + ix * h, y0 + iy * h); a cell (iy, ix) spans
nodes iy..iy+1, ix..ix+1. Cell kinds: CELL_INSIDE and CELL_OUTSIDE lie entirely on one side of
every wall; a CELL_WALL is crossed by exactly one straight wall and nothing else comes near it,
so the half-plane of that wall decides exactly; a CELL_CORNER holds a corner of the region, and
the exact test against the region's convex pieces decides.
"""

from __future__ import annotations

import math
import os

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

CHUNK = 16  # particles advanced in lockstep by one thread (independent chains overlap in the CPU)

# How the helpers are inlined. The tests need only this kernel's arithmetic, which LLVM's
# inlining (forceinline) leaves as numba's own (inline="always") computes it, and compiles in
# under half the time (tests/core/kernels/test_kernel_reference.py on a cold cache: 19 s
# against 47 s). bench/scale.py times the kernel as it was compiled before issue 9:
# SWARM_REFERENCE_AS_BEFORE=1, set before this module is imported, compiles it that way, and
# then not into numba's cache (whose index does not tell the two apart).
AS_BEFORE = os.environ.get("SWARM_REFERENCE_AS_BEFORE") == "1"
_inline = dict(inline="always") if AS_BEFORE else dict(forceinline=True)
_opts = dict(cache=not AS_BEFORE, nogil=True)


@njit(**_inline, **_opts)
def locate(px, py, x0, y0, inv_h, nx, ny):
    """Cell (ix, iy) holding a point and the fractions (tx, ty) within it; ix = -1 off the grid."""
    fx = (px - x0) * inv_h
    fy = (py - y0) * inv_h
    if not (fx >= 0.0 and fx < nx - 1 and fy >= 0.0 and fy < ny - 1):  # also catches NaN
        return -1, -1, 0.0, 0.0
    ix = int(fx)
    iy = int(fy)
    return ix, iy, fx - ix, fy - iy


@njit(**_inline, **_opts)
def bilinear(a, ix, iy, tx, ty, c):
    """Bilinear interpolation of component c of a (ny, nx, k) node array inside cell (ix, iy)."""
    lo = a[iy, ix, c] * (1.0 - tx) + a[iy, ix + 1, c] * tx
    hi = a[iy + 1, ix, c] * (1.0 - tx) + a[iy + 1, ix + 1, c] * tx
    return lo * (1.0 - ty) + hi * ty


@njit(**_inline, **_opts)
def bilinear2(a, ix, iy, tx, ty):
    """Bilinear interpolation of a (ny, nx) node array inside cell (ix, iy)."""
    lo = a[iy, ix] * (1.0 - tx) + a[iy, ix + 1] * tx
    hi = a[iy + 1, ix] * (1.0 - tx) + a[iy + 1, ix + 1] * tx
    return lo * (1.0 - ty) + hi * ty


@njit(**_inline, **_opts)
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


@njit(**_inline, **_opts)
def inside_cell(px, py, ix, iy, region):
    """Exact test of a point known to lie in cell (ix, iy): is it in the closed region?

    region = (cell_kind, cell_line, lines, cell_corner, corner_ptr, corner_pieces, pieces),
    see Raster; cell_line is flattened.
    """
    cell_kind, cell_line, lines, cell_corner, corner_ptr, corner_pieces, pieces = region
    kind = cell_kind[iy, ix]
    if kind == CELL_INSIDE:
        return True
    if kind == CELL_OUTSIDE:
        return False
    if kind == CELL_WALL:
        li = cell_line[iy * cell_kind.shape[1] + ix]
        return lines[li, 0] * px + lines[li, 1] * py + lines[li, 2] >= 0.0
    m = cell_corner[iy, ix]
    for j in range(corner_ptr[m], corner_ptr[m + 1]):
        if in_convex(pieces, corner_pieces[j], px, py):
            return True
    return False


@njit(**_inline, **_opts)
def inside(px, py, grid, region):
    """Exact test: is the point in the closed vessel region? grid = (x0, y0, 1/h, nx, ny)."""
    ix, iy, _, _ = locate(px, py, grid[0], grid[1], grid[2], grid[3], grid[4])
    if ix < 0:
        return False
    return inside_cell(px, py, ix, iy, region)


@njit(**_inline, **_opts)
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


@njit(**_inline, **_opts)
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


@njit(**_inline, **_opts)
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


@njit(**_inline, **_opts)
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
    cap_ends = caps[1]
    cap_out = caps[2]
    last = cap_ends.shape[0] - 1
    c, f = crossed_cap(x, y, rx, ry, 0, last, cap_ends, cap_out)
    if c >= 0:
        return x + f * (rx - x), y + f * (ry - y), c, f
    c, f = crossed_cap(x, y, sx, sy, 0, last, cap_ends, cap_out)
    if c >= 0:
        return x + f * tx, y + f * ty, c, f
    px, py = round_corner(x, y, tx, ty, friction, grid, walls, region)
    return px, py, -1, 0.0


@njit(**_opts)
def round_corner(x, y, tx, ty, friction, grid, walls, region):
    """A slide along one wall that runs into the next one (an obtuse outer corner of the
    region): bounce the slide off that next wall, so the particle goes round the corner."""
    s = first_wall_crossed(x, y, tx, ty, grid, walls)
    if s < 0:
        return x, y
    nxv, nyv, z0 = segment_normal(walls[5], s, x, y)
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
def first_wall_crossed(x, y, dx, dy, grid, walls):
    """The wall segment that the step (x, y) + t (dx, dy), 0 <= t <= 1, crosses first, or -1.

    walls = (sdf, normal, cell_walls, wall_ptr, wall_ids, segments, seg_on_cap): the
    candidates are the boundary segments listed for the cell of (x, y), which hold every
    segment a step up to the engine's longest step can reach; caps are not walls.
    """
    _, _, cell_walls, wall_ptr, wall_ids, segs, on_cap = walls
    ix, iy, _, _ = locate(x, y, grid[0], grid[1], grid[2], grid[3], grid[4])
    if ix < 0:
        return -1
    m = cell_walls[iy, ix]
    if m < 0:
        return -1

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


@njit(**_opts)
def bounce_exact(x, y, dx, dy, friction, grid, walls, region, caps):
    """reflect() off the wall that the step crosses first, found exactly among the walls near
    the particle; near corners, near caps and for long steps. If no listed wall is crossed
    (an end point on a wall, rounding), the rasterised wall normal and distance stand in."""
    sdf, normal = walls[0], walls[1]
    segs = walls[5]
    s = first_wall_crossed(x, y, dx, dy, grid, walls)
    if s >= 0:
        nxv, nyv, z0 = segment_normal(segs, s, x, y)
        return reflect(x, y, dx, dy, nxv, nyv, z0, friction, -1.0, grid, region, caps, walls)
    nxv, nyv = _grid_normal(normal, x + dx, y + dy, grid)
    if not dx * nxv + dy * nyv < 0.0:
        nxv, nyv = _grid_normal(normal, x, y, grid)
    ix, iy, tx, ty = locate(x, y, grid[0], grid[1], grid[2], grid[3], grid[4])
    z0 = bilinear2(sdf, ix, iy, tx, ty) if ix >= 0 else 0.0
    return reflect(x, y, dx, dy, nxv, nyv, z0, friction, -1.0, grid, region, caps, walls)


@njit(**_inline, **_opts)
def minor_step(i, k, pos, status, exit_time, vmx, vmy, t0, dt, friction, grid, flow, walls,
               region, caps):
    """One minor step of particle i (step k of the call)."""
    x0, y0, inv_h, nx, ny = grid
    cell_line = region[1]
    lines = region[2]
    x = pos[i, 0]
    y = pos[i, 1]
    ix, iy, tx, ty = locate(x, y, x0, y0, inv_h, nx, ny)
    if ix < 0:
        return  # unreachable for a particle inside the region; never move it off the grid
    # flow is the (ny, nx, 2) velocity array flattened; unsigned indices spare numba's
    # negative-index handling on these eight loads of the hot path.
    b0 = np.uint64(iy * nx + ix) * np.uint64(2)
    b1 = b0 + np.uint64(2 * nx)
    two = np.uint64(2)
    one = np.uint64(1)
    wx = 1.0 - tx
    wy = 1.0 - ty
    u = (flow[b0] * wx + flow[b0 + two] * tx) * wy + (flow[b1] * wx + flow[b1 + two] * tx) * ty
    v = ((flow[b0 + one] * wx + flow[b0 + one + two] * tx) * wy
         + (flow[b1 + one] * wx + flow[b1 + one + two] * tx) * ty)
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
    elif not short and walls[2][iy, ix] < 0:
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
        if (jx >= 0 and region[0][jy, jx] == CELL_CORNER
                and inside_cell(qx, qy, jx, jy, region)
                and first_wall_crossed(x, y, dx, dy, grid, walls) < 0):
            pos[i, 0] = qx
            pos[i, 1] = qy
            return
        # The step leaves the region: through a cap, or into a wall near a corner.
        cell_cap, cap_ends, cap_out, _ = caps
        first, last = 0, cap_ends.shape[0] - 1
        if jx >= 0:
            near = cell_cap[jy, jx]
            if near == CAP_NONE:
                last = -1
            elif near >= 0:
                first = last = near
        c, f = crossed_cap(x, y, qx, qy, first, last, cap_ends, cap_out)
        if c >= 0:
            x += f * dx
            y += f * dy
        else:
            x, y, c, f = bounce_exact(x, y, dx, dy, friction, grid, walls, region, caps)
    pos[i, 0] = x
    pos[i, 1] = y
    if c >= 0:
        status[i] = caps[3][c]
        exit_time[i] = t0 + (k + f) * dt


@njit(parallel=True, **_opts)
def advance(pos, status, exit_time, vmx, vmy, t0, dt, n_steps, friction, grid, flow, walls,
            region, caps):
    """Advance every active particle by n_steps minor steps of dt, starting at time t0.

    pos (N, 2) m, status (N,) int16 and exit_time (N,) s are updated in place. (vmx, vmy) is
    the magnetic drift velocity (m/s), constant over the call; a particle moves with the
    interpolated flow plus that drift (quasi-static drag balance, design.md 3). A particle that
    crosses cap c gets status cap_status[c], its crossing point and time, and stops.
    grid = (x0, y0, 1/h, nx, ny); walls: see first_wall_crossed; region: see inside_cell;
    caps = (cell_cap, cap_ends, cap_out, cap_status).

    Each thread advances CHUNK particles in lockstep, step by step: one particle's steps form
    a chain of dependent operations, and interleaving independent chains lets the CPU overlap
    them. Particles do not interact, so the order changes nothing in the results.
    """
    n = pos.shape[0]
    for chunk in prange((n + CHUNK - 1) // CHUNK):
        lo = np.uint64(chunk * CHUNK)  # unsigned indices: no negative-index handling
        hi = np.uint64(min(n, chunk * CHUNK + CHUNK))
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
