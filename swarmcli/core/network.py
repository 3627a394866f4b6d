"""Vessel networks: read and validate a network file, build the vessel region and its end caps.

A network file (``schemas/network-v1.md``) names centre-line nodes in mm and vessels as node pairs
with a width. The vessel region is the union of the vessels drawn as strips with flat ends, with
mitred joins where two vessels meet at an outer corner. Everything here is in metres.

The region is also kept as a list of convex pieces (each strip, each mitre fill), which the
kernels use for an exact point-in-region test near the walls.
"""

from __future__ import annotations

import hashlib
import json
import math
from dataclasses import dataclass
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np
import shapely
from shapely.affinity import translate
from shapely.geometry import LineString, Polygon
from shapely.geometry.polygon import orient

from swarmcli.errors import NetworkError

FORMAT = "swarm-network"
VERSION = 1
MM = 1e-3
MITRE_LIMIT = 4.0  # a mitre longer than this many half-widths is cut off (bevelled)
BUILTIN = ("tree5", "straight", "y")
INLET_LABEL = "inlet"


@dataclass(frozen=True)
class StartRegion:
    """A square where particles start: centre (m), side (m), rotation (rad, counter-clockwise)."""

    name: str
    center: tuple[float, float]
    size: float
    angle: float = 0.0

    def corners(self) -> np.ndarray:
        c, s = math.cos(self.angle), math.sin(self.angle)
        h = self.size / 2
        local = np.array([[-h, -h], [h, -h], [h, h], [-h, h]])
        return local @ np.array([[c, s], [-s, c]]) + np.asarray(self.center)


@dataclass(frozen=True)
class Cap:
    """A flat end cap (inlet or outlet): segment a-b (m) and the unit normal pointing out."""

    label: str
    node: str
    a: tuple[float, float]
    b: tuple[float, float]
    outward: tuple[float, float]
    width: float


@dataclass(frozen=True, eq=False)
class Network:
    """A validated vessel network; geometry in metres."""

    name: str
    source: str  # "builtin:NAME" or the file path
    text: str  # the file content, kept verbatim for session logs
    nodes: dict[str, tuple[float, float]]
    vessels: tuple[tuple[str, str, float], ...]  # (from, to, width m)
    inlet: str
    outlets: tuple[str, ...]
    goal: str
    regions: dict[str, StartRegion]
    starts: dict[str, tuple[tuple[str, float], ...]]  # name -> ((region, share), ...)
    polygon: Polygon
    pieces: np.ndarray  # (P, 4, 2) convex quads, counter-clockwise (triangles repeat a vertex)
    caps: tuple[Cap, ...]  # caps[0] is the inlet, caps[1:] the outlets in order

    @property
    def content_hash(self) -> str:
        return hashlib.sha256(self.text.encode()).hexdigest()

    @property
    def cap_labels(self) -> tuple[str, ...]:
        return (INLET_LABEL, *self.outlets)

    @property
    def start_names(self) -> tuple[str, ...]:
        return tuple(sorted({*self.starts, *self.regions}))

    def start_plan(self, start: str) -> tuple[tuple[StartRegion, float], ...]:
        """The regions and shares of a start configuration or of a single named region."""
        if start in self.starts:
            return tuple((self.regions[r], share) for r, share in self.starts[start])
        if start in self.regions:
            return ((self.regions[start], 1.0),)
        raise NetworkError(
            f"start {start!r} is not defined by network {self.name!r}; "
            f"allowed: {', '.join(self.start_names)}"
        )

    def check_goal(self, goal: str) -> str:
        if goal not in self.outlets:
            raise NetworkError(
                f"goal {goal!r} is not an outlet of network {self.name!r}; "
                f"allowed: {', '.join(self.outlets)}"
            )
        return goal

    def cap_arrays(self) -> tuple[np.ndarray, np.ndarray]:
        """Caps as arrays for the kernels: endpoints (C, 2, 2) and outward normals (C, 2)."""
        ends = np.array([[c.a, c.b] for c in self.caps], dtype=np.float64)
        out = np.array([c.outward for c in self.caps], dtype=np.float64)
        return ends, out

    def boundary_segments(self) -> np.ndarray:
        """Wall segments (S, 2, 2) of the region, oriented with the vessel on their left."""
        poly = orient(self.polygon, sign=1.0)
        segs = []
        for ring in (poly.exterior, *poly.interiors):
            xy = np.asarray(ring.coords)
            segs.append(np.stack([xy[:-1], xy[1:]], axis=1))
        return np.concatenate(segs).astype(np.float64)

    def min_width(self) -> float:
        return min(w for _, _, w in self.vessels)


