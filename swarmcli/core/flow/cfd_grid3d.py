"""A 3-D flow field from a CFD table (issue 33): a table's points (x, y, z) and velocities
(u, v, w), never flattened, on a regular grid over a 3-D network's lumen.

``parse_table_3d`` reads a table in any dialect ``cfd_tables`` knows (COMSOL's ``% x y z u v
w`` text export, ParaView's CSV, OpenFOAM's sets, Fluent's ASCII), with the units, solutions
and validity masks of the 2-D reader (``imported.parse_table``), and refuses a table without
z or w, or whose points lie in one plane or on one line. ``grid_field`` puts the points on a
regular grid: a table that is a regular lattice (COMSOL's Grid 3D data set, ParaView's
Resample To Image) is that grid, reshaped exactly; scattered points (a mesh's nodes) are
interpolated linearly (scipy's LinearNDInterpolator over their Delaunay tetrahedra), with the
lumen's wall as points of zero velocity (no slip). Either way the nodes outside the lumen are
zero. NaN is what the tools write outside the fluid: a NaN point inside the lumen (deeper than
``NAN_DEPTH_SHARE`` of the radius) is refused, as is a table that leaves part of the lumen
farther than ``COVER_SHARE`` of the narrowest radius from its nearest point. SI units.
"""

from __future__ import annotations

import hashlib
import math
from dataclasses import dataclass, field

import numpy as np

from swarmcli.core.flow.cfd_field import coordinate_columns, velocity_columns
from swarmcli.core.flow.cfd_tables import read_text_table
from swarmcli.core.flow.imported import (
    LENGTH_UNITS,
    MAX_OUTSIDE_SHARE,
    MAX_SPEED_M_PER_S,
    MIN_SPEED_M_PER_S,
    SI_DIALECTS,
    VELOCITY_UNITS,
    _unit,
)
from swarmcli.core.grid.tubes import capsules, contains, discs, distances, in_network
from swarmcli.core.kernels.tube_tables import SEG_RADIUS, Capsules, Discs, FlowGrid
from swarmcli.core.network.tubes import TubeNetwork
from swarmcli.errors import FlowFieldError

MODEL = "cfd-table-3d"  # a 3-D session's flow model when a table gives it (log-v4.md)
NODES_PER_RADIUS = 8  # a scattered table's grid: this many nodes across the narrowest radius
MAX_NODES = 4_000_000  # ... coarser where the network's box would need more (96 MB)
NAN_DEPTH_SHARE = 0.05  # NaN deeper in the lumen than this share of its radius: refused
COVER_SHARE = 0.5  # every point of the lumen needs a table point within this share of r_min
WALL_SHARE = 0.02  # points this share of the radius outside a wall still count as inside
FLAT_SHARE = 1e-6  # points whose spread across a plane is below this share: one plane
LATTICE_TOLERANCE = 1e-6  # a lattice's levels lie within this share of its extent of even


@dataclass(frozen=True)
class Points3D:
    """A table's points (m) and velocities (m/s, NaN outside the fluid), with their lines."""

    xyz: np.ndarray  # (K, 3)
    uvw: np.ndarray  # (K, 3)
    lines: np.ndarray  # (K,) int
    info: dict = field(default_factory=dict)


@dataclass(frozen=True)
class TableField3D:
    """A CFD table's field on a regular grid over a 3-D network: what engine.tubes.TubeTrial
    moves chains with in place of the Poiseuille tubes (tube_grid.advance_tubes_grid)."""

    grid: FlowGrid
    inlet_speed_m_per_s: float  # at the inlet disc's centre, two nodes in
    max_speed_m_per_s: float  # the grid's largest
    info: dict
    model: str = MODEL


