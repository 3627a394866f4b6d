"""What a vessel network is made of, and what is wrong with a network file: the figures of
``swarm network show`` (vessels, the narrowest, the step and grid it allows, loops, dead ends)
and the problems of ``swarm network check`` (the file's, then the geometry rules).

Pure: numpy and shapely on a Network or on the parts ``validate_network`` could build; no I/O.
The figures are in mm (and um for the grid), as the key names say; the Network is in metres.
"""

from __future__ import annotations

import heapq
import json
import math
from dataclasses import dataclass, field

import numpy as np
import shapely
from shapely.geometry import Polygon

from swarmcli.core.network.geometry import (
    DEFAULT_SPACING_M,
    MAX_STEP_FRACTION,
    MIN_CELLS_ACROSS,
    convex_pieces,
)
from swarmcli.core.network.vessels import MM, Draft, Network, StartRegion, validate_network

# A start region with more than this share of its square outside the vessels is a problem
# for ``check`` (``load_network`` refuses only one almost wholly outside).
REGION_OUTSIDE_SHARE = 0.01


def loops(nodes: dict, vessels: tuple) -> list[list[str]]:
    """The graph's independent cycles (a cycle basis: vessels - nodes + components of them),
    each as its nodes in order around it. One per vessel outside a breadth-first spanning
    forest: that vessel and the forest's path between its ends."""
    adjacent: dict[str, list[str]] = {n: [] for n in nodes}
    for a, b, _ in vessels:
        adjacent[a].append(b)
        adjacent[b].append(a)
    parent: dict[str, str | None] = {}
    depth: dict[str, int] = {}
    tree: set[frozenset] = set()
    for root in nodes:
        if root in parent:
            continue
        parent[root], depth[root] = None, 0
        todo = [root]
        while todo:
            nxt = []
            for n in todo:
                for m in adjacent[n]:
                    if m not in parent:
                        parent[m], depth[m] = n, depth[n] + 1
                        tree.add(frozenset((n, m)))
                        nxt.append(m)
            todo = nxt
    cycles = []
    for a, b, _ in vessels:
        if frozenset((a, b)) in tree:
            continue
        left, right = [a], [b]  # climb from both ends to their common ancestor
        while left[-1] != right[-1]:
            if depth[left[-1]] >= depth[right[-1]]:
                left.append(parent[left[-1]])
            else:
                right.append(parent[right[-1]])
        cycles.append(left + right[-2::-1])
    return cycles


def free_ends(nodes: dict, vessels: tuple) -> list[str]:
    """Nodes where exactly one vessel ends."""
    degree = {n: 0 for n in nodes}
    for a, b, _ in vessels:
        degree[a] += 1
        degree[b] += 1
    return [n for n, d in degree.items() if d == 1]


def dead_ends(network: Network) -> list[str]:
    """Free ends that are neither the inlet nor an outlet: closed, the flow stands there."""
    ends = {network.inlet, *network.outlets}
    return [n for n in free_ends(network.nodes, network.vessels) if n not in ends]


def _vessel_mm(i: int, vessel: tuple, nodes: dict,
               ends: tuple[float, float] | None = None) -> dict:
    """A vessel in mm: ``width_mm`` is its narrowest, ``width_from_mm`` and ``width_to_mm``
    its widths at its two nodes (equal unless it tapers)."""
    a, b, w = vessel
    w_from, w_to = ends or (w, w)
    return {"index": i, "from": a, "to": b, "length_mm": math.dist(nodes[a], nodes[b]) / MM,
            "width_mm": w / MM, "width_from_mm": w_from / MM, "width_to_mm": w_to / MM}


def _region_mm(r: StartRegion) -> dict:
    return {"center_mm": [r.center[0] / MM, r.center[1] / MM], "size_mm": r.size / MM,
            "angle_deg": math.degrees(r.angle)}


def summary(network: Network) -> dict:
    """Everything ``swarm network show`` prints, as one JSON-ready dict (lengths in mm)."""
    nodes, vessels = network.nodes, network.vessels
    widths = [w for _, _, w in vessels]
    narrow = int(np.argmin(widths))
    description = json.loads(network.text).get("description")
    used = {n for v in vessels for n in v[:2]}
    x0, y0, x1, y1 = network.polygon.bounds
    ends = network.widths_at()
    rows = [_vessel_mm(i, v, nodes, ends[i]) for i, v in enumerate(vessels)]
    return {
        "network": network.name,
        "source": network.source,
        "description": description if isinstance(description, str) else None,
        "nodes_mm": {n: [x / MM, y / MM] for n, (x, y) in nodes.items()},
        "vessels": rows,
        "inlet": network.inlet,
        "outlets": list(network.outlets),
        "goal": network.goal,
        "start_regions": {k: _region_mm(r) for k, r in network.regions.items()},
        "starts": {k: dict(mix) for k, mix in network.starts.items()},
        "narrowest_vessel": _vessel_mm(narrow, vessels[narrow], nodes, ends[narrow]),
        "vessels_as_narrow": sum(w == widths[narrow] for w in widths),
        "max_minor_step_mm": MAX_STEP_FRACTION * widths[narrow] / MM,
        "max_grid_spacing_um": widths[narrow] / MM / MIN_CELLS_ACROSS * 1e3,
        "min_cells_across": MIN_CELLS_ACROSS,
        "loop_count": len(vessels) - len(used) + _components(used, vessels),
        "loops": loops(nodes, vessels),
        "dead_ends": dead_ends(network),
        "centre_line_length_mm": sum(v["length_mm"] for v in rows),
        "area_mm2": network.polygon.area / MM ** 2,
        "bounds_mm": [x0 / MM, y0 / MM, x1 / MM, y1 / MM],
    }


