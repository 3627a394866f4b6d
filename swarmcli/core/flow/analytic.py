"""The analytic ``poiseuille`` flow of a tree of vessels, built from a stream function.

Each vessel carries the plane Poiseuille profile of a straight channel. The flux entering a
junction is shared equally by the branches below it that lead to an outlet (none for branches
that lead nowhere). To make the branches join without sources or sinks, the field is built from
a stream function psi, u = d psi / dy, v = -d psi / dx, which makes it divergence-free:

- in vessel v, with lateral coordinate s from its right wall (0) to its left wall (1), looking
  downstream, psi_v = psi_right + Q_v (3 s^2 - 2 s^3): the parabolic profile of flux Q_v, no
  slip at both walls;
- the walls take the stream values that the fluxes imply (the right wall of a junction's
  rightmost branch continues its parent's right wall, each further branch's right wall lies
  its right neighbour's flux higher), so the vessels' psi agree on every wall they share;
- within 1.5 widths of a junction node (and wherever strips overlap or leave a gap), psi
  solves the biharmonic equation on the grid, the stream-function form of Stokes flow, with
  those wall values and no slip, joining the vessels' profiles smoothly around it.

Away from junctions this is exactly Poiseuille; near them, streamlines turn from the parent into
every branch in proportion to its flux. It is a stand-in until the FEM solve of the
Navier-Stokes equations: Stokes flow at the junctions, no inertia.
"""

from __future__ import annotations

import math

import numpy as np
from scipy import sparse
from scipy.sparse.linalg import spsolve

from swarmcli.core.grid.raster import Raster
from swarmcli.errors import FlowFieldError

ZONE = 1.5  # junction zones reach this many (widest incident) widths from the junction node
MAX_ZONE_NODES = 400_000  # grid nodes the junction solve may take (memory, time)


def tree_vessels(raster: Raster, inlet_speed: float) -> list[dict]:
    """Every vessel oriented downstream, with its flux (m^2/s) and right-wall stream value."""
    net = raster.network
    if net.tapers:
        raise FlowFieldError(
            f"the poiseuille flow model needs vessels of one width each, and network "
            f"{net.name!r} has tapering ones; use --flow-model navier-stokes or stokes"
        )
    adjacent: dict[str, list[tuple[str, float]]] = {n: [] for n in net.nodes}
    for a, b, w in net.vessels:
        adjacent[a].append((b, w))
        adjacent[b].append((a, w))
    if len(net.vessels) != len(net.nodes) - sum(1 for n in adjacent if not adjacent[n]) - 1:
        raise FlowFieldError(
            f"the poiseuille flow model needs a tree, and network {net.name!r} has a loop; "
            "use --flow-model uniform or zero"
        )
    parent: dict[str, str | None] = {net.inlet: None}
    order = [net.inlet]  # breadth first: every node after its parent
    for node in order:
        for m, _ in adjacent[node]:
            if m not in parent:
                parent[m] = node
                order.append(m)
    outlets = set(net.outlets)
    leads_out: dict[str, bool] = {}
    for node in reversed(order):  # children before parents
        leads_out[node] = node in outlets or any(
            leads_out[m] for m, _ in adjacent[node] if parent.get(m) == node)
    width_in = adjacent[net.inlet][0][1]
    flux = {net.inlet: 2.0 / 3.0 * inlet_speed * width_in}
    right = {net.inlet: 0.0}  # stream value on the right wall of the vessel ending at the node
    arriving = {net.inlet: None}  # direction of the vessel that ends at the node
    vessels = []
    for node in order:
        p = np.asarray(net.nodes[node])
        below = [(m, w) for m, w in adjacent[node] if parent.get(m) == node]
        d_in = arriving[node]
        if d_in is None:
            d_in = np.subtract(net.nodes[below[0][0]], p)
        # Right to left looking downstream: by angle from the arriving direction.
        below.sort(key=lambda mw: _turn(d_in, np.subtract(net.nodes[mw[0]], p)))
        n_open = sum(leads_out[m] for m, _ in below)
        psi = right[node]
        for m, w in below:
            q = flux[node] / n_open if leads_out[m] else 0.0
            flux[m], right[m] = q, psi
            arriving[m] = np.subtract(net.nodes[m], p)
            vessels.append(dict(a=p, b=np.asarray(net.nodes[m]), width=w, flux=q, psi_right=psi,
                                a_joins=len(adjacent[node]) > 1, b_joins=len(adjacent[m]) > 1))
            psi += q
    return vessels


def _turn(d_in, d_out) -> float:
    """Signed angle from d_in to d_out in (-pi, pi]: negative turns right."""
    return math.atan2(d_in[0] * d_out[1] - d_in[1] * d_out[0], d_in[0] * d_out[0]
                      + d_in[1] * d_out[1])