def parse_table_3d(text: str, source: str, length_unit: str | None = None,
                   velocity_unit: str | None = None, solution: str | None = None) -> Points3D:
    """The points and velocities of a 3-D table (a CFD tool's export, any dialect), in SI."""
    table = read_text_table(text, source)
    coords = coordinate_columns(table)
    head = f"line {table.header_line}: {table.header_text()}"
    if "z" not in coords:
        raise FlowFieldError(f"{source}: no column z in the header ({head}); a 3-D network "
                             "needs a 3-D table: columns x, y, z and u, v, w (or a CFD tool's "
                             "names for them)")
    velocity, label = velocity_columns(table, solution)
    if "w" not in velocity:
        raise FlowFieldError(f"{source}: no column w in the header ({head}); a 3-D network "
                             "needs all three velocity components u, v, w")
    xyz = np.column_stack([table.values[coords[k]] for k in "xyz"])
    uvw = np.column_stack([table.values[velocity[k]] for k in "uvw"])
    bad = ~np.isfinite(xyz)
    if bad.any():
        r, k = np.argwhere(bad)[0]
        raise FlowFieldError(f"{source} line {table.lines[r]}: {'xyz'[k]} = {xyz[r, k]}; "
                             "allowed: a number (NaN only in velocities, outside the fluid)")
    if np.isinf(uvw).any():
        r, k = np.argwhere(np.isinf(uvw))[0]
        raise FlowFieldError(f"{source} line {table.lines[r]}: {'uvw'[k]} = {uvw[r, k]}; "
                             "allowed: a number, or NaN for points outside the fluid")
    mask = next((i for i, c in enumerate(table.columns) if c.role == "mask"), None)
    if mask is not None:
        uvw[table.values[mask] <= 0.5] = np.nan  # ParaView's vtkValidPointMask 0: no fluid
    _refuse_flat(xyz, source)
    lengths = [table.columns[i].unit for i in coords.values()] + [table.meta.get("length unit")]
    default = table.dialect in SI_DIALECTS
    speeds = [table.columns[i].unit for i in velocity.values()]
    # swarm steer has no unit options: the header is where a table without units gets them
    for what, given, header, units, x, pv in (
            ("length", length_unit, lengths, LENGTH_UNITS, "x (mm)", '"Points:0 (m)"'),
            ("velocity", velocity_unit, speeds, VELOCITY_UNITS, "u (m/s)", '"U:0 (m/s)"')):
        if not default and given is None and not any(header):
            raise FlowFieldError(
                f"{source}: the {what} unit is not given; name it in the header, e.g. "
                f"{pv if table.dialect == 'paraview' else x} (units: {', '.join(units)})")
    lu = _unit(table, "length", LENGTH_UNITS, length_unit, lengths, "m" if default else None)
    vu = _unit(table, "velocity", VELOCITY_UNITS, velocity_unit, speeds,
               "m/s" if default else None)
    info: dict = {"dialect": table.dialect, "points": len(xyz), "length_unit": lu,
                  "velocity_unit": vu,
                  "points_outside_fluid": int((~np.isfinite(uvw).all(axis=1)).sum())}
    if label is not None:
        info["solution"] = label
    return Points3D(xyz * LENGTH_UNITS[lu], uvw * VELOCITY_UNITS[vu], table.lines, info)


def _refuse_flat(xyz: np.ndarray, source: str) -> None:
    if len(xyz) < 4:
        raise FlowFieldError(f"{source}: {len(xyz)} point{'s' * (len(xyz) != 1)}; a 3-D "
                             "field needs points that fill the vessels")
    s = np.linalg.svd(xyz - xyz.mean(axis=0), compute_uv=False)
    if s[0] == 0 or s[2] <= FLAT_SHARE * s[0]:
        what = "on one line (a line sample)" if s[1] <= FLAT_SHARE * s[0] else "in one plane"
        raise FlowFieldError(f"{source}: its {len(xyz):,} points lie {what}; a 3-D network "
                             "needs a 3-D table: points that fill its vessels (for a plane of "
                             "a 2-D network: swarm flow import --plane)")


