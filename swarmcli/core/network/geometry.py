"""Geometry of a vessel network: the region as convex pieces and a polygon, its end caps.

Each vessel is a strip of its width around its centre-line segment, with flat ends (a tapering
vessel, with a width at each end, is a trapezoid: its sides run straight from one end's width to
the other's, so that a chain of tapering vessels has walls without steps). The region is the
union of the strips, with mitred joins: where two vessels meet at an outer corner (more
than 180 degrees between them on that side) the gap is filled up to the mitre point, or
bevelled where the mitre would reach beyond MITRE_LIMIT half-widths; where vessels of
different widths meet, a ramp fills the ledge the wider one's corner would make (``_ramps``).
All lengths in metres.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import shapely
from shapely.affinity import translate
from shapely.geometry import LineString, Polygon

from swarmcli.errors import NetworkError

MITRE_LIMIT = 4.0
# The longest minor step the engine allows, as a fraction of the narrowest vessel's width.
MAX_STEP_FRACTION = 0.25
# The resolution a network asks of the simulation grid (grid.raster checks it, network.info
# reports it): the default node spacing (m), and the fewest cells across the narrowest vessel.
DEFAULT_SPACING_M = 20e-6
MIN_CELLS_ACROSS = 5
INLET_LABEL = "inlet"
WEDGE_TIP_AREA = 2.0
HOLE_AREA_M2 = 1e-18  # 1 um^2: holes in the region smaller than this are rounding, not walls


@dataclass(frozen=True)
class Cap:
    """A flat end cap (inlet or outlet): segment a-b (m) and the unit normal pointing out."""

    label: str
    node: str
    a: tuple[float, float]
    b: tuple[float, float]
    outward: tuple[float, float]
    width: float


def direction(p, q) -> np.ndarray:
    d = np.subtract(q, p)
    return d / np.hypot(*d)


def convex_pieces(nodes: dict, vessels: tuple,
                  end_widths: tuple[tuple[float, float], ...] = ()) -> np.ndarray:
    """Convex pieces of the region (P, 4, 2), counter-clockwise: one rectangle (a trapezoid
    for a tapering vessel: ``end_widths``, its widths at its from and to nodes) per vessel
    (rows 0..V-1, in vessel order), then the mitre or bevel fills at outer corners and the
    ramps where vessels of different widths meet."""
    return region_pieces(nodes, vessels, end_widths)[0]


def region_pieces(nodes: dict, vessels: tuple,
                  end_widths: tuple[tuple[float, float], ...] = ()) -> tuple[np.ndarray, int]:
    """``convex_pieces`` and how many of them are ramps (0 where every node joins vessels of
    one width)."""
    quads = []
    n_ramps = 0
    incident: dict[str, list[tuple[float, np.ndarray, float, float]]] = {n: [] for n in nodes}
    for k, (a, b, w) in enumerate(vessels):
        w_a, w_b = end_widths[k] if end_widths else (w, w)
        pa, pb = np.asarray(nodes[a]), np.asarray(nodes[b])
        u = direction(pa, pb)
        normal = np.array([-u[1], u[0]])
        na, nb = normal * (w_a / 2), normal * (w_b / 2)
        quads.append([pa - na, pb - nb, pb + nb, pa + na])
        length = math.dist(pa, pb)
        incident[a].append((math.atan2(u[1], u[0]), u, w_a / 2, length))
        incident[b].append((math.atan2(-u[1], -u[0]), -u, w_b / 2, length))
    for name, around in incident.items():
        if len(around) < 2:
            continue
        around.sort(key=lambda item: item[0])
        c = np.asarray(nodes[name])
        for k, (ang_i, u_i, h_i, len_i) in enumerate(around):
            ang_j, u_j, h_j, len_j = around[(k + 1) % len(around)]
            outer = (ang_j - ang_i) % (2 * math.pi) > math.pi + 1e-9
            a_pt = c + h_i * np.array([-u_i[1], u_i[0]])  # strip i's corner facing the gap
            b_pt = c + h_j * np.array([u_j[1], -u_j[0]])  # strip j's corner facing the gap
            ramps = _ramps(c, a_pt, b_pt, u_i, h_i, len_i, u_j, h_j, len_j)
            if ramps:
                quads += ramps
                n_ramps += len(ramps)
                if outer:  # the wedge between the two flat ends, as a bevel
                    quads.append([c, a_pt, b_pt, b_pt])
                continue
            if not outer:
                continue  # the strips' edges meet at an inner corner: the union is mitred already
            m = _intersect(a_pt, u_i, b_pt, u_j)
            if m is None or np.hypot(*(m - c)) > MITRE_LIMIT * max(h_i, h_j):
                quads.append([c, a_pt, b_pt, b_pt])  # bevel
                continue
            # Each mitre triangle reaches a little way along its strip's side (a_pt lies between
            # m and the moved corner), so that it overlaps the strip instead of merely touching
            # it along an edge, where rounding could leave a hairline gap in the union.
            reach_i = a_pt + min(0.05 * h_i, 0.5 * len_i) * u_i
            reach_j = b_pt + min(0.05 * h_j, 0.5 * len_j) * u_j
            quads.append([c, reach_i, m, m])
            quads.append([c, m, reach_j, reach_j])
    return np.array([_ccw(np.array(q)) for q in quads], dtype=np.float64), n_ramps


# Where vessels of different widths meet at a node, the wider one's corner stands out past the
# narrower one's wall: a ledge facing along the vessel, in which chains pressed on that wall are
# held. A ramp fills it: a triangle from that corner to the narrower wall RAMP_LENGTH times as
# far along it as the corner stands out (a slope of about 1 in 6), at most half that vessel's
# length. Corners that stand out by less than RAMP_MIN of the narrower half-width (rounding, or
# vessels of one width meeting at a straight angle) get none.
RAMP_LENGTH = 6.0
RAMP_MIN = 1e-4
RAMP_DEPTH = 0.05


def _ramps(c: np.ndarray, a_pt: np.ndarray, b_pt: np.ndarray, u_i: np.ndarray, h_i: float,
           len_i: float, u_j: np.ndarray, h_j: float, len_j: float) -> list[list[np.ndarray]]:
    """The ramps between strip i and strip j at node c (j next counter-clockwise from i; u:
    each strip's direction away from c, h: its half-width there; a_pt, b_pt: their corners
    facing each other).

    A ramp is the triangle from the corner that stands out to the other strip's wall, a short
    way inside that strip (RAMP_DEPTH of the step), and back to the other strip's corner, moved
    as far into both strips: its only sides on the region's boundary are the ramp itself and the
    corner, which it shares with its strip exactly. None of its sides runs along a strip's
    side, where the union, in floating point, could leave zero-width spikes (the mesher fails
    on them)."""
    out = []
    for corner, u_c, other, u, h, length in ((a_pt, u_i, b_pt, u_j, h_j, len_j),
                                             (b_pt, u_j, a_pt, u_i, h_i, len_i)):
        side = (other - c) / h  # the outward unit normal of the other strip's wall
        stands_out = float((corner - c) @ side) - h
        if stands_out > RAMP_MIN * h:
            along = min(RAMP_LENGTH * stands_out, 0.5 * length)
            depth = RAMP_DEPTH * stands_out
            foot = other + along * u - depth * side
            out.append([corner, foot, other - depth * side + depth * u_c, corner])
    return out


def _intersect(p: np.ndarray, u: np.ndarray, q: np.ndarray, v: np.ndarray) -> np.ndarray | None:
    det = u[0] * (-v[1]) - u[1] * (-v[0])
    if abs(det) < 1e-12:
        return None
    rhs = q - p
    t = (rhs[0] * (-v[1]) - rhs[1] * (-v[0])) / det
    return p + t * u


def _ccw(quad: np.ndarray) -> np.ndarray:
    x, y = quad[:, 0], quad[:, 1]
    area2 = np.sum(x * np.roll(y, -1) - np.roll(x, -1) * y)
    return quad if area2 >= 0 else quad[::-1].copy()


def region_polygon(pieces: np.ndarray) -> Polygon:
    """The union of the pieces as one polygon; NetworkError if it falls apart."""
    polys = [Polygon(p) for p in pieces]
    region = shapely.union_all(polys)
    if region.geom_type != "Polygon":
        # Pieces that only touch (bevels) can leave hairline gaps in floating point: snap.
        region = shapely.union_all(polys, grid_size=1e-12)
    if region.geom_type != "Polygon" or not region.is_valid:
        raise NetworkError("the vessels do not form one connected region")
    if any(Polygon(r).area <= HOLE_AREA_M2 for r in region.interiors):
        # the union of pieces that meet at a node can leave a hole of no area (1e-30 mm^2,
        # rounding), which is no wall and on which the mesher fails: it is not kept
        region = Polygon(region.exterior,
                         [r for r in region.interiors if Polygon(r).area > HOLE_AREA_M2])
    return region


def end_cap(label: str, node: str, nodes: dict, vessels: tuple,
            end_widths: tuple[tuple[float, float], ...] = (), vessel: int | None = None) -> Cap:
    """The flat end of the one vessel that ends at node (as wide as the vessel there).
    ``vessel``: that vessel's index where the caller knows it (``end_caps``), else found."""
    if vessel is None:
        vessel = next(k for k, v in enumerate(vessels) if node in v[:2])
    k, (a, b, w) = vessel, vessels[vessel]
    if end_widths:
        w = end_widths[k][0] if node == a else end_widths[k][1]
    other = b if node == a else a
    u = direction(nodes[other], nodes[node])  # pointing out of the network
    n = np.array([-u[1], u[0]]) * (w / 2)
    p = np.asarray(nodes[node])
    return Cap(label, node, tuple(p - n), tuple(p + n), tuple(u), w)


