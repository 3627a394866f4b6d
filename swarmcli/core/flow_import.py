"""Flow fields from point tables (x, y, u, v), as COMSOL or any CFD tool exports them.

``parse_table`` reads the text of a CSV or whitespace-separated table: comment lines start with
``%`` (COMSOL) or ``#``; the header names the columns x, y, u, v with optional units in
parentheses or brackets (``x (mm)``, ``u [m/s]``); COMSOL's ``% Length unit: mm`` line is
understood too. Units given as arguments must agree with the header's. ``resample`` checks that
the points belong to the network and cover it, and interpolates them linearly onto the nodes of
the raster grid inside the vessels, with the walls as points of zero velocity (no slip).
"""

from __future__ import annotations

import math
import re

import numpy as np

from swarmcli.core.grid import Raster
from swarmcli.errors import FlowFieldError

LENGTH_UNITS = {"m": 1.0, "mm": 1e-3, "um": 1e-6, "µm": 1e-6}
VELOCITY_UNITS = {"m/s": 1.0, "mm/s": 1e-3, "um/s": 1e-6, "µm/s": 1e-6}
ALIASES = {"x": "x", "y": "y", "u": "u", "v": "v", "ux": "u", "uy": "v", "u_x": "u",
           "u_y": "v", "vx": "u", "vy": "v"}
MAX_SPEED_M_PER_S = 0.2  # the largest inlet speed a trial allows (flow option)
# The slowest largest speed a table may have: 50 times below the paper's slowest flow (0.005
# m/s). Slower tables are mostly m/s written as mm/s.
MIN_SPEED_M_PER_S = 1e-4
MAX_OUTSIDE_SHARE = 0.5  # more points outside the network than this: wrong units or network
COVER_FRACTION = 0.25  # every node inside needs a point within this share of the narrowest vessel
WALL_TOLERANCE = 0.01  # points this share of the narrowest vessel outside a wall still count


def parse_table(text: str, source: str, length_unit: str | None = None,
                velocity_unit: str | None = None) -> tuple[np.ndarray, np.ndarray, dict]:
    """Points (K, 2) m and velocities (K, 2) m/s from a table; also the units used."""
    header: list[str] | None = None
    header_line = 0
    comment_length_unit = None
    rows: list[list[str]] = []
    first_row = 0
    sep: str | None = None
    for number, raw in enumerate(text.splitlines(), start=1):
        line = raw.strip()
        if not line:
            continue
        if line[0] in "%#":
            body = line[1:].strip()
            m = re.match(r"length unit\s*:\s*(\S+)", body, re.IGNORECASE)
            if m:
                comment_length_unit = m.group(1)
            elif rows == [] and _looks_like_header(body):
                header, header_line = _split(body, _sep_of(body)), number
            continue
        if sep is None:
            sep = _sep_of(line)
        cells = _split(line, sep)
        if not rows and _looks_like_header(line):
            header, header_line = cells, number
            continue
        if not rows:
            first_row = number
        rows.append(cells)
    if header is None:
        raise FlowFieldError(f"{source}: no header line naming the columns x, y, u, v")
    columns, units = {}, {}
    for i, name in enumerate(header):
        key, unit = _column(name)
        if key is not None and key not in columns:
            columns[key] = i
            units[key] = unit
    missing = [k for k in ("x", "y", "u", "v") if k not in columns]
    if missing:
        raise FlowFieldError(
            f"{source}: no column {', '.join(repr(m) for m in missing)} in the header (line "
            f"{header_line}: {', '.join(header)}); need x, y, u, v"
        )
    if not rows:
        raise FlowFieldError(f"{source}: no data rows after the header")
    width = max(columns.values()) + 1
    data = np.empty((len(rows), 4))
    for r, cells in enumerate(rows):
        if len(cells) < width:
            raise FlowFieldError(
                f"{source} line {first_row + r}: {len(cells)} values; the header has {width}"
            )
        for j, key in enumerate(("x", "y", "u", "v")):
            try:
                data[r, j] = float(cells[columns[key]])
            except ValueError:
                raise FlowFieldError(
                    f"{source} line {first_row + r}: {key} = {cells[columns[key]]!r} is not a "
                    "number"
                ) from None
    bad = ~np.isfinite(data)
    if bad.any():
        r, j = np.argwhere(bad)[0]
        raise FlowFieldError(
            f"{source}: {int(bad.any(axis=1).sum())} rows hold NaN or infinite values, the "
            f"first at line {first_row + r} ({'xyuv'[j]}); export only points inside the "
            "vessels"
        )
    lu = _unit(source, "length", LENGTH_UNITS, length_unit,
               [units["x"], units["y"], comment_length_unit])
    vu = _unit(source, "velocity", VELOCITY_UNITS, velocity_unit, [units["u"], units["v"]])
    xy = data[:, :2] * LENGTH_UNITS[lu]
    uv = data[:, 2:] * VELOCITY_UNITS[vu]
    return xy, uv, {"length_unit": lu, "velocity_unit": vu, "points": len(rows)}


