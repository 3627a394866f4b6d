"""The simulation grid and a network rasterised onto it: mask, wall distance and normal, caps.

A network is rasterised once per trial setup. The raster holds, per node: inside mask, signed
distance to the nearest wall (positive inside), the unit wall normal pointing into the vessel,
and the label of the end cap whose outside strip holds the node; per cell: whether it is
entirely inside, entirely outside or crossed by a wall, and for crossed cells the convex pieces
that the kernels test exactly.

The grid alone (``grid_of``) needs no kernel: the kernel modules (numba) load when a raster is
built or used, so that a look-up keyed by the grid (a cached flow field) starts fast.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import cached_property
from typing import TYPE_CHECKING

import numpy as np
import shapely

from swarmcli.core.network.geometry import (
    DEFAULT_SPACING_M,
    MAX_STEP_FRACTION,
    MIN_CELLS_ACROSS,
    cap_extension,
)
from swarmcli.core.network.vessels import Network
from swarmcli.errors import ParameterError

if TYPE_CHECKING:
    from swarmcli.core.kernels.tables import Caps, GridScalars, Region, Walls

PAD_CELLS = 3
BYTES_PER_NODE = 250  # raster, flow field and the temporaries of building them (measured)
MAX_RASTER_BYTES = 4 * 2**30


@dataclass(frozen=True)
class Grid:
    """A regular grid: node (iy, ix) at (x0 + ix * spacing, y0 + iy * spacing), metres."""

    x0: float
    y0: float
    spacing: float
    nx: int
    ny: int

    @classmethod
    def covering(cls, bounds: tuple[float, float, float, float], spacing: float) -> Grid:
        minx, miny, maxx, maxy = bounds
        pad = PAD_CELLS * spacing
        # Snap the origin to a multiple of the spacing so that grids of the same spacing align.
        x0 = math.floor((minx - pad) / spacing) * spacing
        y0 = math.floor((miny - pad) / spacing) * spacing
        nx = int(math.ceil((maxx + pad - x0) / spacing)) + 1
        ny = int(math.ceil((maxy + pad - y0) / spacing)) + 1
        return cls(x0, y0, spacing, nx, ny)

    @property
    def shape(self) -> tuple[int, int]:
        return (self.ny, self.nx)

    def xs(self) -> np.ndarray:
        return self.x0 + self.spacing * np.arange(self.nx)

    def ys(self) -> np.ndarray:
        return self.y0 + self.spacing * np.arange(self.ny)

    def scalars(self) -> GridScalars:
        """The grid as the kernels take it: (x0, y0, 1/spacing, nx, ny)."""
        from swarmcli.core.kernels.tables import GridScalars

        return GridScalars(self.x0, self.y0, 1.0 / self.spacing, self.nx, self.ny)


@dataclass(frozen=True, eq=False)
class Raster:
    """A network on a grid. Arrays are read-only once built."""

    network: Network
    grid: Grid
    inside: np.ndarray  # (ny, nx) bool, closed region
    sdf: np.ndarray  # (ny, nx) float64, m, positive inside; magnitude capped at `band`
    normal: np.ndarray  # (ny, nx, 2) float64, unit, pointing into the vessel
    nearest_segment: np.ndarray  # (ny, nx) int32: index in `segments` of the nearest one, or -1
    cap_label: np.ndarray  # (ny, nx) int16: -1 none, c for caps[c] (0 inlet, 1.. outlets)
    cell_kind: np.ndarray  # (ny-1, nx-1) int8: CELL_INSIDE / WALL / CORNER / OUTSIDE
    cell_line: np.ndarray  # (ny-1, nx-1) int32: row of `lines` (inside: 0, wall), else -1
    lines: np.ndarray  # (L, 3): signed distance a x + b y + c; row 0 = (0, 0, 1) for inside
    cell_corner: np.ndarray  # (ny-1, nx-1) int32: index m of a corner cell, else -1
    corner_ptr: np.ndarray  # (M+1,) int32: pieces of corner m: corner_pieces[ptr[m]:ptr[m+1]]
    corner_pieces: np.ndarray  # int32
    cell_cap: np.ndarray  # (ny-1, nx-1) int16: cap whose outside strip meets the cell, or
    #                       CAP_NONE / CAP_SEVERAL
    segments: np.ndarray  # (S, 2, 2) boundary segments, vessel on their left
    seg_on_cap: np.ndarray  # (S,) int8: 1 where the segment is (part of) an end cap, 0: wall
    cell_walls: np.ndarray  # (ny-1, nx-1) int32: index k of a cell near the boundary, else -1
    wall_ptr: np.ndarray  # (K+1,) int32: segments near cell k: wall_ids[ptr[k]:ptr[k+1]]
    wall_ids: np.ndarray  # int32
    band: float

    @property
    def walls(self) -> Walls:
        """The wall tables as the kernels take them."""
        from swarmcli.core.kernels.tables import Walls

        return Walls(self.sdf, self.normal, self.cell_walls, self.wall_ptr, self.wall_ids,
                     self.segments, self.seg_on_cap)

    @property
    def region(self) -> Region:
        """The region tables as the kernels take them."""
        from swarmcli.core.kernels.tables import Region

        return Region(self.cell_kind, self.cell_line.reshape(-1), self.lines, self.cell_corner,
                      self.corner_ptr, self.corner_pieces, self.network.pieces)

    @property
    def caps(self) -> Caps:
        """The end caps as the kernels take them, with the status code of a chain that left
        through each (cap 0, the inlet: kernels.region.INLET; outlet k: INLET + k)."""
        from swarmcli.core.kernels.region import INLET
        from swarmcli.core.kernels.tables import Caps

        ends, outward = self.network.cap_arrays()
        status = np.arange(INLET, INLET + len(ends), dtype=np.int16)
        return Caps(self.cell_cap, ends, outward, status)

    @cached_property
    def free_cells(self) -> np.ndarray:
        """((ny-1) (nx-1),) int8: 1 where kernels.minor_loop.fast_step may move a chain; built
        on first use and kept with the raster (a sweep's trials share it)."""
        from swarmcli.core.kernels import raster as kernels_raster

        return kernels_raster.free_cells(self.cell_kind)

    def contains(self, points: np.ndarray) -> np.ndarray:
        """Exact test of (K, 2) points against the closed vessel region."""
        from swarmcli.core.kernels.region import points_inside

        pts = np.ascontiguousarray(points, dtype=np.float64).reshape(-1, 2)
        out = np.zeros(len(pts), dtype=np.bool_)
        points_inside(pts, out, self.grid.scalars(), self.region)
        return out


def grid_of(network: Network, spacing: float = DEFAULT_SPACING_M) -> Grid:
    """The grid ``rasterise`` puts a network on, checked the same way, without the raster:
    the network's bounds with its caps' outside strips, padded and snapped (``Grid.covering``).
    """
    if not (math.isfinite(spacing) and spacing > 0):
        raise ParameterError(f"grid-spacing = {spacing!r} m; allowed: a number > 0")
    exts = [cap_extension(c, c.width / 2) for c in network.caps]
    bounds = np.array([network.polygon.bounds, *(e.bounds for e in exts)])
    grid = Grid.covering((bounds[:, 0].min(), bounds[:, 1].min(),
                          bounds[:, 2].max(), bounds[:, 3].max()), spacing)
    narrow = network.min_width()
    if narrow < MIN_CELLS_ACROSS * spacing:
        raise ParameterError(
            f"grid-spacing = {spacing * 1e6:g} um is too coarse for network {network.name!r}: "
            f"its narrowest vessel ({narrow * 1e3:g} mm) needs at most "
            f"{narrow / MIN_CELLS_ACROSS * 1e6:g} um ({MIN_CELLS_ACROSS} cells across)"
        )
    nodes = grid.nx * grid.ny
    if nodes * BYTES_PER_NODE > MAX_RASTER_BYTES:
        raise ParameterError(
            f"grid-spacing = {spacing * 1e6:g} um gives {grid.nx} x {grid.ny} nodes for network "
            f"{network.name!r}, about {nodes * BYTES_PER_NODE / 2**30:.1f} GiB; allowed: at most "
            f"{MAX_RASTER_BYTES / 2**30:g} GiB (use a coarser spacing)"
        )
    return grid


def rasterise(network: Network, spacing: float = DEFAULT_SPACING_M) -> Raster:
    """Rasterise a network onto a grid of the given spacing (m): ``grid_of`` the network."""
    from swarmcli.core.kernels import raster as kernels_raster

    grid = grid_of(network, spacing)
    half = network.max_width() / 2
    exts = [cap_extension(c, c.width / 2) for c in network.caps]
    x0, y0, h = grid.x0, grid.y0, grid.spacing
    pieces = network.pieces

    inside = np.zeros(grid.shape, dtype=np.bool_)
    kernels_raster.raster_inside(pieces, x0, y0, h, inside)

    band = half + 4 * h  # every inside node is within band of a wall
    dist = np.full(grid.shape, band)
    away = np.zeros((*grid.shape, 2))
    nearest = np.full(grid.shape, -1, dtype=np.int32)
    segs = network.boundary_segments()
    kernels_raster.raster_wall_distance(segs, band, x0, y0, h, dist, away, nearest)
    sdf = np.where(inside, dist, -dist)
    normal = np.ascontiguousarray(np.where(inside[..., None], away, -away))

    cap_label = np.full(grid.shape, -1, dtype=np.int16)
    for c, ext in enumerate(exts):
        quad = _ccw(np.asarray(ext.exterior.coords)[:4])[None]
        mask = np.zeros(grid.shape, dtype=np.bool_)
        kernels_raster.raster_inside(quad, x0, y0, h, mask)
        cap_label[mask & ~inside] = c

    cell_cap = _cap_cells(exts, grid)
    kind, cell_line, lines = _classify_cells(sdf, segs, grid, cell_cap)
    seg_on_cap = on_caps(segs, network.caps)
    cell_corner, ptr, members = _corner_pieces(kind, pieces, grid)
    reach = MAX_STEP_FRACTION * network.min_width()
    cell_walls, wall_ptr, wall_ids = _near_walls(segs, grid, reach)
    arrays = (inside, sdf, normal, nearest, cap_label, kind, cell_line, lines, cell_corner, ptr,
              members, cell_cap, segs, seg_on_cap, cell_walls, wall_ptr, wall_ids)
    for a in arrays:
        a.setflags(write=False)
    return Raster(network, grid, inside, sdf, normal, nearest, cap_label, kind, cell_line, lines,
                  cell_corner, ptr, members, cell_cap, segs, seg_on_cap, cell_walls, wall_ptr,
                  wall_ids, band)


def _ccw(quad: np.ndarray) -> np.ndarray:
    x, y = quad[:, 0], quad[:, 1]
    area2 = float(np.sum(x * np.roll(y, -1) - np.roll(x, -1) * y))
    return np.ascontiguousarray(quad if area2 >= 0 else quad[::-1])


def _cell_centres(grid: Grid, j0: int, j1: int, i0: int, i1: int) -> tuple[np.ndarray, ...]:
    h = grid.spacing
    cx = grid.x0 + (np.arange(i0, i1 + 1) + 0.5) * h
    cy = grid.y0 + (np.arange(j0, j1 + 1) + 0.5) * h
    return np.meshgrid(cx, cy)


def _cell_window(grid: Grid, lo: np.ndarray, hi: np.ndarray, pad: float):
    h = grid.spacing
    i0 = max(0, int(math.floor((lo[0] - pad - grid.x0) / h)) - 1)
    i1 = min(grid.nx - 2, int(math.floor((hi[0] + pad - grid.x0) / h)) + 1)
    j0 = max(0, int(math.floor((lo[1] - pad - grid.y0) / h)) - 1)
    j1 = min(grid.ny - 2, int(math.floor((hi[1] + pad - grid.y0) / h)) + 1)
    return i0, i1, j0, j1


def _centre_distances(grid: Grid, a: np.ndarray, b: np.ndarray, pad: float):
    """Distances from the centres of the cells within pad of segment a-b to that segment:
    the block of cells (slices into cell arrays) and the distances over it."""
    i0, i1, j0, j1 = _cell_window(grid, np.minimum(a, b), np.maximum(a, b), pad)
    cx, cy = _cell_centres(grid, j0, j1, i0, i1)
    e = b - a
    t = np.clip(((cx - a[0]) * e[0] + (cy - a[1]) * e[1]) / (e @ e), 0.0, 1.0)
    return (slice(j0, j1 + 1), slice(i0, i1 + 1)), np.hypot(cx - a[0] - t * e[0],
                                                             cy - a[1] - t * e[1])


def _classify_cells(sdf: np.ndarray, segs: np.ndarray, grid: Grid, cell_cap: np.ndarray):
    """Cell kinds, and for inside and wall cells the row of their line in the line table.

    A cell is crossed by a wall only if a wall segment comes within its circumradius R of its
    centre. If exactly one segment comes within R + h (no corner near: a corner joins two
    segments), the wall in and around the cell is that straight line: a CELL_WALL, decided by
    one half-plane test, where a point within h of the cell needs no further test either, and
    which a step no longer than h that ends in the cell crosses at most once. Inside cells
    with two segments within R + h count as corner cells for the same reason.
    Cells near a cap's outside strip stay corner cells, so that the kernel's wall path never
    needs to look for caps.
    """
    from swarmcli.core.kernels.region import (
        CAP_NONE,
        CELL_CORNER,
        CELL_INSIDE,
        CELL_OUTSIDE,
        CELL_WALL,
    )

    h = grid.spacing
    radius = h / math.sqrt(2) * (1 + 1e-9)
    wide = radius + h
    count = np.zeros((grid.ny - 1, grid.nx - 1), dtype=np.int32)
    count_wide = np.zeros_like(count)
    which = np.full(count.shape, -1, dtype=np.int32)
    for s, (a, b) in enumerate(segs):
        block, d = _centre_distances(grid, a, b, wide)
        count[block] += d <= radius
        count_wide[block] += d <= wide
        which[block][d <= wide] = s
    centre_sdf = 0.25 * (sdf[:-1, :-1] + sdf[:-1, 1:] + sdf[1:, :-1] + sdf[1:, 1:])
    kind = np.where(centre_sdf > 0, CELL_INSIDE, CELL_OUTSIDE).astype(np.int8)
    crossed = count >= 1
    single = crossed & (count_wide == 1) & (cell_cap == CAP_NONE)
    kind[crossed] = CELL_CORNER
    kind[single] = CELL_WALL
    # An inside cell with two walls within R + h (near a corner or the tip of a crotch) could be
    # reached by a step that cut through both: let the exact path decide there.
    kind[(kind == CELL_INSIDE) & (count_wide >= 2)] = CELL_CORNER
    # Inside cells share row 0, a "line" (0, 0, 1) that every point is on the inner side of,
    # so that the kernel treats inside and wall cells alike, without a branch.
    cell_line = np.full(count.shape, -1, dtype=np.int32)
    cell_line[kind == CELL_INSIDE] = 0
    cell_line[single] = 1 + np.arange(int(single.sum()), dtype=np.int32)
    a, b = segs[which[single], 0], segs[which[single], 1]
    e = b - a
    n = np.column_stack([-e[:, 1], e[:, 0]]) / np.hypot(e[:, 0], e[:, 1])[:, None]
    lines = np.concatenate([[[0.0, 0.0, 1.0]], np.column_stack([n, -(n * a).sum(axis=1)])])
    return kind, cell_line, np.ascontiguousarray(lines)


def _csr(cells: np.ndarray, members: np.ndarray, count: int) -> tuple[np.ndarray, np.ndarray]:
    """Group members by cell index 0..count-1: ptr (count+1,) and members sorted by cell."""
    order = np.argsort(cells, kind="stable")
    ptr = np.zeros(count + 1, dtype=np.int32)
    np.cumsum(np.bincount(cells, minlength=count), out=ptr[1:])
    return ptr, np.ascontiguousarray(members[order], dtype=np.int32)


def _corner_pieces(kind: np.ndarray, pieces: np.ndarray, grid: Grid):
    """Index the corner cells and list for each the convex pieces whose bounding box meets it."""
    from swarmcli.core.kernels.region import CELL_CORNER

    is_corner = kind == CELL_CORNER
    m_count = int(is_corner.sum())
    corner = np.full(kind.shape, -1, dtype=np.int32)
    corner[is_corner] = np.arange(m_count, dtype=np.int32)
    cells, members = [], []
    for p, quad in enumerate(pieces):
        i0, i1, j0, j1 = _cell_window(grid, quad.min(axis=0), quad.max(axis=0), 0.0)
        block = corner[j0:j1 + 1, i0:i1 + 1]
        ids = block[block >= 0]
        cells.append(ids)
        members.append(np.full(ids.shape, p, dtype=np.int32))
    ptr, ids = _csr(np.concatenate(cells), np.concatenate(members), m_count)
    return corner, ptr, ids


def _near_walls(walls: np.ndarray, grid: Grid, reach: float):
    """For every cell within reach (plus its circumradius) of the boundary: those boundary
    segments (CSR).

    A step of length up to reach that starts in a cell can only cross segments listed for it,
    and one that starts in a cell without a list crosses none; the kernel looks the crossed
    wall up this way near corners and for long steps.
    """
    radius = grid.spacing / math.sqrt(2) * (1 + 1e-9) + reach
    pairs_cell, pairs_wall = [], []
    for s, (a, b) in enumerate(walls):
        block, d = _centre_distances(grid, a, b, radius)
        jj, ii = np.nonzero(d <= radius)
        pairs_cell.append((jj + block[0].start) * (grid.nx - 1) + ii + block[1].start)
        pairs_wall.append(np.full(jj.shape, s, dtype=np.int32))
    flat = np.concatenate(pairs_cell)
    used = np.unique(flat)
    cell_walls = np.full((grid.ny - 1) * (grid.nx - 1), -1, dtype=np.int32)
    cell_walls[used] = np.arange(len(used), dtype=np.int32)
    ptr, ids = _csr(cell_walls[flat], np.concatenate(pairs_wall), len(used))
    return cell_walls.reshape(grid.ny - 1, grid.nx - 1), ptr, ids


def on_caps(segs: np.ndarray, caps) -> np.ndarray:
    """Which boundary segments lie on an end cap (the others are walls): int8 0 / 1."""
    keep = np.ones(len(segs), dtype=bool)
    for cap in caps:
        a, b = np.asarray(cap.a), np.asarray(cap.b)
        e = b - a
        for k, (p, q) in enumerate(segs):
            on = [abs((pt - a)[0] * e[1] - (pt - a)[1] * e[0]) / np.hypot(*e) < 1e-12
                  and -1e-12 <= (pt - a) @ e / (e @ e) <= 1 + 1e-12 for pt in (p, q)]
            if all(on):
                keep[k] = False
    return (~keep).astype(np.int8)


def _cap_cells(exts: list, grid: Grid) -> np.ndarray:
    """Per cell: the one cap whose outside strip may meet it, CAP_NONE, or CAP_SEVERAL."""
    from swarmcli.core.kernels.region import CAP_NONE, CAP_SEVERAL

    radius = grid.spacing / math.sqrt(2) * (1 + 1e-6)
    cell_cap = np.full((grid.ny - 1, grid.nx - 1), CAP_NONE, dtype=np.int16)
    for c, ext in enumerate(exts):
        lo, hi = np.asarray(ext.bounds[:2]), np.asarray(ext.bounds[2:])
        i0, i1, j0, j1 = _cell_window(grid, lo, hi, radius)
        cx, cy = _cell_centres(grid, j0, j1, i0, i1)
        near = shapely.dwithin(ext, shapely.points(cx, cy), radius)
        block = cell_cap[j0:j1 + 1, i0:i1 + 1]
        block[near & (block != CAP_NONE)] = CAP_SEVERAL
        block[near & (block == CAP_NONE)] = c
    return cell_cap
