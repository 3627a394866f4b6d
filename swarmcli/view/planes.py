"""The view in three planes (issue 33 item 5): a 3-D trial's top, front and side projections.

Pure numpy and text (no rich), as ``canvas`` is: each plane is a braille canvas
(``canvas.Viewport``: 2 x 4 dots a cell) of the lumen's outline seen along the third axis
(``TubeNetwork.projection``: the union of the capsules' stadiums, exact), the chains in the
network projected onto it, and the gradient's projection as a line from the plane's centre
(|g| / limit of its half-size long). Beside the planes a depth gauge shows the chains' z: the
network's z range top to bottom, the swarm's mean (``>``) and its spread (``|``, one standard
deviation; the mean in mm beside it), with the range's ends in mm.

``layout(cols, rows)`` chooses what fits: from 120 columns the three planes, else top and
front (at 80 x 24 and up), each with its title; ``render`` returns the lines of one frame.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from swarmcli.core.network.tubes import PLANE_TITLES
from swarmcli.core.network.tubes import PLANES as PLANE_AXES
from swarmcli.view.canvas import (
    BRAILLE,
    DOT_BITS,
    DOTS_X,
    DOTS_Y,
    Viewport,
    _plot,
    _segment_points,
)

PLANES = PLANE_TITLES  # each plane's title
AXES = PLANE_AXES  # each plane's two axes (x 0, y 1, z 2)
GAUGE_COLS = 9  # the depth gauge's width, with its one-column gap
THREE_PLANES_COLS = 120  # from this width the side view joins the top and front ones
MARGIN = (2, 2)  # free dots around each plane's network


@dataclass(frozen=True)
class Layout:
    planes: tuple[str, ...]  # which planes, left to right
    cols: int  # cells per plane
    rows: int  # rows per plane (below its title)


def layout(cols: int, rows: int, header_rows: int = 2) -> Layout:
    """The planes that fit a terminal of cols x rows, below ``header_rows`` lines of text."""
    planes = ("xy", "xz", "yz") if cols >= THREE_PLANES_COLS else ("xy", "xz")
    room = max(cols - GAUGE_COLS - (len(planes) - 1), len(planes) * 8)
    return Layout(planes, max(room // len(planes), 8), max(rows - header_rows - 1, 4))


class PlaneStatics:
    """Each plane's viewport and outline dots for one network and size, made once."""

    def __init__(self, network, lay: Layout):
        self.network, self.layout = network, lay
        box = network.bounds_m()
        self.z_range = (float(box[2, 0]), float(box[2, 1]))
        self.viewports: dict[str, Viewport] = {}
        self.outlines: dict[str, np.ndarray] = {}
        for plane in lay.planes:
            a, b = AXES[plane]
            bounds = (box[a, 0], box[b, 0], box[a, 1], box[b, 1])
            vp = Viewport.fit(bounds, lay.cols, lay.rows, MARGIN)
            wide, high = vp.dots
            dots = np.zeros((high, wide), dtype=bool)
            shape = network.projection(plane)
            for poly in getattr(shape, "geoms", [shape]):
                for ring in (poly.exterior, *poly.interiors):
                    pts = vp.to_dots(np.asarray(ring.coords))
                    _plot(dots, _segment_points(pts[:-1], pts[1:]))
            dots.flags.writeable = False
            self.viewports[plane], self.outlines[plane] = vp, dots


def plane_lines(statics: PlaneStatics, plane: str, positions: np.ndarray, status: np.ndarray,
                gradient: tuple[float, float, float], limit: float) -> list[str]:
    """One plane's braille rows: outline, chains in the network, the gradient's line."""
    vp, outline = statics.viewports[plane], statics.outlines[plane]
    a, b = AXES[plane]
    wide, high = vp.dots
    dots = outline.copy()
    pos = np.asarray(positions, dtype=np.float64).reshape(-1, 3)
    active = np.asarray(status).reshape(-1) == 0
    if active.any():
        _plot(dots, vp.to_dots(pos[active][:, [a, b]]))
    g = [float(v) if math.isfinite(v) else 0.0 for v in gradient]
    ga, gb = g[a], g[b]
    size = math.hypot(ga, gb)
    centre = np.array([[wide / 2, high / 2]])
    if size > 0:
        frac = min(size / limit, 1.0) if limit > 0 else 1.0
        end = centre + frac * (min(wide, high) / 2 - 0.5) * np.array([[ga, -gb]]) / size
        _plot(dots, _segment_points(centre, end))
    else:
        _plot(dots, centre)
    blocks = dots.reshape(vp.rows, DOTS_Y, vp.cols, DOTS_X)
    mask = (blocks * DOT_BITS[None, :, None, :]).sum(axis=(1, 3), dtype=np.uint32)
    chars = np.where(mask > 0, BRAILLE + mask, 0x20).astype("<u4")
    return [row.tobytes().decode("utf-32-le") for row in chars]


def gauge_lines(z_range: tuple[float, float], z: np.ndarray, rows: int) -> list[str]:
    """The depth gauge (``GAUGE_COLS - 1`` wide): top row the network's highest z, bottom its
    lowest (mm); ``>`` the chains' mean z, ``|`` within one standard deviation of it."""
    lo, hi = z_range
    width = GAUGE_COLS - 1
    lines = [" " * width for _ in range(rows)]
    if rows < 3:
        return lines

    def row_of(v: float) -> int:
        frac = (hi - v) / (hi - lo) if hi > lo else 0.5
        return min(max(int(round(frac * (rows - 3))) + 1, 1), rows - 2)

    bar = ["  :" for _ in range(rows)]
    if z.size:
        mean, sd = float(z.mean()), float(z.std())
        top, bottom = row_of(mean + sd), row_of(mean - sd)
        for r in range(top, bottom + 1):
            bar[r] = "  |"
        bar[row_of(mean)] = f"  >{mean * 1e3:+.1f}"
    lines = [f"{b[:width]:<{width}}" for b in bar]
    lines[0] = f"{hi * 1e3:+.1f}mm"[:width].ljust(width)
    lines[-1] = f"{lo * 1e3:+.1f}mm"[:width].ljust(width)
    return lines


def render(statics: PlaneStatics, positions: np.ndarray, status: np.ndarray,
           gradient: tuple[float, float, float], limit: float, header: list[str],
           cols: int) -> list[str]:
    """The lines of one frame: the header, then each plane with its title side by side, and
    the depth gauge at the right; every line at most ``cols`` characters."""
    lay = statics.layout
    titles = [PLANES[p].center(lay.cols)[:lay.cols] for p in lay.planes]
    bodies = [plane_lines(statics, p, positions, status, gradient, limit) for p in lay.planes]
    pos = np.asarray(positions, dtype=np.float64).reshape(-1, 3)
    z = pos[np.asarray(status).reshape(-1) == 0, 2]
    gauge = gauge_lines(statics.z_range, z, lay.rows)
    out = [h[:cols] for h in header]
    out.append((" ".join(titles) + " " + "depth".center(GAUGE_COLS - 1))[:cols])
    for r in range(lay.rows):
        out.append((" ".join(body[r] for body in bodies) + " " + gauge[r])[:cols])
    return out
