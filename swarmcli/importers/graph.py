"""Centre-line graph to network document: simplification, width segments, inlet and outlets.

Every importer (image, SVG, DXF) reduces its input to ``CentreLines``: graph nodes (junctions
and free ends, in mm) joined by sampled centre-line paths that carry a width at each sample.
``to_document`` turns that into a network file (schemas/network-v1.md): each path becomes a
chain of straight vessels within ``tolerance`` of the centre line (Douglas-Peucker), split
further where the width drifts by more than ``width_tolerance`` (relative), so a curved vessel
is a chain of short vessels and a tapering one a chain of segments of different widths.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field

import numpy as np

from swarmcli.errors import NetworkError, ParameterError

NDIGITS = 4  # mm: 0.1 um, far below any pixel or drawing tolerance
SHORT_PIECE = 0.25  # widths: a shorter piece at a junction is merged into its neighbour


@dataclass
class Path:
    """A centre line from graph node ``a`` to ``b``: samples (n, 2) in mm, widths (n,) in mm;
    the first and last sample are the nodes' positions."""

    a: int
    b: int
    xy: np.ndarray
    width: np.ndarray

    def length(self) -> float:
        return float(np.sum(np.hypot(*np.diff(self.xy, axis=0).T)))


@dataclass
class CentreLines:
    """What an importer found: nodes (mm), paths between them, the frame of the picture
    (xmin, ymin, xmax, ymax in mm) whose edges count as its border, and notes to print."""

    nodes: list[tuple[float, float]]
    paths: list[Path]
    frame: tuple[float, float, float, float]
    border_mm: float
    notes: list[str] = field(default_factory=list)


@dataclass
class Imported:
    """The network document and what to say about it."""

    document: dict
    summary: dict


def parse_point_list(text: str, what: str) -> list[tuple[float, float]]:
    """``"x,y;x,y"`` in mm, each pair finite."""
    points = []
    for part in text.split(";"):
        xy = part.strip().split(",")
        try:
            x, y = (float(v) for v in xy)
        except ValueError:
            raise ParameterError(f"{what} {text!r}; allowed: auto or x,y in mm "
                                 "(several as \"x,y;x,y\")") from None
        if not (math.isfinite(x) and math.isfinite(y)):
            raise ParameterError(f"{what} {text!r}; allowed: finite x,y in mm")
        points.append((x, y))
    return points


def _degrees(n: int, paths: list[Path]) -> list[int]:
    degree = [0] * n
    for p in paths:
        degree[p.a] += 1
        degree[p.b] += 1
    return degree


def _components(n: int, paths: list[Path]) -> list[set[int]]:
    import networkx as nx

    g = nx.MultiGraph()
    g.add_edges_from((p.a, p.b) for p in paths)
    return [set(c) for c in nx.connected_components(g)]


def keep_largest(lines: CentreLines) -> CentreLines:
    """Only the connected part with the longest centre lines; the rest is noted as dropped."""
    parts = _components(len(lines.nodes), lines.paths)
    if len(parts) <= 1:
        return lines
    lengths = [sum(p.length() for p in lines.paths if p.a in part) for part in parts]
    best = parts[int(np.argmax(lengths))]
    dropped = len(parts) - 1
    lines.paths = [p for p in lines.paths if p.a in best]
    lines.notes.append(f"dropped {dropped} piece(s) not connected to the largest network "
                       f"({sum(lengths) - max(lengths):.3g} mm of centre line)")
    return lines


def _chord_distance(xy: np.ndarray) -> np.ndarray:
    a, b = xy[0], xy[-1]
    d = b - a
    n = math.hypot(*d)
    if n < 1e-12:
        return np.hypot(*(xy - a).T)
    return np.abs(d[0] * (xy[:, 1] - a[1]) - d[1] * (xy[:, 0] - a[0])) / n


def _change_point(w: np.ndarray) -> int:
    """The split index (1..n-2) that best separates w into two runs of different mean."""
    n = len(w)
    c = np.cumsum(w)
    k = np.arange(1, n - 1)
    left = c[k - 1] / k
    right = (c[-1] - c[k - 1]) / (n - k)
    return int(k[np.argmax(k * (n - k) * (left - right) ** 2)])


def segment_path(xy: np.ndarray, w: np.ndarray, tolerance: float,
                 width_tolerance: float) -> list[int]:
    """Indices of the samples kept: every piece between two of them is within ``tolerance``
    (mm) of its chord and its widths within ``width_tolerance`` of their median."""
    n = len(xy)
    keep = {0, n - 1}
    todo = [(0, n - 1)]
    while todo:
        i, j = todo.pop()
        if j - i < 2:
            continue
        d = _chord_distance(xy[i:j + 1])
        k = int(np.argmax(d))
        if d[k] > tolerance:
            s = i + k
        else:
            ws = w[i:j + 1]
            lo, hi = np.percentile(ws, [10, 90])
            if hi - lo <= width_tolerance * float(np.median(ws)):
                continue
            s = i + _change_point(ws)
        keep.add(s)
        todo += [(i, s), (s, j)]
    return sorted(keep)