def grid_field(network: TubeNetwork, points: Points3D, source: str, sha256: str = "",
               spacing_m: float | None = None) -> TableField3D:
    """The table's field on a regular grid over the network's lumen (see the module)."""
    xyz, uvw = points.xyz, points.uvw
    caps, ends = capsules(network), discs(network)
    r_min = float(caps.rows[:, SEG_RADIUS].min())
    finite = np.isfinite(uvw).all(axis=1)
    if not finite.any():
        raise FlowFieldError(f"{source}: all {len(xyz):,} points lie outside the fluid (NaN); "
                             "allowed: a table with points inside the vessels")
    speed = np.linalg.norm(uvw[finite], axis=1).max()
    if not MIN_SPEED_M_PER_S <= speed <= MAX_SPEED_M_PER_S:
        raise FlowFieldError(
            f"{source}: speeds up to {speed:.4g} m/s; allowed: a largest speed from "
            f"{MIN_SPEED_M_PER_S:g} to {MAX_SPEED_M_PER_S:g} m/s (the velocity unit? name it "
            "in the header, e.g. u (m/s))")
    near = contains(xyz[finite], _scaled(caps, 1.0 + WALL_SHARE))
    outside = 1.0 - near.mean()
    if outside > MAX_OUTSIDE_SHARE:
        raise FlowFieldError(
            f"{source}: {int((~near).sum()):,} of {int(finite.sum()):,} points "
            f"({100 * outside:.0f}%) lie outside network {network.name!r}; allowed: at most "
            f"{100 * MAX_OUTSIDE_SHARE:.0f}% (wrong length unit or wrong network?)")
    holes = np.flatnonzero(~finite)
    if holes.size:
        inner = Discs(ends.centre - (NAN_DEPTH_SHARE * ends.radius)[:, None] * ends.outward,
                      ends.outward, ends.radius, ends.status)  # short of the discs, too
        deep = holes[in_network(xyz[holes], _scaled(caps, 1.0 - NAN_DEPTH_SHARE), inner)]
        if deep.size:
            r = deep[0]
            x, y, z = xyz[r] * 1e3
            raise FlowFieldError(
                f"{source} line {points.lines[r]}: NaN velocity at ({x:.4g}, {y:.4g}, {z:.4g}) "
                f"mm, inside the lumen of network {network.name!r} ({deep.size:,} such points); "
                "allowed: numbers inside the vessels (NaN only outside the fluid)")
    lattice = _lattice(xyz)
    used = xyz[finite] if lattice is not None else xyz[finite][near]
    from scipy.spatial import cKDTree

    tree = cKDTree(used)  # the points' tree, for the gap and the interpolation's holes
    gap = _largest_gap(tree, network.bounds_m(), caps, ends, r_min, source, network.name)
    if lattice is not None:
        origin, steps, shape, flat = lattice
        velocity = np.full((int(np.prod(shape)), 3), np.nan)
        velocity[flat] = uvw
        velocity = velocity.reshape(*shape, 3)
    else:
        box = np.asarray(network.bounds_m(), dtype=np.float64)
        h = spacing_m or r_min / NODES_PER_RADIUS
        span = box[:, 1] - box[:, 0] + 2 * h
        h = max(h, float(np.prod(span) / MAX_NODES) ** (1 / 3))
        shape = tuple(int(math.ceil(s / h)) + 1 for s in span[::-1])  # (nz, ny, nx)
        origin, steps = box[:, 0] - h, np.full(3, h)
    carry = lumen_nodes(origin, steps, shape, caps, ends, 2.0 * float(steps.max()))
    if lattice is not None:
        inside = lumen_nodes(origin, steps, shape, caps, ends)  # a scattered table needs none
        # NaN beyond an end disc (the tool's geometry stops there): the nearest node's
        # velocity; NaN in the lumen (within NAN_DEPTH_SHARE of a wall): zero, as outside
        known = np.isfinite(velocity).all(axis=-1)
        fill = carry & ~inside & ~known
        if fill.any() and (known & carry).any():
            src = np.argwhere(known & carry)
            _, j = cKDTree(src).query(np.argwhere(fill))
            velocity[fill] = velocity[tuple(src[j].T)]
    else:
        velocity = np.zeros((*shape, 3))
        nodes = origin + np.argwhere(carry)[:, ::-1] * steps
        velocity[carry] = _interpolate(tree, uvw[finite][near], nodes, caps,
                                       wall_points(caps, h), disc_points(ends, h, 2.0 * h),
                                       2.0 * h)
    velocity[~carry] = 0.0
    velocity[~np.isfinite(velocity)] = 0.0
    grid = FlowGrid(float(origin[0]), float(origin[1]), float(origin[2]),
                    1.0 / float(steps[0]), 1.0 / float(steps[1]), 1.0 / float(steps[2]),
                    int(shape[2]), int(shape[1]), int(shape[0]), np.ascontiguousarray(velocity))
    grid.velocity.setflags(write=False)
    inlet = _inlet_speed(grid, ends, float(steps.max()))
    top = float(np.linalg.norm(velocity, axis=-1).max())
    info = {**points.info, "kind": "CFD table, 3-D", "source": source, "sha256": sha256,
            "key": f"{MODEL}-{sha256[:32]}" if sha256 else MODEL,
            "regular": lattice is not None, "grid_nodes": [shape[2], shape[1], shape[0]],
            "spacing_m": [float(s) for s in steps], "points_used": int(len(used)),
            "points_outside": int((~near).sum()), "largest_gap_m": gap,
            "max_speed_m_per_s": top, "inlet_speed_m_per_s": inlet,
            "grid_sha256": hashlib.sha256(grid.velocity.tobytes()).hexdigest()[:32]}
    return TableField3D(grid, inlet, top, info)


def _scaled(caps: Capsules, factor: float) -> Capsules:
    rows = caps.rows.copy()
    rows[:, SEG_RADIUS] *= factor
    return Capsules(rows, caps.vessel)


