"""Centre-line graphs in, as vessel tracing tools write them, into 3-D networks (version 2).

- **SWC** (``id type x y z radius parent``, one point per line, ``#`` comments; neuron and
  vessel tracing tools export it): the root (parent -1) is the inlet; points with no child are
  the outlets; points with two children or more are junctions; the points between are a
  vessel's centre line, and its radius is the median of theirs (the junction's own radius
  belongs to the vessel that reaches it).
- **VMTK centre lines** (``.vtp``, through vtk): ``read_vtp``.
- **Node and edge tables** (CSV, as VesselGraph publishes graphs): a node table with ``x, y,
  z`` (or ``pos_x, pos_y, pos_z``) and an optional ``id`` (else the row number from 0), and an
  edge table with ``node1, node2`` and a radius (``radius``, or VesselGraph's ``avgRadiusAvg``);
  edges are straight between their nodes. The inlet is named (``inlet``): a node that ends one
  edge; the other such nodes are the outlets.

Coordinates and radii come in micrometres unless ``units`` says ``mm`` or ``m``. Every problem
is one ``NetworkError`` line: a parent that is not a point, a cycle of parents, several roots
(a disconnected piece), a radius of zero, an edge to an unknown node.
"""

from __future__ import annotations

import csv
import io
import json
from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from swarmcli.errors import NetworkError

UNITS_TO_MM = {"um": 1e-3, "mm": 1.0, "m": 1e3}
MAX_POINTS = 2_000_000


def _scale(units: str) -> float:
    if units not in UNITS_TO_MM:
        raise NetworkError(f"--units {units!r}; allowed: {', '.join(UNITS_TO_MM)}")
    return UNITS_TO_MM[units]


@dataclass
class _Point:
    id: int
    xyz: np.ndarray  # mm
    radius: float  # mm
    parent: int


def read_swc(text: str, source: str, units: str = "um") -> list[_Point]:
    scale = _scale(units)
    points: dict[int, _Point] = {}
    for number, line in enumerate(text.splitlines(), 1):
        line = line.split("#", 1)[0].strip()
        if not line:
            continue
        parts = line.split()
        try:
            pid, _, x, y, z, r, parent = (int(parts[0]), int(parts[1]), *map(float, parts[2:6]),
                                          int(parts[6]))
        except (ValueError, IndexError):
            raise NetworkError(f"{source}, line {number}: {line[:60]!r} is not 'id type x y z "
                               "radius parent'") from None
        if len(parts) != 7 or not np.isfinite([x, y, z, r]).all():
            raise NetworkError(f"{source}, line {number}: {line[:60]!r} is not seven finite "
                               "values 'id type x y z radius parent'")
        if pid in points:
            raise NetworkError(f"{source}, line {number}: point {pid} is given twice")
        if r <= 0:
            raise NetworkError(f"{source}, line {number}: point {pid} has radius {r:g}; a "
                               "lumen needs a radius above 0")
        points[pid] = _Point(pid, np.array([x, y, z]) * scale, r * scale, parent)
        if len(points) > MAX_POINTS:
            raise NetworkError(f"{source}: more than {MAX_POINTS:,} points")
    if not points:
        raise NetworkError(f"{source} holds no points (SWC: 'id type x y z radius parent' per "
                           "line)")
    roots = [p.id for p in points.values() if p.parent == -1]
    for p in points.values():
        if p.parent != -1 and p.parent not in points:
            raise NetworkError(f"{source}: point {p.id}'s parent {p.parent} is not a point")
    if len(roots) != 1:
        raise NetworkError(f"{source}: {len(roots)} roots (parent -1)"
                           + (f", {', '.join(map(str, roots[:5]))}: the tree has a "
                              "disconnected piece" if roots else ": the parents form a cycle")
                           + "; allowed: one root, the inlet")
    for p in points.values():  # every chain of parents must reach the root
        seen, q = set(), p
        while q.parent != -1:
            if q.id in seen:
                raise NetworkError(f"{source}: the parents of point {p.id} form a cycle")
            seen.add(q.id)
            q = points[q.parent]
    return list(points.values())