def _arc(xy: np.ndarray) -> np.ndarray:
    return np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(xy, axis=0).T))])


def _pieces(path: Path, free: tuple[bool, bool], tolerance: float,
            width_tolerance: float) -> tuple[list[int], list[tuple[float, float]]]:
    """The samples kept as nodes, and each piece's widths at its two ends (mm)."""
    keep = segment_path(path.xy, path.width, tolerance, width_tolerance)
    s = _arc(path.xy)

    def width(i, j):
        return float(np.median(path.width[keep[i]:keep[j] + 1]))

    # a free end's vessel at least as long as it is wide, so that its flat end cap lies on the
    # wall and not inside the next vessel of the chain (schemas/network-v1.md)
    if free[0]:
        while len(keep) > 2 and s[keep[1]] - s[keep[0]] < width(0, 1):
            del keep[1]
    if free[1]:
        while len(keep) > 2 and s[keep[-1]] - s[keep[-2]] < width(-2, -1):
            del keep[-2]
    # at a junction, a first piece much shorter than wide is where the centre line bends into
    # the junction (a pixel or two off the legs' crossing): merged into the next piece
    if not free[0]:
        while len(keep) > 2 and s[keep[1]] - s[keep[0]] < SHORT_PIECE * width(0, 1):
            del keep[1]
    if not free[1]:
        while len(keep) > 2 and s[keep[-1]] - s[keep[-2]] < SHORT_PIECE * width(-2, -1):
            del keep[-2]
    if path.a == path.b and len(keep) < 4:  # a ring through one node: keep it a ring
        keep = sorted({0, *(int(np.searchsorted(s, f * s[-1])) for f in (1 / 3, 2 / 3)),
                       len(s) - 1})
    widths = [width(i, i + 1) for i in range(len(keep) - 1)]
    return keep, _tapered(_level(keep, widths, path.width, width_tolerance))


def _vessel(u: str, v: str, ends: tuple[float, float]) -> dict:
    """A vessel of the document: ``width`` at u, and ``width_to`` at v where it tapers."""
    w_from, w_to = (round(max(w, 0.01), NDIGITS) for w in ends)
    out = {"from": u, "to": v, "width": w_from}
    if w_to != w_from:
        out["width_to"] = w_to
    return out


def _tapered(widths: list[float]) -> list[tuple[float, float]]:
    """Each piece's widths at its ends: the levelled width, and where it changes from one
    piece to the next, the second piece tapers from the first one's width to its own
    (schemas/network-v1.md ``width_to``), so that the wall has no step there."""
    return [(widths[k - 1] if k and widths[k - 1] != w else w, w)
            for k, w in enumerate(widths)]


def _level(keep: list[int], widths: list[float], samples: np.ndarray,
           width_tolerance: float) -> list[float]:
    """The pieces' widths, levelled: a run of consecutive pieces, each within
    ``width_tolerance`` of the run's median, shares the median of its samples. A width step
    between two pieces is a ledge on the vessel wall, where a chain pressed on the wall is
    held; only a real change of width (beyond the tolerance) keeps one."""
    out: list[float] = []
    start = 0
    for k in range(1, len(widths) + 1):
        if k < len(widths):
            middle = float(np.median(widths[start:k + 1]))
            if all(abs(w - middle) <= width_tolerance * middle for w in widths[start:k + 1]):
                continue
        out += [float(np.median(samples[keep[start]:keep[k] + 1]))] * (k - start)
        start = k
    return out


def _choose(ends: dict[int, tuple[float, float]], wanted: list[tuple[float, float]],
            what: str) -> list[int]:
    chosen = []
    for x, y in wanted:
        best = min(ends, key=lambda k: math.dist(ends[k], (x, y)))
        if best in chosen:
            raise ParameterError(f"{what} {x:g},{y:g}: its nearest free end ({ends[best][0]:.3f},"
                                 f"{ends[best][1]:.3f}) is chosen already; allowed: distinct "
                                 "free ends")
        chosen.append(best)
    return chosen


def _on_border(p: tuple[float, float], frame, border: float) -> bool:
    x0, y0, x1, y1 = frame
    return min(p[0] - x0, x1 - p[0], p[1] - y0, y1 - p[1]) <= border


