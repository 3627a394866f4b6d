"""Compiled lookups on the grid (numba): point location, interpolation, the exact inside test.

Also the status, cell and cap codes that every kernel shares, and how every kernel is compiled
and called: the numba options (KERNEL, HELPER, INLINE), the one form of their arguments
(readonly, canonical_grid) and the threads that share a large call (in_parts).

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

import os
import threading
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from typing import TYPE_CHECKING, Any, TypeVar

import numba
import numpy as np
from numba import njit

from swarmcli.core.kernels.stamp import tie_caches

if TYPE_CHECKING:
    from swarmcli.core.kernels.tables import Caps, GridScalars, Region, Walls

    TableT = TypeVar("TableT", Walls, Region, Caps)

ACTIVE = 0  # status: still in the network
INLET = 1  # status: left through the inlet cap
FIRST_OUTLET = 2  # status: FIRST_OUTLET + j left through outlet j

CELL_INSIDE = 0
CELL_CORNER = 1
CELL_OUTSIDE = 2
CELL_WALL = 3

CAP_NONE = -1  # cell_cap: no cap strip near this cell
CAP_SEVERAL = -2  # cell_cap: more than one cap strip near this cell

# How the kernels are compiled (issue 15: the first major step of a trial compiled for 21 s on
# the quiet 2-core machine). A kernel is what host code calls, through numba's CPython
# wrapper; a helper is called by compiled code only, so that it gets no wrapper (a caller
# links in the whole compiled library of each callee, and every helper's wrappers were
# compiled again in each of its callers: half of what was left). So a helper cannot be
# called from Python (it would crash the interpreter): call its ``.py_func`` there, as the
# tests and kernels.cuda do. Helpers skip numba's reference counting (_nrt=False: they
# allocate nothing), which put atomic increments and decrements of every table array they
# read into the minor loop. The helpers on the minor step's paths are inlined by LLVM
# (INLINE: forceinline): numba's own inlining (inline="always") typed every inlined copy
# again and was most of the compile, and without any inlining the minor loop ran at a third
# of its speed (calls that pass the tables' hundred-odd fields). Everything is kept in
# numba's on-disk cache (cache=True; a kernel's cache file holds all that it calls).
KERNEL: dict[str, Any] = {"cache": True, "nogil": True, "no_cfunc_wrapper": True}
HELPER: dict[str, Any] = {"cache": True, "no_cpython_wrapper": True, "no_cfunc_wrapper": True,
                          "_nrt": False}
INLINE: dict[str, Any] = {**HELPER, "forceinline": True}
# A helper called from one place only, on a path that few steps take (bounce_exact,
# round_corner), is inlined by numba itself instead (ONCE: inline="always"): typed once, where
# it is called, it needs no library of its own, which LLVM would optimise and compile to
# machine code on its own and then again inside each caller (about 0.3 s of the minor loop's
# compile; the minor loop's speed and results are the same).
ONCE: dict[str, Any] = {**HELPER, "inline": "always"}


# Below this many chains (or points) a kernel runs on one thread: the work is too small to
# share, and waking a second thread costs more than it saves, badly so when another process
# holds a core or after the live loop has slept (500 chains: 0.5 ms on one thread, 6.8 ms on
# two, measured on the 2-core machine with a 45 ms sleep between steps and a busy core).
PARALLEL_MIN_PARTICLES = 16_384
_pool: ThreadPoolExecutor | None = None  # the threads of in_parts, shared, grown on demand
_pool_size = 0
_pool_lock = threading.Lock()


def threads_for(n: int) -> int:
    """How many threads share a kernel call over n particles: numba's thread count (which a
    sweep's worker sets with numba.set_num_threads), or 1 for fewer than
    PARALLEL_MIN_PARTICLES."""
    return 1 if n < PARALLEL_MIN_PARTICLES else max(1, numba.get_num_threads())


def in_parts(kernel: Callable[..., object], args: tuple, parts: int) -> None:
    """kernel(*args, part, parts) for every part, at once: part 0 on this thread, the others
    on threads of a shared pool (the kernels release the GIL). numba's parallel=True would do
    this inside the kernel, at a much higher compile cost (see kernels.advance), and its
    workqueue threading layer (the one always there, used where no OpenMP or TBB is found)
    terminates the process when two Python threads launch parallel kernels at once, as a
    background warm-up beside a trial's setup would (compile.warm_kernels)."""
    if parts <= 1:
        kernel(*args, 0, 1)
        return
    pool = _threads(parts - 1)
    others = [pool.submit(kernel, *args, part, parts) for part in range(1, parts)]
    kernel(*args, 0, parts)
    for f in others:
        f.result()