def poiseuille_velocity(raster: Raster, inlet_speed: float) -> np.ndarray:
    """The (ny, nx, 2) velocity of the analytic tree flow, zero outside the vessels."""
    grid = raster.grid
    vessels = tree_vessels(raster, inlet_speed)
    psi = np.full(grid.shape, np.nan)  # stream function where one vessel alone decides it
    velocity = np.zeros((*grid.shape, 2))
    cover = np.zeros(grid.shape, dtype=np.int32)
    frames = [_frame(v) for v in vessels]
    for v, (e, n, length) in zip(vessels, frames, strict=True):
        blk, along, s = _local(grid, v, e, n, length, 0.0)
        sel = (along >= 0) & (along <= length) & (s >= 0) & (s <= 1) & raster.inside[blk]
        cover[blk] += sel
        psi[blk] = np.where(sel, v["psi_right"] + v["flux"] * (3 * s ** 2 - 2 * s ** 3),
                            psi[blk])
        speed = v["flux"] * 6 * s * (1 - s) / v["width"]
        velocity[blk] = np.where(sel[..., None], speed[..., None] * e, velocity[blk])
    xs, ys = np.meshgrid(grid.xs(), grid.ys())
    zone = _junction_zones(raster, vessels, cover, xs, ys)
    if zone.any():
        if zone.sum() > MAX_ZONE_NODES:
            raise FlowFieldError(
                f"the junctions of network {raster.network.name!r} cover {int(zone.sum())} grid "
                f"nodes; the poiseuille flow model solves for at most {MAX_ZONE_NODES}: use a "
                "coarser --grid-spacing"
            )
        known = np.where(raster.inside, psi, _ghost_values(raster, vessels, frames, xs, ys))
        solved = _biharmonic(known, zone)
        velocity[zone] = _curl(solved, grid.spacing)[zone]
    velocity[~raster.inside] = 0.0
    return velocity


def _frame(v: dict):
    length = float(np.hypot(*(v["b"] - v["a"])))
    e = (v["b"] - v["a"]) / length
    return e, np.array([-e[1], e[0]]), length  # n: left normal, looking downstream


def _local(grid, v, e, n, length, pad):
    """The block of the grid around vessel v, and its along / lateral (0..1) coordinates."""
    a, w, h = v["a"], v["width"], grid.spacing
    ends = np.array([a - n * w / 2, a + n * w / 2, v["b"] - n * w / 2, v["b"] + n * w / 2])
    i0 = max(0, int((ends[:, 0].min() - pad - grid.x0) / h) - 1)
    i1 = min(grid.nx, int((ends[:, 0].max() + pad - grid.x0) / h) + 2)
    j0 = max(0, int((ends[:, 1].min() - pad - grid.y0) / h) - 1)
    j1 = min(grid.ny, int((ends[:, 1].max() + pad - grid.y0) / h) + 2)
    px, py = np.meshgrid(grid.xs()[i0:i1], grid.ys()[j0:j1])
    along = (px - a[0]) * e[0] + (py - a[1]) * e[1]
    s = ((px - a[0]) * n[0] + (py - a[1]) * n[1]) / w + 0.5
    return (slice(j0, j1), slice(i0, i1)), along, s


def _junction_zones(raster: Raster, vessels: list, cover: np.ndarray, xs: np.ndarray,
                    ys: np.ndarray) -> np.ndarray:
    """Inside nodes near a junction node or a bend (where strips overlap or leave gaps)."""
    zone = raster.inside & (cover != 1)  # overlaps, and mitre fills that no strip covers
    degree: dict[tuple, list[float]] = {}
    for v in vessels:
        for key in ("a", "b"):
            degree.setdefault(tuple(v[key]), []).append(v["width"])
    for node, widths in degree.items():
        if len(widths) > 1:
            zone |= raster.inside & (np.hypot(xs - node[0], ys - node[1]) < ZONE * max(widths))
    return zone


def _segment_values(raster: Raster, vessels: list, frames: list) -> np.ndarray:
    """The stream value of every wall segment (NaN for caps).

    A wall is a streamline: its value is constant between two caps. Segments on a vessel's side
    take that side's value; the others (end faces, mitre and bevel edges) take the value of the
    wall they continue, found by walking along the boundary.
    """
    segs, on_cap = raster.segments, raster.seg_on_cap
    value = np.full(len(segs), np.nan)
    mid = segs.mean(axis=1)
    for v, (e, n, length) in zip(vessels, frames, strict=True):
        along = (mid - v["a"]) @ e
        s = (mid - v["a"]) @ n / v["width"] + 0.5
        on = (along >= -1e-9) & (along <= length + 1e-9) & (on_cap == 0)
        value[on & (np.abs(s) < 1e-6)] = v["psi_right"]
        value[on & (np.abs(s - 1) < 1e-6)] = v["psi_right"] + v["flux"]
    ends: dict[tuple, list[int]] = {}
    for k, (p, q) in enumerate(np.round(segs / 1e-12).astype(np.int64)):
        if not on_cap[k]:
            ends.setdefault(tuple(p), []).append(k)
            ends.setdefault(tuple(q), []).append(k)
    todo = [k for k in range(len(segs)) if np.isfinite(value[k])]
    while todo:
        k = todo.pop()
        for end in np.round(segs[k] / 1e-12).astype(np.int64):
            for m in ends.get(tuple(end), ()):
                if np.isnan(value[m]):
                    value[m] = value[k]
                    todo.append(m)
    return value


