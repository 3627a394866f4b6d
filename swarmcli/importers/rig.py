"""Rig calibrations in, in the forms labs have them (schemas/rig-v1.md).

- **Field maps** as text, one file per coil (a folder of them, in the order of their names):
  line 1 the number of points, line 2 the grid's size (nx ny nz), three lines of min and max per
  axis in metres, then one row ``x y z Bx By Bz`` per point, in T per A of that coil, in any
  order (lexicographic and serpentine scans both occur: each row is placed by its position).
- **Multipole models** (MPEM) as YAML, as the ETH Zurich Multi-Scale Robotics Lab's systems
  write them: coils ``Coil_0``, ``Coil_1``, ... (in the order a ``Coil_List`` gives, if any),
  each of point dipoles ``Src_0``, ... (or as its ``Source_List`` names them) with
  ``Source_Position`` (m), ``Source_Direction`` and ``B_Coeff``; ``A_Coeff`` must be absent or
  ``~``; an ``Offset`` entry, of the same form, is a field that does not depend on the
  currents; ``Workspace_Dimensions`` the calibrated box.
- **A swarm rig file** (TOML, ``format = "swarm-rig"``): ``kind = "ideal"`` with ``field_mT``
  and ``gradient_mT_per_m`` (the paper's assumption), or ``kind = "maps"`` / ``"mpem"`` naming
  the calibration (``path``, relative to the file).
- **Built-in names**: ``ideal`` (the paper's), ``minimag-maps`` and ``minimag-mpem`` (a real
  8-coil calibration shipped in ``swarmcli/rigs/minimag``, with its licence).

Every problem with a file is one ``RigError`` line naming the file and what is allowed.
"""

from __future__ import annotations

import hashlib
import math
import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from swarmcli.core.field.maps import FieldMaps
from swarmcli.core.field.mpem import Multipole, Sources
from swarmcli.core.field.rig import CoilRig, IdealRig, full_gradient
from swarmcli.errors import RigError
from swarmcli.fileio import refuse_special_file

RIGS = Path(__file__).resolve().parent.parent / "rigs"
BUILT_IN = {"ideal": RIGS / "ideal.toml", "minimag-maps": RIGS / "minimag" / "field-maps",
            "minimag-mpem": RIGS / "minimag" / "MINIMAG_E090094.yaml"}
FORMAT = "swarm-rig"
VERSION = 1
ALLOWED = ("a folder of field maps (.txt, one per coil), a field map, an MPEM model (.yaml), "
           "a swarm rig file (.toml) or " + ", ".join(BUILT_IN))
MAX_POINTS = 10_000_000  # a grid larger than this is not a calibration (and would not fit)
MAX_COORDINATE_M = 1.0  # a workspace beyond a metre: positions in mm, not m
MAX_FIELD_T_PER_A = 1.0  # no electromagnet makes a tesla per ampere


@dataclass
class Calibration:
    """A rig as read: the model, where it came from, and the files' digest."""

    rig: CoilRig | IdealRig
    source: str
    form: str  # "maps" | "mpem" | "ideal"
    sha256: str
    files: list[str] = field(default_factory=list)


def read_calibration(spec: str | Path) -> Calibration:
    """The calibration a path or built-in name gives."""
    text = str(spec)
    if text in BUILT_IN:
        cal = read_calibration(BUILT_IN[text])
        cal.source = text
        if cal.form == "maps":  # a folder's name says less than the built-in's
            cal.rig.name = text
        return cal
    path = Path(spec)
    shown = text if len(text) <= 80 else f"{text[:60]}... ({len(text)} characters)"
    try:
        path.stat()
    except (OSError, ValueError) as e:  # missing, a name too long, a NUL byte
        why = getattr(e, "strerror", None) or "not a usable path"
        raise RigError(f"rig {shown} does not exist ({why}); allowed: {ALLOWED}") from None
    if path.is_dir():
        return _read_map_folder(path)
    refuse_special_file(path, "rig", allowed=ALLOWED, error=RigError)
    suffix = path.suffix.lower()
    if suffix in (".yaml", ".yml"):
        return _read_mpem(path)
    if suffix == ".toml":
        return _read_rig_file(path)
    return _read_map_files([path], str(path))


# -- field maps -------------------------------------------------------------------------------

@dataclass
class _Map:
    path: Path
    axes: tuple[np.ndarray, np.ndarray, np.ndarray]
    values: np.ndarray  # (nx, ny, nz, 3)


def _numbers(line: str, count: int, path: Path, number: int, what: str) -> list[float]:
    parts = line.split()
    try:
        values = [float(p) for p in parts]
    except ValueError:
        values = []
    if len(values) != count or not all(math.isfinite(v) for v in values):
        raise RigError(f"field map {path}, line {number}: {line.strip()[:80]!r} is not "
                       f"{what}")
    return values