def _sep_of(line: str) -> str | None:
    for sep in (",", ";", "\t"):
        if sep in line:
            return sep
    return None  # whitespace


def _split(line: str, sep: str | None) -> list[str]:
    if sep is None:  # whitespace: keep "x (mm)" together
        return re.findall(r"[^\s(\[]+(?:\s*[(\[][^)\]]*[)\]])?", line)
    return [c.strip() for c in line.split(sep)]


def _looks_like_header(line: str) -> bool:
    cells = _split(line, _sep_of(line))
    return any(_column(c)[0] is not None for c in cells) and not all(_is_number(c)
                                                                    for c in cells)


def _is_number(text: str) -> bool:
    try:
        float(text)
    except ValueError:
        return False
    return True


def _column(name: str) -> tuple[str | None, str | None]:
    m = re.match(r"\s*([^\s(\[]+)\s*(?:[(\[]\s*([^)\]]*?)\s*[)\]])?", name)
    if not m:
        return None, None
    return ALIASES.get(m.group(1).lower()), (m.group(2) or None)


def _unit(source: str, what: str, table: dict, option: str | None, header: list) -> str:
    found = {h.replace("μ", "µ") for h in header if h}
    for h in found:
        if h not in table:
            raise FlowFieldError(
                f"{source}: {what} unit {h!r} is not known; allowed: {', '.join(table)}"
            )
    if option is not None:
        if option not in table:
            raise FlowFieldError(
                f"{what} unit {option!r} is not known; allowed: {', '.join(table)}"
            )
        if found and {table[h] for h in found} != {table[option]}:
            raise FlowFieldError(
                f"{source}: the header gives the {what} in {', '.join(sorted(found))} but the "
                f"option says {option}"
            )
        return option
    if len({table[h] for h in found}) > 1:
        raise FlowFieldError(f"{source}: mixed {what} units {', '.join(sorted(found))}")
    if not found:
        flag = "--length-unit" if what == "length" else "--velocity-unit"
        raise FlowFieldError(
            f"{source}: the {what} unit is not given; name it in the header (e.g. "
            f"{'x (mm)' if what == 'length' else 'u (m/s)'}) or with {flag} "
            f"({', '.join(table)})"
        )
    return found.pop()


def wall_points(network, spacing: float) -> np.ndarray:
    """Points (K, 2) along every wall (the boundary without the caps), at most spacing apart."""
    segs = network.boundary_segments()
    keep = np.ones(len(segs), dtype=bool)
    for cap in network.caps:
        a, b = np.asarray(cap.a), np.asarray(cap.b)
        e = (b - a) / cap.width
        n = np.array([-e[1], e[0]])
        tol = 1e-9 * cap.width
        off = np.abs((segs - a) @ n).max(axis=1)
        along = (segs - a) @ e
        keep &= ~((off < tol) & (along.min(axis=1) > -tol) & (along.max(axis=1) < cap.width
                                                                  + tol))
    out = []
    for p, q in segs[keep]:
        k = max(1, int(math.ceil(np.hypot(*(q - p)) / spacing)))
        t = np.arange(k + 1) / k  # both ends: the corners with the caps too
        out.append(p + t[:, None] * (q - p))
    return np.concatenate(out) if out else np.zeros((0, 2))


def cap_profiles(network, xy: np.ndarray, uv: np.ndarray, spacing: float):
    """Points along every cap (at most spacing apart) and velocities for them: the profile of
    the points nearest the cap, interpolated across it (the flow runs through the caps)."""
    pts, vals = [], []
    for cap in network.caps:
        a, b = np.asarray(cap.a), np.asarray(cap.b)
        e = (b - a) / cap.width
        depth = (a - xy) @ np.asarray(cap.outward)  # > 0 inside, distance from the cap line
        lateral = (xy - a) @ e
        near = (depth > -1e-12) & (lateral > 0) & (lateral < cap.width)
        if not near.any():
            continue
        band = depth[near].min() + 1.5 * spacing
        row = near & (depth <= band)
        order = np.argsort(lateral[row])
        s_row = np.concatenate([[0.0], lateral[row][order], [cap.width]])
        k = max(2, int(math.ceil(cap.width / spacing)))
        t = np.arange(1, k) / k * cap.width
        pts.append(a + t[:, None] * e)
        vals.append(np.column_stack([
            np.interp(t, s_row, np.concatenate([[0.0], uv[row][order, c], [0.0]]))
            for c in range(2)]))
    if not pts:
        return np.zeros((0, 2)), np.zeros((0, 2))
    return np.concatenate(pts), np.concatenate(vals)


