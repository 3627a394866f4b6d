"""A 3-D network as the 3-D kernels see it: capsules, the cells that list them, the end discs.

The lumen is the union of capsules, one around each centre-line segment of each vessel
(``network.tubes``). ``tube_tables`` packs them for ``kernels.tube_loop`` with a grid of cubic
cells, each listing the capsules that come within ``margin`` (the longest minor step) of it, so
that a chain's step looks at its cell's capsules only; ``distances`` and ``contains`` are the
same geometry in numpy, for start positions, checks and tests.
"""

from __future__ import annotations

import math

import numpy as np

from swarmcli.core.kernels.region import FIRST_OUTLET, INLET
from swarmcli.core.kernels.tube_tables import (
    SEG_CELLS_HI,
    SEG_CELLS_LO,
    SEG_COLUMNS,
    SEG_LENGTH,
    SEG_RADIUS,
    SEG_ZONE_HI,
    SEG_ZONE_LO,
    Capsules,
    Discs,
    TubeCells,
    TubeTables,
)
from swarmcli.core.network.tubes import TubeNetwork
from swarmcli.errors import ParameterError

MAX_CELLS = 20_000_000  # a finer grid than this is a mistake (memory: 6 bytes per cell)
CELLS_PER_RADIUS = 2  # cell size: half the narrowest radius
# ... or a quarter of it where that grid has at most FINE_CELLS cells: finer cells hug the
# junctions closer, so that more of the lumen takes the kernels' fast path (tree5-3d: 89%
# of its chains rather than 84%)
FINE_CELLS_PER_RADIUS = 4
FINE_CELLS = 4_000_000
STRETCH_SLACK = 1e-6  # cells: what rounding may move a point by, and more, in a cell's stretch


def capsules(net: TubeNetwork) -> Capsules:
    """One row per centre-line segment of every vessel, in the network's order."""
    rows, vessel = [], []
    for t in net.tubes:
        for a, b in zip(t.line[:-1], t.line[1:], strict=True):
            length = float(np.linalg.norm(b - a))
            if length <= 0.0:
                continue  # a repeated centre-line point
            rows.append([*a, *((b - a) / length), length, t.radius_m, 1.0, 0.0,  # no zone
                         1.0 / (t.radius_m * t.radius_m), 1.0, 0.0])  # nor a cells' stretch
            vessel.append(t.index)
    return Capsules(np.array(rows, dtype=np.float64).reshape(-1, SEG_COLUMNS),
                    np.array(vessel, dtype=np.int32))


def discs(net: TubeNetwork) -> Discs:
    """The inlet's end disc (0) and each outlet's (1..), facing out of the network."""
    centre, outward, radius = [], [], []
    for node in (net.inlet, *net.outlets):
        t = next(t for t in net.tubes if node in (t.start, t.end))
        line = t.line if t.end == node else t.line[::-1]
        k = len(line) - 2
        while k > 0 and np.linalg.norm(line[-1] - line[k]) <= 0.0:
            k -= 1
        u = line[-1] - line[k]
        centre.append(line[-1])
        outward.append(u / np.linalg.norm(u))
        radius.append(t.radius_m)
    status = [INLET, *(FIRST_OUTLET + j for j in range(len(net.outlets)))]
    return Discs(np.array(centre), np.array(outward), np.array(radius),
                 np.array(status, dtype=np.int16))


def distances(points: np.ndarray, caps: Capsules) -> tuple[np.ndarray, np.ndarray]:
    """(n, S) distances (m) of points (n, 3) from each capsule's segment, and the positions
    along each segment's axis of the nearest points (m, 0 .. length)."""
    rows = caps.rows
    rel = points[:, None, :] - rows[None, :, 0:3]
    t = np.clip(np.einsum("nsk,sk->ns", rel, rows[:, 3:6]), 0.0, rows[:, SEG_LENGTH])
    perp = rel - t[..., None] * rows[None, :, 3:6]
    return np.sqrt(np.einsum("nsk,nsk->ns", perp, perp)), t


def contains(points: np.ndarray, caps: Capsules, chunk: int = 4096) -> np.ndarray:
    """(n,) bool: which points lie in the lumen (within some capsule's radius)."""
    pts = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    out = np.zeros(len(pts), dtype=bool)
    for lo in range(0, len(pts), chunk):
        d, _ = distances(pts[lo:lo + chunk], caps)
        out[lo:lo + chunk] = (d <= caps.rows[:, SEG_RADIUS]).any(axis=1)
    return out


def in_network(points: np.ndarray, caps: Capsules, ends: Discs) -> np.ndarray:
    """(n,) bool: which points lie in the lumen and not beyond an end disc (in the round end
    of an inlet's or outlet's capsule, which a chain leaves through the disc)."""
    pts = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    out = contains(pts, caps)
    for e, u, rad in zip(ends.centre, ends.outward, ends.radius, strict=True):
        rel = pts - e
        axial = rel @ u
        radial = np.linalg.norm(rel - axial[:, None] * u, axis=1)
        out &= ~((axial > 0.0) & (radial <= rad))
    return out


