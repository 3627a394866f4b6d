"""Vessel centre lines from a DXF drawing (ezdxf): LINE, LWPOLYLINE and ARC, HATCH outlines.

The model space's LINEs, open LWPOLYLINEs and ARCs are centre lines: an LWPOLYLINE's width is
its constant width (``const_width``, or one width shared by all its vertices), every other
centre line takes ``width_mm`` (``--width``). Bulges and arcs are flattened into chords within
``tolerance`` (mm) of the circle. A closed LWPOLYLINE without a width, and each boundary path of
a HATCH, is a channel drawn as its outline: those are rasterised and go the picture's way
(``outline.lines_from_drawing``, as for SVG). Units come from the header's ``$INSUNITS`` or
``units``; DXF's y is already up, so coordinates stay as drawn (in mm).
"""

from __future__ import annotations

import math
from pathlib import Path as FilePath

import numpy as np

from swarmcli.errors import ParameterError
from swarmcli.importers.graph import CentreLines

#: what one drawing unit is in mm, by the name ``--units`` takes
UNIT_MM = {"mm": 1.0, "um": 1e-3, "cm": 10.0, "m": 1000.0, "in": 25.4}

#: $INSUNITS codes (AutoCAD's table) of lengths: (name, mm)
INSUNITS_MM = {
    1: ("inch", 25.4), 2: ("foot", 304.8), 3: ("mile", 1_609_344.0), 4: ("mm", 1.0),
    5: ("cm", 10.0), 6: ("m", 1000.0), 7: ("km", 1e6), 8: ("microinch", 25.4e-6),
    9: ("mil", 0.0254), 10: ("yard", 914.4), 11: ("angstrom", 1e-7), 12: ("nm", 1e-6),
    13: ("micron", 1e-3), 14: ("dm", 100.0), 15: ("dam", 1e4), 16: ("hm", 1e5),
    21: ("US survey foot", 1200 / 3937 * 1000),
}

CENTRE_LINE_TYPES = ("LINE", "LWPOLYLINE", "ARC")


def unit_mm(units: str | None) -> float | None:
    """--units as mm per drawing unit (None: the file's)."""
    if units is None:
        return None
    if units not in UNIT_MM:
        raise ParameterError(f"--units {units!r}; allowed: {', '.join(UNIT_MM)}")
    return UNIT_MM[units]


def arc_points(centre: tuple[float, float], radius: float, start: float, sweep: float,
               tolerance: float) -> np.ndarray:
    """Points on a circular arc from angle ``start`` through ``sweep`` (radians, signed), the
    first and last exactly its ends, every chord within ``tolerance`` of the circle."""
    if tolerance >= radius:
        n = max(1, math.ceil(abs(sweep) / math.pi))
    else:
        n = max(1, math.ceil(abs(sweep) / (2 * math.acos(1 - tolerance / radius))))
    a = start + sweep * np.linspace(0.0, 1.0, n + 1)
    return np.stack([centre[0] + radius * np.cos(a), centre[1] + radius * np.sin(a)], axis=1)


def bulge_points(p0: np.ndarray, p1: np.ndarray, bulge: float, tolerance: float
                 ) -> np.ndarray:
    """The points after ``p0`` up to ``p1`` of a polyline segment with a bulge (tan of a
    quarter of the included angle, positive counter-clockwise)."""
    chord = float(math.dist(p0, p1))
    if bulge == 0 or chord == 0:
        return np.array([p1])
    theta = 4 * math.atan(bulge)
    d = (p1 - p0) / chord
    h = chord / 2 / math.tan(theta / 2)  # signed: the centre lies left of the chord for > 0
    c = (p0 + p1) / 2 + h * np.array([-d[1], d[0]])
    radius = chord / 2 / abs(math.sin(theta / 2))
    start = math.atan2(p0[1] - c[1], p0[0] - c[0])
    pts = arc_points((float(c[0]), float(c[1])), radius, start, theta, tolerance)
    pts[-1] = p1
    return pts[1:]


