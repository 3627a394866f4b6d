"""Networks in space (network format version 2, schemas/network-v2.md): vessels as tubes.

A 3-D network is a centre-line graph: nodes with x, y and z, and vessels between them with a
radius (a circular lumen) and, optionally, intermediate centre-line points. Its lumen is the
union of the capsules (a cylinder with round ends) around each segment of each centre line
(design.md 11). Version 1 (the 2-D strips of ``vessels``) is unchanged; the 3-D model (flow in
tubes, 3-D kernels, steering in three planes) is still to come, so ``vessels.load_network``
refuses a version-2 file in one line and ``load_any`` reads both for ``swarm network show``
and ``check``.

Projections: a capsule seen along an axis is a stadium of the same radius around the projected
segment, so each of the three views (top x-y, front x-z, side y-z) is the union of buffered
segments (shapely), exactly.
"""

from __future__ import annotations

import hashlib
import math
from dataclasses import dataclass
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np

from swarmcli.core.network.vessels import (
    BUILTIN,
    BUILTIN_3D,
    FORMAT,
    MAX_COORD_MM,
    MAX_NAME_CHARS,
    MAX_OUTLETS,
    MM,
    Network,
    _check_connected,
    _decode,
    _end_node,
    _number,
    load_network,
)
from swarmcli.errors import NetworkError

VERSION = 2
RADIUS_RANGE_MM = (0.005, 500.0)
MAX_POINTS_PER_VESSEL = 100_000
PLANES = {"xy": (0, 1), "xz": (0, 2), "yz": (1, 2)}  # top, front, side
PLANE_TITLES = {"xy": "top (x-y)", "xz": "front (x-z)", "yz": "side (y-z)"}


@dataclass(frozen=True)
class Tube:
    """One vessel in space: its end nodes, its radius (m) and its centre line (k, 3) in m,
    from the ``start`` node's position to the ``end`` node's."""

    index: int
    start: str
    end: str
    radius_m: float
    line: np.ndarray

    @property
    def length_m(self) -> float:
        return float(np.linalg.norm(np.diff(self.line, axis=0), axis=1).sum())

    @property
    def chord_m(self) -> float:
        return float(np.linalg.norm(self.line[-1] - self.line[0]))

    @property
    def tortuosity(self) -> float:
        """Centre-line length over the straight distance between its ends (1: straight)."""
        return self.length_m / self.chord_m


@dataclass(frozen=True)
class TubeNetwork:
    name: str
    description: str
    source: str
    text: str
    nodes: dict[str, np.ndarray]
    tubes: tuple[Tube, ...]
    inlet: str
    outlets: tuple[str, ...]
    goal: str

    @property
    def content_hash(self) -> str:
        return hashlib.sha256(self.text.encode("utf-8")).hexdigest()

    def bounds_m(self) -> np.ndarray:
        """(3, 2): the box that holds every lumen (the centre lines widened by their radii)."""
        lo = np.min([t.line.min(axis=0) - t.radius_m for t in self.tubes], axis=0)
        hi = np.max([t.line.max(axis=0) + t.radius_m for t in self.tubes], axis=0)
        return np.column_stack([lo, hi])

    def projection(self, plane: str):
        """The lumen seen along the third axis: a shapely (multi)polygon in m."""
        import shapely

        a, b = PLANES[plane]
        pieces = []
        for t in self.tubes:
            flat = t.line[:, [a, b]]
            keep = np.concatenate([[True], np.linalg.norm(np.diff(flat, axis=0), axis=1) > 0])
            line = flat[keep]
            shape = (shapely.points(line[0]) if len(line) == 1 else shapely.linestrings(line))
            pieces.append(shapely.buffer(shape, t.radius_m, quad_segs=16))
        return shapely.union_all(pieces)


def load_any(spec: str | Path) -> Network | TubeNetwork:
    """A shipped network or a network file of either version: 2-D strips or 3-D tubes."""
    text_spec = str(spec)
    if text_spec in BUILTIN_3D:
        text = resources.files("swarmcli.networks").joinpath(f"{text_spec}.json").read_text()
        return parse_tubes(text, f"builtin:{text_spec}")
    if not names_3d(spec):
        return load_network(spec)  # a 2-D network, or the one line of what is wrong
    return parse_tubes(Path(text_spec).read_text(encoding="utf-8-sig"), text_spec)


def names_3d(spec: str | Path) -> bool:
    """Whether ``spec`` names a 3-D network: a shipped one, or a readable file of version 2
    (read as JSON only; anything else is for ``vessels.load_network`` to judge)."""
    if str(spec) in BUILTIN_3D:
        return True
    if str(spec) in BUILTIN:
        return False
    try:
        path = Path(spec)
        if not path.is_file():
            return False
        doc = _decode(path.read_text(encoding="utf-8-sig"))
    except (OSError, ValueError, NetworkError):
        return False
    return isinstance(doc, dict) and doc.get("version") == VERSION