def load_network(spec: str | Path) -> Network:
    """Load a shipped network by name (tree5, straight, y) or a network file by path."""
    spec_str = str(spec)
    if spec_str in BUILTIN:
        text = resources.files("swarmcli.networks").joinpath(f"{spec_str}.json").read_text()
        return parse_network(text, source=f"builtin:{spec_str}")
    path = Path(spec_str)
    if not path.exists():
        raise NetworkError(
            f"network {spec_str!r} is neither a shipped network ({', '.join(BUILTIN)}) "
            "nor an existing file"
        )
    try:
        text = path.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as e:
        raise NetworkError(f"network file {spec_str}: cannot be read ({e})") from e
    return parse_network(text, source=spec_str)


def parse_network(text: str, source: str = "<string>") -> Network:
    """Parse and validate network JSON text; any problem raises NetworkError naming it."""
    where = source.removeprefix("builtin:")
    try:
        doc = json.loads(text)
    except json.JSONDecodeError as e:
        raise NetworkError(
            f"network file {where}: not valid JSON ({e.msg} at line {e.lineno} column {e.colno})"
        ) from e
    try:
        return _build(doc, text, source)
    except NetworkError as e:
        raise NetworkError(f"network file {where}: {e}") from None


def _build(doc: Any, text: str, source: str) -> Network:
    if not isinstance(doc, dict):
        raise NetworkError("the top level must be a JSON object")
    if doc.get("format") != FORMAT:
        raise NetworkError(f"'format' must be {FORMAT!r}, found {doc.get('format')!r}")
    version = doc.get("version")
    if version != VERSION:
        raise NetworkError(f"version {version!r} is not supported; this swarm reads version 1")
    for key in ("nodes", "vessels", "inlet", "outlets"):
        if key not in doc:
            raise NetworkError(f"missing required key {key!r}")
    nodes = _nodes(doc["nodes"])
    vessels = _vessels(doc["vessels"], nodes)
    degree: dict[str, int] = {n: 0 for n in nodes}
    for a, b, _ in vessels:
        degree[a] += 1
        degree[b] += 1
    inlet = _end_node(doc["inlet"], "inlet", nodes, degree)
    outlets = doc["outlets"]
    if not isinstance(outlets, list) or not outlets:
        raise NetworkError("'outlets' must be a non-empty list of node names")
    outlets = tuple(_end_node(o, "outlet", nodes, degree) for o in outlets)
    if len(set(outlets)) != len(outlets) or inlet in outlets:
        raise NetworkError("outlets must be distinct nodes, none of them the inlet")
    goal = doc.get("goal", outlets[0])
    if goal not in outlets:
        raise NetworkError(f"goal {goal!r} is not one of the outlets {', '.join(outlets)}")
    _check_connected(nodes, vessels, inlet)
    name = str(doc.get("name", Path(source).stem))
    pieces = _pieces(nodes, vessels)
    polygon = shapely.union_all([Polygon(p) for p in pieces])
    if polygon.geom_type != "Polygon" or not polygon.is_valid:
        raise NetworkError("the vessels do not form one connected region")
    caps = tuple(
        _cap(label, node, nodes, vessels)
        for label, node in ((INLET_LABEL, inlet), *((o, o) for o in outlets))
    )
    _check_caps(caps, polygon, pieces, vessels)
    regions = _regions(doc.get("start_regions"), nodes, vessels, inlet, polygon)
    starts = _starts(doc.get("starts", {}), regions)
    return Network(name, source, text, nodes, vessels, inlet, outlets, goal, regions, starts,
                   polygon, pieces, caps)


def _number_pair(value: Any, what: str) -> tuple[float, float]:
    ok = (isinstance(value, list) and len(value) == 2
          and all(isinstance(v, int | float) and not isinstance(v, bool) for v in value))
    if not ok or not all(math.isfinite(v) for v in value):
        raise NetworkError(f"{what} must be [x, y] with two finite numbers in mm, found {value!r}")
    return float(value[0]) * MM, float(value[1]) * MM


def _nodes(raw: Any) -> dict[str, tuple[float, float]]:
    if not isinstance(raw, dict) or not raw:
        raise NetworkError("'nodes' must be a non-empty object of name: [x, y] in mm")
    return {str(k): _number_pair(v, f"node {k!r}") for k, v in raw.items()}


