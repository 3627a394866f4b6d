"""Which points of a CFD table make one 2-D flow field: solution, plane, points in the fluid.

A table may hold several solutions (COMSOL's ``u (m/s) @ t=0.5`` columns: one is chosen, by
name), be 3-D (its points in several planes z = const: one plane is chosen, never flattened),
hold points outside the fluid (NaN rows; ParaView's ``vtkValidPointMask`` 0: dropped, counted),
or be a 1-D profile (a line sample: refused). Lengths here are in the table's own unit.
"""

from __future__ import annotations

import math
import re

import numpy as np

from swarmcli.core.flow.cfd_tables import Table
from swarmcli.errors import FlowFieldError

# Shares of the table's extent in x and y (the larger): z spread below FLAT_SHARE is one plane;
# --plane takes the points within PLANE_TOLERANCE_SHARE of it unless --plane-tolerance says.
FLAT_SHARE = 1e-6
PLANE_TOLERANCE_SHARE = 1e-3
LINE_SHARE = 1e-6  # points whose spread across their main direction is below this: a line


def coordinate_columns(table: Table) -> dict[str, int]:
    """The columns of x, y (and z): the first of each role."""
    found: dict[str, int] = {}
    for i, c in enumerate(table.columns):
        if c.role in ("x", "y", "z") and c.role not in found:
            found[c.role] = i
    head = f"{table.source} line {table.header_line}"
    dimension = table.meta.get("dimension", "").strip()
    along = [c.name for c in table.columns if c.name.lower() in ("distance", "arc_length")]
    if dimension == "1" or (("x" not in found or "y" not in found)
                            and (len(found) == 1 or along)):
        named = along or [table.columns[i].name for i in found.values()]
        why = ("COMSOL Dimension 1" if dimension == "1" else
               f"one coordinate column, {named[0]!r}: a line sample")
        raise FlowFieldError(f"{head}: a 1-D profile ({why}); swarm needs a 2-D field: points "
                             "over the plane of the network (x, y)")
    roles = {c.role for c in table.columns}
    missing = [k for k in ("x", "y", "u", "v") if k not in roles]
    if missing:
        raise FlowFieldError(
            f"{table.source}: no column {', '.join(repr(m) for m in missing)} in the header "
            f"(line {table.header_line}: {table.header_text()}); need x, y, u, v or a CFD "
            "tool's names for them (schemas/flow-field-v1.md)")
    if dimension == "3" and "z" not in found:
        raise FlowFieldError(f"{head}: COMSOL Dimension 3 but no column z in the header "
                             f"({table.header_text()}); allowed: columns x, y, z")
    return found


def velocity_columns(table: Table, solution: str | None) -> tuple[dict[str, int], str | None]:
    """The columns of u, v (and w) of one solution, and its label (COMSOL's @ descriptor)."""
    cols = table.columns
    labels = list(dict.fromkeys(c.solution for c in cols if c.role == "u"))
    listing = ", ".join(label or "(no descriptor)" for label in labels)
    head = f"{table.source} line {table.header_line}"
    if solution is None:
        if len(labels) > 1:
            raise FlowFieldError(
                f"{head}: {len(labels)} solutions in one table ({listing}); allowed: one, "
                f"chosen with --solution (e.g. --solution '{labels[-1]}')")
        chosen = labels[0]
    else:
        matches = [s for s in labels if s is not None and same_solution(s, solution)]
        if not matches:
            held = ("one solution, without an @ descriptor" if labels == [None] else
                    f"{len(labels)} solution{'s' * (len(labels) > 1)}: {listing}")
            raise FlowFieldError(f"{head}: no solution {solution!r}; the table holds {held}")
        chosen = matches[0]
    picked: dict[str, int] = {}
    for role in ("u", "v", "w"):
        for i, c in enumerate(cols):
            if c.role == role and c.solution == chosen:
                picked[role] = i
                break
    if "v" not in picked:
        raise FlowFieldError(f"{head}: no column 'v' for the solution {chosen}; the header: "
                             f"{table.header_text()}")
    return picked, chosen


def same_solution(a: str, b: str) -> bool:
    """Whether two @ descriptors name the same solution: ``t=0.5`` is ``t = 0.50``."""
    def parts(text: str) -> list[str]:
        return re.sub(r"\s*=\s*", "=", text.strip()).replace(",", " ").split()

    pa, pb = parts(a), parts(b)
    if len(pa) != len(pb):
        return False
    for p, q in zip(pa, pb, strict=True):
        kp, _, vp = p.rpartition("=")
        kq, _, vq = q.rpartition("=")
        if kp != kq:
            return False
        try:
            if not math.isclose(float(vp), float(vq), rel_tol=1e-9, abs_tol=1e-300):
                return False
        except ValueError:
            if vp != vq:
                return False
    return True