def swc_network(points: list[_Point], name: str, description: str = "") -> dict[str, Any]:
    """The version-2 document of an SWC tree."""
    by_id = {p.id: p for p in points}
    children: dict[int, list[int]] = {p.id: [] for p in points}
    for p in points:
        if p.parent != -1:
            children[p.parent].append(p.id)
    root = next(p.id for p in points if p.parent == -1)
    if len(children[root]) != 1:
        raise NetworkError(f"the root, point {root}, has {len(children[root])} children; the "
                           "inlet must end exactly one vessel")
    nodes: dict[str, list[float]] = {}
    vessels: list[dict[str, Any]] = []

    def node(pid: int) -> str:
        key = f"n{pid}"
        nodes.setdefault(key, [round(float(v), 9) for v in by_id[pid].xyz])
        return key

    todo = [root]
    while todo:
        start = todo.pop()
        for child in sorted(children[start]):
            chain = [child]
            while len(children[chain[-1]]) == 1:
                chain.append(children[chain[-1]][0])
            radius = float(np.median([by_id[c].radius for c in chain]))
            vessels.append({"from": node(start), "to": node(chain[-1]),
                            "radius": round(radius, 9),
                            **({"points": [[round(float(v), 9) for v in by_id[c].xyz]
                                           for c in chain[:-1]]} if len(chain) > 1 else {})})
            todo.append(chain[-1])
    leaves = sorted(p.id for p in points if not children[p.id])
    return _document(name, description, nodes, vessels, f"n{root}", [f"n{i}" for i in leaves])


def _document(name: str, description: str, nodes: dict, vessels: list, inlet: str,
              outlets: list[str]) -> dict[str, Any]:
    return {"format": "swarm-network", "version": 2, "name": name,
            "description": description, "units": "mm", "nodes": nodes, "vessels": vessels,
            "inlet": inlet, "outlets": outlets, "goal": outlets[0]}


def _rows(text: str, source: str, needed: Iterable[tuple[str, ...]]) -> tuple[list[dict],
                                                                                list[str]]:
    """The rows of a CSV table and, for each group of alternative column names, the one it
    has."""
    reader = csv.DictReader(io.StringIO(text))
    columns = [c.strip() for c in reader.fieldnames or []]
    reader.fieldnames = columns
    chosen = []
    for names in needed:
        found = next((n for n in names if n in columns), None)
        if found is None:
            raise NetworkError(f"{source}: no column {' or '.join(names)}; columns: "
                               f"{', '.join(columns[:12]) or 'none'}")
        chosen.append(found)
    return list(reader), chosen


def _float(row: dict, column: str, source: str, number: int) -> float:
    try:
        v = float(row[column])
    except (TypeError, ValueError):
        raise NetworkError(f"{source}, row {number}: {column} = {row.get(column)!r} is not a "
                           "number") from None
    if not np.isfinite(v):
        raise NetworkError(f"{source}, row {number}: {column} is not finite")
    return v


def table_network(nodes_text: str, edges_text: str, nodes_source: str, edges_source: str,
                  inlet: str, name: str, units: str = "um", description: str = ""
                  ) -> dict[str, Any]:
    """The version-2 document of node and edge tables (VesselGraph style)."""
    scale = _scale(units)
    rows, (cx, cy, cz) = _rows(nodes_text, nodes_source,
                               [("x", "pos_x"), ("y", "pos_y"), ("z", "pos_z")])
    has_id = bool(rows) and "id" in rows[0]
    nodes: dict[str, list[float]] = {}
    for i, row in enumerate(rows):
        key = str(row["id"]).strip() if has_id else str(i)
        if key in nodes:
            raise NetworkError(f"{nodes_source}, row {i + 1}: node {key} is given twice")
        nodes[key] = [_float(row, c, nodes_source, i + 1) * scale for c in (cx, cy, cz)]
    if not nodes:
        raise NetworkError(f"{nodes_source} holds no nodes")
    rows, (c1, c2, cr) = _rows(edges_text, edges_source,
                               [("node1",), ("node2",), ("radius", "avgRadiusAvg")])
    edges: list[tuple[str, str, float]] = []
    degree = dict.fromkeys(nodes, 0)
    for i, row in enumerate(rows):
        a, b = str(row[c1]).strip(), str(row[c2]).strip()
        for end in (a, b):
            if end not in nodes:
                raise NetworkError(f"{edges_source}, row {i + 1}: node {end!r} is not in "
                                   f"{nodes_source}")
        r = _float(row, cr, edges_source, i + 1) * scale
        if r <= 0:
            raise NetworkError(f"{edges_source}, row {i + 1}: radius {r:g} mm; a lumen needs "
                               "a radius above 0")
        edges.append((a, b, r))
        degree[a] += 1
        degree[b] += 1
    if inlet not in nodes:
        raise NetworkError(f"--inlet {inlet!r} is not a node of {nodes_source}")
    if degree[inlet] != 1:
        raise NetworkError(f"--inlet {inlet!r} ends {degree[inlet]} edges; the inlet must end "
                           "exactly one")
    vessels = _chains(edges, nodes, degree, inlet)
    kept = {v[k] for v in vessels for k in ("from", "to")}
    used = {k: [round(float(c), 9) for c in v] for k, v in nodes.items() if k in kept}
    outlets = [k for k in used if degree[k] == 1 and k != inlet]
    if not outlets:
        raise NetworkError(f"{edges_source}: no node other than the inlet ends one edge: no "
                           "outlet")
    return _document(name, description, used, vessels, inlet, outlets)


