"""The tables the minor-loop kernels read, as named tuples: grid, walls, region, caps, flow.

numba passes a NamedTuple to a compiled function (a CPU kernel or a CUDA device function) as
a plain struct, at no cost over a tuple, and the kernels read its fields by name: a kernel
says which table it reads, and a table added to a tuple cannot shift the others.

Shapes refer to a grid of nx by ny nodes, with (ny - 1) by (nx - 1) cells; SI units.

This module is the kernels' side of the seam and imports nothing but numpy: a raster fills
the grid, wall, region and cap tables (``grid.raster.Raster``), a flow field the velocity, and
the engine bundles them (``engine.swarm.kernel_tables``).
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np


class GridScalars(NamedTuple):
    """A regular grid as the kernels take it: node (iy, ix) at (x0 + ix h, y0 + iy h)."""

    x0: float  # m: x of node column 0
    y0: float  # m: y of node row 0
    inv_h: float  # 1/m: one over the node spacing h (the kernels multiply, never divide)
    nx: int  # nodes along x
    ny: int  # nodes along y


class Walls(NamedTuple):
    """The vessel walls: distance and normal at every node, nearby boundary segments per cell
    (see kernels.walls.first_wall_crossed)."""

    sdf: np.ndarray  # (ny, nx) float64, m: signed distance to the nearest wall, > 0 inside
    normal: np.ndarray  # (ny, nx, 2) float64: unit wall normal, pointing into the vessel
    cell_walls: np.ndarray  # (ny-1, nx-1) int32: index k of a cell near the boundary, else -1
    wall_ptr: np.ndarray  # (K+1,) int32: cell k's segments are wall_ids[ptr[k]:ptr[k+1]]
    wall_ids: np.ndarray  # (ptr[K],) int32: rows of `segments`
    segments: np.ndarray  # (S, 2, 2) float64, m: boundary segments, the vessel on their left
    seg_on_cap: np.ndarray  # (S,) int8: 1 where a segment lies on an end cap (not a wall)


class Region(NamedTuple):
    """The vessel region cell by cell, for the exact point-in-region test
    (see kernels.region.inside_cell)."""

    cell_kind: np.ndarray  # (ny-1, nx-1) int8: CELL_INSIDE, CELL_CORNER, CELL_OUTSIDE, CELL_WALL
    cell_line: np.ndarray  # ((ny-1) (nx-1),) int32, flattened: row of `lines`, else -1
    lines: np.ndarray  # (L, 3) float64: (a, b, c), a x + b y + c >= 0 (m) on the inner side;
    #                    row 0 = (0, 0, 1), the line of every inside cell
    cell_corner: np.ndarray  # (ny-1, nx-1) int32: index m of a corner cell, else -1
    corner_ptr: np.ndarray  # (M+1,) int32: corner m's pieces are corner_pieces[ptr[m]:ptr[m+1]]
    corner_pieces: np.ndarray  # (ptr[M],) int32: rows of `pieces`
    pieces: np.ndarray  # (P, 4, 2) float64, m: convex quads (counter-clockwise), union = region


class Caps(NamedTuple):
    """The end caps, where chains leave the network: cap 0 is the inlet, 1.. the outlets."""

    cell_cap: np.ndarray  # (ny-1, nx-1) int16: the cap whose outside strip meets the cell,
    #                       else CAP_NONE or CAP_SEVERAL
    ends: np.ndarray  # (C, 2, 2) float64, m: the two end points of each cap
    outward: np.ndarray  # (C, 2) float64: unit normal of each cap, pointing out of the network
    status: np.ndarray  # (C,) int16: the status code of a chain that left through cap c


class KernelTables(NamedTuple):
    """All that the minor loop reads besides the particle state, for one (raster, flow) pair.

    Host code bundles the tables in one; the kernels take the fields one by one.
    """

    grid: GridScalars
    flow: np.ndarray  # (ny nx 2,) float64, m/s: node velocities, the (ny, nx, 2) array flattened
    walls: Walls
    region: Region
    caps: Caps
    free: np.ndarray  # ((ny-1) (nx-1),) int8: 1 where minor_loop.fast_step may move a chain


def empty_tables() -> KernelTables:
    """Tables of no grid at all (every array empty, of the dtype and rank documented above):
    what kernels.minor_loop.advance can be compiled for, over no chains, before any raster exists
    (compile.warm_kernels). The types are those of every real table set (a test checks it
    against engine.swarm.kernel_tables of a raster)."""

    def a(dtype, *shape: int) -> np.ndarray:
        return np.zeros(shape or (0,), dtype=dtype)

    f8, i4, i1, i2 = np.float64, np.int32, np.int8, np.int16
    return KernelTables(
        GridScalars(0.0, 0.0, 1.0, 1, 1), a(f8),
        Walls(a(f8, 0, 0), a(f8, 0, 0, 2), a(i4, 0, 0), a(i4), a(i4), a(f8, 0, 2, 2), a(i1)),
        Region(a(i1, 0, 0), a(i4), a(f8, 0, 3), a(i4, 0, 0), a(i4), a(i4), a(f8, 0, 4, 2)),
        Caps(a(i2, 0, 0), a(f8, 0, 2, 2), a(f8, 0, 2), a(i2)), a(i1))