def _vessels(raw: Any, nodes: dict) -> tuple[tuple[str, str, float], ...]:
    if not isinstance(raw, list) or not raw:
        raise NetworkError("'vessels' must be a non-empty list")
    out, seen = [], set()
    for i, v in enumerate(raw):
        if not isinstance(v, dict) or not {"from", "to", "width"} <= v.keys():
            raise NetworkError(f"vessel {i} must be an object with 'from', 'to' and 'width'")
        a, b, w = v["from"], v["to"], v["width"]
        for end in (a, b):
            if end not in nodes:
                raise NetworkError(f"vessel {i} ({a}-{b}) names unknown node {end!r}")
        if isinstance(w, bool) or not isinstance(w, int | float) or not math.isfinite(w) or w <= 0:
            raise NetworkError(f"vessel {i} ({a}-{b}) width = {w!r}; allowed: a number > 0 mm")
        length = math.dist(nodes[a], nodes[b])
        if length <= 1e-9:
            raise NetworkError(f"vessel {i} ({a}-{b}) has zero length")
        if frozenset((a, b)) in seen:
            raise NetworkError(f"vessel {i} ({a}-{b}) is listed twice")
        seen.add(frozenset((a, b)))
        out.append((a, b, float(w) * MM))
    return tuple(out)


def _end_node(name: Any, role: str, nodes: dict, degree: dict) -> str:
    if not isinstance(name, str) or name not in nodes:
        raise NetworkError(f"{role} {name!r} is not a node; known nodes: {', '.join(nodes)}")
    if degree[name] != 1:
        raise NetworkError(
            f"{role} {name!r} must end exactly one vessel, but {degree[name]} vessels meet there"
        )
    return name


def _check_connected(nodes: dict, vessels: tuple, inlet: str) -> None:
    adjacent: dict[str, set[str]] = {n: set() for n in nodes}
    for a, b, _ in vessels:
        adjacent[a].add(b)
        adjacent[b].add(a)
    seen, todo = {inlet}, [inlet]
    while todo:
        for m in adjacent[todo.pop()] - seen:
            seen.add(m)
            todo.append(m)
    unreached = [n for n in nodes if n not in seen and adjacent[n]]
    if unreached:
        raise NetworkError(
            f"disconnected parts: node(s) {', '.join(unreached)} cannot be reached from the inlet"
        )


def _direction(p: tuple[float, float], q: tuple[float, float]) -> np.ndarray:
    d = np.subtract(q, p)
    return d / np.hypot(*d)


def _pieces(nodes: dict, vessels: tuple) -> np.ndarray:
    """Convex pieces of the region: one rectangle per vessel, mitre fills at outer corners."""
    quads = []
    incident: dict[str, list[tuple[float, np.ndarray, float]]] = {n: [] for n in nodes}
    for a, b, w in vessels:
        pa, pb = np.asarray(nodes[a]), np.asarray(nodes[b])
        u = _direction(nodes[a], nodes[b])
        n = np.array([-u[1], u[0]]) * (w / 2)
        quads.append([pa - n, pb - n, pb + n, pa + n])
        incident[a].append((math.atan2(u[1], u[0]), u, w / 2))
        incident[b].append((math.atan2(-u[1], -u[0]), -u, w / 2))
    for name, around in incident.items():
        if len(around) < 2:
            continue
        around.sort(key=lambda item: item[0])
        c = np.asarray(nodes[name])
        for k, (ang_i, u_i, h_i) in enumerate(around):
            ang_j, u_j, h_j = around[(k + 1) % len(around)]
            sector = (ang_j - ang_i) % (2 * math.pi)
            if sector <= math.pi + 1e-9:
                continue  # the strips' edges meet at an inner corner; the union is mitred already
            a_pt = c + h_i * np.array([-u_i[1], u_i[0]])  # strip i's edge facing the gap
            b_pt = c + h_j * np.array([u_j[1], -u_j[0]])  # strip j's edge facing the gap
            m = _intersect(a_pt, u_i, b_pt, u_j)
            if m is None or np.hypot(*(m - c)) > MITRE_LIMIT * max(h_i, h_j):
                quads.append([c, a_pt, b_pt, b_pt])  # bevel
            else:
                quads.append([c, a_pt, m, m])
                quads.append([c, m, b_pt, b_pt])
    return np.array([_ccw(np.array(q)) for q in quads], dtype=np.float64)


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


def _cap(label: str, node: str, nodes: dict, vessels: tuple) -> Cap:
    for a, b, w in vessels:
        if node in (a, b):
            other = b if node == a else a
            u = _direction(nodes[other], nodes[node])  # pointing out of the network
            n = np.array([-u[1], u[0]]) * (w / 2)
            p = np.asarray(nodes[node])
            return Cap(label, node, tuple(p - n), tuple(p + n), tuple(u), w)
    raise AssertionError("end node without a vessel")  # excluded by _end_node