def _to_wcs(entity, xy: np.ndarray, z: float = 0.0) -> np.ndarray:
    """Object coordinates (an ARC's or LWPOLYLINE's, in its plane) to the drawing's x, y."""
    from ezdxf.math import Vec3

    ocs = entity.ocs()
    if not ocs.transform:
        return xy
    return np.array([tuple(ocs.to_wcs(Vec3(x, y, z)))[:2] for x, y in xy])


def _polyline_width(entity) -> float:
    """An LWPOLYLINE's width in drawing units: its constant width, else one width that all its
    vertices share at both ends, else 0 (none, or a taper: not a width of its own)."""
    const = float(entity.dxf.get("const_width", 0) or 0)
    if const > 0:
        return const
    widths = {round(w, 12) for _, _, s, e in entity.get_points("xyse") for w in (s, e)}
    return widths.pop() if len(widths) == 1 else 0.0


def _lwpolyline(entity, tolerance: float) -> tuple[np.ndarray, bool]:
    """The flattened points of an LWPOLYLINE (closed: the first point repeated at the end)."""
    pts = [(float(x), float(y), float(b)) for x, y, b in entity.get_points("xyb")]
    closed = bool(entity.closed) and len(pts) >= 2
    if closed:
        pts.append(pts[0])
    out = [np.array(pts[0][:2])]
    for (x0, y0, b), (x1, y1, _) in zip(pts[:-1], pts[1:], strict=False):
        out += list(bulge_points(np.array([x0, y0]), np.array([x1, y1]), b, tolerance))
    xy = np.array(out)
    return _to_wcs(entity, xy, float(entity.dxf.get("elevation", 0) or 0)), closed


def _arc(entity, tolerance: float) -> np.ndarray:
    c = entity.dxf.center
    a0, a1 = float(entity.dxf.start_angle), float(entity.dxf.end_angle)
    sweep = (a1 - a0) % 360.0 or 360.0
    xy = arc_points((float(c.x), float(c.y)), float(entity.dxf.radius), math.radians(a0),
                    math.radians(sweep), tolerance)
    return _to_wcs(entity, xy, float(c.z))


def _hatch_rings(entity, tolerance: float) -> list[np.ndarray]:
    from ezdxf import path as dxfpath

    rings = []
    for p in dxfpath.from_hatch(entity):
        xy = np.array([(v.x, v.y) for v in p.flattening(tolerance)])
        if len(xy) >= 3:
            if math.dist(xy[0], xy[-1]) > 0:
                xy = np.vstack([xy, xy[:1]])
            rings.append(xy)
    return rings


def _area(ring: np.ndarray) -> float:
    x, y = ring[:, 0], ring[:, 1]
    return 0.5 * abs(float(np.dot(x[:-1], y[1:]) - np.dot(x[1:], y[:-1])))


def _same_ring(a: np.ndarray, b: np.ndarray, tolerance: float) -> bool:
    """Two outlines of one shape (a closed polyline and the HATCH that fills it)."""
    box = np.abs(np.r_[a.min(0) - b.min(0), a.max(0) - b.max(0)]).max()
    perimeter = float(np.sum(np.hypot(*np.diff(a, axis=0).T)))
    return bool(box <= 2 * tolerance and abs(_area(a) - _area(b)) <= 2 * tolerance * perimeter)


def _read(path: str | FilePath):
    import ezdxf

    try:
        return ezdxf.readfile(str(path))
    except (OSError, UnicodeDecodeError) as e:
        raise ParameterError(f"DXF file {path}: cannot be read ({type(e).__name__}: "
                             f"{str(e)[:80]})") from None
    except ezdxf.DXFError as e:
        raise ParameterError(f"DXF file {path}: not a DXF drawing ({type(e).__name__}: "
                             f"{str(e)[:80]})") from None