def end_caps(ends: tuple[tuple[str, str], ...], nodes: dict, vessels: tuple,
             end_widths: tuple[tuple[float, float], ...] = ()) -> tuple[Cap, ...]:
    """``end_cap`` of each (label, node), each node's first vessel looked up once."""
    first: dict[str, int] = {}
    for k, (a, b, _) in enumerate(vessels):
        first.setdefault(a, k)
        first.setdefault(b, k)
    return tuple(end_cap(label, node, nodes, vessels, end_widths, first[node])
                 for label, node in ends)


def cap_extension(cap: Cap, depth: float) -> Polygon:
    """The strip beyond a cap, ``depth`` deep: where a particle that crosses the cap lands."""
    a, b, u = np.asarray(cap.a), np.asarray(cap.b), np.asarray(cap.outward)
    return Polygon([a, b, b + depth * u, a + depth * u])


CAP_TOLERANCE = 1e-9  # m: a cap within this of the wall lies on it; caps this close touch


class CapChecks:
    """The checks of end caps against the region, each looking only at the region's parts
    near the cap (spatial indices of the boundary's segments and of the pieces), so that a
    network of many caps is checked in near-linear time. Each check gives what the whole
    region gives: a cap's segment is on the wall where the boundary within tolerance covers
    it; the strip beyond a cap meets the region where it meets one of the pieces, whose union
    is the region."""

    def __init__(self, caps: tuple[Cap, ...], polygon: Polygon, pieces: np.ndarray,
                 vessels: tuple):
        self.caps, self.vessels = caps, vessels
        self.label_of = {c.node: c.label for c in caps}
        rings = (polygon.exterior, *polygon.interiors)
        coords = [np.asarray(r.coords) for r in rings]
        self.edges = shapely.linestrings(np.concatenate(
            [np.stack([c[:-1], c[1:]], axis=1) for c in coords]))
        self.edge_tree = shapely.STRtree(self.edges)
        self.pieces = shapely.polygons(np.asarray(pieces))
        self.piece_tree = shapely.STRtree(self.pieces)
        self.rect_tree = shapely.STRtree(self.pieces[:len(vessels)])
        self.extensions = [cap_extension(c, c.width / 2) for c in caps]

    def problem(self, k: int) -> str | None:
        """What is wrong with cap k on its own (None: it is sound)."""
        cap, tol = self.caps[k], CAP_TOLERANCE
        seg = LineString([cap.a, cap.b])
        near = self.edges[np.sort(self.edge_tree.query(seg, predicate="dwithin",
                                                       distance=2 * tol))]
        uncovered = (seg.difference(shapely.multilinestrings(near).buffer(tol)).length
                     if len(near) else seg.length)
        if uncovered > tol:
            for i in np.sort(self.rect_tree.query(seg)):
                a, b, _ = self.vessels[i]
                if cap.node not in (a, b) and seg.intersection(self.pieces[i]).length > tol:
                    others = [self.label_of[e] for e in (a, b) if e in self.label_of]
                    merge = f"; it merges {cap.label!r} with {others[0]!r}" if others else ""
                    return (f"end cap of {cap.label!r} is not on the wall: vessel {a}-{b} "
                            f"overlaps it{merge}")
            return f"end cap of {cap.label!r} is not on the vessel wall"
        ext = self.extensions[k]
        beyond = translate(ext, *(np.asarray(cap.outward) * 10 * tol))
        touching = self.pieces[np.sort(self.piece_tree.query(beyond))]
        if len(touching) and \
                beyond.intersection(shapely.union_all(touching)).area > 1e-9 * ext.area:
            return (f"end cap of {cap.label!r} is blocked: another vessel lies within half a "
                    "width beyond it")
        return None

    def merging(self, among: list[int]) -> list[tuple[int, int]]:
        """The pairs (i, j), i < j, of the caps ``among`` whose strips beyond them touch, in
        order."""
        tol = CAP_TOLERANCE
        exts = [self.extensions[k] for k in among]
        left, right = shapely.STRtree(exts).query(exts, predicate="dwithin", distance=2 * tol)
        pairs = sorted((among[i], among[j]) for i, j in zip(left, right, strict=True) if i < j)
        return [(i, j) for i, j in pairs
                if self.extensions[i].distance(self.extensions[j]) <= tol]

    def merge_message(self, i: int, j: int) -> str:
        return (f"{self.caps[i].label!r} and {self.caps[j].label!r} merge: their end caps "
                "touch or overlap")