def cap_extension(cap: Cap, depth: float) -> Polygon:
    """The strip beyond a cap, ``depth`` deep: where a particle that crosses the cap lands."""
    a, b, u = np.asarray(cap.a), np.asarray(cap.b), np.asarray(cap.outward)
    return Polygon([a, b, b + depth * u, a + depth * u])


def _check_caps(caps: tuple[Cap, ...], polygon: Polygon, pieces: np.ndarray,
                vessels: tuple) -> None:
    boundary = polygon.boundary
    tol = 1e-9
    label_of = {c.node: c.label for c in caps}
    for cap in caps:
        seg = LineString([cap.a, cap.b])
        if seg.difference(boundary.buffer(tol)).length <= tol:
            continue
        for (a, b, _), rect in zip(vessels, pieces, strict=False):
            if cap.node in (a, b):
                continue
            if seg.intersection(Polygon(rect)).length > tol:
                other = [label_of[e] for e in (a, b) if e in label_of]
                if other:
                    raise NetworkError(
                        f"{cap.label!r} and {other[0]!r} merge: their vessels overlap at the caps"
                    )
                raise NetworkError(
                    f"end cap of {cap.label!r} is not on the wall: vessel {a}-{b} overlaps it"
                )
        raise NetworkError(f"end cap of {cap.label!r} is not on the vessel wall")
        ext = cap_extension(cap, cap.width / 2)
        inner = translate(ext, *(np.asarray(cap.outward) * 10 * tol))
        if inner.intersection(polygon).area > 1e-6 * ext.area:
            raise NetworkError(f"end cap of {cap.label!r} is blocked by another vessel beyond it")
    for i, ci in enumerate(caps):
        for cj in caps[i + 1:]:
            ei, ej = cap_extension(ci, ci.width / 2), cap_extension(cj, cj.width / 2)
            if ei.distance(ej) <= tol:
                raise NetworkError(
                    f"{ci.label!r} and {cj.label!r} merge: their end caps touch or overlap"
                )


def _regions(raw: Any, nodes: dict, vessels: tuple, inlet: str,
             polygon: Polygon) -> dict[str, StartRegion]:
    if raw is None:  # default: a clump 1.5 mm into the inlet vessel, 80% of its width
        a, b, w = next(v for v in vessels if inlet in v[:2])
        other = b if a == inlet else a
        u = _direction(nodes[inlet], nodes[other])
        along = min(1.5 * MM, math.dist(nodes[inlet], nodes[other]) / 2)
        centre = np.asarray(nodes[inlet]) + along * u
        raw = {"clump": {"center": list(centre / MM), "size": 0.8 * w / MM,
                         "angle_deg": math.degrees(math.atan2(u[1], u[0]))}}
    if not isinstance(raw, dict) or not raw:
        raise NetworkError("'start_regions' must be a non-empty object of name: region")
    regions = {}
    for name, r in raw.items():
        if not isinstance(r, dict) or "center" not in r or "size" not in r:
            raise NetworkError(f"start region {name!r} needs 'center' [x, y] and 'size' in mm")
        centre = _number_pair(r["center"], f"start region {name!r} center")
        size, angle = r["size"], r.get("angle_deg", 0.0)
        if isinstance(size, bool) or not isinstance(size, int | float) or not size > 0:
            raise NetworkError(f"start region {name!r} size = {size!r}; allowed: a number > 0 mm")
        if isinstance(angle, bool) or not isinstance(angle, int | float) \
                or not math.isfinite(angle):
            raise NetworkError(f"start region {name!r} angle_deg = {angle!r} is not a number")
        region = StartRegion(str(name), centre, float(size) * MM, math.radians(angle))
        overlap = Polygon(region.corners()).intersection(polygon).area
        if overlap < 0.05 * region.size ** 2:
            raise NetworkError(f"start region {name!r} lies (almost) outside the vessels")
        regions[str(name)] = region
    return regions


def _starts(raw: Any, regions: dict) -> dict[str, tuple[tuple[str, float], ...]]:
    if not isinstance(raw, dict):
        raise NetworkError("'starts' must be an object of name: {region: share}")
    out = {}
    for name, mix in raw.items():
        if not isinstance(mix, dict) or not mix:
            raise NetworkError(f"start {name!r} must map region names to shares")
        for region, share in mix.items():
            if region not in regions:
                raise NetworkError(f"start {name!r} names unknown start region {region!r}")
            if isinstance(share, bool) or not isinstance(share, int | float) or not share > 0:
                raise NetworkError(f"start {name!r} share of {region!r} must be a number > 0")
        total = float(sum(mix.values()))
        out[str(name)] = tuple((r, float(s) / total) for r, s in mix.items())
    return out