def _threads(n: int) -> ThreadPoolExecutor:
    global _pool, _pool_size
    with _pool_lock:
        if _pool is None or _pool_size < n:
            # a larger pool replaces it; a call still using the old one keeps it alive, and
            # its threads end once it is garbage (so: no shutdown, which would fail that call)
            _pool, _pool_size = ThreadPoolExecutor(n, thread_name_prefix="swarm-kernel"), n
        return _pool


def _forget_threads() -> None:
    """In a forked child (a sweep's worker): its parent's threads are not there."""
    global _pool, _pool_size, _pool_lock
    _pool, _pool_size, _pool_lock = None, 0, threading.Lock()


os.register_at_fork(after_in_child=_forget_threads)


def readonly(a: np.ndarray) -> np.ndarray:
    """a as the kernels take their input arrays: read-only and C-contiguous (a view; a copy
    if a is not contiguous). numba compiles a kernel again for each writability and layout of
    an argument, so that host code passes every input array this way, and every kernel is
    compiled for one signature."""
    view = np.ascontiguousarray(a).view()
    view.flags.writeable = False
    return view


def readonly_table(table: TableT) -> TableT:
    """A named tuple of arrays (tables.Walls, Region, Caps) with every array readonly()."""
    return type(table)(*(readonly(a) for a in table))


def canonical_grid(grid: GridScalars) -> GridScalars:
    """A tables.GridScalars with Python floats and ints (numpy integers of another width
    would make another signature)."""
    return grid._replace(x0=float(grid.x0), y0=float(grid.y0), inv_h=float(grid.inv_h),
                         nx=int(grid.nx), ny=int(grid.ny))


@njit(**INLINE)
def locate(px, py, x0, y0, inv_h, nx, ny):
    """Cell (ix, iy) holding a point and the fractions (tx, ty) within it; ix = -1 off the grid."""
    fx = (px - x0) * inv_h
    fy = (py - y0) * inv_h
    if not (fx >= 0.0 and fx < nx - 1 and fy >= 0.0 and fy < ny - 1):  # also catches NaN
        return -1, -1, 0.0, 0.0
    ix = int(fx)
    iy = int(fy)
    return ix, iy, fx - ix, fy - iy


@njit(**INLINE)
def bilinear_vector(a, ix, iy, tx, ty):
    """Bilinear interpolation of both components of a (ny, nx, 2) node array inside cell
    (ix, iy). (One call for both: a component index given as a constant would make numba
    compile this function once per constant.)"""
    lo = a[iy, ix, 0] * (1.0 - tx) + a[iy, ix + 1, 0] * tx
    hi = a[iy + 1, ix, 0] * (1.0 - tx) + a[iy + 1, ix + 1, 0] * tx
    u = lo * (1.0 - ty) + hi * ty
    lo = a[iy, ix, 1] * (1.0 - tx) + a[iy, ix + 1, 1] * tx
    hi = a[iy + 1, ix, 1] * (1.0 - tx) + a[iy + 1, ix + 1, 1] * tx
    return u, lo * (1.0 - ty) + hi * ty


@njit(**INLINE)
def bilinear2(a, ix, iy, tx, ty):
    """Bilinear interpolation of a (ny, nx) node array inside cell (ix, iy)."""
    lo = a[iy, ix] * (1.0 - tx) + a[iy, ix + 1] * tx
    hi = a[iy + 1, ix] * (1.0 - tx) + a[iy + 1, ix + 1] * tx
    return lo * (1.0 - ty) + hi * ty


@njit(**INLINE)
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


@njit(**INLINE)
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


@njit(**INLINE)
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


@njit(**INLINE)
def inside(px, py, grid, region):
    """Exact test: is the point in the closed vessel region? (tables.GridScalars, Region)"""
    ix, iy, _, _ = locate(px, py, grid.x0, grid.y0, grid.inv_h, grid.nx, grid.ny)
    if ix < 0:
        return False
    return inside_cell(px, py, ix, iy, region)


def points_inside(points: np.ndarray, out: np.ndarray, grid: GridScalars,
                  region: Region) -> None:
    """out[i] = whether points[i] lies in the closed vessel region."""
    args = (readonly(points), out, canonical_grid(grid), readonly_table(region))
    in_parts(_points_inside, args, threads_for(len(points)))


@njit(**KERNEL)
def _points_inside(points, out, grid, region, part, parts):
    n = points.shape[0]
    for i in range(part * n // parts, (part + 1) * n // parts):
        out[i] = inside(points[i, 0], points[i, 1], grid, region)


tie_caches(globals(), __name__)  # last: before any kernel here is compiled or loaded
