"""Vessel networks: read and validate a network file (schemas/network-v1.md) into a Network.

A network file names centre-line nodes in mm and vessels as node pairs with a width; the
geometry built from it (convex pieces, region polygon, end caps) is in ``geometry``. Every
problem with a file raises NetworkError with one line that names the file and the problem.
Inside the Network everything is in metres.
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
from shapely.geometry import Polygon
from shapely.geometry.polygon import orient

from swarmcli.core.geometry import (
    INLET_LABEL,
    Cap,
    check_caps,
    convex_pieces,
    direction,
    end_cap,
    region_polygon,
)
from swarmcli.errors import NetworkError

FORMAT = "swarm-network"
VERSION = 1
MM = 1e-3
BUILTIN = ("tree5", "straight", "y")
MAX_COORD_MM = 10_000.0  # 10 m: far beyond any microfluidic or vascular sample
WIDTH_RANGE_MM = (0.01, 1000.0)
SIZE_RANGE_MM = (0.001, MAX_COORD_MM)
MAX_OUTLETS = 10_000  # statuses and cap labels are int16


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
        """Boundary segments (S, 2, 2) of the region, caps included, vessel on their left."""
        poly = orient(self.polygon, sign=1.0)
        segs = []
        for ring in (poly.exterior, *poly.interiors):
            xy = np.asarray(ring.coords)
            segs.append(np.stack([xy[:-1], xy[1:]], axis=1))
        return np.ascontiguousarray(np.concatenate(segs), dtype=np.float64)

    def min_width(self) -> float:
        return min(w for _, _, w in self.vessels)


def load_network(spec: str | Path) -> Network:
    """Load a shipped network by name (tree5, straight, y) or a network file by path."""
    spec_str = str(spec)
    if spec_str in BUILTIN:
        text = resources.files("swarmcli.networks").joinpath(f"{spec_str}.json").read_text()
        return parse_network(text, source=f"builtin:{spec_str}")
    path = Path(spec_str)
    if not path.is_file():
        raise NetworkError(
            f"network {spec_str!r} is neither a shipped network ({', '.join(BUILTIN)}) "
            "nor an existing file"
        )
    try:
        text = path.read_text(encoding="utf-8-sig")
    except (OSError, UnicodeDecodeError) as e:
        raise NetworkError(f"network file {spec_str}: cannot be read ({e})") from e
    return parse_network(text, source=spec_str)


def parse_network(text: str, source: str = "<string>") -> Network:
    """Parse and validate network JSON text; any problem raises NetworkError naming it."""
    where = source.removeprefix("builtin:")
    try:
        doc = json.loads(text, object_pairs_hook=_unique_keys, parse_constant=_no_constant)
    except json.JSONDecodeError as e:
        raise NetworkError(
            f"network file {where}: not valid JSON ({e.msg} at line {e.lineno} column {e.colno})"
        ) from e
    except (ValueError, RecursionError) as e:  # numbers too long, nesting too deep, ...
        raise NetworkError(f"network file {where}: not usable JSON ({_short(e)})") from e
    try:
        return _build(doc, text, source)
    except NetworkError as e:
        raise NetworkError(f"network file {where}: {e}") from None


def _short(e: BaseException) -> str:
    return str(e).split("\n")[0][:120] or type(e).__name__


def _unique_keys(pairs: list[tuple[str, Any]]) -> dict:
    out: dict[str, Any] = {}
    for k, v in pairs:
        if k in out:
            raise ValueError(f"key {k!r} appears twice in one object")
        out[k] = v
    return out


def _no_constant(name: str) -> float:
    raise ValueError(f"{name} is not a number JSON allows")


def _build(doc: Any, text: str, source: str) -> Network:
    if not isinstance(doc, dict):
        raise NetworkError("the top level must be a JSON object")
    if doc.get("format") != FORMAT:
        raise NetworkError(f"'format' must be {FORMAT!r}, found {doc.get('format')!r}")
    version = doc.get("version")
    if type(version) is not int or version != VERSION:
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
    if len(outlets) > MAX_OUTLETS:
        raise NetworkError(f"{len(outlets)} outlets; allowed: at most {MAX_OUTLETS}")
    outlets = tuple(_end_node(o, "outlet", nodes, degree) for o in outlets)
    if len(set(outlets)) != len(outlets) or inlet in outlets:
        raise NetworkError("outlets must be distinct nodes, none of them the inlet")
    goal = doc.get("goal", outlets[0])
    if not isinstance(goal, str) or goal not in outlets:
        raise NetworkError(f"goal {goal!r} is not one of the outlets {', '.join(outlets)}")
    _check_connected(nodes, vessels, inlet)
    name = doc.get("name", Path(source).stem)
    if not isinstance(name, str):
        raise NetworkError(f"'name' must be a string, found {name!r}")
    pieces = convex_pieces(nodes, vessels)
    polygon = region_polygon(pieces)
    caps = tuple(end_cap(label, node, nodes, vessels)
                 for label, node in ((INLET_LABEL, inlet), *((o, o) for o in outlets)))
    check_caps(caps, polygon, pieces, vessels)
    regions = _regions(doc.get("start_regions"), nodes, vessels, inlet, polygon)
    starts = _starts(doc.get("starts", {}), regions)
    return Network(name, source, text, nodes, vessels, inlet, outlets, goal, regions, starts,
                   polygon, pieces, caps)


def _number(value: Any, what: str, lo: float, hi: float) -> float:
    """A JSON number within lo..hi (in mm or degrees); anything else is a NetworkError."""
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise NetworkError(f"{what} = {value!r} is not a number")
    try:
        x = float(value)
    except OverflowError:
        x = math.inf
    if not (math.isfinite(x) and lo <= x <= hi):
        shown = f"{x:g}" if math.isfinite(x) else "too large"
        raise NetworkError(f"{what} = {shown}; allowed: {lo:g} to {hi:g}")
    return x


def _number_pair(value: Any, what: str) -> tuple[float, float]:
    if not (isinstance(value, list) and len(value) == 2):
        raise NetworkError(f"{what} must be [x, y] in mm, found {str(value)[:60]}")
    x, y = (_number(v, what, -MAX_COORD_MM, MAX_COORD_MM) for v in value)
    return x * MM, y * MM


def _nodes(raw: Any) -> dict[str, tuple[float, float]]:
    if not isinstance(raw, dict) or not raw:
        raise NetworkError("'nodes' must be a non-empty object of name: [x, y] in mm")
    return {k: _number_pair(v, f"node {k!r}") for k, v in raw.items()}


def _vessels(raw: Any, nodes: dict) -> tuple[tuple[str, str, float], ...]:
    if not isinstance(raw, list) or not raw:
        raise NetworkError("'vessels' must be a non-empty list")
    out, seen = [], set()
    for i, v in enumerate(raw):
        if not isinstance(v, dict) or not {"from", "to", "width"} <= v.keys():
            raise NetworkError(f"vessel {i} must be an object with 'from', 'to' and 'width'")
        a, b = v["from"], v["to"]
        for end in (a, b):
            if not isinstance(end, str) or end not in nodes:
                raise NetworkError(f"vessel {i} names unknown node {end!r}")
        w = _number(v["width"], f"vessel {i} ({a}-{b}) width", *WIDTH_RANGE_MM)
        if math.dist(nodes[a], nodes[b]) <= 1e-9:
            raise NetworkError(f"vessel {i} ({a}-{b}) has zero length")
        if frozenset((a, b)) in seen:
            raise NetworkError(f"vessel {i} ({a}-{b}) is listed twice")
        seen.add(frozenset((a, b)))
        out.append((a, b, w * MM))
    return tuple(out)


def _end_node(name: Any, role: str, nodes: dict, degree: dict) -> str:
    if not isinstance(name, str) or name not in nodes:
        shown = ", ".join(list(nodes)[:20])
        raise NetworkError(f"{role} {str(name)[:40]!r} is not a node; known nodes: {shown}")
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
            f"disconnected parts: node(s) {', '.join(unreached[:10])} cannot be reached from "
            "the inlet"
        )


def _regions(raw: Any, nodes: dict, vessels: tuple, inlet: str,
             polygon: Polygon) -> dict[str, StartRegion]:
    if raw is None:  # default: a clump 1.5 mm into the inlet vessel, 80% of its width
        a, b, w = next(v for v in vessels if inlet in v[:2])
        other = b if a == inlet else a
        u = direction(nodes[inlet], nodes[other])
        along = min(1.5 * MM, math.dist(nodes[inlet], nodes[other]) / 2)
        middle = np.asarray(nodes[inlet]) + along * u
        raw = {"clump": {"center": list(middle / MM), "size": 0.8 * w / MM,
                         "angle_deg": math.degrees(math.atan2(u[1], u[0]))}}
    if not isinstance(raw, dict) or not raw:
        raise NetworkError("'start_regions' must be a non-empty object of name: region")
    regions = {}
    for name, r in raw.items():
        if not isinstance(r, dict) or "center" not in r or "size" not in r:
            raise NetworkError(f"start region {name!r} needs 'center' [x, y] and 'size' in mm")
        centre = _number_pair(r["center"], f"start region {name!r} center")
        size = _number(r["size"], f"start region {name!r} size", *SIZE_RANGE_MM) * MM
        angle = _number(r.get("angle_deg", 0.0), f"start region {name!r} angle_deg", -360, 360)
        region = StartRegion(name, centre, size, math.radians(angle))
        overlap = Polygon(region.corners()).intersection(polygon).area
        if overlap < 0.05 * region.size ** 2:
            raise NetworkError(f"start region {name!r} lies (almost) outside the vessels")
        regions[name] = region
    return regions


def _starts(raw: Any, regions: dict) -> dict[str, tuple[tuple[str, float], ...]]:
    if not isinstance(raw, dict):
        raise NetworkError("'starts' must be an object of name: {region: share}")
    out = {}
    for name, mix in raw.items():
        if not isinstance(mix, dict) or not mix:
            raise NetworkError(f"start {name!r} must map region names to shares")
        shares = {}
        for region, share in mix.items():
            if region not in regions:
                raise NetworkError(f"start {name!r} names unknown start region {region!r}")
            shares[region] = _number(share, f"start {name!r} share of {region!r}", 0, 1e300)
            if shares[region] <= 0:
                raise NetworkError(f"start {name!r} share of {region!r} must be above 0")
        top = max(shares.values())  # normalise by the largest first: sums cannot overflow
        total = sum(s / top for s in shares.values())
        out[name] = tuple((r, s / top / total) for r, s in shares.items())
    return out
