"""Braille rasteriser for the live view: network, particles and markers to character cells.

Pure numpy (no rich): ``draw`` maps the network's bounding box onto a grid of braille cells
(2 x 4 dots each; a terminal cell is about twice as tall as wide, so a dot is about square and
one scale serves both axes) and returns a ``Canvas``: one character and one layer code per
cell. The view turns layer codes into colours. Everything that depends only on the network,
the goal and the canvas size (outline, goal cap, outlet labels) is computed once and cached.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import numpy as np

from swarmcli.core.network.vessels import Network

BRAILLE = 0x2800
# Bit of the braille dot at (dot row 0..3, dot column 0..1) inside a cell (Unicode order).
DOT_BITS = np.array([[0x01, 0x08], [0x02, 0x10], [0x04, 0x20], [0x40, 0x80]], dtype=np.uint16)
DOTS_X, DOTS_Y = 2, 4

# Layer codes of a cell, lowest priority first: a cell shows the highest layer it holds.
EMPTY, OUTLINE, INPUT, PARTICLES_1, PARTICLES_FEW, PARTICLES_MANY, PARTICLES_DENSE = range(7)
GOAL, JUNCTION, LABEL, GOAL_LABEL = range(7, 11)
# The replay of an experiment log (view/experiment.py): its video frame's edge is OUTLINE
TRACK, MASK, ELLIPSE, START, CENTROID = range(11, 16)
# A camera beside a live session: the tracked swarm's spread ellipse and centre (draw's tracked)
TRACKED = 16
PARTICLE_LAYERS = (PARTICLES_1, PARTICLES_FEW, PARTICLES_MANY, PARTICLES_DENSE)
# Chains per cell at which each particle layer starts (1 chain, 2-4, 5-15, 16 or more).
DENSITY_STEPS = (1, 2, 5, 16)
# Above this many chains the shades count chains per cell scaled to a swarm of this size
REFERENCE_CHAINS = 2000
MARGIN_DOTS = (10, 6)  # free dots left and right, above and below the network: outlet labels


@dataclass(frozen=True)
class Viewport:
    """Canvas cells <-> world metres: dot (0, 0) is the top-left corner, x right, y down."""

    cols: int
    rows: int
    left: float  # world x (m) of the canvas's left edge
    top: float  # world y (m) of its top edge
    scale: float  # dots per metre, along x and y alike

    @classmethod
    def fit(cls, bounds: tuple[float, float, float, float], cols: int, rows: int,
            margin_dots: tuple[int, int] = MARGIN_DOTS) -> Viewport:
        """The largest scale that shows ``bounds`` (minx, miny, maxx, maxy; m), centred."""
        cols, rows = max(int(cols), 1), max(int(rows), 1)
        minx, miny, maxx, maxy = bounds
        wide, high = DOTS_X * cols, DOTS_Y * rows
        room_x = max(wide - 2 * margin_dots[0], 0.5 * wide)
        room_y = max(high - 2 * margin_dots[1], 0.5 * high)
        span_x, span_y = max(maxx - minx, 1e-12), max(maxy - miny, 1e-12)
        scale = min(room_x / span_x, room_y / span_y)
        cx, cy = (minx + maxx) / 2, (miny + maxy) / 2
        return cls(cols, rows, cx - wide / (2 * scale), cy + high / (2 * scale), scale)

    @property
    def dots(self) -> tuple[int, int]:
        """Canvas size in dots (width, height)."""
        return DOTS_X * self.cols, DOTS_Y * self.rows

    @property
    def centre(self) -> tuple[float, float]:
        """The workspace centre in world metres (the centre of the canvas)."""
        w, h = self.dots
        return self.left + w / 2 / self.scale, self.top - h / 2 / self.scale

    def to_dots(self, xy: np.ndarray) -> np.ndarray:
        """World points (..., 2) in m -> dot coordinates (..., 2), x right, y down (floats)."""
        xy = np.asarray(xy, dtype=np.float64)
        return np.stack([(xy[..., 0] - self.left) * self.scale,
                         (self.top - xy[..., 1]) * self.scale], axis=-1)

    def cell_of(self, x: float, y: float) -> tuple[int, int]:
        """The (row, col) of the cell holding world point (x, y) m; may lie off the canvas."""
        dx, dy = self.to_dots(np.array([x, y]))
        return math.floor(dy / DOTS_Y), math.floor(dx / DOTS_X)


@dataclass(frozen=True)
class Canvas:
    """One drawn frame: a code point and a layer code per cell, and chains per cell."""

    viewport: Viewport
    chars: np.ndarray  # (rows, cols) uint32 code points (space where a cell is empty)
    layers: np.ndarray  # (rows, cols) int8 layer code (EMPTY ... GOAL_LABEL)
    counts: np.ndarray  # (rows, cols) int32 chains in the network per cell

    def lines(self) -> list[str]:
        data = np.ascontiguousarray(self.chars, dtype="<u4")
        return [row.tobytes().decode("utf-32-le") for row in data]


@dataclass(frozen=True)
class _Static:
    viewport: Viewport
    outline: np.ndarray  # (H, W) bool dots
    goal: np.ndarray  # (H, W) bool dots
    labels: tuple[tuple[int, int, str, bool], ...]  # (row, col, text, is_goal)


def draw(network: Network, positions: np.ndarray, status: np.ndarray, goal: str,
         next_junction: tuple[float, float] | None, gradient: tuple[float, float],
         limit: float, cols: int, rows: int, density=None, weight: float = 1.0,
         tracked=None) -> Canvas:
    """Rasterise one frame onto cols x rows braille cells; positions (N, 2) in m; density:
    (counts (ny, nx), bin centres x, y in m) to draw instead of the positions; weight: what
    one chain counts for in the shades; tracked: the swarm a camera sees, (centroid m,
    spread (major, minor) m, orientation deg), drawn over the chains as its 2-sigma ellipse
    and a cross at its centre (NaN: nothing seen, nothing drawn)."""
    st = _static(network, goal, max(int(cols), 1), max(int(rows), 1))
    vp = st.viewport
    wide, high = vp.dots
    if density is None:
        counts, dots_p = _particles(vp, positions, status)
    else:
        counts, dots_p = _binned(vp, *density)
    dots_in = np.zeros((high, wide), dtype=bool)
    _plot(dots_in, _input_points(vp, gradient, limit))
    dots_j = np.zeros((high, wide), dtype=bool)
    if next_junction is not None:
        _plot(dots_j, _ring(vp, next_junction, network.min_width()))
    dots_t = np.zeros((high, wide), dtype=bool)
    if tracked is not None:
        _plot(dots_t, _tracked_points(vp, *tracked))
    union = st.outline | st.goal | dots_p | dots_in | dots_j | dots_t
    blocks = union.reshape(vp.rows, DOTS_Y, vp.cols, DOTS_X)
    mask = (blocks * DOT_BITS[None, :, None, :]).sum(axis=(1, 3), dtype=np.uint32)
    chars = np.where(mask > 0, BRAILLE + mask, 0x20).astype(np.uint32)
    layers = np.zeros((vp.rows, vp.cols), dtype=np.int8)
    layers[_cells(st.outline, vp)] = OUTLINE
    layers[_cells(dots_in, vp)] = INPUT
    shade = counts if weight == 1.0 else np.where(counts > 0, np.maximum(counts * weight, 1), 0)
    level = np.searchsorted(DENSITY_STEPS, shade, side="right")  # 0: none, 1..4
    layers[level > 0] = np.asarray(PARTICLE_LAYERS, dtype=np.int8)[level[level > 0] - 1]
    layers[_cells(st.goal, vp)] = GOAL
    layers[_cells(dots_j, vp)] = JUNCTION
    layers[_cells(dots_t, vp)] = TRACKED
    for r, c, text, is_goal in st.labels:
        chars[r, c:c + len(text)] = [ord(ch) for ch in text]
        layers[r, c:c + len(text)] = GOAL_LABEL if is_goal else LABEL
    return Canvas(vp, chars, layers, counts)


def _cells(dots: np.ndarray, vp: Viewport) -> np.ndarray:
    """(rows, cols) bool: cells holding at least one set dot."""
    return dots.reshape(vp.rows, DOTS_Y, vp.cols, DOTS_X).any(axis=(1, 3))


def _particles(vp: Viewport, positions: np.ndarray,
               status: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Chains in the network: per-cell counts (rows, cols) and the dots they set (H, W)."""
    pos = np.asarray(positions, dtype=np.float64).reshape(-1, 2)
    wide, high = vp.dots
    x = (pos[:, 0] - vp.left) * vp.scale
    y = (vp.top - pos[:, 1]) * vp.scale
    ok = (np.asarray(status).reshape(-1) == 0) & (x >= 0) & (x < wide) & (y >= 0) & (y < high)
    if not ok.all():  # NaN compares False: dropped too
        x, y = x[ok], y[ok]
    ix, iy = x.astype(np.intp), y.astype(np.intp)  # >= 0, so truncation is floor
    dots = np.zeros(high * wide, dtype=bool)
    dots[iy * wide + ix] = True
    cells = (iy // DOTS_Y) * vp.cols + ix // DOTS_X
    counts = np.bincount(cells, minlength=vp.rows * vp.cols).astype(np.int32)
    return counts.reshape(vp.rows, vp.cols), dots.reshape(high, wide)


def _binned(vp: Viewport, grid: np.ndarray, xs: np.ndarray, ys: np.ndarray
            ) -> tuple[np.ndarray, np.ndarray]:
    """A density grid (counts per bin, bin centres in m) as per-cell counts and the dots of
    the bins that hold chains."""
    iy, ix = np.nonzero(grid)
    weights = grid[iy, ix].astype(np.float64)
    wide, high = vp.dots
    x = (xs[ix] - vp.left) * vp.scale
    y = (vp.top - ys[iy]) * vp.scale
    ok = (x >= 0) & (x < wide) & (y >= 0) & (y < high)
    dx, dy, weights = x[ok].astype(np.intp), y[ok].astype(np.intp), weights[ok]
    dots = np.zeros(high * wide, dtype=bool)
    dots[dy * wide + dx] = True
    cells = (dy // DOTS_Y) * vp.cols + dx // DOTS_X
    counts = np.bincount(cells, weights, minlength=vp.rows * vp.cols).round().astype(np.int32)
    return counts.reshape(vp.rows, vp.cols), dots.reshape(high, wide)


def _plot(dots: np.ndarray, points: np.ndarray) -> None:
    """Set the dots under points (K, 2) in dot coordinates; those off the canvas are dropped."""
    if len(points) == 0:
        return
    high, wide = dots.shape
    ok = ((points[:, 0] >= 0) & (points[:, 0] < wide)
          & (points[:, 1] >= 0) & (points[:, 1] < high))
    p = points[ok].astype(np.int64)
    dots[p[:, 1], p[:, 0]] = True


def _segment_points(p: np.ndarray, q: np.ndarray) -> np.ndarray:
    """Points along segments p -> q ((S, 2) dot coordinates each), at most half a dot apart."""
    if len(p) == 0:
        return np.zeros((0, 2))
    n = np.ceil(np.hypot(*(q - p).T) * 2).astype(np.int64) + 1
    seg = np.repeat(np.arange(len(p)), n)
    first = np.repeat(np.cumsum(n) - n, n)
    t = (np.arange(n.sum()) - first) / np.repeat(np.maximum(n - 1, 1), n)
    return p[seg] + (q - p)[seg] * t[:, None]


def _input_points(vp: Viewport, gradient: tuple[float, float], limit: float) -> np.ndarray:
    """The input line: from the canvas centre, |g| / limit of the canvas's half-size long."""
    wide, high = vp.dots
    centre = np.array([[wide / 2, high / 2]])
    gx, gy = (float(v) if math.isfinite(v) else 0.0 for v in gradient)
    size = math.hypot(gx, gy)
    if size == 0:
        return centre
    frac = min(size / limit, 1.0) if limit > 0 else 1.0
    length = frac * (min(wide, high) / 2 - 0.5)
    end = centre + length * np.array([[gx, -gy]]) / size  # screen y points down
    return _segment_points(centre, end)


def _tracked_points(vp: Viewport, centre: tuple[float, float], spread: tuple[float, float],
                    orientation_deg: float) -> np.ndarray:
    """The tracked swarm's mark in dot coordinates: its ellipse at two standard deviations
    (at least a few dots across) and a cross at its centre; nothing where it is NaN."""
    values = (*centre, *spread, orientation_deg)
    if not all(math.isfinite(float(v)) for v in values):
        return np.zeros((0, 2))
    c = vp.to_dots(np.asarray(centre, dtype=np.float64))
    a = max(2.0 * float(spread[0]) * vp.scale, 2.5)
    b = max(2.0 * float(spread[1]) * vp.scale, 2.5)
    n = max(24, int(2 * math.pi * max(a, b) * 2))
    t = np.linspace(0, 2 * math.pi, n, endpoint=False)
    phi = -math.radians(float(orientation_deg))  # screen y points down
    ex, ey = a * np.cos(t), b * np.sin(t)
    ring = np.stack([c[0] + ex * math.cos(phi) - ey * math.sin(phi),
                     c[1] + ex * math.sin(phi) + ey * math.cos(phi)], axis=1)
    arm = np.arange(-1.0, 1.5, 1.0)
    cross = np.concatenate([np.stack([c[0] + arm, np.full(3, c[1])], 1),
                            np.stack([np.full(3, c[0]), c[1] + arm], 1)])
    return np.concatenate([ring, cross])


def _ring(vp: Viewport, at: tuple[float, float], width: float) -> np.ndarray:
    """A small ring around a world point (the next-junction marker), in dot coordinates."""
    radius = max(2.0, 0.35 * width * vp.scale)
    n = max(16, int(2 * math.pi * radius * 2))
    a = np.linspace(0, 2 * math.pi, n, endpoint=False)
    c = vp.to_dots(np.asarray(at, dtype=np.float64))
    return np.stack([c[0] + radius * np.cos(a), c[1] + radius * np.sin(a)], axis=1)


@functools.lru_cache(maxsize=8)
def _static(network: Network, goal: str, cols: int, rows: int) -> _Static:
    vp = Viewport.fit(network.polygon.bounds, cols, rows)
    wide, high = vp.dots
    outline = np.zeros((high, wide), dtype=bool)
    segs = vp.to_dots(network.boundary_segments())
    _plot(outline, _segment_points(segs[:, 0], segs[:, 1]))
    goal_dots = np.zeros((high, wide), dtype=bool)
    occupied = _cells(outline, vp)
    labels = []
    for cap in network.caps[1:]:
        ends = vp.to_dots(np.array([cap.a, cap.b]))
        out = np.array([cap.outward[0], -cap.outward[1]])
        if cap.label == goal:  # two dots thick, the second just outside the cap
            _plot(goal_dots, _segment_points(ends[:1], ends[1:]))
            _plot(goal_dots, _segment_points(ends[:1] + out, ends[1:] + out))
        label = _place_label(vp, occupied, ends.mean(axis=0) + 4 * out, out, cap.label)
        if label is not None:
            labels.append((*label, cap.label == goal))
    occupied_goal = _cells(goal_dots, vp)
    labels = [lab for lab in labels if not occupied_goal[lab[0], lab[1]:lab[1] + len(lab[2])].any()]
    for arr in (outline, goal_dots):
        arr.flags.writeable = False
    return _Static(vp, outline, goal_dots, tuple(labels))


def _place_label(vp: Viewport, occupied: np.ndarray, anchor: np.ndarray, out: np.ndarray,
                 text: str) -> tuple[int, int, str] | None:
    """Cells for an outlet's name just beyond its cap, or None where it does not fit cleanly."""
    text = "".join(ch if ch.isprintable() else "?" for ch in text)[: max(vp.cols // 4, 1)]
    row, col = int(anchor[1] // DOTS_Y), int(anchor[0] // DOTS_X)
    if abs(out[0]) >= abs(out[1]):
        col = col if out[0] > 0 else col - len(text) + 1
    else:
        col -= len(text) // 2
    if not (0 <= row < vp.rows and 0 <= col and col + len(text) <= vp.cols):
        return None
    if occupied[row, col:col + len(text)].any():
        return None
    return row, col, text
