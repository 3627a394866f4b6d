"""Flow fields on disk: the field file (NPZ, schemas/flow-field-v1.md), the solve cache, CSV.

A trial's flow field comes from a field file (``--flow-field``), from the cache of solved
fields, or from a fresh solve, which is then cached. The cache lives in ``$SWARM_CACHE_DIR``,
else ``$XDG_CACHE_HOME/swarm``, else ``~/.cache/swarm``, under ``flow/<key>.npz``; the key is a
digest of the network file's content, the grid, the model, the inlet speed, the mesh size, the
fluid's viscosity and density and the solver version (``FlowSpec.key``).
"""

from __future__ import annotations

import contextlib
import datetime as _dt
import io
import json
import math
import os
import zipfile
from collections.abc import Callable, Iterator
from dataclasses import replace
from pathlib import Path

import numpy as np

from swarmcli._version import __version__
from swarmcli.core.flow.fem import SOLVER_VERSION, solver_reynolds_number
from swarmcli.core.flow.field import (
    FEM_MODELS,
    FlowField,
    FlowSpec,
    build_flow,
    flux_summary,
    pulse_speeds,
)
from swarmcli.core.grid.raster import Grid, Raster
from swarmcli.core.network.vessels import Network, parse_network
from swarmcli.errors import DiskFullError, FlowFieldError
from swarmcli.fileio import atomic_path, refuse_special_file, temporaries, write_atomic

FORMAT = "swarm-flow-field"
VERSION = 1
ARRAYS = ("format", "version", "software_version", "created_utc", "network_name",
          "network_sha256", "network_text", "grid", "velocity", "model", "inlet_speed_m_per_s",
          "info")


def cache_dir() -> Path:
    if os.environ.get("SWARM_CACHE_DIR"):
        return Path(os.environ["SWARM_CACHE_DIR"])
    base = os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache"
    return Path(base) / "swarm"


def _flow_cache() -> Path:
    return cache_dir() / "flow"


# -- field files ------------------------------------------------------------------------------

def save_field(path: str | Path, flow: FlowField, network: Network) -> int:
    """Write a field file atomically (a temporary file, then rename); returns its size. No
    room for it (a full disk, a quota, the file-size limit) is a ``DiskFullError``, and the
    file that was there before stays."""
    path = Path(path)
    g = flow.grid
    arrays = {
        "format": np.array(FORMAT), "version": np.array(VERSION),
        "software_version": np.array(__version__),
        "created_utc": np.array(_dt.datetime.now(_dt.UTC).strftime("%Y-%m-%dT%H:%M:%SZ")),
        "network_name": np.array(network.name), "network_sha256": np.array(network.content_hash),
        "network_text": np.array(network.text),
        "grid": np.array([g.x0, g.y0, g.spacing, g.nx, g.ny], dtype=np.float64),
        "velocity": np.asarray(flow.velocity, dtype=np.float64), "model": np.array(flow.model),
        "inlet_speed_m_per_s": np.array(flow.inlet_speed_m_per_s),
        "info": np.array(json.dumps({k: v for k, v in flow.info.items() if k != "cached"},
                                    allow_nan=False)),
    }
    buf = io.BytesIO()
    np.savez_compressed(buf, **arrays)
    data = buf.getvalue()
    what = f"flow field {path}"
    try:
        path.parent.mkdir(parents=True, exist_ok=True)  # the cache's folder, made on first use
    except OSError as e:
        if DiskFullError.matches(e):
            raise DiskFullError.of("flow field", path, e) from None
        raise FlowFieldError(f"cannot write {what}: {e.strerror or e}") from None
    with atomic_path(path, what, error=FlowFieldError) as tmp:
        tmp.write_bytes(data)
    return len(data)