def _chains(edges: list[tuple[str, str, float]], nodes: dict, degree: dict, inlet: str
            ) -> list[dict[str, Any]]:
    """The vessels of a graph: runs of edges through nodes that join exactly two (their
    positions become the vessel's centre-line points, its radius the median of the edges'),
    from the inlet outwards; a run with no end of another degree (a ring) starts anywhere."""
    at: dict[str, list[int]] = {n: [] for n in nodes}
    for i, (a, b, _) in enumerate(edges):
        at[a].append(i)
        at[b].append(i)
    used = [False] * len(edges)
    out: list[dict[str, Any]] = []
    starts = [inlet, *sorted(n for n in nodes if degree[n] not in (0, 2) and n != inlet)]
    for start in [*starts, *sorted(n for n in nodes if degree[n] == 2)]:
        for first in at[start]:
            if used[first]:
                continue
            node, edge, inner, radii = start, first, [], []
            while True:
                used[edge] = True
                a, b, r = edges[edge]
                radii.append(r)
                node = b if a == node else a
                if degree[node] != 2 or node == start:
                    break
                nxt = next((e for e in at[node] if not used[e]), None)
                if nxt is None:
                    break
                inner.append(node)
                edge = nxt
            vessel: dict[str, Any] = {"from": start, "to": node,
                                      "radius": round(float(np.median(radii)), 9)}
            if inner:
                vessel["points"] = [[round(float(c), 9) for c in nodes[k]] for k in inner]
            out.append(vessel)
    return out