def parse_tubes(text: str, source: str = "<string>") -> TubeNetwork:
    """Parse and validate a version-2 network; the first problem raises NetworkError."""
    where = source.removeprefix("builtin:")
    try:
        return _build(_decode(text), text, source)
    except NetworkError as e:
        raise NetworkError(f"network file {where}: {e}") from None


def _triple(value: Any, what: str) -> np.ndarray:
    if not (isinstance(value, list) and len(value) == 3):
        raise NetworkError(f"{what} must be [x, y, z] in mm, found {str(value)[:60]}")
    return np.array([_number(v, what, -MAX_COORD_MM, MAX_COORD_MM) for v in value]) * MM


def _build(doc: Any, text: str, source: str) -> TubeNetwork:
    if not isinstance(doc, dict):
        raise NetworkError("the top level must be a JSON object")
    if doc.get("format") != FORMAT:
        raise NetworkError(f"'format' must be {FORMAT!r}, found {doc.get('format')!r}")
    if doc.get("version") != VERSION or type(doc.get("version")) is not int:
        raise NetworkError(f"version {doc.get('version')!r}: a 3-D network is version 2")
    for key in ("nodes", "vessels", "inlet", "outlets"):
        if key not in doc:
            raise NetworkError(f"missing required key {key!r}")
    if doc.get("units", "mm") != "mm":
        raise NetworkError(f"units {doc['units']!r}; allowed: 'mm' (coordinates and radii "
                           "are millimetres)")
    raw = doc["nodes"]
    if not isinstance(raw, dict) or not raw:
        raise NetworkError("'nodes' must be a non-empty object of name: [x, y, z] in mm")
    nodes = {str(k): _triple(v, f"node {k!r}") for k, v in raw.items()}
    vessels = doc["vessels"]
    if not isinstance(vessels, list) or not vessels:
        raise NetworkError("'vessels' must be a non-empty list")
    tubes: list[Tube] = []
    seen: set[frozenset[str]] = set()
    for i, v in enumerate(vessels):
        tubes.append(_tube(i, v, nodes, seen))
    degree = {n: 0 for n in nodes}
    for t in tubes:
        degree[t.start] += 1
        degree[t.end] += 1
    inlet = _end_node(doc["inlet"], "inlet", nodes, degree)
    outlets = doc["outlets"]
    if not isinstance(outlets, list) or not outlets or len(outlets) > MAX_OUTLETS:
        raise NetworkError(f"'outlets' must be a list of 1 to {MAX_OUTLETS} node names")
    outs = tuple(_end_node(o, "outlet", nodes, degree) for o in outlets)
    if len(set(outs)) != len(outs) or inlet in outs:
        raise NetworkError("the inlet and the outlets must be different nodes, each named once")
    _check_connected(nodes, tuple((t.start, t.end, t.radius_m) for t in tubes), inlet)
    goal = doc.get("goal", outs[0])
    if goal not in outs:
        raise NetworkError(f"goal {str(goal)[:40]!r} is not an outlet; outlets: "
                           f"{', '.join(outs[:20])}")
    name = doc.get("name", Path(source.removeprefix("builtin:")).stem)
    if not isinstance(name, str) or not 1 <= len(name) <= MAX_NAME_CHARS:
        raise NetworkError(f"'name' must be a text of 1 to {MAX_NAME_CHARS} characters")
    description = doc.get("description", "")
    if not isinstance(description, str):
        raise NetworkError("'description' must be a text")
    return TubeNetwork(name, description, source, text, nodes, tuple(tubes), inlet, outs,
                       str(goal))