def _units(doc, units: str | None, notes: list[str]) -> float:
    code = int(doc.header.get("$INSUNITS", 0) or 0)
    given = unit_mm(units)
    if given is not None:
        if code in INSUNITS_MM and INSUNITS_MM[code][1] != given:
            notes.append(f"--units {units} in place of the file's $INSUNITS "
                         f"({INSUNITS_MM[code][0]})")
        return given
    if code == 0:
        notes.append("the file's $INSUNITS is 0 (unitless): read as mm (--units to say "
                     "otherwise)")
        return 1.0
    if code not in INSUNITS_MM:
        raise ParameterError(f"$INSUNITS {code} is not a length swarm knows; give --units "
                             f"({', '.join(UNIT_MM)})")
    return INSUNITS_MM[code][1]


def read_dxf(path: str | FilePath, tolerance_mm: float = 0.05, units: str | None = None,
             width_mm: float | None = None, layer: str | None = None):
    """(centre polylines [(xy mm, width mm)], filled outlines [xy mm], notes)."""
    doc = _read(path)
    notes: list[str] = []
    mm = _units(doc, units, notes)
    tol = tolerance_mm / mm  # in drawing units
    msp = doc.modelspace()
    if layer is not None:
        names = sorted({t.dxf.name for t in doc.layers} | {e.dxf.layer for e in msp},
                       key=str.lower)
        match = [n for n in names if n.lower() == layer.lower()]
        if not match:
            raise ParameterError(f"--layer {layer!r}: the file has no such layer; its "
                                 f"layers: {', '.join(names)}")
        entities = [e for e in msp if e.dxf.layer.lower() == layer.lower()]
    else:
        entities = list(msp)
    lines: list[tuple[np.ndarray, float]] = []
    widthless: list[np.ndarray] = []
    outlines: list[np.ndarray] = []
    hatches: list[np.ndarray] = []
    skipped: dict[str, int] = {}
    for e in entities:
        kind = e.dxftype()
        if kind == "LINE":
            s, t = e.dxf.start, e.dxf.end
            widthless.append(np.array([[s.x, s.y], [t.x, t.y]], dtype=float))
        elif kind == "ARC":
            widthless.append(_arc(e, tol))
        elif kind == "LWPOLYLINE":
            xy, closed = _lwpolyline(e, tol)
            w = _polyline_width(e)
            if w > 0:
                lines.append((xy * mm, w * mm))
            elif closed:
                outlines.append(xy)
            else:
                widthless.append(xy)
        elif kind == "HATCH":
            hatches += _hatch_rings(e, tol)
        else:
            skipped[kind] = skipped.get(kind, 0) + 1
    if widthless:
        if width_mm is None:
            raise ParameterError(f"{len(widthless)} centre line(s) (LINE, ARC or LWPOLYLINE "
                                 "without a constant width) have no width: give --width MM")
        lines += [(xy * mm, width_mm) for xy in widthless]
    # a closed outline drawn again as the HATCH that fills it is one channel, not a hole
    outlines += [h for h in hatches if not any(_same_ring(h, o, tol) for o in outlines)]
    outlines = [o * mm for o in outlines]
    if skipped:
        notes.append("ignored " + ", ".join(f"{n} {k}" for k, n in sorted(skipped.items())))
    if not lines and not outlines:
        where = f" on layer {layer!r}" if layer is not None else ""
        raise ParameterError(f"DXF file {path}: no LINE, LWPOLYLINE, ARC or HATCH{where}")
    return lines, outlines, notes


def lines_from_dxf(path: str | FilePath, tolerance_mm: float = 0.05, units: str | None = None,
                   width_mm: float | None = None, layer: str | None = None,
                   pixel_um: float | None = None) -> tuple[CentreLines, object]:
    """The centre lines of a DXF drawing and, for filled outlines, the raster they came from."""
    from swarmcli.importers.outline import lines_from_drawing

    lines, outlines, notes = read_dxf(path, tolerance_mm, units, width_mm, layer)
    centre, raster = lines_from_drawing(lines, outlines, None, pixel_um)
    centre.notes[:0] = notes
    return centre, raster