def read_field(path: str | Path) -> dict:
    """The arrays of a field file, checked for format, version and shapes."""
    path = Path(path)
    if path.is_dir():
        raise FlowFieldError(f"flow field {path} is a folder, not a flow-field file (.npz)")
    if not path.is_file():
        raise FlowFieldError(f"flow field {path} does not exist")
    try:
        with path.open("rb") as f:
            magic = f.read(4)
    except OSError as e:
        raise FlowFieldError(f"flow field {path} cannot be read ({e.strerror or e})") from None
    if magic != b"PK\x03\x04":
        raise FlowFieldError(f"{path} is not a swarm flow-field file (an NPZ archive); point "
                             "tables (CSV) go through swarm flow import")
    try:
        with np.load(path, allow_pickle=False) as z:
            missing = [k for k in ARRAYS if k not in z.files]
            if "format" in missing or (not missing and str(z["format"]) != FORMAT):
                raise FlowFieldError(f"{path} is not a swarm flow-field file")
            if missing:
                raise FlowFieldError(f"flow field {path} lacks {', '.join(missing)}")
            doc = {k: z[k] for k in ARRAYS}
    except (zipfile.BadZipFile, ValueError, OSError, EOFError, KeyError) as e:
        raise FlowFieldError(f"{path} is not a readable swarm flow-field file (NPZ): "
                             f"{str(e).splitlines()[0] if str(e) else type(e).__name__}") from None
    version = doc["version"]
    if version.shape != () or version.dtype.kind not in "iu":
        raise FlowFieldError(f"flow field {path}: version {version!r} is not a whole number")
    if int(version) != VERSION:
        raise FlowFieldError(f"flow field {path} has format version {int(version)}; this swarm "
                             f"reads version {VERSION}")
    grid = doc["grid"]
    if grid.shape != (5,) or grid.dtype.kind != "f" or not np.isfinite(grid).all():
        raise FlowFieldError(f"flow field {path}: grid must be 5 finite numbers (x0, y0, "
                             f"spacing, nx, ny), not {grid.dtype} of shape {grid.shape}")
    x0, y0, h, nx, ny = (float(v) for v in grid)
    if not (h > 0 and nx >= 2 and ny >= 2 and nx.is_integer() and ny.is_integer()):
        raise FlowFieldError(f"flow field {path}: grid {list(grid)} is not a grid")
    doc["grid"] = Grid(x0, y0, h, int(nx), int(ny))
    velocity = doc["velocity"]
    if velocity.shape != (int(ny), int(nx), 2) or velocity.dtype.kind != "f":
        raise FlowFieldError(f"flow field {path}: velocity is {velocity.dtype} of shape "
                             f"{velocity.shape}, not float of the grid's {(int(ny), int(nx), 2)}")
    if not np.isfinite(velocity).all():
        raise FlowFieldError(f"flow field {path}: velocity holds NaN or infinite values")
    for key in ("format", "model", "network_text", "network_sha256", "network_name", "info"):
        if doc[key].shape != () or doc[key].dtype.kind != "U":
            raise FlowFieldError(f"flow field {path}: {key} is not a text")
    try:
        doc["info"] = json.loads(str(doc["info"]))
    except json.JSONDecodeError:
        raise FlowFieldError(f"flow field {path}: its info is not JSON") from None
    if not isinstance(doc["info"], dict):
        raise FlowFieldError(f"flow field {path}: its info is not a JSON object")
    return doc


def field_network(path: str | Path, doc: dict | None = None) -> Network:
    """The network a field file was made for (from the copy of its file it holds); ``doc``:
    the file as ``read_field`` gave it, if it has been read already."""
    doc = read_field(path) if doc is None else doc
    return parse_network(str(doc["network_text"]), source=f"{path} (network)")


def load_field(path: str | Path, raster: Raster, doc: dict | None = None) -> FlowField:
    """A field file as the flow field of a raster; it must be for the same network and grid.
    ``doc``: the file as ``read_field`` gave it, if it has been read already (a trial reads
    its field file once: ``setup.prepare_flow``)."""
    return load_field_of(path, raster.network, raster.grid, doc)


