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
- within 1.5 widths of a junction node (and wherever strips overlap or leave a gap), psi is
  the harmonic function (Laplace's equation, solved on the grid) that takes those wall values
  and joins the vessels' psi around it.

Away from junctions this is exactly Poiseuille; near them, streamlines turn from the parent into
every branch in proportion to its flux. It is a kinematic stand-in, not a solution of the
Stokes equations (the FEM solve is); junction zones carry potential flow (no no-slip there).
"""

from __future__ import annotations

import math

import numpy as np
from scipy import sparse
from scipy.sparse.linalg import spsolve

from swarmcli.core.grid import Raster
from swarmcli.errors import FlowFieldError

ZONE = 1.5  # junction zones reach this many (widest incident) widths from the junction node


def tree_vessels(raster: Raster, inlet_speed: float) -> list[dict]:
    """Every vessel oriented downstream, with its flux (m^2/s) and right-wall stream value."""
    net = raster.network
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
    zone = _junction_zones(raster, vessels, cover)
    if zone.any():
        walls = _wall_values(raster, vessels, frames)
        known = np.where(raster.inside, psi, walls)
        solved = _harmonic(known, zone)
        zone_velocity = _curl(solved, grid.spacing)
        velocity[zone] = zone_velocity[zone]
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


def _junction_zones(raster: Raster, vessels: list, cover: np.ndarray) -> np.ndarray:
    """Inside nodes near a junction node or a bend (where strips overlap or leave gaps)."""
    grid = raster.grid
    xs, ys = np.meshgrid(grid.xs(), grid.ys())
    zone = raster.inside & (cover != 1)  # overlaps, and mitre fills that no strip covers
    degree: dict[tuple, list[float]] = {}
    for v in vessels:
        for key in ("a", "b"):
            degree.setdefault(tuple(v[key]), []).append(v["width"])
    for node, widths in degree.items():
        if len(widths) > 1:
            zone |= raster.inside & (np.hypot(xs - node[0], ys - node[1]) < ZONE * max(widths))
    return zone


def _wall_values(raster: Raster, vessels: list, frames: list) -> np.ndarray:
    """Stream function at every outside node: its value at the nearest point of the wall."""
    grid = raster.grid
    xs, ys = np.meshgrid(grid.xs(), grid.ys())
    out = ~raster.inside
    fx = xs[out] - raster.sdf[out] * raster.normal[out][:, 0]  # foot on the nearest wall
    fy = ys[out] - raster.sdf[out] * raster.normal[out][:, 1]
    best = np.full(fx.shape, np.inf)
    value = np.zeros(fx.shape)
    for v, (e, n, length) in zip(vessels, frames, strict=True):
        a, w = v["a"], v["width"]
        along = (fx - a[0]) * e[0] + (fy - a[1]) * e[1]
        s = ((fx - a[0]) * n[0] + (fy - a[1]) * n[1]) / w + 0.5
        # How far the foot lies from this strip (0: on its side or its end).
        miss = (np.maximum(0, np.maximum(-along, along - length))
                + w * np.maximum(0, np.maximum(-s, s - 1)))
        sc = np.clip(s, 0, 1)
        better = miss < best
        best = np.where(better, miss, best)
        value = np.where(better, v["psi_right"] + v["flux"] * (3 * sc ** 2 - 2 * sc ** 3), value)
    walls = np.full(grid.shape, np.nan)
    walls[out] = value
    return walls


def _harmonic(known: np.ndarray, zone: np.ndarray) -> np.ndarray:
    """Solve Laplace's equation for the zone nodes, the other nodes held at known values."""
    ny, nx = known.shape
    idx = -np.ones(known.shape, dtype=np.int64)
    iy, ix = np.nonzero(zone)
    idx[iy, ix] = np.arange(len(iy))
    rows, cols, vals = [np.arange(len(iy))], [np.arange(len(iy))], [np.full(len(iy), 4.0)]
    rhs = np.zeros(len(iy))
    for dy, dx in ((1, 0), (-1, 0), (0, 1), (0, -1)):
        jy, jx = np.clip(iy + dy, 0, ny - 1), np.clip(ix + dx, 0, nx - 1)
        inner = idx[jy, jx] >= 0
        rows.append(np.nonzero(inner)[0])
        cols.append(idx[jy, jx][inner])
        vals.append(np.full(int(inner.sum()), -1.0))
        rhs[~inner] += np.nan_to_num(known[jy, jx][~inner])
    matrix = sparse.csr_matrix((np.concatenate(vals), (np.concatenate(rows),
                                                       np.concatenate(cols))),
                               shape=(len(iy), len(iy)))
    solved = known.copy()
    solved[iy, ix] = spsolve(matrix, rhs)
    return solved


def _curl(psi: np.ndarray, h: float) -> np.ndarray:
    """(d psi / dy, -d psi / dx) by central differences."""
    vel = np.zeros((*psi.shape, 2))
    p = np.nan_to_num(psi)
    vel[1:-1, :, 0] = (p[2:, :] - p[:-2, :]) / (2 * h)
    vel[:, 1:-1, 1] = -(p[:, 2:] - p[:, :-2]) / (2 * h)
    return vel