def _ghost_values(raster: Raster, vessels: list, frames: list, xs: np.ndarray,
                  ys: np.ndarray) -> np.ndarray:
    """Stream function at the outside nodes near the boundary: the value of the nearest wall
    (walls are streamlines, and holding the outside at that value makes the solved flow stick
    to them), or beyond a cap the profile of the vessel it ends."""
    grid = raster.grid
    ghost = np.full(grid.shape, np.nan)
    near = ~raster.inside & (raster.nearest_segment >= 0)
    ghost[near] = _segment_values(raster, vessels, frames)[raster.nearest_segment[near]]
    ends = {tuple(np.round(v[key] / 1e-12)): (v, f) for v, f in zip(vessels, frames, strict=True)
            for key in ("a", "b")}
    mid = raster.segments.mean(axis=1)
    for cap in raster.network.caps:
        v, (_, n, _) = ends[tuple(np.round(np.asarray(raster.network.nodes[cap.node]) / 1e-12))]
        a, b = np.asarray(cap.a), np.asarray(cap.b)
        rel = mid - a
        across = rel[:, 0] * (b - a)[1] - rel[:, 1] * (b - a)[0]
        on_this = (raster.seg_on_cap == 1) & (np.abs(across) < 1e-18)
        beyond = near & np.isin(raster.nearest_segment, np.flatnonzero(on_this))
        s = np.clip(((xs - v["a"][0]) * n[0] + (ys - v["a"][1]) * n[1]) / v["width"] + 0.5, 0, 1)
        ghost[beyond] = (v["psi_right"] + v["flux"] * (3 * s ** 2 - 2 * s ** 3))[beyond]
    return ghost


def _biharmonic(known: np.ndarray, zone: np.ndarray) -> np.ndarray:
    """Solve the biharmonic equation (Stokes flow's stream function) on the zone nodes, with
    the nodes around them held at their known values.

    The discrete operator is the square of the five-point Laplacian. Holding two rings of
    nodes around the zone (the vessels' Poiseuille stream function inside, the walls' values
    outside) matches both the value and the slope of psi there, so the velocity joins the
    parabolic profiles smoothly and vanishes on the walls (no slip).
    """
    ny, nx = known.shape
    flat_zone = np.flatnonzero(zone)
    ring = zone.copy()
    ring[1:, :] |= zone[:-1, :]
    ring[:-1, :] |= zone[1:, :]
    ring[:, 1:] |= zone[:, :-1]
    ring[:, :-1] |= zone[:, 1:]
    rows_at = np.flatnonzero(ring)
    iy, ix = np.divmod(rows_at, nx)
    r, c, val = [rows_at], [rows_at], [np.full(len(rows_at), -4.0)]
    for dy, dx in ((1, 0), (-1, 0), (0, 1), (0, -1)):
        ok = (iy + dy >= 0) & (iy + dy < ny) & (ix + dx >= 0) & (ix + dx < nx)
        r.append(rows_at[ok])
        c.append((iy[ok] + dy) * nx + ix[ok] + dx)
        val.append(np.ones(int(ok.sum())))
    lap = sparse.csr_matrix((np.concatenate(val), (np.concatenate(r), np.concatenate(c))),
                            shape=(ny * nx, ny * nx))
    rows = (lap[flat_zone] @ lap).tocsc()
    unknown = np.zeros(ny * nx, dtype=bool)
    unknown[flat_zone] = True
    held = np.flatnonzero(~unknown & (np.diff(rows.indptr) > 0))
    values = known.reshape(-1)[held]
    if not np.isfinite(values).all():
        raise FlowFieldError("the junction flow lacks wall values near a junction")
    rhs = -(rows[:, held] @ values)
    solved = known.copy().reshape(-1)
    solved[flat_zone] = spsolve(rows[:, flat_zone].tocsc(), rhs)
    return solved.reshape(known.shape)


def _curl(psi: np.ndarray, h: float) -> np.ndarray:
    """(d psi / dy, -d psi / dx) by central differences."""
    vel = np.zeros((*psi.shape, 2))
    p = np.nan_to_num(psi)
    vel[1:-1, :, 0] = (p[2:, :] - p[:-2, :]) / (2 * h)
    vel[:, 1:-1, 1] = -(p[:, 2:] - p[:, :-2]) / (2 * h)
    return vel
