"""Maps the autopilots steer by: geodesic distance to the goal outlet and the route's vessels.

Built once per network raster and goal (cached), from what the operator sees: the vessel
geometry and the goal, never the flow field. ``GoalMap`` holds, per grid node inside the
vessels, the geodesic distance (m) to the goal outlet's cap (Dijkstra on the grid with 16
neighbours: 8 plus the knight moves, so distances are within ~3% of the Euclidean path
length), the unit direction down that distance, and which vessel of the network holds the node.
Lookups for particle positions are nearest-node gathers: cheap for 1e5 chains.
"""

from __future__ import annotations

import math
from collections import OrderedDict
from dataclasses import dataclass

import numpy as np

from swarmcli.core.grid.raster import Raster
from swarmcli.core.network.route import Route, route_to

# (di, dj) steps of the graph: 8 neighbours and 8 knight moves, half of each (undirected).
_STEPS = ((0, 1), (1, 0), (1, 1), (1, -1), (1, 2), (2, 1), (1, -2), (2, -1))
_CACHE: OrderedDict[tuple, GoalMap] = OrderedDict()
CACHE_SIZE = 4  # a map of tree5 at 20 um holds ~30 MB


@dataclass(frozen=True, eq=False)
class GoalMap:
    """Geodesic distance to the goal and vessel labels on a raster's grid (read-only arrays)."""

    raster: Raster
    goal: str
    route: Route
    distance: np.ndarray  # (ny, nx) m to the goal cap along the vessels; inf outside / unreached
    direction: np.ndarray  # (ny, nx, 2) unit vector down the distance; 0 far outside
    vessel: np.ndarray  # (ny, nx) int16: index in network.vessels of the nearest vessel
    along: np.ndarray  # (ny, nx) m: arc length of the node's projection on that vessel (from its
    #                    'from' node)

    def nodes_of(self, positions: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(iy, ix) of the grid node nearest each position (N, 2), clipped to the grid."""
        g = self.raster.grid
        inv = 1.0 / g.spacing
        ix = np.rint((positions[:, 0] - g.x0) * inv).astype(np.intp)
        iy = np.rint((positions[:, 1] - g.y0) * inv).astype(np.intp)
        # np.clip's result, by its two ufuncs: np.clip's Python wrapper cost more than the
        # work at a few hundred chains (the simulated operator calls this several times a look)
        np.minimum(np.maximum(ix, 0, out=ix), g.nx - 1, out=ix)
        np.minimum(np.maximum(iy, 0, out=iy), g.ny - 1, out=iy)
        return iy, ix

    def directions_at(self, positions: np.ndarray) -> np.ndarray:
        """(N, 2) unit directions down the distance map at the positions' nearest nodes."""
        iy, ix = self.nodes_of(positions)
        return self.direction[iy, ix]


def goal_map(raster: Raster, goal: str) -> GoalMap:
    """The GoalMap of a raster and goal, built on first use and then cached."""
    g = raster.grid
    key = (raster.network.content_hash, g, goal)
    hit = _CACHE.get(key)
    if hit is not None:
        _CACHE.move_to_end(key)
        return hit
    built = build_goal_map(raster, goal)
    _CACHE[key] = built
    while len(_CACHE) > CACHE_SIZE:
        _CACHE.popitem(last=False)
    return built


def build_goal_map(raster: Raster, goal: str) -> GoalMap:
    network = raster.network
    network.check_goal(goal)
    cap = network.caps[1 + network.outlets.index(goal)]
    dist = geodesic_distance(raster, np.asarray(cap.a), np.asarray(cap.b))
    direction = spread_outward(descent_directions(dist, raster.grid.spacing), raster.inside)
    vessel, along = vessel_labels(raster)
    for a in (dist, direction, vessel, along):
        a.setflags(write=False)
    return GoalMap(raster, goal, route_to(network, goal), dist, direction, vessel, along)


def geodesic_distance(raster: Raster, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Distance (m) along the vessels from every inside node to the segment a-b (a cap)."""
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import dijkstra

    inside = raster.inside
    ny, nx = inside.shape
    h = raster.grid.spacing
    index = np.full(inside.shape, -1, dtype=np.int64)
    n = int(inside.sum())
    index[inside] = np.arange(n)
    rows, cols, weights = [], [], []
    for di, dj in _STEPS:
        lo, hi = max(0, -dj), max(0, dj)  # every step has di >= 0
        src = index[:ny - di, lo:nx - hi]
        dst = index[di:, hi:nx - lo]
        ok = (src >= 0) & (dst >= 0)
        rows.append(src[ok])
        cols.append(dst[ok])
        weights.append(np.full(int(ok.sum()), h * math.hypot(di, dj)))
    # A virtual node n joins every inside node within 1.5 cells of the cap at its distance.
    xs = raster.grid.x0 + h * np.arange(nx)
    ys = raster.grid.y0 + h * np.arange(ny)
    px, py = np.meshgrid(xs, ys)
    near = inside & (_segment_distance(px, py, a, b) <= 1.5 * h)
    d0 = _segment_distance(px[near], py[near], a, b)
    rows.append(np.full(int(near.sum()), n))
    cols.append(index[near])
    weights.append(d0 + 1e-12 * h)  # csgraph drops explicit zeros
    graph = coo_matrix((np.concatenate(weights), (np.concatenate(rows), np.concatenate(cols))),
                       shape=(n + 1, n + 1)).tocsr()
    found = dijkstra(graph, directed=False, indices=n)
    out = np.full(inside.shape, np.inf)
    out[inside] = found[:n]
    return out


def _segment_distance(px, py, a: np.ndarray, b: np.ndarray):
    e = b - a
    t = np.clip(((px - a[0]) * e[0] + (py - a[1]) * e[1]) / float(e @ e), 0.0, 1.0)
    return np.hypot(px - a[0] - t * e[0], py - a[1] - t * e[1])


def descent_directions(dist: np.ndarray, h: float) -> np.ndarray:
    """Unit vectors down a distance field: central differences, one-sided next to the walls."""
    ok = np.isfinite(dist)
    out = np.zeros((*dist.shape, 2))
    for axis, comp in ((1, 0), (0, 1)):
        fwd = np.roll(dist, -1, axis=axis)
        bwd = np.roll(dist, 1, axis=axis)
        fwd_ok = np.roll(ok, -1, axis=axis)
        bwd_ok = np.roll(ok, 1, axis=axis)
        edge: list[slice | int] = [slice(None)] * 2
        edge[axis] = -1
        fwd_ok[tuple(edge)] = False
        edge[axis] = 0
        bwd_ok[tuple(edge)] = False
        both = fwd_ok & bwd_ok
        with np.errstate(invalid="ignore"):
            grad = np.where(both, (fwd - bwd) / (2 * h),
                            np.where(fwd_ok, (fwd - dist) / h,
                                     np.where(bwd_ok, (dist - bwd) / h, 0.0)))
        out[..., comp] = np.where(ok, -grad, 0.0)
    size = np.hypot(out[..., 0], out[..., 1])
    with np.errstate(invalid="ignore", divide="ignore"):
        out /= np.where(size > 0, size, 1.0)[..., None]
    return out


def spread_outward(field: np.ndarray, inside: np.ndarray, rings: int = 2) -> np.ndarray:
    """Copy a node field from inside nodes to the outside nodes up to ``rings`` nodes away
    (the nearest node of a chain at a wall may lie just outside)."""
    out = field.copy()
    known = inside.copy()
    for _ in range(rings):
        for axis, shift in ((0, 1), (0, -1), (1, 1), (1, -1)):
            src_known = np.roll(known, shift, axis=axis)
            take = src_known & ~known
            out[take] = np.roll(out, shift, axis=axis)[take]
            known = known | take
    return out


def vessel_labels(raster: Raster) -> tuple[np.ndarray, np.ndarray]:
    """Per node: the vessel whose centre-line segment is nearest, and the arc length of the
    node's projection on it from the vessel's first node."""
    network = raster.network
    g = raster.grid
    px, py = np.meshgrid(g.xs(), g.ys())
    best = np.full(px.shape, np.inf)
    label = np.full(px.shape, -1, dtype=np.int16)
    along = np.zeros(px.shape)
    for k, (na, nb, _) in enumerate(network.vessels):
        a, b = np.asarray(network.nodes[na]), np.asarray(network.nodes[nb])
        e = b - a
        length = float(np.hypot(*e))
        t = np.clip(((px - a[0]) * e[0] + (py - a[1]) * e[1]) / length ** 2, 0.0, 1.0)
        d = np.hypot(px - a[0] - t * e[0], py - a[1] - t * e[1])
        closer = d < best
        best[closer] = d[closer]
        label[closer] = k
        along[closer] = t[closer] * length
    return label, along