def load_field_of(path: str | Path, network: Network, grid: Grid,
                  doc: dict | None = None) -> FlowField:
    """``load_field`` for a network and its grid (``core.grid.grid_of``), without a raster."""
    doc = read_field(path) if doc is None else doc
    if str(doc["network_sha256"]) != network.content_hash:
        raise FlowFieldError(
            f"flow field {path} was made for network {str(doc['network_name'])!r} (another "
            f"file content), not for {network.name!r}; leave out --network to use its own"
        )
    g, r = doc["grid"], grid
    if not math.isclose(g.spacing, r.spacing, rel_tol=1e-9):
        raise FlowFieldError(
            f"flow field {path} is on a grid of {g.spacing * 1e6:g} um; this trial uses "
            f"{r.spacing * 1e6:g} um (set --grid-spacing to match)"
        )
    tol = 1e-6 * r.spacing
    if (g.nx, g.ny) != (r.nx, r.ny) or abs(g.x0 - r.x0) > tol or abs(g.y0 - r.y0) > tol:
        raise FlowFieldError(
            f"flow field {path} is on a grid of {g.nx} x {g.ny} nodes from ({g.x0 * 1e3:.6g}, "
            f"{g.y0 * 1e3:.6g}) mm; this network's grid is {r.nx} x {r.ny} from "
            f"({r.x0 * 1e3:.6g}, {r.y0 * 1e3:.6g}) mm"
        )
    velocity = np.ascontiguousarray(doc["velocity"], dtype=np.float64)
    velocity.setflags(write=False)
    speed = doc["inlet_speed_m_per_s"]
    if speed.shape != () or speed.dtype.kind != "f" or not (0 <= float(speed) < math.inf):
        raise FlowFieldError(f"flow field {path}: inlet_speed_m_per_s {speed!r} is not a speed")
    return FlowField(r, velocity, str(doc["model"]), float(speed), doc["info"])


# -- cache ------------------------------------------------------------------------------------

def spec_of(settings) -> FlowSpec:
    """The flow spec of trial settings (settings.TrialSettings)."""
    p = settings.params
    return FlowSpec(settings.flow_model, p.flow_m_per_s, p.mesh_size_m, p.viscosity_Pa_s,
                    p.fluid_density_kg_m3)


def cache_path(raster: Raster, spec: FlowSpec) -> Path:
    """Where the cache keeps the field of a spec (which may not be there yet)."""
    return cache_path_of(raster.network, raster.grid, spec)


def cache_path_of(network: Network, grid: Grid, spec: FlowSpec) -> Path:
    """``cache_path`` for a network and its grid (``core.grid.grid_of``), without a raster."""
    return _flow_cache() / f"{spec.key_of(network, grid)}.npz"


def cached_field(network: Network, grid: Grid, spec: FlowSpec) -> FlowField | None:
    """The cached FEM field of a spec on a network's grid (``core.grid.grid_of``), read without
    a raster, or None where the cache lacks it or cannot read it: ``cached_flow`` then says why
    and solves. What ``cached_flow`` returns from the cache, the same field."""
    if spec.model not in FEM_MODELS:
        return None
    path = cache_path_of(network, grid, spec)
    if not path.is_file():
        return None
    try:
        flow = load_field_of(path, network, grid)
    except FlowFieldError:
        return None
    flow.info["cached"] = True
    return flow


def cached_flow(raster: Raster, spec: FlowSpec, use_cache: bool = True,
                progress: Callable[[str], None] | None = None,
                warn: Callable[[str], None] | None = None) -> FlowField:
    """The flow field of a spec: from the cache when it holds the key, else solved (and kept).

    A Navier-Stokes solve starts from the nearest solution this process holds or the cache
    holds (``core.flow.build_flow``: continuation); the field is the same to the solver's
    tolerance, so it is cached under the same key.
    """
    say = progress or (lambda _: None)
    if spec.model not in FEM_MODELS:
        return build_flow(raster, spec)  # analytic: cheaper to build than to read
    path = cache_path(raster, spec)
    if use_cache and path.is_file():
        try:
            flow = load_field(path, raster)
            flow.info["cached"] = True
            say(f"flow field from the cache: {path}")
            return flow
        except FlowFieldError as e:
            if warn:
                warn(f"ignoring a damaged cache file ({e}); solving again")
    nearby = _nearest_cached(raster, spec) if use_cache and spec.model == "navier-stokes" else []
    flow = build_flow(raster, spec, say, nearby=nearby)
    if use_cache:
        try:  # a cache that cannot keep the field (a full disk) does not stop the trial
            save_field(path, flow, raster.network)
        except (FlowFieldError, DiskFullError) as e:
            if warn:
                warn(f"the solved field is not cached: {e}")
    flow.info["cached"] = False
    return flow


