"""Centre lines from drawn polylines (SVG, DXF): end points snapped into nodes, T-joins split.

A drawing gives polylines in mm, each with one width. End points closer than ``snap`` become
one node; an end point that lies on another polyline (within ``snap``, away from its ends)
splits that polyline there, so a branch drawn from the middle of a vessel joins it.
"""

from __future__ import annotations

import math

import numpy as np

from swarmcli.errors import ParameterError
from swarmcli.importers.graph import CentreLines, Path


def _split_at_joins(polylines: list[tuple[np.ndarray, float]], snap: float
                    ) -> list[tuple[np.ndarray, float]]:
    ends = [p for xy, _ in polylines for p in (xy[0], xy[-1])]
    out = []
    for xy, width in polylines:
        cuts: list[tuple[int, float, np.ndarray]] = []  # (segment, position along it, point)
        for e in ends:
            if min(math.dist(e, xy[0]), math.dist(e, xy[-1])) <= snap:
                continue
            a, b = xy[:-1], xy[1:]
            d = b - a
            t = np.clip(np.einsum("ij,ij->i", e - a, d) / np.maximum(
                np.einsum("ij,ij->i", d, d), 1e-300), 0, 1)
            foot = a + t[:, None] * d
            dist = np.hypot(*(foot - e).T)
            k = int(np.argmin(dist))
            if dist[k] <= snap:
                cuts.append((k, float(t[k]), foot[k]))
        pieces, current, last = [], [xy[0]], 0
        for k, _, foot in sorted(cuts, key=lambda c: (c[0], c[1])):
            current += list(xy[last + 1:k + 1])
            current.append(foot)
            if len(current) >= 2 and math.dist(current[0], current[-1]) > snap:
                pieces.append(np.array(current))
                current = [foot]
            last = k
        current += list(xy[last + 1:])
        pieces.append(np.array(current))
        out += [(p, width) for p in pieces if len(p) >= 2]
    return out


def _check_bounds(polylines: list[tuple[np.ndarray, float]]) -> None:
    """Refuse, before any arithmetic on them, coordinates and widths a network cannot hold
    (schemas/network-v1.md: within +-10000 mm, widths 0.01 to 1000 mm): 1e308 mm overflowed."""
    from swarmcli.core.network.vessels import MAX_COORD_MM, WIDTH_RANGE_MM

    for xy, width in polylines:
        if not (np.isfinite(xy).all() and np.abs(xy).max() <= MAX_COORD_MM):
            far = float(np.abs(np.where(np.isfinite(xy), xy, np.inf)).max())
            where = f"{far:g} mm from its origin" if math.isfinite(far) else \
                "beyond any finite coordinate"
            raise ParameterError(f"the drawing reaches {where}; allowed: coordinates within "
                                 f"+-{MAX_COORD_MM:g} mm (check --units)")
        if not (math.isfinite(width) and WIDTH_RANGE_MM[0] <= width <= WIDTH_RANGE_MM[1]):
            raise ParameterError(f"a centre line {width:g} mm wide; allowed: widths of "
                                 f"{WIDTH_RANGE_MM[0]:g} to {WIDTH_RANGE_MM[1]:g} mm (check "
                                 "--width and --units)")


def lines_from_polylines(polylines: list[tuple[np.ndarray, float]],
                         frame: tuple[float, float, float, float], snap: float | None = None,
                         notes: list[str] | None = None) -> CentreLines:
    """The centre-line graph of ``polylines`` ((n, 2) mm, width mm) within ``frame``."""
    polylines = [(np.asarray(xy, dtype=float), float(w)) for xy, w in polylines
                 if len(xy) >= 2 and w > 0]
    if not polylines:
        raise ParameterError("the drawing holds no stroked centre line with a width")
    _check_bounds(polylines)
    if snap is None:
        snap = 0.25 * min(w for _, w in polylines)
    polylines = _split_at_joins(polylines, snap)
    nodes: list[np.ndarray] = []

    def node_at(p: np.ndarray) -> int:
        for i, q in enumerate(nodes):
            if math.dist(p, q) <= snap:
                return i
        nodes.append(np.asarray(p, dtype=float))
        return len(nodes) - 1

    paths = []
    for xy, width in polylines:
        a, b = node_at(xy[0]), node_at(xy[-1])
        xy = xy.copy()
        xy[0], xy[-1] = nodes[a], nodes[b]
        keep = np.concatenate([[True], np.hypot(*np.diff(xy, axis=0).T) > 1e-9])
        xy = xy[keep]
        if len(xy) < 2 or (a == b and len(xy) < 4):
            continue
        paths.append(Path(a, b, xy, np.full(len(xy), width)))
    widths = [w for _, w in polylines]
    return CentreLines([tuple(n) for n in nodes], paths, frame,
                       border_mm=max(snap, 0.5 * max(widths)), notes=list(notes or []))