def _read_text(path: Path) -> str:
    try:
        data = path.read_bytes()
    except OSError as e:
        raise RigError(f"rig {path} cannot be read ({e.strerror or e})") from None
    if b"\0" in data[:65536]:
        raise RigError(f"rig {path} is a binary file; allowed: {ALLOWED}")
    return data.decode("utf-8", errors="replace")


def read_map(path: Path) -> _Map:
    """One coil's map, checked: its header, its grid and one finite row per node."""
    lines = _read_text(path).splitlines()
    if len(lines) < 5:
        raise RigError(f"field map {path} has {len(lines)} lines, not a header of 5 (points, "
                       "grid size, min/max per axis) and its rows")
    count = _numbers(lines[0], 1, path, 1, "the number of points")[0]
    size = _numbers(lines[1], 3, path, 2, "the grid size (nx ny nz)")
    if not count.is_integer() or not all(s.is_integer() and s >= 4 for s in size):
        raise RigError(f"field map {path}: {int(count) if count.is_integer() else count} "
                       f"points on a grid of {' x '.join(f'{s:g}' for s in size)}: the grid "
                       "needs whole sizes of 4 nodes or more per axis (a tricubic fit)")
    nx, ny, nz = (int(s) for s in size)
    if nx * ny * nz != count or count > MAX_POINTS:
        raise RigError(f"field map {path}: {int(count)} points, but the grid {nx} x {ny} x "
                       f"{nz} has {nx * ny * nz}" if count <= MAX_POINTS else
                       f"field map {path}: {int(count)} points; at most {MAX_POINTS:,}")
    bounds = [_numbers(lines[2 + a], 2, path, 3 + a, f"the min and max of {'xyz'[a]} (m)")
              for a in range(3)]
    for a, (lo, hi) in enumerate(bounds):
        if not lo < hi:
            raise RigError(f"field map {path}: the {'xyz'[a]} range {lo:g} .. {hi:g} m is "
                           "empty; min must be below max")
        if max(abs(lo), abs(hi)) > MAX_COORDINATE_M:
            raise RigError(f"field map {path}: the {'xyz'[a]} range {lo:g} .. {hi:g} is in "
                           "metres beyond 1 m; positions are in metres (mm divided by 1000)")
    rows = [ln for ln in lines[5:] if ln.strip()]
    if len(rows) != count:
        raise RigError(f"field map {path} has {len(rows)} rows of points; its header says "
                       f"{int(count)}")
    try:
        table = np.array([[float(v) for v in ln.split()] for ln in rows], dtype=np.float64)
    except ValueError:
        bad = next(i for i, ln in enumerate(rows) if not _is_row(ln))
        raise RigError(f"field map {path}, line {6 + bad}: {rows[bad].strip()[:80]!r} is not "
                       "six numbers x y z Bx By Bz") from None
    if table.ndim != 2 or table.shape[1] != 6:
        bad = next(i for i, ln in enumerate(rows) if len(ln.split()) != 6)
        raise RigError(f"field map {path}, line {6 + bad}: {rows[bad].strip()[:80]!r} is not "
                       "six numbers x y z Bx By Bz")
    finite = np.isfinite(table).all(axis=1)
    if not finite.all():
        bad = int(np.argmin(finite))
        raise RigError(f"field map {path}, line {6 + bad}: {rows[bad].strip()[:80]!r} holds "
                       "NaN or infinite values")
    axes = tuple(np.linspace(lo, hi, n) for (lo, hi), n in zip(bounds, (nx, ny, nz),
                                                               strict=True))
    index = []
    for a in range(3):
        step = (bounds[a][1] - bounds[a][0]) / ((nx, ny, nz)[a] - 1)
        pos = (table[:, a] - bounds[a][0]) / step
        near = np.rint(pos)
        off = np.abs(pos - near) > 1e-3
        off |= (near < 0) | (near > (nx, ny, nz)[a] - 1)
        if off.any():
            bad = int(np.argmax(off))
            raise RigError(f"field map {path}, line {6 + bad}: {'xyz'[a]} = {table[bad, a]:g} "
                           f"m is not a node of the header's grid ({bounds[a][0]:g} .. "
                           f"{bounds[a][1]:g} m in {(nx, ny, nz)[a]} nodes)")
        index.append(near.astype(np.int64))
    flat = np.ravel_multi_index(tuple(index), (nx, ny, nz))
    seen = np.bincount(flat, minlength=nx * ny * nz)
    if (seen != 1).any():
        twice = np.flatnonzero(seen > 1)
        node = np.unravel_index(int(twice[0] if len(twice) else np.argmin(seen)), (nx, ny, nz))
        at = ", ".join(f"{axes[a][node[a]] * 1e3:g}" for a in range(3))
        what = "twice" if len(twice) else "not at all"
        raise RigError(f"field map {path}: the node at ({at}) mm is given {what}; a map has "
                       "one row per node")
    values = np.empty((nx * ny * nz, 3))
    values[flat] = table[:, 3:]
    if np.abs(values).max() > MAX_FIELD_T_PER_A:
        raise RigError(f"field map {path}: a field of {np.abs(values).max():g} per ampere; the "
                       "format is tesla per ampere (mT/A divided by 1000)")
    return _Map(path, axes, values.reshape(nx, ny, nz, 3))  # type: ignore[arg-type]