def _lattice(xyz: np.ndarray):
    """(origin, steps, (nz, ny, nx), flat index of each row) when the points are a full
    regular lattice, one row per node; else None."""
    levels = [np.unique(xyz[:, k]) for k in range(3)]
    counts = [len(v) for v in levels]
    if min(counts) < 2 or math.prod(counts) != len(xyz):
        return None
    origin = np.array([v[0] for v in levels])
    steps = np.array([(v[-1] - v[0]) / (len(v) - 1) for v in levels])
    for v, o, s in zip(levels, origin, steps, strict=True):
        if np.abs(v - (o + s * np.arange(len(v)))).max() > LATTICE_TOLERANCE * (v[-1] - v[0]):
            return None
    idx = np.rint((xyz - origin) / steps).astype(np.int64)
    nx, ny, nz = counts
    flat = (idx[:, 2] * ny + idx[:, 1]) * nx + idx[:, 0]
    if len(np.unique(flat)) != len(flat):
        return None
    return origin, steps, (nz, ny, nx), flat


def lumen_nodes(origin: np.ndarray, steps: np.ndarray, shape: tuple[int, ...], caps: Capsules,
                ends: Discs, through_m: float = 0.0) -> np.ndarray:
    """(nz, ny, nx) bool: the grid's nodes in the lumen, not beyond an end disc; with
    ``through_m`` > 0, also those within that distance beyond a disc, in its cylinder (the
    flow runs on through the inlet and the outlets: a chain's last cell before an outlet
    must not read zeros beyond it). Each capsule's box is tested alone: a network's box is
    mostly outside its lumen."""
    rows = caps.rows
    if through_m > 0.0:
        extra = np.zeros((len(ends.centre), rows.shape[1]))
        extra[:, 0:3] = ends.centre
        extra[:, 3:6] = ends.outward
        extra[:, 6] = through_m
        extra[:, SEG_RADIUS] = ends.radius
        rows = np.concatenate([rows, extra])
    mask = np.zeros(shape, dtype=bool)
    size = np.array(shape[::-1])
    for row in rows:
        a = row[0:3]
        b = a + row[3:6] * row[6]
        r = row[SEG_RADIUS]
        lo = np.clip(np.ceil((np.minimum(a, b) - r - origin) / steps), 0, size).astype(int)
        hi = np.clip(np.floor((np.maximum(a, b) + r - origin) / steps) + 1, 0, size).astype(int)
        if (hi <= lo).any():
            continue
        axes = [origin[k] + np.arange(lo[k], hi[k]) * steps[k] for k in range(3)]
        gz, gy, gx = np.meshgrid(axes[2], axes[1], axes[0], indexing="ij")
        pts = np.column_stack([gx.ravel(), gy.ravel(), gz.ravel()])
        d, _ = distances(pts, Capsules(row[None, :], caps.vessel[:1]))
        sub = mask[lo[2]:hi[2], lo[1]:hi[1], lo[0]:hi[0]]
        sub |= (d[:, 0] <= r).reshape(sub.shape)
    if through_m > 0.0:
        return mask
    idx = np.argwhere(mask)
    keep = in_network(origin + idx[:, ::-1] * steps, caps, ends)
    mask[tuple(idx[~keep].T)] = False
    return mask


def wall_points(caps: Capsules, spacing: float) -> np.ndarray:
    """Points (K, 3) on the lumen's wall at most about ``spacing`` apart: each capsule's
    cylinder, less what lies inside another capsule."""
    out = []
    for row in caps.rows:
        a, u, length, r = row[0:3], row[3:6], row[6], row[SEG_RADIUS]
        helper = np.array([0.0, 0.0, 1.0]) if abs(u[2]) < 0.9 else np.array([1.0, 0.0, 0.0])
        e1 = np.cross(u, helper)
        e1 /= np.linalg.norm(e1)
        e2 = np.cross(u, e1)
        t = np.linspace(0.0, length, max(2, int(math.ceil(length / spacing)) + 1))
        th = np.linspace(0.0, 2 * math.pi, max(8, int(math.ceil(2 * math.pi * r / spacing))),
                         endpoint=False)
        ring = r * (np.cos(th)[:, None] * e1 + np.sin(th)[:, None] * e2)
        out.append((a + t[:, None, None] * u + ring[None]).reshape(-1, 3))
    pts = np.concatenate(out) if out else np.zeros((0, 3))
    d, _ = distances(pts, caps) if len(pts) else (np.zeros((0, 0)), None)
    return pts[(d >= caps.rows[:, SEG_RADIUS] * (1.0 - 1e-6)).all(axis=1)]