def tube_tables(net: TubeNetwork, margin_m: float, cell_m: float | None = None) -> TubeTables:
    """The kernels' tables of a network for steps of at most ``margin_m``: cells of
    ``cell_m`` (default: a quarter of the narrowest radius where that grid has at most
    FINE_CELLS cells, else half of it), each listing every capsule that comes within
    margin_m of it (conservatively: within margin + half the cell's diagonal of its centre)
    and the end discs as near."""
    caps = capsules(net)
    ends = discs(net)
    rows = caps.rows
    r = rows[:, SEG_RADIUS]

    def extent(h: float) -> tuple[np.ndarray, np.ndarray]:
        lo = net.bounds_m()[:, 0] - margin_m - h
        hi = net.bounds_m()[:, 1] + margin_m + h
        return lo, np.maximum(1, np.ceil((hi - lo) / h).astype(np.int64))

    if cell_m is not None:
        h = float(cell_m)
    else:
        h = float(r.min() / FINE_CELLS_PER_RADIUS)
        if int(np.prod(extent(h)[1])) > FINE_CELLS:
            h = float(r.min() / CELLS_PER_RADIUS)
    lo, n = extent(h)
    if int(np.prod(n)) > MAX_CELLS:
        raise ParameterError(f"network {net.name!r} needs {int(np.prod(n)):.3g} cells of "
                             f"{h * 1e3:g} mm; allowed: at most {MAX_CELLS:.0e} (a network "
                             "this large against its narrowest vessel)")
    nx, ny, nz = (int(k) for k in n)
    reach = margin_m + h * math.sqrt(3.0) / 2.0
    cell_of: list[np.ndarray] = []
    seg_of: list[np.ndarray] = []
    touch_of: list[np.ndarray] = []  # the cells each capsule meets (no margin)
    hold_of: list[tuple[np.ndarray, np.ndarray]] = []  # the cells a point of it can fall
    #                                                   in, and their centres along its axis
    for s, row in enumerate(rows):
        a = row[0:3]
        b = a + row[3:6] * row[SEG_LENGTH]
        box_lo = np.floor((np.minimum(a, b) - row[SEG_RADIUS] - reach - lo) / h).astype(int)
        box_hi = np.ceil((np.maximum(a, b) + row[SEG_RADIUS] + reach - lo) / h).astype(int)
        box_lo, box_hi = np.maximum(box_lo, 0), np.minimum(box_hi, n)
        idx = np.stack(np.meshgrid(*(np.arange(box_lo[k], box_hi[k]) for k in range(3)),
                                   indexing="ij"), axis=-1).reshape(-1, 3)
        centres = lo + (idx + 0.5) * h
        d, _ = distances(centres, Capsules(row[None, :], caps.vessel[s:s + 1]))
        close = d[:, 0] <= row[SEG_RADIUS] + reach
        near = idx[close]
        cell_of.append((near[:, 2] * ny + near[:, 1]) * nx + near[:, 0])
        seg_of.append(np.full(len(near), s, dtype=np.int32))
        touching = (d[close, 0] <= row[SEG_RADIUS] + h * math.sqrt(3.0) / 2.0)
        touch_of.append(cell_of[-1][touching])
        holds = d[close, 0] <= row[SEG_RADIUS] + h * math.sqrt(3.0) / 2.0 + STRETCH_SLACK * h
        hold_of.append((cell_of[-1][holds], (centres[close][holds] - a) @ row[3:6]))
    cells = np.concatenate(cell_of) if cell_of else np.zeros(0, dtype=np.int64)
    segs = np.concatenate(seg_of) if seg_of else np.zeros(0, dtype=np.int32)
    order = np.lexsort((segs, cells))
    cells, segs = cells[order], segs[order]
    total = nx * ny * nz
    counts = np.bincount(cells, minlength=total)
    ptr = np.zeros(total + 1, dtype=np.int64)
    np.cumsum(counts, out=ptr[1:])
    cap = _near_discs(ends, lo, h, (nx, ny, nz), reach)
    # fast: a cell that one capsule alone meets, with no disc within the margin: the flow
    # there is that capsule's profile and a step ending in it needs no other test
    touched = np.concatenate(touch_of) if touch_of else np.zeros(0, dtype=np.int64)
    meets = np.bincount(touched, minlength=total)
    fast = np.full(total, -1, dtype=np.int32)
    one = np.zeros(total, dtype=np.int64)
    one[touched] = np.concatenate([np.full(len(c), s) for s, c in enumerate(touch_of)])
    single = (meets == 1) & (cap == -1)
    fast[single] = one[single]
    lone = ((counts == 1) & single).astype(np.int8)
    grid = TubeCells(float(lo[0]), float(lo[1]), float(lo[2]), 1.0 / h, nx, ny, nz,
                     float(margin_m), ptr.astype(np.int32), segs.astype(np.int32), cap, fast,
                     lone)
    rows = _zones(caps, ends, margin_m)
    _cells_stretches(rows, hold_of, fast, lone, h)
    return TubeTables(Capsules(rows, caps.vessel), grid, ends)