def _tube(i: int, v: Any, nodes: dict[str, np.ndarray], seen: set) -> Tube:
    if not isinstance(v, dict) or not {"from", "to", "radius"} <= v.keys():
        raise NetworkError(f"vessel {i} must be an object with 'from', 'to' and 'radius'")
    a, b = v["from"], v["to"]
    for end in (a, b):
        if not isinstance(end, str) or end not in nodes:
            raise NetworkError(f"vessel {i} names unknown node {str(end)[:40]!r}")
    r = _number(v["radius"], f"vessel {i} ({a}-{b}) radius", *RADIUS_RANGE_MM) * MM
    inner = v.get("points", [])
    if not isinstance(inner, list) or len(inner) > MAX_POINTS_PER_VESSEL:
        raise NetworkError(f"vessel {i} ({a}-{b}) points must be a list of at most "
                           f"{MAX_POINTS_PER_VESSEL} [x, y, z] in mm")
    line = np.vstack([nodes[a], *[_triple(p, f"vessel {i} ({a}-{b}) point {k}")
                                  for k, p in enumerate(inner)], nodes[b]])
    if float(np.linalg.norm(np.diff(line, axis=0), axis=1).sum()) <= 1e-9:
        raise NetworkError(f"vessel {i} ({a}-{b}) has zero length")
    if a == b and np.linalg.norm(line[-1] - line[0]) <= 1e-9 and len(line) < 4:
        raise NetworkError(f"vessel {i} ({a}-{b}) is a loop onto one node without a course")
    key = frozenset((a, b))
    if key in seen and not inner:
        raise NetworkError(f"vessel {i} ({a}-{b}) is listed twice")
    seen.add(key)
    return Tube(i, a, b, r, line)


def summary(net: TubeNetwork) -> dict[str, Any]:
    """The figures of ``swarm network show`` for a 3-D network (mm)."""
    bounds = net.bounds_m() / MM
    narrow = min(net.tubes, key=lambda t: t.radius_m)
    curled = max(net.tubes, key=lambda t: t.tortuosity)
    return {
        "network": net.name, "source": net.source, "dimensions": 3,
        "description": net.description, "sha256": net.content_hash,
        "nodes_mm": {k: [float(c) / MM for c in p] for k, p in net.nodes.items()},
        "vessels": [{"index": t.index, "from": t.start, "to": t.end,
                     "radius_mm": t.radius_m / MM, "length_mm": t.length_m / MM,
                     "points": len(t.line) - 2, "tortuosity": t.tortuosity}
                    for t in net.tubes],
        "inlet": net.inlet, "outlets": list(net.outlets), "goal": net.goal,
        "bounding_box_mm": bounds.tolist(),
        "centre_line_length_mm": sum(t.length_m for t in net.tubes) / MM,
        "narrowest_lumen": {"index": narrow.index, "from": narrow.start, "to": narrow.end,
                            "diameter_mm": 2 * narrow.radius_m / MM},
        "tortuosity": {"largest": curled.tortuosity, "index": curled.index,
                       "mean": float(np.mean([t.tortuosity for t in net.tubes]))},
        "projected_area_mm2": {p: float(net.projection(p).area) / MM ** 2 for p in PLANES},
    }


def tilted_tree(base: Network, angle_deg: float = 30.0) -> dict[str, Any]:
    """A 2-D tree bent out of plane, as a version-2 document: the inlet vessel stays in the
    plane z = 0; at each bifurcation the daughter that turns left (or, of a straight one and a
    turning one, the straight one when its sibling turns right) rises at ``angle_deg`` and the
    other falls, each vessel keeping its length; radii are half the widths."""
    tilt = math.radians(angle_deg)
    adjacent: dict[str, list[tuple[str, float]]] = {n: [] for n in base.nodes}
    for a, b, w in base.vessels:
        adjacent[a].append((b, w))
        adjacent[b].append((a, w))
    pos = {base.inlet: np.zeros(3)}
    xy = {k: np.array(v) for k, v in base.nodes.items()}
    out_vessels: list[dict[str, Any]] = []
    todo: list[tuple[str, str | None]] = [(base.inlet, None)]
    while todo:
        node, parent = todo.pop()
        heading = None if parent is None else xy[node] - xy[parent]
        children = [(c, w) for c, w in adjacent[node] if c != parent]
        turns = []
        for c, _ in children:
            d = xy[c] - xy[node]
            cross = 0.0 if heading is None else float(heading[0] * d[1] - heading[1] * d[0])
            turns.append(0.0 if abs(cross) < 1e-12 * np.dot(d, d) else math.copysign(1, cross))
        if len(children) == 2 and 0.0 in turns:
            k = turns.index(0.0)
            turns[k] = -turns[1 - k] or 1.0
        for (c, w), sign in zip(children, turns, strict=True):
            d = xy[c] - xy[node]
            length = float(np.linalg.norm(d))
            elevation = 0.0 if parent is None and len(children) == 1 else sign * tilt
            step = np.array([*(d / length * math.cos(elevation)), math.sin(elevation)]) * length
            pos[c] = pos[node] + step
            out_vessels.append({"from": node, "to": c, "radius": round(w / MM / 2, 9)})
            todo.append((c, node))
    return {"format": FORMAT, "version": VERSION, "units": "mm",
            "nodes": {k: [round(float(c) / MM, 6) for c in p] for k, p in pos.items()},
            "vessels": out_vessels, "inlet": base.inlet, "outlets": list(base.outlets),
            "goal": base.goal}