def _extent_hint(xy: np.ndarray, network) -> str:
    """A hint when the points span a region much smaller than the network (a length unit)."""
    if len(xy) < 2:
        return ""
    minx, miny, maxx, maxy = network.polygon.bounds
    span = max(np.ptp(xy[:, 0]), np.ptp(xy[:, 1]))
    size = max(maxx - minx, maxy - miny)
    if span < size / 5:
        return (f"; the points span {span * 1e3:.3g} mm, the network {size * 1e3:.3g} mm "
                "(wrong length unit?)")
    return ""


def resample(raster: Raster, xy: np.ndarray, uv: np.ndarray, source: str) -> tuple[np.ndarray,
                                                                                  dict]:
    """Interpolate point velocities linearly onto the grid nodes inside the vessels."""
    from scipy.interpolate import LinearNDInterpolator
    from scipy.spatial import cKDTree
    from shapely import contains_xy

    net, grid = raster.network, raster.grid
    narrow = net.min_width()
    speed = np.hypot(uv[:, 0], uv[:, 1])
    if speed.max(initial=0.0) > MAX_SPEED_M_PER_S:
        raise FlowFieldError(
            f"{source}: speeds up to {speed.max():.4g} m/s; allowed: at most "
            f"{MAX_SPEED_M_PER_S:g} m/s (are the velocities in mm/s? set the unit in the header "
            "or with --velocity-unit)"
        )
    if speed.max(initial=0.0) < MIN_SPEED_M_PER_S:
        raise FlowFieldError(
            f"{source}: speeds at most {speed.max(initial=0.0):.4g} m/s; allowed: a largest "
            f"speed of at least {MIN_SPEED_M_PER_S:g} m/s (are the velocities in m/s, written "
            "as mm/s? set the unit in the header or with --velocity-unit)"
        )
    near = net.polygon.buffer(WALL_TOLERANCE * narrow)
    ok = contains_xy(near, xy[:, 0], xy[:, 1])
    outside = 1.0 - ok.mean() if len(ok) else 1.0
    if outside > MAX_OUTSIDE_SHARE:
        raise FlowFieldError(
            f"{source}: {int((~ok).sum())} of {len(ok)} points ({100 * outside:.0f}%) lie "
            f"outside network {net.name!r}; allowed: at most {100 * MAX_OUTSIDE_SHARE:.0f}% "
            "(wrong length unit or wrong network?)"
        )
    xy, uv = xy[ok], uv[ok]
    nodes = np.argwhere(raster.inside)  # (K, 2): iy, ix
    pts = np.column_stack([grid.x0 + nodes[:, 1] * grid.spacing,
                           grid.y0 + nodes[:, 0] * grid.spacing])
    gap, _ = cKDTree(xy).query(pts, distance_upper_bound=math.inf)
    worst = int(np.argmax(gap))
    allowed = COVER_FRACTION * narrow
    if len(xy) < 3 or gap[worst] > allowed:
        x, y = pts[worst] * 1e3
        raise FlowFieldError(
            f"{source}: {len(xy)} points inside network {net.name!r} do not cover its vessels: "
            f"the nearest point to ({x:.3g}, {y:.3g}) mm is {gap[worst] * 1e3:.3g} mm away; "
            f"allowed: at most {allowed * 1e3:g} mm (a quarter of the narrowest vessel)"
            + _extent_hint(xy, net)
        )
    # No slip: zero velocity on every wall. The caps carry the profile of the points nearest
    # them (the flow runs through), so that nodes between the last points and a cap are not
    # interpolated towards the zeros at the cap's ends.
    walls = wall_points(net, grid.spacing)
    caps, cap_uv = cap_profiles(net, xy, uv, grid.spacing)
    values = LinearNDInterpolator(np.concatenate([xy, walls, caps]),
                                  np.concatenate([uv, np.zeros_like(walls), cap_uv]))(pts)
    hole = ~np.isfinite(values).all(axis=1)  # outside the points' convex hull: nearest point
    if hole.any():
        _, idx = cKDTree(xy).query(pts[hole])
        values[hole] = uv[idx]
    velocity = np.zeros((*grid.shape, 2))
    velocity[nodes[:, 0], nodes[:, 1]] = values
    info = {"points_used": len(xy), "points_outside": int((~ok).sum()),
            "largest_gap_m": float(gap[worst])}
    return velocity, info
