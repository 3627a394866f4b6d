"""Vessel centre lines from an SVG drawing (svgelements: transforms, viewBox, units applied).

Stroked paths, lines and polylines are centre lines with their stroke width as the vessel
width; curves are flattened within ``tolerance``. Filled closed shapes without a stroke are a
channel drawn as its outline: they are rasterised and go the picture's way. svgelements gives
coordinates in px at 96 dpi (a file with width="30mm" and a viewBox comes out in px too); y
is flipped so that the origin is the drawing's bottom-left corner, y up.
"""

from __future__ import annotations

import math
from pathlib import Path as FilePath

import numpy as np

from swarmcli.errors import ParameterError
from swarmcli.importers.graph import CentreLines

UNIT_MM = {"mm": 1.0, "um": 1e-3, "cm": 10.0, "in": 25.4, "px": 25.4 / 96}


def unit_mm(units: str | None, default: float) -> float:
    if units is None:
        return default
    if units not in UNIT_MM:
        raise ParameterError(f"--units {units!r}; allowed: {', '.join(UNIT_MM)}")
    return UNIT_MM[units]


def _flatten(segment, tolerance_px: float) -> list[complex]:
    """Points along one segment, the chord of each piece within the tolerance of the curve."""
    n = 2
    while n < 4096:
        t = np.linspace(0, 1, n + 1)
        pts = np.array([complex(*segment.point(x)) for x in t])
        mid = np.array([complex(*segment.point(x)) for x in (t[:-1] + t[1:]) / 2])
        if np.max(np.abs(mid - (pts[:-1] + pts[1:]) / 2)) <= tolerance_px:
            return list(pts[1:])
        n *= 2
    return list(pts[1:])


def _subpaths(shape, tolerance_px: float) -> list[tuple[list[complex], bool]]:
    import svgelements as se

    out: list[tuple[list[complex], bool]] = []
    current: list[complex] = []
    for seg in se.Path(shape).segments():
        if isinstance(seg, se.Move):
            if len(current) >= 2:
                out.append((current, False))
            current = [complex(*seg.end)]
        elif isinstance(seg, se.Close):
            if current and current[0] != current[-1]:
                current.append(current[0])
            out.append((current, True))
            current = [current[-1]] if current else []
        elif isinstance(seg, se.Line):
            current.append(complex(*seg.end))
        else:
            current += _flatten(seg, tolerance_px)
    if len(current) >= 2:
        out.append((current, False))
    return out


def read_svg(path: str | FilePath, tolerance_mm: float = 0.05, units: str | None = None):
    """(centre polylines [(xy mm, width mm)], filled outlines [xy mm], frame mm)."""
    import svgelements as se

    try:
        svg = se.SVG.parse(str(path), reify=True)
    except Exception as e:  # svgelements raises ParseError, ValueError, ...: all unreadable
        raise ParameterError(f"SVG file {path}: cannot be read ({type(e).__name__}: "
                             f"{str(e)[:80]})") from None
    if not isinstance(svg, se.SVG):  # XML whose root is not <svg>: an HTML page, say
        values = getattr(svg, "values", None)
        tag = values.get("tag") if isinstance(values, dict) else None
        root = f"<{str(tag)[:40]}>" if tag else "not <svg>"
        raise ParameterError(f"SVG file {path}: its root element is {root}; allowed: an SVG "
                             "drawing (an <svg> root element)")
    mm = unit_mm(units, 25.4 / 96)
    height = float(svg.height or 0) * mm
    width = float(svg.width or 0) * mm
    lines, outlines = [], []
    for shape in svg.elements():
        if not isinstance(shape, se.Shape) or isinstance(shape, se.Text):
            continue
        stroked = shape.stroke is not None and shape.stroke.value is not None
        stroke_w = float(shape.implicit_stroke_width or 0) * mm if stroked else 0.0
        filled = shape.fill is not None and shape.fill.value is not None
        for points, closed in _subpaths(shape, tolerance_mm / mm):
            xy = np.array([[p.real * mm, height - p.imag * mm] for p in points])
            if filled and closed and stroke_w == 0:
                outlines.append(xy)
            elif stroke_w > 0:
                lines.append((xy, stroke_w))
    if not lines and not outlines:
        raise ParameterError(f"SVG file {path}: no stroked path, line or polyline and no "
                             "filled outline")
    frame = (0.0, 0.0, width, height) if width > 0 and height > 0 else None
    return lines, outlines, frame


def lines_from_svg(path: str | FilePath, tolerance_mm: float = 0.05, units: str | None = None,
                   pixel_um: float | None = None) -> tuple[CentreLines, object]:
    """The centre lines of a drawing and, for filled outlines, the raster they came from."""
    from swarmcli.importers.outline import lines_from_drawing

    lines, outlines, frame = read_svg(path, tolerance_mm, units)
    return lines_from_drawing(lines, outlines, frame, pixel_um)


def check_tolerance(tolerance: float) -> None:
    if not (math.isfinite(tolerance) and tolerance > 0):
        raise ParameterError(f"--tolerance {tolerance:g}; allowed: a number above 0 (mm)")
