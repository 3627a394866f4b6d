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
import stat
from collections.abc import Callable
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from typing import Any, TypeVar

import numpy as np
from shapely.geometry import Polygon
from shapely.geometry.polygon import orient

from swarmcli.core.network.geometry import (
    INLET_LABEL,
    Cap,
    CapChecks,
    check_caps,
    direction,
    end_caps,
    region_pieces,
    region_polygon,
)
from swarmcli.errors import NetworkError

FORMAT = "swarm-network"
VERSION = 1
MM = 1e-3
BUILTIN = ("tree5", "straight", "y")
BUILTIN_3D = ("tree5-3d",)  # shipped 3-D networks (version 2: core.network.tubes)
MAX_NAME_CHARS = 200  # a short name shown in outputs (it names flow caches, plots, ...)
MAX_COORD_MM = 10_000.0  # 10 m: far beyond any microfluidic or vascular sample
WIDTH_RANGE_MM = (0.01, 1000.0)
SIZE_RANGE_MM = (0.001, MAX_COORD_MM)
MAX_OUTLETS = 10_000  # statuses and cap labels are int16
T = TypeVar("T")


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
    # per vessel, its width (m) at its from and to nodes: they differ for a tapering vessel
    # ("width_to"); vessels[i][2] is the narrower of the two
    end_widths: tuple[tuple[float, float], ...] = ()
    # how many of the pieces are ramps, where vessels of different widths meet (geometry.py)
    width_steps: int = 0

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

    def max_width(self) -> float:
        """The widest any vessel is, at either end (m)."""
        return max(max(ends) for ends in self.widths_at())

    def widths_at(self) -> tuple[tuple[float, float], ...]:
        """Per vessel, its widths (m) at its from and to nodes."""
        return self.end_widths or tuple((w, w) for _, _, w in self.vessels)

    @property
    def tapers(self) -> bool:
        """Some vessel's width changes along it."""
        return any(a != b for a, b in self.widths_at())