def read_vtp(path: Path, units: str = "mm", inlet: str = "auto",
             name: str = "", description: str = "") -> dict[str, Any]:
    """The version-2 document of VMTK centre lines (``.vtp``: polylines with the point array
    ``MaximumInscribedSphereRadius``), read through vtk (the extra ``swarmcli[centrelines]``).

    One polyline per vessel, as VMTK's branch extractor splits them: lines are joined where
    their end points meet (within a micrometre); a line's inner points are its vessel's
    points, its radius the median of the inscribed spheres' after its first point. The inlet is
    the first point of the first line (``auto``) or the end nearest ``X,Y,Z`` (mm); the other
    ends met by one line are the outlets. Lines that start together and run along each other
    (one per outlet, from the inlet, as vmtkcenterlines writes before branch splitting) are
    refused: split them into branches first."""
    import importlib.util

    if importlib.util.find_spec("vtkmodules") is None:
        raise NetworkError(f"reading {path} needs vtk, which is not installed; allowed: pip "
                           "install 'swarmcli[centrelines]'")
    from vtkmodules.util.numpy_support import vtk_to_numpy
    from vtkmodules.vtkIOXML import vtkXMLPolyDataReader

    scale = _scale(units)
    reader = vtkXMLPolyDataReader()
    if not reader.CanReadFile(str(path)):
        raise NetworkError(f"{path} is not a VTK XML PolyData file (.vtp)")
    reader.SetFileName(str(path))
    reader.Update()
    data = reader.GetOutput()
    if data is None or data.GetNumberOfPoints() == 0 or data.GetNumberOfLines() == 0:
        raise NetworkError(f"{path} holds no polylines (VMTK centre lines are lines)")
    radii_array = data.GetPointData().GetArray("MaximumInscribedSphereRadius")
    if radii_array is None:
        raise NetworkError(f"{path} has no point array MaximumInscribedSphereRadius (the "
                           "radius VMTK gives each centre-line point)")
    points = vtk_to_numpy(data.GetPoints().GetData()).astype(float) * scale
    radii = vtk_to_numpy(radii_array).astype(float) * scale
    cells = data.GetLines()
    offsets = vtk_to_numpy(cells.GetOffsetsArray()).astype(int)
    connectivity = vtk_to_numpy(cells.GetConnectivityArray()).astype(int)
    lines = [connectivity[a:b] for a, b in zip(offsets[:-1], offsets[1:], strict=True)]
    if not (np.isfinite(points).all() and np.isfinite(radii).all()):
        raise NetworkError(f"{path}: points or radii hold NaN or infinite values")
    lines = [ln for ln in lines if len(ln) >= 2]
    ends: list[np.ndarray] = []

    def end_node(p: np.ndarray) -> str:
        for k, q in enumerate(ends):
            if np.linalg.norm(p - q) <= 1e-3:  # a micrometre, in mm
                return f"e{k}"
        ends.append(p)
        return f"e{len(ends) - 1}"

    vessels = []
    starts = {}
    for k, ln in enumerate(lines):
        a, b = end_node(points[ln[0]]), end_node(points[ln[-1]])
        second = points[ln[1]]
        if a in starts and np.linalg.norm(second - starts[a]) <= 1e-3:
            raise NetworkError(f"{path}: lines {list(starts).index(a)} and {k} start together "
                               "and run along each other (one line per outlet, before branch "
                               "splitting); allowed: one line per vessel (vmtkbranchextractor)")
        starts.setdefault(a, second)
        r = float(np.median(radii[ln[1:]]))
        if r <= 0:
            raise NetworkError(f"{path}: line {k} has radius {r:g} mm; a lumen needs a radius "
                               "above 0")
        vessel: dict[str, Any] = {"from": a, "to": b, "radius": round(r, 9)}
        if len(ln) > 2:
            vessel["points"] = [[round(float(c), 9) for c in points[j]] for j in ln[1:-1]]
        vessels.append(vessel)
    nodes = {f"e{k}": [round(float(c), 9) for c in p] for k, p in enumerate(ends)}
    degree = dict.fromkeys(nodes, 0)
    for v in vessels:
        degree[v["from"]] += 1
        degree[v["to"]] += 1
    if inlet == "auto":
        first = "e0"
    else:
        try:
            at = np.array([float(c) for c in inlet.split(",")])
        except ValueError:
            at = np.zeros(0)
        if at.shape != (3,) or not np.isfinite(at).all():
            raise NetworkError(f"--inlet {inlet!r}: allowed: auto or X,Y,Z in mm")
        first = min(nodes, key=lambda k: float(np.linalg.norm(np.array(nodes[k]) - at)))
    if degree[first] != 1:
        raise NetworkError(f"the inlet {first} at {nodes[first]} mm ends {degree[first]} lines; "
                           "the inlet must end exactly one")
    outlets = [k for k in nodes if degree[k] == 1 and k != first]
    if not outlets:
        raise NetworkError(f"{path}: no end other than the inlet: no outlet")
    return _document(name or path.stem, description, nodes, vessels, first, outlets)


def write(doc: dict[str, Any], source: str) -> str:
    """The document's text, checked by the network reader (a disconnected piece, a zero-length
    vessel, ... refused here, before anything is written)."""
    from swarmcli.core.network.tubes import parse_tubes

    text = json.dumps(doc, indent=1) + "\n"
    parse_tubes(text, source)
    return text


def read_text(path: Path) -> str:
    from swarmcli.fileio import refuse_special_file

    if path.is_dir():
        raise NetworkError(f"{path} is a folder, not a file")
    refuse_special_file(path, "input", allowed="a regular file", error=NetworkError)
    try:
        return path.read_text(encoding="utf-8-sig")
    except FileNotFoundError:
        raise NetworkError(f"{path} does not exist") from None
    except (OSError, UnicodeDecodeError) as e:
        raise NetworkError(f"{path} cannot be read ({getattr(e, 'strerror', None) or e})"
                           ) from None