def _components(used: set, vessels: tuple) -> int:
    root = {n: n for n in used}

    def find(n: str) -> str:
        while root[n] != n:
            root[n] = root[root[n]]
            n = root[n]
        return n

    for a, b, _ in vessels:
        root[find(a)] = find(b)
    return len({find(n) for n in used})


def overlapping_vessels(nodes: dict, vessels: tuple,
                        end_widths: tuple[tuple[float, float], ...] = ()
                        ) -> list[tuple[int, int]]:
    """Pairs of vessels (indices) whose strips intersect although they share no node and lie
    further apart along the network than their two widths: a short cut the file does not
    describe. Vessels near each other along the network (a finely digitised bend is a chain of
    short vessels that overlap) are not counted."""
    rects = [Polygon(q) for q in convex_pieces(nodes, vessels, end_widths)[:len(vessels)]]
    tree = shapely.STRtree(rects)
    adjacent: dict[str, list[tuple[str, float]]] = {n: [] for n in nodes}
    for a, b, _ in vessels:
        adjacent[a].append((b, math.dist(nodes[a], nodes[b])))
        adjacent[b].append((a, math.dist(nodes[a], nodes[b])))
    out = []
    for i, j in zip(*tree.query(rects, predicate="intersects"), strict=True):
        if i >= j or set(vessels[i][:2]) & set(vessels[j][:2]):
            continue
        if rects[i].intersection(rects[j]).area <= 1e-6 * min(vessels[i][2], vessels[j][2]) ** 2:
            continue  # corners that only touch
        reach = vessels[i][2] + vessels[j][2]
        if _along(adjacent, vessels[i][:2], set(vessels[j][:2]), reach) > reach:
            out.append((int(i), int(j)))
    return out


def _along(adjacent: dict, starts: tuple, goals: set, limit: float) -> float:
    """The shortest centre-line distance from any of ``starts`` to any of ``goals``
    (Dijkstra, given up beyond ``limit``: then infinity)."""
    best = {s: 0.0 for s in starts}
    heap = [(0.0, s) for s in starts]
    while heap:
        d, n = heapq.heappop(heap)
        if n in goals:
            return d
        if d > limit or d > best.get(n, math.inf):
            continue
        for m, length in adjacent[n]:
            if d + length < best.get(m, math.inf):
                best[m] = d + length
                heapq.heappush(heap, (d + length, m))
    return math.inf


def narrow_vessels(vessels: tuple, spacing_m: float = DEFAULT_SPACING_M) -> list[int]:
    """Vessels (indices) narrower than MIN_CELLS_ACROSS cells of the grid spacing (m)."""
    return [i for i, (_, _, w) in enumerate(vessels) if w < MIN_CELLS_ACROSS * spacing_m]


def regions_reaching_out(regions: dict[str, StartRegion], polygon: Polygon
                         ) -> list[tuple[str, float]]:
    """Start regions with more than REGION_OUTSIDE_SHARE of their square outside the vessels,
    with that share."""
    out = []
    for name, r in regions.items():
        share = 1 - Polygon(r.corners()).intersection(polygon).area / r.size ** 2
        if share > REGION_OUTSIDE_SHARE:
            out.append((name, share))
    return out


@dataclass
class Check:
    """The outcome of ``check_network``: every problem, and the network where the file loads."""

    problems: list[str] = field(default_factory=list)
    network: Network | None = None


def check_network(text: str, source: str = "<string>",
                  spacing_m: float = DEFAULT_SPACING_M) -> Check:
    """Every problem of a network file's text: those ``load_network`` refuses (all of them,
    not only the first), then the geometry rules on the parts that could be built: vessels
    that overlap where they should not, start regions reaching outside the vessels, vessels
    narrower than MIN_CELLS_ACROSS cells of the grid spacing (m)."""
    draft = validate_network(text, source)
    return Check(draft.problems + geometry_problems(draft, spacing_m), draft.network)


def geometry_problems(draft: Draft, spacing_m: float = DEFAULT_SPACING_M) -> list[str]:
    """The rules ``check`` adds to the file's, on what ``validate_network`` built."""
    nodes, vessels, problems = draft.nodes, draft.vessels, []
    if vessels:
        for i, j in overlapping_vessels(nodes, vessels, draft.end_widths):
            (a, b, _), (c, d, _) = vessels[i], vessels[j]
            problems.append(f"vessels {i} ({a}-{b}) and {j} ({c}-{d}) overlap but share no "
                            "node: the region joins them where the file does not")
        for i in narrow_vessels(vessels, spacing_m):
            a, b, w = vessels[i]
            problems.append(
                f"vessel {i} ({a}-{b}) is {w / MM:g} mm wide, narrower than the grid allows: "
                f"{MIN_CELLS_ACROSS} cells of {spacing_m * 1e6:g} um need at least "
                f"{MIN_CELLS_ACROSS * spacing_m / MM:g} mm (or --grid-spacing at most "
                f"{w / MIN_CELLS_ACROSS * 1e6:g} um)")
    if draft.polygon is not None:
        for name, share in regions_reaching_out(draft.regions, draft.polygon):
            problems.append(f"start region {name!r} reaches outside the vessels: "
                            f"{100 * share:.0f}% of its square lies outside")
    return problems