def _cells_stretches(rows: np.ndarray, hold_of: list[tuple[np.ndarray, np.ndarray]],
                     fast: np.ndarray, lone: np.ndarray, h: float) -> None:
    """Each capsule's cells' stretch (SEG_CELLS_LO, SEG_CELLS_HI, in rows): the longest
    stretch of its axis that no cell off its fast path comes within reach of: a point of
    the capsule lies within half a cell's diagonal of its cell's centre, so that a cell
    whose centre lies at t along the axis holds points at t +- that at most (hold_of:
    every cell a point of the capsule can fall in, rounding's slack included, and the
    positions of their centres along its axis)."""
    reach = h * (math.sqrt(3.0) / 2.0 + STRETCH_SLACK)
    for s, (cells, along) in enumerate(hold_of):
        centre = np.sort(along[(fast[cells] != s) | (lone[cells] == 0)])
        # the free stretches of [0, length]: from the end of one such cell's reach (they
        # all reach as far, so in the order of their centres) to the start of the next's
        length = rows[s, SEG_LENGTH]
        starts = np.clip(np.concatenate([[0.0], centre + reach]), 0.0, length)
        stops = np.clip(np.concatenate([centre - reach, [length]]), 0.0, length)
        k = int(np.argmax(stops - starts))
        if stops[k] > starts[k]:
            rows[s, SEG_CELLS_LO], rows[s, SEG_CELLS_HI] = starts[k], stops[k]


def _zones(caps: Capsules, ends: Discs, margin_m: float) -> np.ndarray:
    """caps.rows with each capsule's zone (SEG_ZONE_LO, SEG_ZONE_HI): the longest stretch
    of its axis whose points c are farther than r + r_k + margin from every other capsule k's
    segment and than r + margin from every end disc, so that no point within the margin of
    the capsule's cross-section at c lies in another capsule or beyond a disc. Sampled every
    r / 8 along the axis, each sample held to that spacing more (the stretch between two
    samples that pass passes)."""
    rows = caps.rows.copy()
    lo_all = rows[:, 0:3]
    hi_all = lo_all + rows[:, 3:6] * rows[:, SEG_LENGTH, None]
    box_lo = np.minimum(lo_all, hi_all) - rows[:, SEG_RADIUS, None]
    box_hi = np.maximum(lo_all, hi_all) + rows[:, SEG_RADIUS, None]
    for s, row in enumerate(caps.rows):
        r, length = row[SEG_RADIUS], row[SEG_LENGTH]
        step = r / 8.0
        t = np.append(np.arange(0.0, length, step), length)
        centres = row[0:3] + t[:, None] * row[3:6]
        reach = r + margin_m + step
        near = ((box_lo <= box_hi[s] + reach) & (box_hi >= box_lo[s] - reach)).all(axis=1)
        near[s] = False
        ok = np.ones(len(t), dtype=bool)
        if near.any():
            others = Capsules(caps.rows[near], caps.vessel[near])
            d, _ = distances(centres, others)
            ok &= (d > others.rows[:, SEG_RADIUS] + reach).all(axis=1)
        for e, u, rad in zip(ends.centre, ends.outward, ends.radius, strict=True):
            rel = centres - e
            axial = rel @ u
            radial = np.linalg.norm(rel - axial[:, None] * u, axis=1)
            ok &= np.hypot(axial, np.maximum(radial - rad, 0.0)) > reach
        if ok.any():  # the longest run of passing samples
            edges = np.flatnonzero(np.diff(np.concatenate([[0], ok.astype(int), [0]])))
            starts, stops = edges[::2], edges[1::2]
            k = int(np.argmax(stops - starts))
            rows[s, SEG_ZONE_LO], rows[s, SEG_ZONE_HI] = t[starts[k]], t[stops[k] - 1]
    return rows


def _near_discs(ends: Discs, lo: np.ndarray, h: float, n: tuple[int, int, int],
                reach: float) -> np.ndarray:
    """Per cell: the one end disc within reach of its centre, -1 none, -2 several."""
    nx, ny, nz = n
    cap = np.full(nx * ny * nz, -1, dtype=np.int16)
    for c, (e, u, rad) in enumerate(zip(ends.centre, ends.outward, ends.radius, strict=True)):
        box_lo = np.maximum(np.floor((e - rad - reach - lo) / h).astype(int), 0)
        box_hi = np.minimum(np.ceil((e + rad + reach - lo) / h).astype(int), n)
        idx = np.stack(np.meshgrid(*(np.arange(box_lo[k], box_hi[k]) for k in range(3)),
                                   indexing="ij"), axis=-1).reshape(-1, 3)
        rel = lo + (idx + 0.5) * h - e
        axial = rel @ u
        radial = np.linalg.norm(rel - axial[:, None] * u, axis=1)
        near = np.hypot(axial, np.maximum(radial - rad, 0.0)) <= reach
        flat = (idx[near, 2] * ny + idx[near, 1]) * nx + idx[near, 0]
        cap[flat] = np.where(cap[flat] == -1, c, -2)
    return cap