def _is_row(line: str) -> bool:
    try:
        return len([float(v) for v in line.split()]) == 6
    except ValueError:
        return False


def _natural(path: Path) -> list[Any]:
    return [int(t) if t.isdigit() else t for t in re.split(r"(\d+)", path.name)]


def _read_map_folder(folder: Path) -> Calibration:
    files = sorted((p for p in folder.iterdir() if p.is_file() and p.suffix.lower() == ".txt"
                    and not p.name.startswith(".")), key=_natural)
    if not files:
        raise RigError(f"rig folder {folder} holds no field maps (.txt, one per coil); "
                       f"allowed: {ALLOWED}")
    return _read_map_files(files, str(folder))


def _read_map_files(files: list[Path], source: str) -> Calibration:
    maps = [read_map(p) for p in files]
    first = maps[0]
    for m in maps[1:]:
        if m.values.shape != first.values.shape or not all(
                np.allclose(a, b, rtol=0, atol=1e-9) for a, b in zip(m.axes, first.axes,
                                                                       strict=True)):
            raise RigError(f"field maps {first.path.name} and {m.path.name} are on different "
                           f"grids ({_grid(first)}; {_grid(m)}); the coils of a rig share one")
    workspace = np.array([[a[0], a[-1]] for a in first.axes])
    values = np.stack([m.values for m in maps], axis=-1)
    rig = FieldMaps(name=Path(source).name, coils=[m.path.stem for m in maps],
                    workspace=workspace, kind="maps", axes=first.axes, values=values)
    return Calibration(rig, source, "maps", _digest(files), [str(p) for p in files])


def _grid(m: _Map) -> str:
    shape = " x ".join(str(len(a)) for a in m.axes)
    span = ", ".join(f"{a[0] * 1e3:g}..{a[-1] * 1e3:g}" for a in m.axes)
    return f"{m.path.name}: {shape} nodes over {span} mm"


def _digest(files: list[Path]) -> str:
    h = hashlib.sha256()
    for p in files:
        h.update(p.read_bytes())
    return h.hexdigest()


# -- multipole models -------------------------------------------------------------------------

def _yaml(path: Path) -> dict:
    try:
        import yaml
    except ImportError:
        raise RigError(f"reading {path} needs PyYAML, which is not installed; allowed: pip "
                       "install pyyaml") from None
    try:
        doc = yaml.safe_load(_read_text(path))
    except yaml.YAMLError as e:
        where = getattr(e, "problem_mark", None)
        at = f" at line {where.line + 1}" if where is not None else ""
        raise RigError(f"MPEM model {path} is not YAML{at}: "
                       f"{getattr(e, 'problem', None) or type(e).__name__}") from None
    except RecursionError:
        raise RigError(f"MPEM model {path} is nested too deeply to be a model") from None
    if not isinstance(doc, dict):
        raise RigError(f"MPEM model {path} is not a mapping of coils (Coil_0, Coil_1, ...)")
    return doc


def _vector(value: Any, n: int, path: Path, where: str, what: str = "MPEM model"
            ) -> np.ndarray:
    try:
        v = np.array(value, dtype=np.float64)
    except (TypeError, ValueError):
        v = np.array([])
    if v.shape != (n,) or not np.isfinite(v).all():
        raise RigError(f"{what} {path}: {where} is {str(value)[:60]!r}, not {n} finite "
                       "numbers")
    return v