def choose_ends(lines: CentreLines, inlet: str, outlets: str
                ) -> tuple[int, list[int], list[int]]:
    """(inlet, outlets, dead ends) among the free ends, as the options say."""
    degree = _degrees(len(lines.nodes), lines.paths)
    ends = {i: lines.nodes[i] for i, d in enumerate(degree) if d == 1}
    if len(ends) < 2:
        raise ParameterError(f"found {len(ends)} free end(s); a network needs at least two "
                             "(an inlet and an outlet)")
    if inlet.strip().lower() == "auto":
        start = min(ends, key=lambda k: (ends[k][0], ends[k][1]))
    else:
        start = _choose(ends, parse_point_list(inlet, "--inlet")[:1], "--inlet")[0]
    others = {k: v for k, v in ends.items() if k != start}
    mode = outlets.strip().lower()
    if mode == "all":
        out = list(others)
    elif mode == "auto":
        out = [k for k, p in others.items() if _on_border(p, lines.frame, lines.border_mm)]
        if not out:
            raise ParameterError(
                "--outlets auto: no free end other than the inlet lies on the border; "
                "allowed: --outlets all or --outlets \"x,y;x,y\" (mm)")
    else:
        out = _choose(others, parse_point_list(outlets, "--outlets"), "--outlets")
    if mode in ("all", "auto"):
        out.sort(key=lambda k: (-round(others[k][1], 3), others[k][0]))  # top to bottom
    dead = [k for k in others if k not in out]
    return start, out, dead


def to_document(lines: CentreLines, *, name: str, description: str, inlet: str = "auto",
                outlets: str = "auto", tolerance: float = 0.01,
                width_tolerance: float = 0.2) -> Imported:
    """The network document of ``lines`` (validated by ``parse_network``) and its summary."""
    from swarmcli.core.network.vessels import parse_network

    lines = keep_largest(lines)
    if not lines.paths:
        raise ParameterError("found no vessel centre line")
    start, outs, dead = choose_ends(lines, inlet, outlets)
    degree = _degrees(len(lines.nodes), lines.paths)
    names: dict[int, str] = {start: "in"}
    names.update({k: f"o{i + 1}" for i, k in enumerate(outs)})
    names.update({k: f"d{i + 1}" for i, k in enumerate(dead)})
    junctions = [i for i, d in enumerate(degree) if d > 1]
    names.update({k: f"j{i + 1}" for i, k in enumerate(junctions)})
    nodes = {names[i]: lines.nodes[i] for i in sorted(names, key=lambda i: names[i])
             if degree[i] > 0}
    vessels: list[tuple[str, str, tuple[float, float]]] = []
    pairs: set[frozenset] = set()
    count = 0
    for path in lines.paths:
        keep, widths = _pieces(path, (degree[path.a] == 1, degree[path.b] == 1), tolerance,
                               width_tolerance)
        if len(keep) == 2 and frozenset((path.a, path.b)) in pairs:  # a second path, same ends
            keep = [0, len(path.xy) // 2, len(path.xy) - 1]
            widths = [(widths[0][1], widths[0][1])] * 2
        chain = [names[path.a]]
        for k in keep[1:-1]:
            count += 1
            chain.append(f"n{count}")
            nodes[chain[-1]] = tuple(path.xy[k])
        chain.append(names[path.b])
        for u, v, ends in zip(chain[:-1], chain[1:], widths, strict=True):
            vessels.append((u, v, ends))
        pairs.add(frozenset((path.a, path.b)))
    doc = {
        "format": "swarm-network", "version": 1, "name": name, "description": description,
        "units": "mm",
        "nodes": {k: [round(float(x), NDIGITS) + 0.0, round(float(y), NDIGITS) + 0.0]
                  for k, (x, y) in nodes.items()},
        "vessels": [_vessel(u, v, ends) for u, v, ends in vessels],
        "inlet": "in", "outlets": [names[k] for k in outs], "goal": names[outs[0]],
    }
    try:
        parse_network(json.dumps(doc), source=f"{name}.json")
    except NetworkError as e:
        raise NetworkError(f"the imported network is not usable: {e}") from None
    parts = _components(len(lines.nodes), lines.paths)
    widths_mm = [w for v in doc["vessels"] for w in (v["width"], v.get("width_to", v["width"]))]
    summary = {
        "nodes": len(doc["nodes"]), "vessels": len(doc["vessels"]),
        "width_mm": [min(widths_mm), max(widths_mm)],
        "centre_line_mm": round(sum(p.length() for p in lines.paths), 3),
        "loops": len(lines.paths) - sum(len(p) for p in parts) + len(parts),
        "free_ends": [{"node": names[k], "at_mm": doc["nodes"][names[k]],
                       "role": "inlet" if k == start else "outlet" if k in outs else "dead end"}
                      for k in [start, *outs, *dead]],
        "notes": list(lines.notes),
    }
    return Imported(doc, summary)


def summary_lines(summary: dict) -> list[str]:
    """What an import found, as lines for the terminal."""
    lo, hi = summary["width_mm"]
    out = [f"{summary['nodes']} nodes, {summary['vessels']} vessels, widths {lo:g} to {hi:g} mm, "
           f"{summary['centre_line_mm']:g} mm of centre line, {summary['loops']} loop(s)"]
    ends = summary["free_ends"]
    out.append(f"{len(ends)} free ends:")
    for e in ends:
        x, y = e["at_mm"]
        out.append(f"  {e['node']:<5} ({x:.3f}, {y:.3f}) mm  {e['role']}")
    out += [f"note: {n}" for n in summary["notes"]]
    return out
