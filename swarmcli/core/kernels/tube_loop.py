"""Compiled kernels (numba) of the 3-D minor loop: chains in a network of tubes.

``advance_tubes`` moves every active chain through n_steps minor steps of the flow plus its
drift (magnetic, gravity and buoyancy: the engine's sum, engine.tubes) and Brownian kicks, as
``minor_loop.advance`` does in 2-D, with the same status codes. The lumen is the union of the
capsules of ``tube_tables`` and the flow is ``flow.tube_field``'s: each capsule's Poiseuille
profile, blended where capsules overlap by the weights (1 - d^2 / r^2)^2.

A step that ends outside every capsule is reflected (``tube_walls``) off the wall of the
capsule whose surface is nearest its end: the step's component along that wall's normal (the
radial direction there) is mirrored at the wall, its tangential component loses friction x
the normal component (Coulomb friction in the overdamped limit, as in 2-D: walls.reflect),
never reversing. A step that crosses an end disc (the inlet's, an outlet's) leaves there. A step
ends inside a capsule or where it began: no chain ever ends a step outside the lumen.

Three paths, the same physics: a chain in its capsule's zone (tube_tables.SEG_ZONE_LO: no
other capsule or disc within reach) moves by that capsule alone (zone_move); one in a cell
that one capsule alone meets takes the cells' fast path (fast_step); every other step
(junctions, bends, ends) blends and tests every capsule its cell lists (minor_step).
advance_tubes keeps a chunk's chains in lanes (``tube_lanes``): each step, the fast steps
of every lane whose home capsule's zone or cells' stretch holds it are taken at once, in
vector instructions (zone_lanes), and so are the reflections of those that hit the wall
(wall_lanes) and the general steps of the lanes in a junction's cells (junction_lanes);
the rest one by one: the cells' fast path (fast_move) and the other general steps. Each
chain's steps are fast_step's and minor_step's, in its order, bit for bit.

``tube_grid.advance_tubes_grid`` is the same loop with the flow of a CFD table on a regular
grid in place of the capsules' profiles; it shares minor_step's tests after the flow
(take_step), and the Poiseuille kernels have no branch for it.

Steps are checked at their ends: the straight path of a step no longer than the cells'
margin between two points of the lumen can only graze a crease where two capsules meet, by
at most (step length)^2 / radius. Same conventions as ``region``.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from swarmcli.core.kernels.minor_loop import _coprime_stride
from swarmcli.core.kernels.region import ACTIVE, INLINE, KERNEL
from swarmcli.core.kernels.stamp import tie_caches
from swarmcli.core.kernels.tube_lanes import (
    GENERAL,
    J_FIELDS,
    J_MOVED,
    J_X,
    J_Y,
    J_Z,
    JUNCTION_LIST,
    L_VX,
    L_VY,
    L_VZ,
    L_X,
    L_Y,
    L_Z,
    LANE_FIELDS,
    LANES,
    MOVED,
    WALL,
    junction_lanes,
    load_junction,
    load_lane,
    wall_lanes,
    zone_lanes,
)
from swarmcli.core.kernels.tube_walls import (
    candidate,
    capsule_d2,
    crossed_disc,
    inside_or_nearest,
    reflect_off,
)

__all__ = ["advance_tubes", "flow_points", "take_step"]

LANE_BLOCK = 16  # chunks of neighbouring chains one thread advances together (1024 chains)
NO_ZONE = -3  # a home that fast_move's zone test skips, and the cells' path never writes


@njit(**INLINE)
def cell_of(x, y, z, cells):
    """The flat index of the cell holding (x, y, z), or -1 off the grid."""
    fx = (x - cells.x0) * cells.inv_h
    fy = (y - cells.y0) * cells.inv_h
    fz = (z - cells.z0) * cells.inv_h
    if not (fx >= 0.0 and fx < cells.nx and fy >= 0.0 and fy < cells.ny
            and fz >= 0.0 and fz < cells.nz):
        return -1
    return (np.int64(fz) * cells.ny + np.int64(fy)) * cells.nx + np.int64(fx)


@njit(**INLINE)
def flow_at(x, y, z, lo, hi, ids, every, rows, speed):
    """The blended Poiseuille velocity at (x, y, z) from the capsules lo..hi of the list
    (ids, or every capsule), and the capsule that holds the point deepest (its 1 - d^2 / r^2
    largest; -1 none)."""
    sw = 0.0
    ux = 0.0
    uy = 0.0
    uz = 0.0
    deep = -1
    most = 0.0
    for j in range(lo, hi):
        s = candidate(ids, j, every)
        d2, _ = capsule_d2(rows, s, x, y, z)
        f = 1.0 - d2 * rows[s, 10]  # 1 - d^2 / r^2
        if f > 0.0:
            if f > most:
                most = f
                deep = s
            w = f * f
            a = 2.0 * speed[s] * f * w
            ux += a * rows[s, 3]
            uy += a * rows[s, 4]
            uz += a * rows[s, 5]
            sw += w
    if sw > 0.0:
        inv = 1.0 / sw
        return ux * inv, uy * inv, uz * inv, deep
    return 0.0, 0.0, 0.0, deep


@njit(**INLINE)
def minor_step(i, k, pos, status, exit_time, vx, vy, vz, t0, dt, friction, cells, rows,
               discs, speed):
    """One minor step of chain i (step k of the call), wherever it is."""
    x = pos[i, 0]
    y = pos[i, 1]
    z = pos[i, 2]
    c = cell_of(x, y, z, cells)
    ids = cells.ids
    every = c < 0
    lo = 0
    hi = rows.shape[0]
    if not every:
        lo = cells.ptr[c]
        hi = cells.ptr[c + 1]
    u, v, w, deep = flow_at(x, y, z, lo, hi, ids, every, rows, speed)
    take_step(i, k, pos, status, exit_time, x, y, z, c, every, lo, hi, (u + vx) * dt,
              (v + vy) * dt, (w + vz) * dt, t0, dt, friction, cells, rows, discs, deep)


@njit(**INLINE)
def take_step(i, k, pos, status, exit_time, x, y, z, c, every, lo, hi, dx, dy, dz, t0, dt,
              friction, cells, rows, discs, hint):
    """The rest of minor_step once the step (dx, dy, dz) of chain i at (x, y, z) in cell c
    (its capsules lo..hi, or every one) is known, whatever field gave it: the end discs,
    the walls, the move. hint: a capsule of the list likely to hold the step's end (tested
    first), -1 none."""
    ids = cells.ids
    margin = cells.margin
    first = 0
    last = discs.status.shape[0] - 1
    if every or dx * dx + dy * dy + dz * dz > margin * margin:
        every = True  # a step longer than the lists cover: every capsule and disc
        lo = 0
        hi = rows.shape[0]
    else:
        near = cells.cap[c]
        if near == -1:
            last = -1
        elif near >= 0:
            first = near
            last = near
    qx = x + dx
    qy = y + dy
    qz = z + dz
    d, f = crossed_disc(x, y, z, qx, qy, qz, first, last, discs)
    if d < 0:
        s, q2, tq = inside_or_nearest(qx, qy, qz, lo, hi, ids, every, rows, hint)
        if s != -2:  # outside every capsule: reflected off the nearest one's wall
            if s < 0:
                qx = x
                qy = y
                qz = z
            else:
                qx, qy, qz = reflect_off(x, y, z, dx, dy, dz, friction, s, rows, q2, tq)
            d, f = crossed_disc(x, y, z, qx, qy, qz, first, last, discs)  # slid out of an end
    if d >= 0:
        pos[i, 0] = x + f * (qx - x)
        pos[i, 1] = y + f * (qy - y)
        pos[i, 2] = z + f * (qz - z)
        status[i] = discs.status[d]
        exit_time[i] = t0 + (k + f) * dt
        return
    pos[i, 0] = qx
    pos[i, 1] = qy
    pos[i, 2] = qz


@njit(**INLINE)
def fast_step(xyz, i, j, vx, vy, vz, dt, friction, x0, y0, z0, inv_h, ends, nx, ny, fast_sq,
              fast, lone, home, rows, speed):
    """minor_step of the chain at xyz[j:j + 3] where one capsule alone meets its cell and no
    disc is near (tube_tables.TubeCells.fast) and the step ends in that capsule, or leaves it
    where no other capsule is within reach (lone): move it and return True; else move
    nothing and return False (minor_step decides): fast_move, and the reflection it leaves
    (advance_tubes does the reflections of a chunk together)."""
    code, s, dx, dy, dz, q2, tq = fast_move(xyz, i, j, vx, vy, vz, dt, x0, y0, z0, inv_h,
                                            ends, nx, ny, fast_sq, fast, lone, home, rows,
                                            speed)
    if code == WALL:
        wall_move(xyz, j, dx, dy, dz, friction, s, rows, q2, tq)
    return code != GENERAL


@njit(**INLINE)
def wall_move(xyz, j, dx, dy, dz, friction, s, rows, q2, tq):
    """The step (dx, dy, dz) of the chain at xyz[j:j + 3] that fast_move left at capsule s's
    wall (q2, tq: capsule_d2 of its end), reflected off it (reflect_off)."""
    j1 = j + np.uint64(1)
    j2 = j + np.uint64(2)
    qx, qy, qz = reflect_off(xyz[j], xyz[j1], xyz[j2], dx, dy, dz, friction, s, rows, q2, tq)
    xyz[j] = qx
    xyz[j1] = qy
    xyz[j2] = qz


@njit(**INLINE)
def fast_move(xyz, i, j, vx, vy, vz, dt, x0, y0, z0, inv_h, ends, nx, ny, fast_sq, fast,
              lone, home, rows, speed):
    """fast_step up to the wall: (code, s, dx, dy, dz, q2, tq). MOVED: the step ended in
    capsule s, xyz holds its end; WALL: it leaves s where no other capsule is within reach,
    xyz unchanged (wall_move reflects it, q2 and tq: capsule_d2 of its end); GENERAL:
    nothing moved (minor_step decides). A chain in the zone of the capsule its last fast
    step found (home[i], tube_tables.SEG_ZONE_LO) takes zone_move, without the cells;
    home[i] is updated from the cells otherwise. The cells' scalars come hoisted out of
    their tuple (ends: the grid's extent in cells as floats; nx, ny unsigned; fast_sq: the
    margin squared), as minor_loop.fast_step takes the grid's: loads the loop need not
    repeat."""
    j1 = j + np.uint64(1)
    j2 = j + np.uint64(2)
    x = xyz[j]
    y = xyz[j1]
    z = xyz[j2]
    k = home[i]
    if k >= 0:  # the capsule of the chain's last fast step: is the chain in its zone?
        s = np.uint64(k)
        rx = x - rows[s, 0]
        ry = y - rows[s, 1]
        rz = z - rows[s, 2]
        t = rx * rows[s, 3] + ry * rows[s, 4] + rz * rows[s, 5]
        if t >= rows[s, 8] and t <= rows[s, 9]:
            code, dx, dy, dz, q2, tq = zone_move(xyz, j, j1, j2, x, y, z, rx, ry, rz, t, vx,
                                                 vy, vz, dt, fast_sq, s, rows, speed)
            if code != GENERAL:
                return code, s, dx, dy, dz, q2, tq
    none = (GENERAL, np.uint64(0), 0.0, 0.0, 0.0, 0.0, 0.0)
    fx = (x - x0) * inv_h
    fy = (y - y0) * inv_h
    fz = (z - z0) * inv_h
    if not (fx >= 0.0 and fx < ends[0] and fy >= 0.0 and fy < ends[1]
            and fz >= 0.0 and fz < ends[2]):
        return none
    c = (np.uint64(np.int64(fz)) * ny + np.uint64(np.int64(fy))) * nx + np.uint64(np.int64(fx))
    k = fast[c]
    home[i] = k
    if k < 0:
        return none
    s = np.uint64(k)
    d2, _ = capsule_d2(rows, s, x, y, z)
    f = 1.0 - d2 * rows[s, 10]  # 1 - d^2 / r^2
    if not f > 0.0:
        return none
    r2 = rows[s, 7] * rows[s, 7]
    a = 2.0 * speed[s] * f
    dx = (a * rows[s, 3] + vx) * dt
    dy = (a * rows[s, 4] + vy) * dt
    dz = (a * rows[s, 5] + vz) * dt
    if not dx * dx + dy * dy + dz * dz <= fast_sq:
        return none
    qx = x + dx
    qy = y + dy
    qz = z + dz
    q2, tq = capsule_d2(rows, s, qx, qy, qz)
    if not q2 <= r2:
        if lone[c] == 0:
            return none
        # capsule s is the only one within reach: the step left the lumen through its wall
        return WALL, s, dx, dy, dz, q2, tq
    xyz[j] = qx
    xyz[j1] = qy
    xyz[j2] = qz
    return MOVED, s, dx, dy, dz, q2, tq


@njit(**INLINE)
def zone_move(xyz, j, j1, j2, x, y, z, rx, ry, rz, t, vx, vy, vz, dt, fast_sq, s, rows,
              speed):
    """fast_move of a chain in the zone of capsule s, where s alone is within reach: its
    flow, and its wall if the step leaves it (no other test): (code, dx, dy, dz, q2, tq) as
    fast_move's; GENERAL: a step longer than the margin, or a chain outside s (rounding),
    for minor_step. (rx, ry, rz): the chain from the segment's start; t: along its axis,
    within the zone (so within the segment)."""
    ux = rows[s, 3]
    uy = rows[s, 4]
    uz = rows[s, 5]
    px = rx - t * ux
    py = ry - t * uy
    pz = rz - t * uz
    d2 = px * px + py * py + pz * pz
    f = 1.0 - d2 * rows[s, 10]  # 1 - d^2 / r^2
    if not f > 0.0:
        return GENERAL, 0.0, 0.0, 0.0, 0.0, 0.0
    r2 = rows[s, 7] * rows[s, 7]
    a = 2.0 * speed[s] * f
    dx = (a * ux + vx) * dt
    dy = (a * uy + vy) * dt
    dz = (a * uz + vz) * dt
    if not dx * dx + dy * dy + dz * dz <= fast_sq:
        return GENERAL, 0.0, 0.0, 0.0, 0.0, 0.0
    # the end against the segment, from the start's (its ends are beyond the zone's reach
    # but for a dead end's: clamped)
    tq = min(max(t + dx * ux + dy * uy + dz * uz, 0.0), rows[s, 6])
    ex = rx + dx - tq * ux
    ey = ry + dy - tq * uy
    ez = rz + dz - tq * uz
    q2 = ex * ex + ey * ey + ez * ez
    if not q2 <= r2:
        return WALL, dx, dy, dz, q2, tq
    xyz[j] = x + dx
    xyz[j1] = y + dy
    xyz[j2] = z + dz
    return MOVED, dx, dy, dz, q2, tq


@njit(**KERNEL)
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
    tube_lanes.LANES neighbouring chains advance in lockstep, in lanes (tube_lanes): each
    step, the fast step of every lane in its home's zone or cells' stretch at once
    (zone_lanes) and the wall reflections of those steps (wall_lanes), then the lanes it
    leaves, one by one: the cells' fast path (fast_move, which also reflects where its
    capsule is alone) and the general steps (minor_step), those in a junction's cells gathered into
    junction lanes and taken at once (junction_lanes, minor_step where they do not end in
    the capsule that holds the chain deepest). Each chain's steps are fast_step's and
    minor_step's, in its order. The parts share the blocks as in 2-D.
    """
    n = pos.shape[0]
    xyz = pos.reshape(3 * n)
    noisy = kicks.shape[0] > 0
    trials = n // per_trial if per_trial > 0 else 0
    per_chunks = (per_trial + LANES - 1) // LANES
    chunks = trials * per_chunks
    blocks = (chunks + LANE_BLOCK - 1) // LANE_BLOCK
    stride = _coprime_stride(blocks)
    total = blocks * LANE_BLOCK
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
    lane = np.empty((LANE_FIELDS, LANES), np.float64)
    alive = np.empty(LANES, np.int8)
    code = np.empty(LANES, np.int8)
    # fast_move's home, for a lane it gives the cells' path: NO_ZONE skips the zone (the
    # lane's zone step has been tried), and is left there where the cells do not say
    found = np.empty(1, np.int32)
    junction = np.empty((J_FIELDS, LANES), np.float64)  # a step's junction lanes,
    joined_lane = np.empty(LANES, np.int64)  # and the lane of each
    cap = cells.cap
    ptr = cells.ptr
    ids = cells.ids
    zero = np.uint64(0)
    for b in range(part * total // parts, (part + 1) * total // parts):
        chunk = ((b // LANE_BLOCK) * stride) % blocks * LANE_BLOCK + b % LANE_BLOCK
        if chunk >= chunks:
            continue
        trial = chunk // per_chunks
        first = trial * per_trial + (chunk - trial * per_chunks) * LANES
        lo = np.uint64(first)
        cnt = min((trial + 1) * per_trial, first + LANES) - first
        gx = drift[trial, 0]
        gy = drift[trial, 1]
        gz = drift[trial, 2]
        for m in range(cnt):
            i = lo + np.uint64(m)
            j = i * np.uint64(3)
            lane[L_X, m] = xyz[j]
            lane[L_Y, m] = xyz[j + np.uint64(1)]
            lane[L_Z, m] = xyz[j + np.uint64(2)]
            lane[L_VX, m] = gx
            lane[L_VY, m] = gy
            lane[L_VZ, m] = gz
            alive[m] = 1 if status[i] == ACTIVE else 0
            load_lane(lane, m, home[i], rows, speed)
        for k in range(n_steps):
            if noisy:
                for m in range(cnt):
                    i = lo + np.uint64(m)
                    lane[L_VX, m] = gx + kicks[k, i, 0]
                    lane[L_VY, m] = gy + kicks[k, i, 1]
                    lane[L_VZ, m] = gz + kicks[k, i, 2]
            zone_lanes(lane, alive, code, cnt, dt, fast_sq)
            walls = 0
            for m in range(cnt):
                walls += code[m] == WALL
            if walls > 0:  # fast steps into the wall of the chain's home
                wall_lanes(lane, code, cnt, friction)
            joined = 0
            for m in range(cnt):
                c = code[m]
                if c != GENERAL:
                    continue
                i = lo + np.uint64(m)
                vx = lane[L_VX, m]
                vy = lane[L_VY, m]
                vz = lane[L_VZ, m]
                c = cell_of(lane[L_X, m], lane[L_Y, m], lane[L_Z, m], cells)
                if (c >= 0 and fast[c] < 0 and cap[c] == -1
                        and ptr[c + 1] - ptr[c] <= JUNCTION_LIST):
                    # a junction's cell: fast_move's cells' path would name no home and
                    # leave the step to minor_step, which the junction lanes take below
                    if home[i] != -1:
                        home[i] = -1
                        load_lane(lane, m, -1, rows, speed)
                    load_junction(junction, joined, lane[L_X, m], lane[L_Y, m],
                                  lane[L_Z, m], vx, vy, vz, ptr[c], ptr[c + 1], ids, rows,
                                  speed)
                    joined_lane[joined] = m
                    joined += 1
                    continue
                j = i * np.uint64(3)
                j1 = j + np.uint64(1)
                j2 = j + np.uint64(2)
                xyz[j] = lane[L_X, m]
                xyz[j1] = lane[L_Y, m]
                xyz[j2] = lane[L_Z, m]
                found[0] = NO_ZONE
                got, s, dx, dy, dz, q2, tq = fast_move(
                    xyz, zero, j, vx, vy, vz, dt, x0, y0, z0, inv_h, ends, nx, ny, fast_sq,
                    fast, lone, found, rows, speed)
                if found[0] != NO_ZONE and found[0] != home[i]:  # the cells named another
                    home[i] = found[0]  # home (or none)
                    load_lane(lane, m, found[0], rows, speed)
                if got == WALL:
                    wall_move(xyz, j, dx, dy, dz, friction, s, rows, q2, tq)
                elif got == GENERAL:
                    minor_step(i, k, pos, status, exit_time, vx, vy, vz, t0, dt, friction,
                               cells, rows, discs, speed)
                    if status[i] != ACTIVE:
                        alive[m] = 0
                lane[L_X, m] = xyz[j]
                lane[L_Y, m] = xyz[j1]
                lane[L_Z, m] = xyz[j2]
            if joined == 0:
                continue
            junction_lanes(junction, joined, dt, fast_sq)
            for q in range(joined):
                m = joined_lane[q]
                if junction[J_MOVED, q] != 0.0:
                    lane[L_X, m] = junction[J_X, q]
                    lane[L_Y, m] = junction[J_Y, q]
                    lane[L_Z, m] = junction[J_Z, q]
                    continue
                i = lo + np.uint64(m)
                j = i * np.uint64(3)
                xyz[j] = lane[L_X, m]
                xyz[j + np.uint64(1)] = lane[L_Y, m]
                xyz[j + np.uint64(2)] = lane[L_Z, m]
                minor_step(i, k, pos, status, exit_time, lane[L_VX, m], lane[L_VY, m],
                           lane[L_VZ, m], t0, dt, friction, cells, rows, discs, speed)
                if status[i] != ACTIVE:
                    alive[m] = 0
                lane[L_X, m] = xyz[j]
                lane[L_Y, m] = xyz[j + np.uint64(1)]
                lane[L_Z, m] = xyz[j + np.uint64(2)]
        for m in range(cnt):
            j = (lo + np.uint64(m)) * np.uint64(3)
            xyz[j] = lane[L_X, m]
            xyz[j + np.uint64(1)] = lane[L_Y, m]
            xyz[j + np.uint64(2)] = lane[L_Z, m]


@njit(**KERNEL)
def flow_points(points, out, cells, rows, speed):
    """out[i] = the field at points[i] (m/s), from the cells' lists: what the minor step
    moves a chain with (tests compare it with flow.tube_field.TubeField.velocity_at)."""
    for i in range(points.shape[0]):
        x = points[i, 0]
        y = points[i, 1]
        z = points[i, 2]
        c = cell_of(x, y, z, cells)
        every = c < 0
        lo = 0
        hi = rows.shape[0]
        if not every:
            lo = cells.ptr[c]
            hi = cells.ptr[c + 1]
        u, v, w, _ = flow_at(x, y, z, lo, hi, cells.ids, every, rows, speed)
        out[i, 0] = u
        out[i, 1] = v
        out[i, 2] = w


tie_caches(globals(), __name__)  # last: before any kernel here is compiled or loaded