def check_caps(caps: tuple[Cap, ...], polygon: Polygon, pieces: np.ndarray,
               vessels: tuple) -> None:
    """Every cap lies on the wall, nothing lies just beyond it, and no two caps touch: the
    first problem (caps in order, then pairs) as a NetworkError."""
    checks = CapChecks(caps, polygon, pieces, vessels)
    for k in range(len(caps)):
        if (message := checks.problem(k)) is not None:
            raise NetworkError(message)
    pairs = checks.merging(list(range(len(caps))))
    if pairs:
        raise NetworkError(checks.merge_message(*pairs[0]))


def thin_walls(polygon: Polygon, thickness: float) -> list[tuple[float, float]]:
    """Places (m) where the outside of the region is thinner than ``thickness``: walls that one
    step of that length could cross from one vessel into another.

    The outside is opened morphologically (eroded, then dilated, by thickness / 2); what the
    opening removes is thinner than the thickness. The tip of every sharp outer corner (a
    bifurcation's crotch) is removed too, but only over an area of order thickness^2; a wall
    between two vessels loses a band all along itself, so only parts larger than
    WEDGE_TIP_AREA * thickness^2 count.
    """
    if thickness <= 0:
        return []
    minx, miny, maxx, maxy = polygon.bounds
    pad = 4 * thickness
    outside = shapely.box(minx - pad, miny - pad, maxx + pad, maxy + pad).difference(polygon)
    opened = outside.buffer(-thickness / 2, join_style="mitre").buffer(
        thickness / 2, join_style="mitre")
    thin = outside.difference(opened.buffer(thickness * 1e-6))
    parts = getattr(thin, "geoms", [thin])
    return [tuple(p.representative_point().coords[0]) for p in parts
            if p.area > WEDGE_TIP_AREA * thickness ** 2]
