"""The 3-D minor loop's zone steps for a chunk of chains at once, laid out for SIMD (numba).

``tube_loop.advance_tubes`` keeps a chunk's chains in lanes: one row of ``lane`` per
quantity, one column per chain (a structure of arrays, LANE_FIELDS x LANES float64), the
chain's position and a copy of its home capsule's row (tube_tables.Capsules: the capsule of
its last fast step, ``home``). ``zone_lanes`` then takes every lane's zone step
(tube_loop.zone_move), or the cells' fast step where the home's cells' stretch holds the
chain, in one loop without a branch, which LLVM compiles to vector instructions (8 lanes an
instruction with AVX-512): the same operations in the same order as zone_move's and
fast_move's on each lane, so the same numbers bit for bit. The reflections of the steps
that leave their capsule through its wall (``wall_lanes``: reflect_off) and most of the
general steps, those of chains in a junction's cells (several capsules, no end disc near:
``junction_lanes``, minor_step's flow_at and take_step), are taken the same way; the rest
are left to the scalar helpers (lane codes below). On the 2-core machine a zone step cost
10-13 ns alone and costs 2-3 ns in lanes.

Same conventions as ``region``; SI units.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from numba import njit

from swarmcli.core.kernels.region import INLINE
from swarmcli.core.kernels.stamp import tie_caches

LANES = 64  # chains a chunk advances in lockstep (64: fewer loop overheads per chain than 16)
# rows of ``lane`` (float64, one column per chain)
L_X, L_Y, L_Z = 0, 1, 2  # m: the chain's position (the chunk's copy, written back at its end)
L_AX, L_AY, L_AZ = 3, 4, 5  # m: its home capsule's segment start
L_UX, L_UY, L_UZ = 6, 7, 8  # the segment's unit axis
L_INV_R2 = 9  # 1/m^2
L_R2 = 10  # m^2: the radius squared
L_SPEED2 = 11  # m/s: twice the capsule's mean speed (the profile's peak)
L_ZONE_LO, L_ZONE_HI = 12, 13  # m along the axis (LO = inf: no zone, or no home)
L_LENGTH = 14  # m
L_VX, L_VY, L_VZ = 15, 16, 17  # m/s: the step's velocity besides the flow (drift, kick)
L_DX, L_DY, L_DZ = 18, 19, 20  # m: the fast step (where it left the capsule: for the wall)
L_Q2, L_TQ = 21, 22  # its end's squared distance from the segment and position along it
L_CELLS_LO, L_CELLS_HI = 23, 24  # m along the axis: the capsule's cells' stretch
L_R = 25  # m: the radius
LANE_FIELDS = 26

# what a chain's fast step did (tube_loop.fast_move's code, and a lane's in ``code``, int8)
MOVED = 0  # the step is taken (the position holds its end)
WALL = 1  # the step leaves its capsule through the wall: reflect_off gives its end
GENERAL = 2  # nothing moved: minor_step takes the step (in a lane: not a zone step, the
#              cells' fast path or minor_step decides)
LANE_OFF = 3  # a lane whose chain is not active (it left, or never moved): nothing to do


@njit(**INLINE)
def load_lane(lane, m, k, rows, speed):
    """Lane m's copy of capsule k's row (k < 0: no home, so no zone)."""
    if k < 0:
        lane[L_ZONE_LO, m] = math.inf
        lane[L_ZONE_HI, m] = -math.inf
        lane[L_CELLS_LO, m] = math.inf
        lane[L_CELLS_HI, m] = -math.inf
        return
    s = np.uint64(k)
    lane[L_AX, m] = rows[s, 0]
    lane[L_AY, m] = rows[s, 1]
    lane[L_AZ, m] = rows[s, 2]
    lane[L_UX, m] = rows[s, 3]
    lane[L_UY, m] = rows[s, 4]
    lane[L_UZ, m] = rows[s, 5]
    lane[L_LENGTH, m] = rows[s, 6]
    lane[L_R2, m] = rows[s, 7] * rows[s, 7]
    lane[L_R, m] = rows[s, 7]
    lane[L_ZONE_LO, m] = rows[s, 8]
    lane[L_ZONE_HI, m] = rows[s, 9]
    lane[L_INV_R2, m] = rows[s, 10]
    lane[L_SPEED2, m] = 2.0 * speed[s]
    lane[L_CELLS_LO, m] = rows[s, 11]
    lane[L_CELLS_HI, m] = rows[s, 12]


@njit(**INLINE)
def zone_lanes(lane, alive, code, cnt, dt, fast_sq):
    """Every lane's fast step at once where its home's zone or cells' stretch holds it:
    tube_loop.fast_move's zone_move in the zone, its cells' fast path in the stretch (the
    cells there being the home's fast ones: tube_tables.SEG_CELLS_LO), the same
    operations in the same order. code[m]: MOVED (the lane's position moved), WALL (it
    left the capsule through the wall: L_DX .. L_TQ for reflect_off), GENERAL (neither:
    fast_move and minor_step decide) or LANE_OFF (alive[m] == 0). Lanes 0 .. cnt - 1; no
    branch, so that it vectorises (what a lane does not use is computed and dropped)."""
    x_ = lane[L_X]
    y_ = lane[L_Y]
    z_ = lane[L_Z]
    ax_ = lane[L_AX]
    ay_ = lane[L_AY]
    az_ = lane[L_AZ]
    ux_ = lane[L_UX]
    uy_ = lane[L_UY]
    uz_ = lane[L_UZ]
    inv_r2_ = lane[L_INV_R2]
    r2_ = lane[L_R2]
    speed2_ = lane[L_SPEED2]
    zlo_ = lane[L_ZONE_LO]
    zhi_ = lane[L_ZONE_HI]
    clo_ = lane[L_CELLS_LO]
    chi_ = lane[L_CELLS_HI]
    len_ = lane[L_LENGTH]
    vx_ = lane[L_VX]
    vy_ = lane[L_VY]
    vz_ = lane[L_VZ]
    dx_ = lane[L_DX]
    dy_ = lane[L_DY]
    dz_ = lane[L_DZ]
    q2_ = lane[L_Q2]
    tq_ = lane[L_TQ]
    for m in range(cnt):
        x = x_[m]
        y = y_[m]
        z = z_[m]
        ux = ux_[m]
        uy = uy_[m]
        uz = uz_[m]
        length = len_[m]
        rx = x - ax_[m]
        ry = y - ay_[m]
        rz = z - az_[m]
        t = rx * ux + ry * uy + rz * uz  # in the zone or the stretch: capsule_d2's t
        px = rx - t * ux
        py = ry - t * uy
        pz = rz - t * uz
        d2 = px * px + py * py + pz * pz
        f = 1.0 - d2 * inv_r2_[m]  # 1 - d^2 / r^2
        a = speed2_[m] * f
        dx = (a * ux + vx_[m]) * dt
        dy = (a * uy + vy_[m]) * dt
        dz = (a * uz + vz_[m]) * dt
        qx = x + dx
        qy = y + dy
        qz = z + dz
        # the end against the segment: zone_move's, from the start's
        tz = min(max(t + dx * ux + dy * uy + dz * uz, 0.0), length)
        ex = rx + dx - tz * ux
        ey = ry + dy - tz * uy
        ez = rz + dz - tz * uz
        # ... and the cells' path's: capsule_d2 of the end
        sx = qx - ax_[m]
        sy = qy - ay_[m]
        sz = qz - az_[m]
        tc = min(max(sx * ux + sy * uy + sz * uz, 0.0), length)
        cx = sx - tc * ux
        cy = sy - tc * uy
        cz = sz - tc * uz
        on = alive[m] != 0
        short = (f > 0.0) & (dx * dx + dy * dy + dz * dz <= fast_sq)
        zone = (t >= zlo_[m]) & (t <= zhi_[m])
        fast = on & short & (zone | ((t >= clo_[m]) & (t <= chi_[m])))
        q2 = ex * ex + ey * ey + ez * ez if zone else cx * cx + cy * cy + cz * cz
        tq = tz if zone else tc
        inside = q2 <= r2_[m]
        moved = fast & inside
        # MOVED 0, WALL 1, GENERAL 2
        c = np.int8(GENERAL) - np.int8(GENERAL) * np.int8(moved) - np.int8(fast & (not inside))
        code[m] = c if on else np.int8(LANE_OFF)
        x_[m] = qx if moved else x
        y_[m] = qy if moved else y
        z_[m] = qz if moved else z
        dx_[m] = dx
        dy_[m] = dy
        dz_[m] = dz
        q2_[m] = q2
        tq_[m] = tq


# the lanes' divisions by numpy's rules (a division by zero gives inf or nan, where
# Python's would raise): the check and its branch would keep the loop from vectorising
VECTOR: dict[str, Any] = {**INLINE, "error_model": "numpy"}


@njit(**VECTOR)
def wall_lanes(lane, code, cnt, friction):
    """tube_walls.reflect_off of every lane whose code is WALL, at once: its step (L_DX ..
    L_DZ, from L_X .. L_Z) reflected off its home capsule's wall (q2, tq: L_Q2, L_TQ), the
    same operations in the same order; the other lanes keep their positions. No branch, so
    that it vectorises: each of reflect_off's returns is a select (and what it divides by is
    never zero where its quotient is used)."""
    for m in range(cnt):
        x = lane[L_X, m]
        y = lane[L_Y, m]
        z = lane[L_Z, m]
        dx = lane[L_DX, m]
        dy = lane[L_DY, m]
        dz = lane[L_DZ, m]
        q2 = lane[L_Q2, m]
        tq = lane[L_TQ, m]
        r = lane[L_R, m]
        ux = lane[L_UX, m]
        uy = lane[L_UY, m]
        uz = lane[L_UZ, m]
        ax = lane[L_AX, m]
        ay = lane[L_AY, m]
        az = lane[L_AZ, m]
        ex = x + dx - (ax + tq * ux)
        ey = y + dy - (ay + tq * uy)
        ez = z + dz - (az + tq * uz)
        de = dx * ex + dy * ey + dz * ez  # > 0: into the wall
        c = de / (q2 if q2 > 0.0 else 1.0)
        nx = c * ex
        ny = c * ey
        nz = c * ez
        tx = dx - nx
        ty = dy - ny
        tz = dz - nz
        wx = dy * ez - dz * ey
        wy = dz * ex - dx * ez
        wz = dx * ey - dy * ex
        w2 = wx * wx + wy * wy + wz * wz
        hold = friction * de
        stops = hold * hold >= w2
        keep = max(0.0, 1.0 - hold / math.sqrt(w2 if w2 > 0.0 else 1.0))
        slides = (w2 > 0.0) & (not stops)
        stop = (w2 > 0.0) & stops
        tx = 0.0 if stop else (tx * keep if slides else tx)
        ty = 0.0 if stop else (ty * keep if slides else ty)
        tz = 0.0 if stop else (tz * keep if slides else tz)
        mx = x + tx + nx
        my = y + ty + ny
        mz = z + tz + nz
        rx = mx - ax
        ry = my - ay
        rz = mz - az
        tm = min(max(rx * ux + ry * uy + rz * uz, 0.0), lane[L_LENGTH, m])
        px = rx - tm * ux
        py = ry - tm * uy
        pz = rz - tm * uz
        m2 = px * px + py * py + pz * pz
        dist = math.sqrt(m2)
        back = min(2.0 * r - dist, r * (1.0 - 1e-12))  # the overshoot mirrored at the wall
        k = back / (dist if dist > 0.0 else 1.0)
        fx = ax + tm * ux
        fy = ay + tm * uy
        fz = az + tm * uz
        bx = fx + (mx - fx) * k
        by = fy + (my - fy) * k
        bz = fz + (mz - fz) * k
        # reflect_off's returns, first to last: no normal, not into the wall, friction
        # alone kept it inside, no mirror point, the mirrored end
        stay = (not q2 > 0.0) | (not de > 0.0)
        inside = m2 <= r * r
        still = stay | ((not inside) & (not back >= 0.0))
        wall = code[m] == WALL
        lane[L_X, m] = x if (still | (not wall)) else (mx if inside else bx)
        lane[L_Y, m] = y if (still | (not wall)) else (my if inside else by)
        lane[L_Z, m] = z if (still | (not wall)) else (mz if inside else bz)


# Junction lanes: the general steps of chains in cells where several capsules meet and no
# disc is near (most general steps), taken in vector instructions as the zone steps are. A
# chain's cell lists at most JUNCTION_LIST capsules; each junction lane holds the chain and
# a copy of each listed capsule's row (``junction``: J_FIELDS x LANES float64).
JUNCTION_LIST = 3
J_X, J_Y, J_Z = 0, 1, 2  # m: the chain's position; after junction_lanes, its step's end
J_VX, J_VY, J_VZ = 3, 4, 5  # m/s: the step's velocity besides the flow
J_LISTED = 6  # how many capsules the chain's cell lists (1 .. JUNCTION_LIST, a float)
J_MOVED = 7  # 1.0 where junction_lanes took the step, else 0.0
J_CAPSULE = 8  # first row of the listed capsules' copies, J_PER_CAPSULE rows each:
J_AX, J_AY, J_AZ, J_UX, J_UY, J_UZ, J_LENGTH, J_INV_R2, J_R2, J_SPEED2 = range(10)
J_PER_CAPSULE = 10
J_FIELDS = J_CAPSULE + JUNCTION_LIST * J_PER_CAPSULE


@njit(**INLINE)
def load_junction(junction, q, x, y, z, vx, vy, vz, lo, hi, ids, rows, speed):
    """Junction lane q: the chain at (x, y, z) and the capsules ids[lo:hi] of its cell."""
    junction[J_X, q] = x
    junction[J_Y, q] = y
    junction[J_Z, q] = z
    junction[J_VX, q] = vx
    junction[J_VY, q] = vy
    junction[J_VZ, q] = vz
    junction[J_LISTED, q] = hi - lo
    for j in range(lo, hi):
        s = np.uint64(ids[j])
        b = J_CAPSULE + (j - lo) * J_PER_CAPSULE
        junction[b + J_AX, q] = rows[s, 0]
        junction[b + J_AY, q] = rows[s, 1]
        junction[b + J_AZ, q] = rows[s, 2]
        junction[b + J_UX, q] = rows[s, 3]
        junction[b + J_UY, q] = rows[s, 4]
        junction[b + J_UZ, q] = rows[s, 5]
        junction[b + J_LENGTH, q] = rows[s, 6]
        junction[b + J_INV_R2, q] = rows[s, 10]
        junction[b + J_R2, q] = rows[s, 7] * rows[s, 7]
        junction[b + J_SPEED2, q] = 2.0 * speed[s]
    for j in range(hi - lo, JUNCTION_LIST):  # finite numbers where nothing is listed
        b = J_CAPSULE + j * J_PER_CAPSULE
        for f in range(J_PER_CAPSULE):
            junction[b + f, q] = 0.0


@njit(**VECTOR)
def junction_lanes(junction, cnt, dt, margin_sq):
    """tube_loop.minor_step in junction lanes 0 .. cnt - 1, where it ends in the capsule
    that holds the chain deepest: flow_at over the listed capsules (their blended profiles,
    summed in the list's order), then take_step's tests of a step no longer than the
    margin whose end lies in that capsule (no disc near: none to cross). Where they hold,
    J_MOVED is 1.0 and J_X .. J_Z hold the step's end, bit for bit minor_step's; elsewhere
    J_MOVED is 0.0 (minor_step decides). No branch, so that it vectorises: a capsule that
    does not hold the chain adds +0 to flow_at's sums, which are never -0."""
    for q in range(cnt):
        x = junction[J_X, q]
        y = junction[J_Y, q]
        z = junction[J_Z, q]
        listed = junction[J_LISTED, q]
        sw = 0.0
        ux = 0.0
        uy = 0.0
        uz = 0.0
        most = 0.0
        deep = False
        # the deepest capsule's copy (inside_or_nearest's hint), by selects
        hax = 0.0
        hay = 0.0
        haz = 0.0
        hux = 0.0
        huy = 0.0
        huz = 0.0
        hlen = 0.0
        hr2 = 0.0
        for j in range(JUNCTION_LIST):
            b = J_CAPSULE + j * J_PER_CAPSULE
            cax = junction[b + J_AX, q]
            cay = junction[b + J_AY, q]
            caz = junction[b + J_AZ, q]
            cux = junction[b + J_UX, q]
            cuy = junction[b + J_UY, q]
            cuz = junction[b + J_UZ, q]
            clen = junction[b + J_LENGTH, q]
            rx = x - cax
            ry = y - cay
            rz = z - caz
            t = min(max(rx * cux + ry * cuy + rz * cuz, 0.0), clen)
            px = rx - t * cux
            py = ry - t * cuy
            pz = rz - t * cuz
            d2 = px * px + py * py + pz * pz
            f = 1.0 - d2 * junction[b + J_INV_R2, q]  # 1 - d^2 / r^2
            holds = (f > 0.0) & (listed > j)
            deeper = holds & (f > most)
            deep = deep | deeper
            most = f if deeper else most
            hax = cax if deeper else hax
            hay = cay if deeper else hay
            haz = caz if deeper else haz
            hux = cux if deeper else hux
            huy = cuy if deeper else huy
            huz = cuz if deeper else huz
            hlen = clen if deeper else hlen
            hr2 = junction[b + J_R2, q] if deeper else hr2
            w = f * f
            a = junction[b + J_SPEED2, q] * f * w
            ux += a * cux if holds else 0.0
            uy += a * cuy if holds else 0.0
            uz += a * cuz if holds else 0.0
            sw += w if holds else 0.0
        inv = 1.0 / (sw if sw > 0.0 else 1.0)  # (a division by zero would raise)
        u = ux * inv if sw > 0.0 else 0.0
        v = uy * inv if sw > 0.0 else 0.0
        w_ = uz * inv if sw > 0.0 else 0.0
        dx = (u + junction[J_VX, q]) * dt
        dy = (v + junction[J_VY, q]) * dt
        dz = (w_ + junction[J_VZ, q]) * dt
        qx = x + dx
        qy = y + dy
        qz = z + dz
        rx = qx - hax
        ry = qy - hay
        rz = qz - haz
        t = min(max(rx * hux + ry * huy + rz * huz, 0.0), hlen)
        px = rx - t * hux
        py = ry - t * huy
        pz = rz - t * huz
        moved = (deep & (not dx * dx + dy * dy + dz * dz > margin_sq)
                 & (px * px + py * py + pz * pz <= hr2))
        junction[J_MOVED, q] = 1.0 if moved else 0.0
        junction[J_X, q] = qx
        junction[J_Y, q] = qy
        junction[J_Z, q] = qz


tie_caches(globals(), __name__)  # last: before any kernel here is compiled or loaded