def with_pulse_fields(raster: Raster, flow: FlowField, spec: FlowSpec, params,
                      use_cache: bool = True, progress: Callable[[str], None] | None = None,
                      warn: Callable[[str], None] | None = None) -> FlowField:
    """The flow with what a pulsatile inflow of params (pulse-amplitude A) needs besides it:
    a Navier-Stokes field also solved at v_f (1 - A) and v_f (1 + A), from the cache or
    solved (engine.Pulse interpolates between them); any other flow as it is (scaled)."""
    a = params.pulse_amplitude
    if a == 0.0 or flow.model != "navier-stokes":
        return flow
    others = [cached_flow(raster, replace(spec, inlet_speed_m_per_s=speed), use_cache,
                          progress, warn)
              for speed in pulse_speeds(flow.inlet_speed_m_per_s, a) if speed > 0.0]
    return replace(flow, at_speeds=tuple(others))


def _nearest_cached(raster: Raster, spec: FlowSpec, count: int = 2) -> list[FlowField]:
    """The cached Navier-Stokes fields of the same network, grid, mesh size and solver at the
    Reynolds numbers nearest the spec's, nearer than Stokes (Re 0), at most ``count``: where a
    solve may start from (``build_flow``). Only the small parts of each cache file are read,
    then those fields; a file that cannot be read is passed over."""
    folder = _flow_cache()
    if not folder.is_dir():
        return []
    target = solver_reynolds_number(spec.inlet_speed_m_per_s, spec.viscosity_Pa_s,
                                    spec.density_kg_m3)
    g, h = raster.grid, raster.network.content_hash
    near: list[tuple[float, Path]] = []
    for path in folder.glob("[!.]*.npz"):
        try:
            with np.load(path, allow_pickle=False) as z:
                if (str(z["model"]) != "navier-stokes" or str(z["network_sha256"]) != h
                        or not np.array_equal(z["grid"], [g.x0, g.y0, g.spacing, g.nx, g.ny])):
                    continue
                info = json.loads(str(z["info"]))
                speed = float(z["inlet_speed_m_per_s"])
            if (info.get("solver") != SOLVER_VERSION
                    or not math.isclose(info["mesh_size_m"], spec.mesh_size_m, rel_tol=1e-9)):
                continue
            re = solver_reynolds_number(speed, float(info["viscosity_Pa_s"]),
                                        float(info["density_kg_m3"]))
        except (OSError, ValueError, KeyError, TypeError, EOFError, zipfile.BadZipFile):
            continue
        if re > 0 and abs(re - target) < target:
            near.append((abs(re - target), path))
    out = []
    for _, path in sorted(near)[:count]:
        try:
            out.append(load_field(path, raster))
        except FlowFieldError:
            continue
    return out


def clear_cache() -> tuple[int, int]:
    """Remove every cached flow field; returns (files, bytes) removed."""
    files = size = 0
    folder = _flow_cache()
    if folder.is_dir():
        # a temporary keeps the suffix, so "*.npz" matches those a killed solve left, too
        for p in sorted({*folder.glob("*.npz"), *temporaries(folder, "*.npz")}):
            size += p.stat().st_size
            p.unlink()
            files += 1
    return files, size


# -- CSV tables -------------------------------------------------------------------------------

