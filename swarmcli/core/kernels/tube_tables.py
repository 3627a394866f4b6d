"""The tables the 3-D minor loop (``tube_loop``) reads, as named tuples: capsules, cells, caps.

A 3-D network's lumen is the union of capsules, one per centre-line segment of each vessel
(design.md 11): the points within the segment's radius of it. The kernels find the capsules
near a chain through a regular grid of cubic cells, each listing every capsule that comes
within ``margin`` (the longest minor step) of it, and the end discs near it.

This module is the kernels' side of the seam and imports nothing but numpy: ``grid.tubes``
fills the tables from a network, ``flow.tube_field`` gives the segments' mean speeds.
SI units.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

# columns of Capsules.rows
SEG_X, SEG_Y, SEG_Z = 0, 1, 2  # m: the segment's start
SEG_UX, SEG_UY, SEG_UZ = 3, 4, 5  # its unit axis, start to end
SEG_LENGTH = 6  # m
SEG_RADIUS = 7  # m
# The capsule's zone: the stretch of its axis, lo to hi (m from its start; lo > hi: none),
# where no other capsule and no end disc comes within the margin of any point of the capsule
# (tube_loop.fast_step moves a chain there by this capsule alone, without the cells)
SEG_ZONE_LO = 8
SEG_ZONE_HI = 9
SEG_INV_R2 = 10  # 1/m^2: one over the radius squared (the profile's 1 - d^2 / r^2 without a
#                  division per step)
# The capsule's cells' stretch: the stretch of its axis, lo to hi (m; lo > hi: none), where
# every cell that a point of the capsule there can fall in is one of the cells' fast path
# for this capsule alone (TubeCells.fast is this capsule, TubeCells.lone is 1), so that a
# chain there whose home this is takes the cells' fast path without looking the cells up
# (tube_lanes.zone_lanes)
SEG_CELLS_LO = 11
SEG_CELLS_HI = 12
SEG_COLUMNS = 13


class Capsules(NamedTuple):
    """The lumen's capsules, one per centre-line segment, packed one row each (a chain's
    step reads one row: one cache line)."""

    rows: np.ndarray  # (S, SEG_COLUMNS) float64: start, unit axis, length, radius, zone,
    #                   1 / radius^2, the cells' stretch
    vessel: np.ndarray  # (S,) int32: the vessel (network order) the segment belongs to


class TubeCells(NamedTuple):
    """A grid of cubic cells over the lumen's box: cell (iz, iy, ix) spans
    [x0 + ix h, x0 + (ix + 1) h) and so on; its flat index is (iz ny + iy) nx + ix."""

    x0: float  # m
    y0: float  # m
    z0: float  # m
    inv_h: float  # 1/m: one over the cell size h
    nx: int  # cells along x
    ny: int
    nz: int
    margin: float  # m: every step of at most this length is covered by its cell's lists
    ptr: np.ndarray  # (cells + 1,) int32: cell c's capsules are ids[ptr[c]:ptr[c + 1]]
    ids: np.ndarray  # (ptr[-1],) int32: rows of Capsules
    cap: np.ndarray  # (cells,) int16: the one end disc within margin, or -1 none, -2 several
    fast: np.ndarray  # (cells,) int32: the one capsule that meets the cell, where no disc is
    #                   within margin, else -1 (tube_loop.fast_step moves such a cell's chains)
    lone: np.ndarray  # (cells,) int8: 1 where that capsule is also the only one within margin
    #                   (fast_step reflects a step off its wall without other tests)


class Discs(NamedTuple):
    """The end discs where chains leave: disc 0 is the inlet's, 1.. the outlets'."""

    centre: np.ndarray  # (C, 3) float64, m
    outward: np.ndarray  # (C, 3) float64: unit normal, pointing out of the network
    radius: np.ndarray  # (C,) float64, m
    status: np.ndarray  # (C,) int16: the status of a chain that leaves through disc c


class FlowGrid(NamedTuple):
    """A flow field on a regular 3-D grid (a CFD table's, ``flow.cfd_grid3d``): node
    (iz, iy, ix) at (x0 + ix / inv_hx, y0 + iy / inv_hy, z0 + iz / inv_hz); zero at the
    nodes outside the lumen. ``tube_grid.advance_tubes_grid`` interpolates it trilinearly,
    clamped to the grid's box."""

    x0: float  # m
    y0: float  # m
    z0: float  # m
    inv_hx: float  # 1/m: one over the node spacing along x
    inv_hy: float
    inv_hz: float
    nx: int  # nodes along x (at least 2)
    ny: int
    nz: int
    velocity: np.ndarray  # (nz, ny, nx, 3) float64, m/s


class TubeTables(NamedTuple):
    """All that the 3-D minor loop reads besides the chains' state and the flow's speeds."""

    capsules: Capsules
    cells: TubeCells
    discs: Discs


def empty_tube_tables() -> TubeTables:
    """Tables of no network (every array empty, of the documented dtype and rank)."""
    f8, i4, i2 = np.float64, np.int32, np.int16
    return TubeTables(
        Capsules(np.zeros((0, SEG_COLUMNS), f8), np.zeros(0, i4)),
        TubeCells(0.0, 0.0, 0.0, 1.0, 1, 1, 1, 0.0, np.zeros(2, i4), np.zeros(0, i4),
                  np.full(1, -1, i2), np.full(1, -1, i4), np.zeros(1, np.int8)),
        Discs(np.zeros((0, 3), f8), np.zeros((0, 3), f8), np.zeros(0, f8), np.zeros(0, i2)))
