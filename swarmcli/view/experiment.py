"""The replay view of an experiment log: the tracked video's frame, the swarm's mask, its
spread ellipse, centroid and track on the braille canvas, and the frame's numbers beside it.

``ExperimentViewState`` is one frame in mm (y up, as the log stores it); ``draw`` rasterises it
onto cells with the canvas's layer codes (the video frame's edge as OUTLINE, then TRACK, MASK,
ELLIPSE, START, CENTROID, the later on top); ``panel`` gives the lines beside it; ``render``
composes the screen with ``terminal.render_beside`` (rich is imported only there, when a
terminal draws). The ellipse is drawn at ``ELLIPSE_SDS`` standard deviations of the second
moments, where most of a cloud's mass lies.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from swarmcli.view import canvas as cv
from swarmcli.view.canvas import _cells, _plot, _segment_points

ELLIPSE_SDS = 2.0
MARGIN = (2, 2)  # dots around the video frame


@dataclass(frozen=True)
class ExperimentViewState:
    """One frame of a tracked video, ready to draw (lengths in mm, x right, y up)."""

    frame_mm: np.ndarray  # (4, 2) the video frame's corners
    track_mm: np.ndarray  # (k, 2) the centroid in the frames with particles up to this one
    centroid_mm: tuple[float, float] | None  # None: no particles in this frame
    spread_mm: tuple[float, float] | None  # major, minor standard deviation
    orientation_deg: float | None  # of the major axis, from +x counterclockwise
    mask_mm: np.ndarray | None  # (m, 2) centres of the mask's pixels; None: no masks saved
    start_mm: tuple[float, float] | None  # the measure's start centroid
    index: int  # row of the log
    frames: int
    time_s: float  # the video's clock
    end_s: float  # the last frame's time
    area_mm2: float
    blobs: int
    video: str
    log_path: str
    summary: dict = field(default_factory=dict)
    replay: str = ""  # e.g. "replay x2, paused"
    message: str = ""
    keys_help: str = ""


def _dots(shape: tuple[int, int]) -> np.ndarray:
    return np.zeros(shape, dtype=bool)


def ellipse_points(centre: tuple[float, float], spread: tuple[float, float],
                   orientation_deg: float, n: int = 96) -> np.ndarray:
    """(n, 2) points in mm on the ellipse of ELLIPSE_SDS standard deviations."""
    a, b = ELLIPSE_SDS * spread[0], ELLIPSE_SDS * spread[1]
    th = math.radians(orientation_deg)
    u = np.linspace(0, 2 * math.pi, n, endpoint=False)
    x = a * np.cos(u) * math.cos(th) - b * np.sin(u) * math.sin(th)
    y = a * np.cos(u) * math.sin(th) + b * np.sin(u) * math.cos(th)
    return np.column_stack([centre[0] + x, centre[1] + y])


def _polyline(vp: cv.Viewport, pts_mm: np.ndarray, closed: bool = False) -> np.ndarray:
    pts = pts_mm[np.isfinite(pts_mm).all(axis=1)]
    if len(pts) == 0:
        return np.zeros((0, 2))
    d = vp.to_dots(pts)
    if closed:
        d = np.vstack([d, d[:1]])
    if len(d) == 1:
        return d
    return _segment_points(d[:-1], d[1:])


def draw(state: ExperimentViewState, cols: int, rows: int) -> cv.Canvas:
    """Rasterise the frame onto cols x rows braille cells; ``counts``: mask pixels per cell."""
    f = state.frame_mm
    bounds = (float(f[:, 0].min()), float(f[:, 1].min()), float(f[:, 0].max()),
              float(f[:, 1].max()))
    vp = cv.Viewport.fit(bounds, cols, rows, margin_dots=MARGIN)
    wide, high = vp.dots
    layers: list[tuple[int, np.ndarray]] = []
    outline = _dots((high, wide))
    _plot(outline, _polyline(vp, f, closed=True))
    layers.append((cv.OUTLINE, outline))
    track = _dots((high, wide))
    _plot(track, _polyline(vp, state.track_mm))
    layers.append((cv.TRACK, track))
    mask = _dots((high, wide))
    counts = np.zeros((vp.rows, vp.cols), np.int32)
    if state.mask_mm is not None and len(state.mask_mm):
        d = vp.to_dots(state.mask_mm)
        ok = (d[:, 0] >= 0) & (d[:, 0] < wide) & (d[:, 1] >= 0) & (d[:, 1] < high)
        d = d[ok].astype(np.intp)
        mask[d[:, 1], d[:, 0]] = True
        np.add.at(counts, (d[:, 1] // cv.DOTS_Y, d[:, 0] // cv.DOTS_X), 1)
    layers.append((cv.MASK, mask))
    ring = _dots((high, wide))
    centre = _dots((high, wide))
    if state.centroid_mm is not None:
        if state.spread_mm is not None and state.orientation_deg is not None:
            _plot(ring, _polyline(vp, ellipse_points(state.centroid_mm, state.spread_mm,
                                                     state.orientation_deg), closed=True))
        c = vp.to_dots(np.asarray(state.centroid_mm))
        arm = np.arange(-2, 3)
        _plot(centre, np.vstack([np.column_stack([c[0] + arm, np.full(5, c[1])]),
                                 np.column_stack([np.full(5, c[0]), c[1] + arm])]))
    layers.append((cv.ELLIPSE, ring))
    start = _dots((high, wide))
    if state.start_mm is not None:
        c = vp.to_dots(np.asarray(state.start_mm))
        a = np.linspace(0, 2 * math.pi, 12, endpoint=False)
        _plot(start, np.column_stack([c[0] + 1.5 * np.cos(a), c[1] + 1.5 * np.sin(a)]))
    layers += [(cv.START, start), (cv.CENTROID, centre)]
    union = np.logical_or.reduce([d for _, d in layers])
    blocks = union.reshape(vp.rows, cv.DOTS_Y, vp.cols, cv.DOTS_X)
    bits = (blocks * cv.DOT_BITS[None, :, None, :]).sum(axis=(1, 3), dtype=np.uint32)
    chars = np.where(bits > 0, cv.BRAILLE + bits, 0x20).astype(np.uint32)
    codes = np.zeros((vp.rows, vp.cols), dtype=np.int8)
    for code, dots in layers:  # lowest first: a cell shows the highest layer it holds
        codes[_cells(dots, vp)] = code
    return cv.Canvas(vp, chars, codes, counts)


def panel(s: ExperimentViewState) -> list[list[list[tuple[str, str]]]]:
    """Sections of lines of (text, style) pieces: where the video is, the swarm in this
    frame, the measure of the whole log, the legend and the replay's state."""
    head = [[(s.video, "bold")],
            [(f"frame {s.index + 1} of {s.frames}", "")],
            [(f"time {s.time_s:6.2f} / {s.end_s:.2f} s", "")]]
    if s.centroid_mm is None:
        swarm = [[("no particles found in this frame", "bold yellow")]]
    else:
        x, y = s.centroid_mm
        swarm = [[("centroid ", ""), (f"{x:.3f}, {y:.3f} mm", "bold bright_red")],
                 [(f"area     {s.area_mm2:.4g} mm²   blobs {s.blobs}", "")]]
        if s.spread_mm is not None and s.orientation_deg is not None:
            swarm.append([(f"spread   {s.spread_mm[0]:.4g} x {s.spread_mm[1]:.4g} mm at "
                           f"{s.orientation_deg:.0f}°", "magenta")])
        if s.start_mm is not None:
            d = math.hypot(x - s.start_mm[0], y - s.start_mm[1])
            swarm.append([(f"from start {d:.3f} mm", "")])
    m = s.summary
    measure = [[("measure", "bold"),
                (f" {m.get('start_s', math.nan):.2f} to {m.get('end_s', math.nan):.2f} s", "")]]
    if m.get("time_per_mm_s"):
        measure.append([(f"{m['distance_mm']:.3f} mm: {m['time_per_mm_s']:.3f} s per mm", "")])
    if m.get("fit_time_per_mm_s"):
        measure.append([(f"line fit {m['fit_time_per_mm_s']:.3f} s per mm (r² "
                         f"{m['fit_r2']:.4f})", "")])
    legend = [[("+", "bold bright_red"), (" centroid  ", ""), ("o", "bold magenta"),
               (f" {ELLIPSE_SDS:g} sd", ""), ("  o", "bold cyan"), (" start", "")],
              [("─", "dodger_blue1"), (" track  ", ""), ("⣿", "yellow"),
               (" mask" if s.mask_mm is not None else " (no masks saved)", "")]]
    tail = [[("replay", "bold"), (" " + s.replay.removeprefix("replay "), "")],
            [(f"log   {s.log_path}", "")]]
    return [head, swarm, measure, legend, tail]


def status_line(s: ExperimentViewState) -> str:
    """The frame as one plain line (a view on a stdout that is not a terminal)."""
    where = ("no particles" if s.centroid_mm is None
             else f"centroid ({s.centroid_mm[0]:.3f}, {s.centroid_mm[1]:.3f}) mm, area "
                  f"{s.area_mm2:.4g} mm^2")
    return " | ".join(p for p in (f"frame {s.index + 1}/{s.frames}", f"t={s.time_s:.2f}s",
                                  where, s.replay, s.message) if p)


def render(state: ExperimentViewState, width: int, height: int):
    """The whole screen (a rich renderable) for a terminal of width x height cells."""
    from swarmcli.view.terminal import render_beside

    return render_beside(lambda c, r: draw(state, c, r), panel(state), state.message,
                         state.keys_help, width, height)