def read_table(path: str | Path, raster: Raster, length_unit: str | None = None,
               velocity_unit: str | None = None, solution: str | None = None,
               plane: float | None = None, plane_tolerance: float | None = None,
               warn: Callable[[str], None] | None = None) -> FlowField:
    """Import a point table (any dialect of ``core.cfd_tables``) as a flow field on the raster's
    grid; ``solution``, ``plane`` and ``plane_tolerance`` as ``core.flow_import.parse_table``."""
    from swarmcli.core.flow.field import imported_flow
    from swarmcli.core.flow.imported import parse_table

    path = Path(path)
    text = decode_table(table_bytes(path), path)
    xy, uv, info = parse_table(text, str(path), length_unit, velocity_unit, solution, plane,
                               plane_tolerance, warn)
    return imported_flow(raster, xy, uv, str(path), info)


def table_stat(path: Path, name: str = "table", allowed: str = "a CSV point table"
               ) -> os.stat_result:
    """A table file's stat, once it is known to be a readable regular file (FlowFieldError,
    in one line naming ``name`` and the path: a folder, a FIFO, which would block the read,
    a missing or unreadable file)."""
    if path.is_dir():
        raise FlowFieldError(f"{name} {path} is a folder, not a table")
    refuse_special_file(path, name, allowed=allowed, error=FlowFieldError)
    with _read_errors(path, name):
        return path.stat()


def table_bytes(path: Path, name: str = "table", allowed: str = "a CSV point table") -> bytes:
    """A table file's bytes, refused as ``table_stat`` refuses it."""
    table_stat(path, name, allowed)
    with _read_errors(path, name):
        return path.read_bytes()


@contextlib.contextmanager
def _read_errors(path: Path, name: str) -> Iterator[None]:
    """A missing or unreadable table file as one line naming ``name`` and the path."""
    try:
        yield
    except FileNotFoundError:
        raise FlowFieldError(f"{name} {path} does not exist") from None
    except OSError as e:
        raise FlowFieldError(f"{name} {path} cannot be read ({e.strerror or e})") from None


def decode_table(data: bytes, path: Path) -> str:
    """The text of a table: UTF-16 after its byte-order mark, else UTF-8 (with or without a
    BOM), else the Windows code page cp1252 (COMSOL and Fluent on Windows write it)."""
    if data[:2] in (b"\xff\xfe", b"\xfe\xff"):
        try:
            return data.decode("utf-16")
        except UnicodeDecodeError:
            raise FlowFieldError(f"table {path} is not valid UTF-16 text") from None
    if b"\0" in data[:65536]:
        raise FlowFieldError(f"table {path} is a binary file, not a text table of points and "
                             "their velocities")
    try:
        return data.decode("utf-8-sig")
    except UnicodeDecodeError:
        return data.decode("cp1252", errors="replace")


def write_table(path: str | Path, flow: FlowField, raster: Raster, stride: int = 1) -> int:
    """Write the field at the grid nodes inside the vessels (every stride-th node) as CSV."""
    g = flow.grid
    inside = np.zeros(g.shape, dtype=bool)
    inside[::stride, ::stride] = raster.inside[::stride, ::stride]
    iy, ix = np.nonzero(inside)
    table = np.column_stack([g.x0 + ix * g.spacing, g.y0 + iy * g.spacing,
                             flow.velocity[iy, ix, 0], flow.velocity[iy, ix, 1]])
    summary = flux_summary(flow, raster)
    head = (f"# swarm {__version__} flow field: network {raster.network.name} "
            f"(sha256 {raster.network.content_hash[:16]}), model {flow.model}, inlet speed "
            f"{flow.inlet_speed_m_per_s:g} m/s, key {flow.info.get('key', '')}\n"
            f"# {len(table)} grid nodes inside the vessels, spacing {g.spacing * 1e6:g} um x "
            f"{stride}; max speed {summary['max_speed_m_per_s']:.6g} m/s\n"
            "x (m),y (m),u (m/s),v (m/s)\n")
    buf = io.StringIO()
    np.savetxt(buf, table, delimiter=",", fmt="%.9g")
    write_atomic(Path(path), head + buf.getvalue(), error=FlowFieldError)
    return len(table)
