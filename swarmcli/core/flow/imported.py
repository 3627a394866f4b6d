"""Flow fields from point tables: one 2-D field of a CFD export, resampled onto a network's grid.

``parse_table`` reads a table in any dialect ``cfd_tables`` knows (COMSOL, ParaView, OpenFOAM,
Fluent, plain x, y, u, v) and takes one 2-D field from it: the solution that ``solution`` names
when the table holds several (COMSOL's ``@ t=0.5`` columns), the points of the plane
``z = plane`` of a 3-D table (never flattened: a 3-D table without a plane is refused), without
the points outside the fluid (NaN rows, ParaView's ``vtkValidPointMask`` 0), counted; lengths
and velocities in the units of the header, of the tool (OpenFOAM and Fluent write SI) or of the
options, which must agree with the header's. A 1-D profile (a line sample) is refused.
``resample`` checks that the points belong to the network and cover it, and interpolates them
linearly onto the nodes of the raster grid inside the vessels, with the walls as points of zero
velocity (no slip).
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np

from swarmcli.core.flow.cfd_field import (
    coordinate_columns,
    inside_fluid,
    plane_rows,
    refuse_line,
    velocity_columns,
)
from swarmcli.core.flow.cfd_tables import Table, read_text_table
from swarmcli.core.grid.raster import Raster
from swarmcli.errors import FlowFieldError

LENGTH_UNITS = {"m": 1.0, "cm": 1e-2, "mm": 1e-3, "um": 1e-6, "µm": 1e-6}
VELOCITY_UNITS = {"m/s": 1.0, "cm/s": 1e-2, "mm/s": 1e-3, "um/s": 1e-6, "µm/s": 1e-6}
SI_DIALECTS = ("openfoam", "fluent")  # tools that always write metres and m/s
MAX_SPEED_M_PER_S = 0.2  # the largest inlet speed a trial allows (flow option)
# The slowest largest speed a table may have: 50 times below the paper's slowest flow (0.005
# m/s). Slower tables are mostly m/s written as mm/s.
MIN_SPEED_M_PER_S = 1e-4
MAX_OUTSIDE_SHARE = 0.5  # more points outside the network than this: wrong units or network
COVER_FRACTION = 0.25  # every node inside needs a point within this share of the narrowest vessel
WALL_TOLERANCE = 0.01  # points this share of the narrowest vessel outside a wall still count
W_SHARE = 0.05  # |w| above this share of the largest in-plane speed: a warning


def parse_table(text: str, source: str, length_unit: str | None = None,
                velocity_unit: str | None = None, solution: str | None = None,
                plane: float | None = None, plane_tolerance: float | None = None,
                warn: Callable[[str], None] | None = None) -> tuple[np.ndarray, np.ndarray, dict]:
    """Points (K, 2) m and velocities (K, 2) m/s of one 2-D field of a table, and what was
    taken: dialect, units, solution, plane, counts. ``plane`` (z) and ``plane_tolerance`` are
    in the table's length unit."""
    table = read_text_table(text, source)
    coords = coordinate_columns(table)
    velocity, label = velocity_columns(table, solution)
    cols = {**coords, **velocity}
    data = {k: table.values[i] for k, i in cols.items()}
    keep, outside_fluid = inside_fluid(table, cols)
    info: dict = {"dialect": table.dialect, "points": len(table.lines),
                  "points_outside_fluid": outside_fluid}
    if label is not None:
        info["solution"] = label
    x, y = data["x"], data["y"]
    refuse_line(np.column_stack([data[k] for k in coords])[keep], source, "")
    if "z" in coords:
        keep = plane_rows(table, data, keep, plane, plane_tolerance, info)
        if "plane" in info:
            refuse_line(np.column_stack([x, y])[keep], source, f" in the plane {info['plane']}")
        if "w" in data:
            speed = float(np.hypot(data["u"][keep], data["v"][keep]).max())
            share = float(np.abs(data["w"][keep]).max()) / speed if speed > 0 else 0.0
            info["w_share"] = share
            if share > W_SHARE and warn is not None:
                warn(f"{source}: w reaches {100 * share:.3g}% of the largest in-plane speed in "
                     f"the plane {info.get('plane', '')}; the 2-D field leaves w out (w is 0 in "
                     "a plane of symmetry, such as the centre plane of a channel)")
    elif plane is not None:
        raise FlowFieldError(
            f"{source}: --plane z={plane:g} takes a plane of a 3-D table; this one is 2-D (no z "
            f"column in line {table.header_line}: {table.header_text()}); leave out --plane")
    lengths = [table.columns[i].unit for i in coords.values()] + [table.meta.get("length unit")]
    default = table.dialect in SI_DIALECTS
    lu = _unit(table, "length", LENGTH_UNITS, length_unit, lengths, "m" if default else None)
    vu = _unit(table, "velocity", VELOCITY_UNITS, velocity_unit,
               [table.columns[i].unit for i in velocity.values()], "m/s" if default else None)
    xy = np.column_stack([x[keep], y[keep]]) * LENGTH_UNITS[lu]
    uv = np.column_stack([data["u"][keep], data["v"][keep]]) * VELOCITY_UNITS[vu]
    info.update(length_unit=lu, velocity_unit=vu)
    return xy, uv, info


def _unit(table: Table, what: str, units: dict, option: str | None, header: list,
          default: str | None) -> str:
    source = table.source
    found = {h.replace("μ", "µ") for h in header if h}
    for h in found:
        if h not in units:
            raise FlowFieldError(
                f"{source}: {what} unit {h!r} is not known; allowed: {', '.join(units)}"
            )
    if option is not None:
        if option not in units:
            raise FlowFieldError(
                f"{what} unit {option!r} is not known; allowed: {', '.join(units)}"
            )
        if found and {units[h] for h in found} != {units[option]}:
            raise FlowFieldError(
                f"{source}: the header gives the {what} in {', '.join(sorted(found))} but the "
                f"option says {option}"
            )
        return option
    if len({units[h] for h in found}) > 1:
        raise FlowFieldError(f"{source}: mixed {what} units {', '.join(sorted(found))}")
    if not found:
        if default is not None:
            return default
        flag = "--length-unit" if what == "length" else "--velocity-unit"
        if table.dialect == "paraview":
            raise FlowFieldError(
                f"{source}: the {what} unit is not given (ParaView's CSV names no units); give "
                f"it with {flag} ({', '.join(units)}), and the other with --"
                f"{'velocity' if what == 'length' else 'length'}-unit (OpenFOAM data: m, m/s)")
        raise FlowFieldError(
            f"{source}: the {what} unit is not given; name it in the header (e.g. "
            f"{'x (mm)' if what == 'length' else 'u (m/s)'}) or with {flag} "
            f"({', '.join(units)})"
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
    from scipy.spatial import cKDTree
    from shapely import contains_xy

    from swarmcli.core.flow.interp import linear_at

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
    values = linear_at(np.concatenate([xy, walls, caps]),
                       np.concatenate([uv, np.zeros_like(walls), cap_uv]), pts)
    hole = ~np.isfinite(values).all(axis=1)  # outside the points' convex hull: nearest point
    if hole.any():
        _, idx = cKDTree(xy).query(pts[hole])
        values[hole] = uv[idx]
    velocity = np.zeros((*grid.shape, 2))
    velocity[nodes[:, 0], nodes[:, 1]] = values
    info = {"points_used": len(xy), "points_outside": int((~ok).sum()),
            "largest_gap_m": float(gap[worst])}
    return velocity, info