def disc_points(ends: Discs, spacing: float, beyond: float) -> np.ndarray:
    """Points (K, 3) across every end disc and ``beyond`` past it, at most ``spacing``
    apart, short of its rim (the wall's points are there)."""
    out = []
    for c, u, r in zip(ends.centre, ends.outward, ends.radius, strict=True):
        helper = np.array([0.0, 0.0, 1.0]) if abs(u[2]) < 0.9 else np.array([1.0, 0.0, 0.0])
        e1 = np.cross(u, helper)
        e1 /= np.linalg.norm(e1)
        e2 = np.cross(u, e1)
        k = np.arange(-math.floor(r / spacing), math.floor(r / spacing) + 1) * spacing
        a, b = (m.ravel() for m in np.meshgrid(k, k))
        keep = np.hypot(a, b) < r * (1.0 - 1e-3)
        face = c + a[keep, None] * e1 + b[keep, None] * e2
        out += [face, face + beyond * u]
    return np.concatenate(out) if out else np.zeros((0, 3))


def _interpolate(tree, uvw: np.ndarray, nodes: np.ndarray, caps: Capsules,
                 walls: np.ndarray, ends: np.ndarray, reach: float) -> np.ndarray:
    """Linear interpolation of scattered points at the nodes, with zero at the walls (no
    slip) and, across and beyond the end discs (``ends``), the nearest point's velocity (the
    flow runs through them: the hull's faces there are not walls).

    One capsule at a time, over the points within ``reach`` beyond its radius: the
    tetrahedra of a whole tree span the space between its branches, where finding a node's
    tetrahedron takes a long walk (seconds per ten thousand nodes). A node that no capsule's
    tetrahedra hold (beyond an end disc, outside a hull) takes its nearest point's velocity.
    ``tree``: the points' cKDTree (its ``data`` the points).
    """
    from swarmcli.core.flow.interp import linear_at

    xyz = tree.data
    _, j = tree.query(ends)
    known = np.concatenate([xyz, walls, ends])
    values = np.concatenate([uvw, np.zeros_like(walls), uvw[j]])
    out = np.full((len(nodes), 3), np.nan)
    for s in range(len(caps.rows)):
        one = Capsules(caps.rows[s:s + 1], caps.vessel[s:s + 1])
        r = caps.rows[s, SEG_RADIUS]
        todo = np.flatnonzero(np.isnan(out[:, 0]))
        mine = todo[distances(nodes[todo], one)[0][:, 0] <= r]
        near = distances(known, one)[0][:, 0] <= r + reach
        if mine.size == 0 or near.sum() < 4:
            continue
        out[mine] = linear_at(known[near], values[near], nodes[mine])
    hole = ~np.isfinite(out).all(axis=1)
    if hole.any():
        _, idx = tree.query(nodes[hole])
        out[hole] = uvw[idx]
    return out


def _largest_gap(tree, box: np.ndarray, caps: Capsules, ends: Discs,
                 r_min: float, source: str, name: str) -> float:
    """The largest distance from a point of the lumen (probes r_min / 3 apart over the
    network's box, (3, 2) m) to the nearest table point with a velocity; refused above
    COVER_SHARE * r_min (``tree``: the points' cKDTree)."""
    h = r_min / 3.0
    shape = tuple(int(math.ceil((box[k, 1] - box[k, 0]) / h)) + 1 for k in (2, 1, 0))
    probe = lumen_nodes(box[:, 0], np.full(3, h), shape, caps, ends)
    pts = box[:, 0] + np.argwhere(probe)[:, ::-1] * h
    gap, _ = tree.query(pts)
    worst = int(np.argmax(gap))
    allowed = COVER_SHARE * r_min
    if gap[worst] > allowed:
        x, y, z = pts[worst] * 1e3
        raise FlowFieldError(
            f"{source}: its points do not cover the lumen of network {name!r}: the nearest "
            f"to ({x:.3g}, {y:.3g}, {z:.3g}) mm is {gap[worst] * 1e3:.3g} mm away; allowed: "
            f"at most {allowed * 1e3:g} mm (half the narrowest radius)")
    return float(gap[worst])


def _inlet_speed(grid: FlowGrid, ends: Discs, h: float) -> float:
    """The speed at the inlet disc's centre, two grid spacings into the network."""
    from swarmcli.core.kernels.tube_grid import grid_flow_points

    point = (ends.centre[0] - 2.0 * h * ends.outward[0]).reshape(1, 3)
    out = np.zeros((1, 3))
    grid_flow_points(point, out, grid)
    return float(np.linalg.norm(out[0]))