def load_network(spec: str | Path) -> Network:
    """Load a shipped network by name (tree5, straight, y) or a network file by path."""
    spec_str = str(spec)
    if spec_str in BUILTIN_3D:
        raise three_d_error(spec_str)
    if spec_str in BUILTIN:
        text = resources.files("swarmcli.networks").joinpath(f"{spec_str}.json").read_text()
        return parse_network(text, source=f"builtin:{spec_str}")
    path = Path(spec_str)
    try:  # is_file() raises for a name too long (ENAMETOOLONG), and a FIFO must not be opened
        regular = stat.S_ISREG(path.stat().st_mode)
    except (OSError, ValueError) as e:  # ValueError: a NUL byte in the name
        regular, why = False, getattr(e, "strerror", None) or "no such file"
    else:
        why = "not a regular file"
    if not regular:
        shown = spec_str if len(spec_str) <= 80 else \
            f"{spec_str[:60]}... ({len(spec_str)} characters)"
        raise NetworkError(
            f"network {shown!r} is neither a shipped network "
            f"({', '.join((*BUILTIN, *BUILTIN_3D))}) "
            f"nor an existing file ({why})"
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
        doc = _decode(text)
    except NetworkError as e:
        raise NetworkError(f"network file {where}: {e}") from e.__cause__
    if isinstance(doc, dict) and doc.get("version") == 2 and doc.get("format") == FORMAT:
        raise three_d_error(where)
    try:
        draft = _build(doc, text, source, _Problems(collect=False))
    except NetworkError as e:
        raise NetworkError(f"network file {where}: {e}") from e.__cause__
    assert draft.network is not None  # the strict collector raised otherwise
    return draft.network


def three_d_error(where: str) -> NetworkError:
    """The one line for a 3-D network (version 2) where only a 2-D one can be used yet
    (``tubes.load_any`` reads either)."""
    what = f"network {where}" if where in BUILTIN_3D else f"network file {where}"
    return NetworkError(f"{what}: a 3-D network (format version 2, schemas/network-v2.md): "
                        "swarm network, flow show, steer, replay, report, sweep and "
                        "sensitivity take it; this command is 2-D only (its 3-D counterpart "
                        "is still to come)")


def validate_network(text: str, source: str = "<string>") -> Draft:
    """Every problem ``parse_network`` would stop at, collected (each without the file name),
    with the parts that could be built; ``Draft.network`` is set where there is none.

    A problem with the nodes or the vessels (the graph is incomplete) stops the checks that
    need the whole graph; the others go on, so that one pass names every independent problem.
    """
    try:
        doc = _decode(text)
    except NetworkError as e:
        return Draft(problems=[str(e)])
    return _build(doc, text, source, _Problems(collect=True))


def _decode(text: str) -> Any:
    try:
        return json.loads(text, object_pairs_hook=_unique_keys, parse_constant=_no_constant)
    except json.JSONDecodeError as e:
        raise NetworkError(
            f"not valid JSON ({e.msg} at line {e.lineno} column {e.colno})") from e
    except (ValueError, RecursionError) as e:  # numbers too long, nesting too deep, ...
        raise NetworkError(f"not usable JSON ({_short(e)})") from e


class _Problems:
    """Where validation reports a problem: raised at once (``parse_network``) or kept while
    the checks go on (``validate_network``)."""

    def __init__(self, collect: bool):
        self.collect = collect
        self.found: list[str] = []

    def add(self, message: str) -> None:
        if not self.collect:
            raise NetworkError(message)
        self.found.append(str(NetworkError(message)))

    def attempt(self, check: Callable[..., T], *args: Any) -> T | None:
        """check(*args), or None (the problem kept) where it raises NetworkError."""
        try:
            return check(*args)
        except NetworkError as e:
            if not self.collect:
                raise
            self.found.append(str(e))
            return None


@dataclass
class Draft:
    """What validation found: the problems, and the parts built (the network if none)."""

    problems: list[str] = field(default_factory=list)
    nodes: dict[str, tuple[float, float]] = field(default_factory=dict)
    vessels: tuple[tuple[str, str, float], ...] = ()
    end_widths: tuple[tuple[float, float], ...] = ()
    inlet: str | None = None
    outlets: tuple[str, ...] = ()
    polygon: Polygon | None = None
    regions: dict[str, StartRegion] = field(default_factory=dict)
    network: Network | None = None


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


def _build(doc: Any, text: str, source: str, problems: _Problems) -> Draft:
    """The checks of schemas/network-v1.md in order; each problem goes to ``problems``."""
    draft = Draft(problems=problems.found)
    if not isinstance(doc, dict):
        problems.add("the top level must be a JSON object")
        return draft
    if doc.get("format") != FORMAT:
        problems.add(f"'format' must be {FORMAT!r}, found {doc.get('format')!r}")
    version = doc.get("version")
    if type(version) is not int or version != VERSION:
        problems.add(f"version {version!r} is not supported; this swarm reads version 1 "
                     "(2-D) and version 2 (3-D, schemas/network-v2.md)")
    for key in ("nodes", "vessels", "inlet", "outlets"):
        if key not in doc:
            problems.add(f"missing required key {key!r}")
    if "nodes" not in doc or "vessels" not in doc:
        return draft
    nodes = draft.nodes = _nodes(doc["nodes"], problems)
    bad_nodes = set(doc["nodes"]) - set(nodes) if isinstance(doc["nodes"], dict) else set()
    vessels, end_widths = _vessels(doc["vessels"], nodes, bad_nodes, problems)
    draft.vessels, draft.end_widths = vessels, end_widths
    if problems.found or "inlet" not in doc or "outlets" not in doc:
        return draft  # an incomplete graph: degrees, reach and region would mislead
    degree: dict[str, int] = {n: 0 for n in nodes}
    for a, b, _ in vessels:
        degree[a] += 1
        degree[b] += 1
    inlet = draft.inlet = problems.attempt(_end_node, doc["inlet"], "inlet", nodes, degree)
    raw_outlets = doc["outlets"]
    outlets: tuple[str, ...] = ()
    if not isinstance(raw_outlets, list) or not raw_outlets:
        problems.add("'outlets' must be a non-empty list of node names")
        raw_outlets = []
    elif len(raw_outlets) > MAX_OUTLETS:
        problems.add(f"{len(raw_outlets)} outlets; allowed: at most {MAX_OUTLETS}")
        raw_outlets = []
    else:
        ends = (problems.attempt(_end_node, o, "outlet", nodes, degree) for o in raw_outlets)
        outlets = draft.outlets = tuple(o for o in ends if o is not None)
    if len(set(outlets)) != len(outlets) or inlet in outlets:
        problems.add("outlets must be distinct nodes, none of them the inlet")
    goal = doc.get("goal", raw_outlets[0] if raw_outlets else None)
    if not isinstance(goal, str) or goal not in outlets:
        # collecting: a goal among the outlets already reported as bad is not a problem more
        if not (problems.collect and (goal in raw_outlets or goal is None and not raw_outlets)):
            problems.add(f"goal {goal!r} is not one of the outlets {', '.join(outlets)}")
    if inlet is not None:
        problems.attempt(_check_connected, nodes, vessels, inlet)
    name = doc.get("name", Path(source).stem)
    if not isinstance(name, str):
        problems.add(f"'name' must be a string, found {name!r}")
    elif "name" in doc and not 1 <= len(name) <= MAX_NAME_CHARS:
        shown = name if len(name) <= 40 else f"{name[:20]}... ({len(name)} characters)"
        problems.add(f"'name' {shown!r}; allowed: a short name of 1 to {MAX_NAME_CHARS} "
                     "characters")
    units = doc.get("units", "mm")
    if units != "mm":
        problems.add(f"'units' {str(units)[:40]!r}; allowed: \"mm\" (coordinates and widths "
                     "are always millimetres)")
    pieces, ramps = region_pieces(nodes, vessels, end_widths)
    polygon = draft.polygon = problems.attempt(region_polygon, pieces)
    if polygon is None:
        return draft
    ends_of = ((INLET_LABEL, inlet), *((o, o) for o in outlets)) if inlet is not None else \
        tuple((o, o) for o in outlets)
    caps = end_caps(ends_of, nodes, vessels, end_widths)
    if problems.collect:
        _collect_cap_problems(caps, polygon, pieces, vessels, problems)
    else:
        check_caps(caps, polygon, pieces, vessels)
    raw_regions = doc.get("start_regions")
    regions: dict[str, StartRegion] = {}
    if raw_regions is not None or inlet is not None:
        regions = draft.regions = _regions(raw_regions, nodes, vessels, inlet, polygon, problems)
    known = set(raw_regions) if isinstance(raw_regions, dict) else set(regions)
    starts = _starts(doc.get("starts", {}), regions, known, problems)
    if problems.found:
        return draft
    assert inlet is not None and isinstance(goal, str) and isinstance(name, str)
    draft.network = Network(name, source, text, nodes, vessels, inlet, outlets, goal, regions,
                            starts, polygon, pieces, caps, end_widths, ramps)
    return draft


def _collect_cap_problems(caps: tuple[Cap, ...], polygon: Polygon, pieces: np.ndarray,
                          vessels: tuple, problems: _Problems) -> None:
    """``check_caps``, keeping every problem: each cap's own, in order (each message names
    the cap it merges with among all of them), then each pair of sound caps that touch."""
    checks = CapChecks(caps, polygon, pieces, vessels)
    sound = []
    for k in range(len(caps)):
        message = checks.problem(k)
        if message is None:
            sound.append(k)
        else:
            problems.add(message)
    for i, j in checks.merging(sound):
        problems.add(checks.merge_message(i, j))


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


def _nodes(raw: Any, problems: _Problems) -> dict[str, tuple[float, float]]:
    if not isinstance(raw, dict) or not raw:
        problems.add("'nodes' must be a non-empty object of name: [x, y] in mm")
        return {}
    pairs = {k: problems.attempt(_number_pair, v, f"node {k!r}") for k, v in raw.items()}
    return {k: xy for k, xy in pairs.items() if xy is not None}


def _vessels(raw: Any, nodes: dict, bad_nodes: set, problems: _Problems
             ) -> tuple[tuple[tuple[str, str, float], ...], tuple[tuple[float, float], ...]]:
    """The vessels (from, to, narrower width) and their widths at both ends (m)."""
    if not isinstance(raw, list) or not raw:
        problems.add("'vessels' must be a non-empty list")
        return (), ()
    out: list[tuple[str, str, float]] = []
    ends: list[tuple[float, float]] = []
    seen: set[frozenset] = set()
    for i, v in enumerate(raw):
        vessel = problems.attempt(_vessel, i, v, nodes, bad_nodes, seen)
        if vessel is not None:
            a, b, w_from, w_to = vessel
            out.append((a, b, min(w_from, w_to)))
            ends.append((w_from, w_to))
    return tuple(out), tuple(ends)


def _vessel(i: int, v: Any, nodes: dict, bad_nodes: set, seen: set
            ) -> tuple[str, str, float, float] | None:
    """Vessel i, checked: (from, to, width at from, width at to), m; None for one that names
    a node already reported as bad."""
    if not isinstance(v, dict) or not {"from", "to", "width"} <= v.keys():
        raise NetworkError(f"vessel {i} must be an object with 'from', 'to' and 'width'")
    a, b = v["from"], v["to"]
    for end in (a, b):
        if isinstance(end, str) and end in bad_nodes:
            return None
        if not isinstance(end, str) or end not in nodes:
            raise NetworkError(f"vessel {i} names unknown node {end!r}")
    w = _number(v["width"], f"vessel {i} ({a}-{b}) width", *WIDTH_RANGE_MM)
    w_to = w if "width_to" not in v else _number(v["width_to"], f"vessel {i} ({a}-{b}) width_to",
                                                 *WIDTH_RANGE_MM)
    if math.dist(nodes[a], nodes[b]) <= 1e-9:
        raise NetworkError(f"vessel {i} ({a}-{b}) has zero length")
    if frozenset((a, b)) in seen:
        raise NetworkError(f"vessel {i} ({a}-{b}) is listed twice")
    seen.add(frozenset((a, b)))
    return a, b, w * MM, w_to * MM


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


def _regions(raw: Any, nodes: dict, vessels: tuple, inlet: str | None, polygon: Polygon,
             problems: _Problems) -> dict[str, StartRegion]:
    if raw is None and inlet is not None:  # default: a clump 1.5 mm into the inlet vessel
        a, b, w = next(v for v in vessels if inlet in v[:2])
        other = b if a == inlet else a
        u = direction(nodes[inlet], nodes[other])
        along = min(1.5 * MM, math.dist(nodes[inlet], nodes[other]) / 2)
        middle = np.asarray(nodes[inlet]) + along * u
        raw = {"clump": {"center": list(middle / MM), "size": 0.8 * w / MM,
                         "angle_deg": math.degrees(math.atan2(u[1], u[0]))}}
    if not isinstance(raw, dict) or not raw:
        problems.add("'start_regions' must be a non-empty object of name: region")
        return {}
    regions = {}
    for name, r in raw.items():
        region = problems.attempt(_region, name, r, polygon)
        if region is not None:
            regions[name] = region
    return regions


def _region(name: str, r: Any, polygon: Polygon) -> StartRegion:
    if not isinstance(r, dict) or "center" not in r or "size" not in r:
        raise NetworkError(f"start region {name!r} needs 'center' [x, y] and 'size' in mm")
    centre = _number_pair(r["center"], f"start region {name!r} center")
    size = _number(r["size"], f"start region {name!r} size", *SIZE_RANGE_MM) * MM
    angle = _number(r.get("angle_deg", 0.0), f"start region {name!r} angle_deg", -360, 360)
    region = StartRegion(name, centre, size, math.radians(angle))
    overlap = Polygon(region.corners()).intersection(polygon).area
    if overlap < 0.05 * region.size ** 2:
        raise NetworkError(f"start region {name!r} lies (almost) outside the vessels")
    return region


def _starts(raw: Any, regions: dict, known: set, problems: _Problems
            ) -> dict[str, tuple[tuple[str, float], ...]]:
    """The starts; ``known``: every region the file names (those already reported as bad
    make no problem more here)."""
    if not isinstance(raw, dict):
        problems.add("'starts' must be an object of name: {region: share}")
        return {}
    out = {}
    for name, mix in raw.items():
        start = problems.attempt(_start, name, mix, regions, known)
        if start is not None:
            out[name] = start
    return out


def _start(name: str, mix: Any, regions: dict, known: set
           ) -> tuple[tuple[str, float], ...] | None:
    if not isinstance(mix, dict) or not mix:
        raise NetworkError(f"start {name!r} must map region names to shares")
    shares = {}
    for region, share in mix.items():
        if region not in regions:
            if region in known:
                return None
            raise NetworkError(f"start {name!r} names unknown start region {region!r}")
        shares[region] = _number(share, f"start {name!r} share of {region!r}", 0, 1e300)
        if shares[region] <= 0:
            raise NetworkError(f"start {name!r} share of {region!r} must be above 0")
    top = max(shares.values())  # normalise by the largest first: sums cannot overflow
    total = sum(s / top for s in shares.values())
    return tuple((r, s / top / total) for r, s in shares.items())