def _sources(entry: Any, path: Path, name: str) -> Sources:
    if not isinstance(entry, dict):
        raise RigError(f"MPEM model {path}: {name} is not a mapping of sources (Src_0, ...)")
    names = entry.get("Source_List")
    if names is None:
        names = sorted((k for k in entry if re.fullmatch(r"Src_\d+", str(k))),
                       key=lambda k: int(str(k)[4:]))
    if not isinstance(names, list) or not names:
        raise RigError(f"MPEM model {path}: {name} has no sources (Src_0, ... with "
                       "Source_Position, Source_Direction and B_Coeff)")
    positions, directions, coefficients = [], [], []
    for src in names:
        s = entry.get(src)
        where = f"{name}.{src}"
        if not isinstance(s, dict):
            raise RigError(f"MPEM model {path}: {where} is listed but not given")
        if s.get("A_Coeff") not in (None, [], [None]):
            raise RigError(f"MPEM model {path}: {where} has an A_Coeff (a monopole term); "
                           "allowed: dipole sources (B_Coeff) only")
        for key in ("Source_Position", "Source_Direction", "B_Coeff"):
            if key not in s:
                raise RigError(f"MPEM model {path}: {where} lacks {key}")
        coeff = s["B_Coeff"] if isinstance(s["B_Coeff"], list) else [s["B_Coeff"]]
        if len(coeff) != 1:
            raise RigError(f"MPEM model {path}: {where} has {len(coeff)} B_Coeff terms; "
                           "allowed: one (a dipole; higher orders are not implemented)")
        positions.append(_vector(s["Source_Position"], 3, path, f"{where}.Source_Position"))
        d = _vector(s["Source_Direction"], 3, path, f"{where}.Source_Direction")
        if np.linalg.norm(d) == 0:
            raise RigError(f"MPEM model {path}: {where}.Source_Direction is zero")
        directions.append(d / np.linalg.norm(d))
        coefficients.append(_vector(coeff, 1, path, f"{where}.B_Coeff")[0])
    return Sources(np.array(positions), np.array(directions), np.array(coefficients))


def _read_mpem(path: Path) -> Calibration:
    doc = _yaml(path)
    coils = doc.get("Coil_List")
    if coils is None:
        coils = sorted((k for k in doc if re.fullmatch(r"Coil_\d+", str(k))),
                       key=lambda k: int(str(k)[5:]))
    if not isinstance(coils, list) or not coils:
        raise RigError(f"MPEM model {path} has no coils (Coil_0, Coil_1, ... or a Coil_List)")
    missing = [c for c in coils if c not in doc]
    if missing:
        raise RigError(f"MPEM model {path}: {missing[0]} is listed in Coil_List but not given")
    sources = [_sources(doc[c], path, str(c)) for c in coils]
    offset = _sources(doc["Offset"], path, "Offset") if doc.get("Offset") is not None else None
    ws = doc.get("Workspace_Dimensions")
    try:
        workspace = np.array(ws, dtype=np.float64)
    except (TypeError, ValueError):
        workspace = np.array([])
    if workspace.shape != (3, 2) or not np.isfinite(workspace).all() or not (
            workspace[:, 0] < workspace[:, 1]).all():
        raise RigError(f"MPEM model {path}: Workspace_Dimensions is {str(ws)[:60]!r}, not "
                       "three (min, max) pairs in m")
    rig = Multipole(name=str(doc.get("System_Name") or path.stem), coils=[str(c) for c in coils],
                    workspace=workspace, kind="mpem", coil_sources=sources,
                    offset_sources=offset)
    return Calibration(rig, str(path), "mpem", _digest([path]), [str(path)])


# -- swarm rig files --------------------------------------------------------------------------

def _read_rig_file(path: Path) -> Calibration:
    import tomllib

    try:
        doc = tomllib.loads(_read_text(path))
    except tomllib.TOMLDecodeError as e:
        raise RigError(f"rig file {path} is not TOML: {e}") from None
    if doc.get("format") != FORMAT:
        raise RigError(f"rig file {path} is not a swarm rig file (format = {FORMAT!r})")
    if doc.get("version") != VERSION:
        raise RigError(f"rig file {path} has version {doc.get('version')!r}; this swarm reads "
                       f"version {VERSION}")
    kind = doc.get("kind")
    if kind in ("maps", "mpem"):
        target = doc.get("path")
        if not isinstance(target, str) or not target:
            raise RigError(f"rig file {path}: kind {kind!r} needs path = the calibration")
        cal = read_calibration(path.parent / target)
        if cal.form != kind:
            raise RigError(f"rig file {path}: path {target!r} is a {cal.form} calibration, not "
                           f"{kind}")
        cal.rig.name = str(doc.get("name") or cal.rig.name)
        cal.source = str(path)
        return cal
    if kind != "ideal":
        raise RigError(f"rig file {path}: kind {kind!r}; allowed: ideal, maps, mpem")
    b = _vector(doc.get("field_mT"), 3, path, "field_mT", "rig file") * 1e-3
    g = full_gradient(_vector(doc.get("gradient_mT_per_m"), 5, path, "gradient_mT_per_m",
                              "rig file") * 1e-3)
    rig = IdealRig(name=str(doc.get("name") or path.stem), field_T=b, gradient_T_per_m=g)
    return Calibration(rig, str(path), "ideal", _digest([path]), [str(path)])