def inside_fluid(table: Table, cols: dict[str, int]) -> tuple[np.ndarray, int]:
    """Rows inside the fluid (no NaN; vtkValidPointMask 1), and how many are not."""
    n = len(table.lines)
    keep = np.ones(n, dtype=bool)
    mask = next((i for i, c in enumerate(table.columns) if c.role == "mask"), None)
    if mask is not None:
        keep &= table.values[mask] > 0.5
    names = list(cols)
    stack = np.column_stack([table.values[cols[k]] for k in names])
    inf = np.isinf(stack) & keep[:, None]
    if inf.any():
        r, j = np.argwhere(inf)[0]
        raise FlowFieldError(
            f"{table.source}: {int(inf.any(axis=1).sum())} rows hold infinite values, the first "
            f"at line {table.lines[r]} ({names[j]}); allowed: numbers, or NaN for points "
            "outside the fluid")
    keep &= ~np.isnan(stack).any(axis=1)
    if not keep.any():
        raise FlowFieldError(
            f"{table.source}: all {n:,} points lie outside the fluid (NaN"
            f"{' or vtkValidPointMask 0' if mask is not None else ''}); allowed: a table with "
            "points inside the vessels")
    return keep, int(n - keep.sum())


def refuse_line(points: np.ndarray, source: str, where: str) -> None:
    """Refuse points that all lie on one line: a 1-D profile, not a 2-D field."""
    if len(points) < 3:
        return  # too few to tell: resample refuses them as not covering the network
    s = np.linalg.svd(points - points.mean(axis=0), compute_uv=False)
    if s[0] == 0 or s[1] <= LINE_SHARE * s[0]:
        raise FlowFieldError(
            f"{source}: its {len(points):,} points{where} lie on one line (a 1-D profile: a "
            "line sample); swarm needs a 2-D field: points that cover the vessels (a slice, or "
            "the whole 2-D domain)")


def _levels(z: np.ndarray, close: float) -> str:
    levels = np.unique(z)
    levels = levels[np.concatenate([[True], np.diff(levels) > close])]
    if len(levels) <= 6:
        return (f"at {len(levels)} level{'s' * (len(levels) > 1)}: "
                f"{', '.join(f'{v:g}' for v in levels)}")
    return f"over {len(levels):,} levels"


def plane_rows(table: Table, data: dict[str, np.ndarray], keep: np.ndarray,
               plane: float | None, tolerance: float | None, info: dict) -> np.ndarray:
    """The rows of the field of a table with a z column: all of them when they lie in one
    plane z = const, else those of the plane ``plane`` (refused without one)."""
    x, y, z = data["x"], data["y"], data["z"]
    span = max(float(np.ptp(x[keep])), float(np.ptp(y[keep])))
    zk = z[keep]
    zmin, zmax = float(zk.min()), float(zk.max())
    levels = _levels(zk, FLAT_SHARE * span)
    name = table.columns[next(i for i, c in enumerate(table.columns) if c.role == "z")].name
    if plane is None:
        if zmax - zmin <= FLAT_SHARE * span:
            info["plane"] = f"z={zmin:g}"
            return keep  # one plane z = const (a slice, a 2-D case): a 2-D field as it is
        why = ("COMSOL Dimension 3" if table.meta.get("dimension", "").strip() == "3" else
               f"column {name!r} varies")
        middle = np.unique(zk)[np.argmin(np.abs(np.unique(zk) - (zmin + zmax) / 2))]
        raise FlowFieldError(
            f"{table.source}: a 3-D table ({why}; z from {zmin:g} to {zmax:g} {levels}); "
            "swarm's flow field is 2-D and a 3-D table is never flattened: choose a plane with "
            f"--plane z=VALUE, in the table's length unit (e.g. --plane z={middle:g})")
    tol = tolerance if tolerance is not None else PLANE_TOLERANCE_SHARE * span
    near = keep & (np.abs(z - plane) <= tol)
    if not near.any():
        raise FlowFieldError(
            f"{table.source}: no points within {tol:g} of the plane z={plane:g} (the table's "
            f"length unit); its z runs from {zmin:g} to {zmax:g} {levels}; allowed: a plane "
            "through its points, or a wider --plane-tolerance")
    # Of points that share x and y (a slab holding several levels), the nearest the plane.
    rows = np.flatnonzero(near)
    rows = rows[np.argsort(np.abs(z[rows] - plane), kind="stable")]
    _, first = np.unique(np.column_stack([x[rows], y[rows]]), axis=0, return_index=True)
    chosen = np.zeros_like(keep)
    chosen[rows[first]] = True
    info.update(plane=f"z={plane:g}", plane_tolerance=tol,
                points_off_plane=int(keep.sum() - chosen.sum()))
    return chosen
