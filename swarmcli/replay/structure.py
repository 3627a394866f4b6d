"""The layout a reader needs before it reads a session log: types and shapes of its parts.

``defects(h5, attrs, raw)`` lists every way in which the root attributes, the frame datasets
and the tables break the layout of schemas/log-v1.md so badly that reading them would fail or
mislead (a string where the outlet list belongs, a (F,) gradient, a plain array as /exits).
Each defect names its part: ``attributes`` and ``frames`` stop info, export and recover
(``LogReader`` refuses such a file unless opened for ``swarm check``), ``exits``, ``events``
and ``state`` only what reads them (recover rebuilds the tables), ``text`` (not UTF-8) only
``swarm check``. An object that cannot even be opened raises (the reader calls the file
corrupt). Pure Python and numpy on the opened file's objects: no h5py import.
"""

from __future__ import annotations

import json
import math
from typing import NamedTuple

import numpy as np

from swarmcli.replay import format as fmt

FATAL = ("attributes", "frames")  # without these nothing can be read
JSON_OBJECTS = ("parameters", "parameter_units", "flow_info")
TABLE_FIELDS = {  # name -> (field, dtype kinds allowed)
    "exits": (("particle", "iu"), ("time", "f"), ("outlet", "iu")),
    "events": (("time", "f"), ("wall_time", "f"), ("kind", "S"), ("text", "S")),
}
_KIND_WORDS = {"f": "float", "iu": "integer", "S": "byte string"}


class Defect(NamedTuple):
    part: str  # attributes, frames, exits, events or text
    name: str  # the attribute or dataset
    message: str


def defects(h5, attrs: dict, raw_attrs: dict) -> list[Defect]:
    """Every structural defect of an opened log (attrs: plain values, raw_attrs: as read)."""
    out = attribute_defects(attrs)
    out += text_defects(raw_attrs)
    particles = attrs.get("particles")
    n = particles if _is_int(particles) and particles >= 1 else None
    out += frame_defects(h5, n)
    out += table_defects(h5)
    return out


def attribute_defects(attrs: dict) -> list[Defect]:
    out = []
    for key, (kind, _) in fmt.ROOT_ATTRS.items():
        value = attrs.get(key)
        if kind is list:
            ok = isinstance(value, list) and all(isinstance(v, str) for v in value)
            want = "a list of strings"
        elif kind is float:
            ok = _is_number(value)
            want = "a number"
        elif kind is int:
            ok = _is_int(value)
            want = "an integer"
        else:
            ok = isinstance(value, kind)
            want = "a string"
        if not ok:
            out.append(Defect("attributes", key,
                              f"root attribute {key} is {_describe(value)}, not {want}"))
    for key in JSON_OBJECTS:
        value = attrs.get(key)
        if isinstance(value, str) and not isinstance(json_object(value), dict):
            out.append(Defect("attributes", key, f"root attribute {key} is not a JSON object "
                                                 f"(got {_clip(value)!r})"))
    units = json_object(attrs.get("parameter_units"))
    if isinstance(units, dict) and not all(isinstance(v, str) for v in units.values()):
        out.append(Defect("attributes", "parameter_units",
                          "root attribute parameter_units has units that are not strings"))
    params = json_object(attrs.get("parameters"))
    if isinstance(params, dict) and not _is_number(params.get("gradient-limit", 0.0)):
        out.append(Defect("attributes", "parameters", "root attribute parameters has "
                          f"gradient-limit {_clip(repr(params['gradient-limit']))}, not a "
                          "number"))
    n = attrs.get("particles")
    if _is_int(n) and n < 1:
        out.append(Defect("attributes", "particles", f"root attribute particles is {n}, not "
                                                     "1 or more"))
    period = attrs.get("major_period_s")
    if _is_number(period) and not (math.isfinite(period) and period > 0):
        out.append(Defect("attributes", "major_period_s",
                          f"root attribute major_period_s is {period!r}, not a positive time"))
    return out


def text_defects(raw_attrs: dict) -> list[Defect]:
    return [Defect("text", k, f"root attribute {k} is not valid UTF-8")
            for k, v in raw_attrs.items() if not _utf8(v)]


def sample_of(h5) -> np.ndarray | None:
    """The chain indices of a subsampled log's /sample (schemas/log-v1.md, Large swarms), or
    None: no /sample, or not a 1-D integer dataset."""
    try:
        ds = h5["sample"] if "sample" in h5 else None
        if not _is_dataset(ds) or ds.ndim != 1 or ds.dtype.kind not in "iu":
            return None
        return ds[:].astype(np.int64)
    except (KeyError, OSError, RuntimeError, TypeError):
        return None


def frame_defects(h5, particles: int | None) -> list[Defect]:
    """The frame datasets: each a chunked dataset of the right kind and per-frame shape
    (positions and statuses of a subsampled log: one column per sampled chain)."""
    out = []
    sample = sample_of(h5)
    if sample is not None:
        particles = len(sample)
    group = h5["frames"]
    pos = group["positions"]
    pos_dtype = getattr(getattr(pos, "dtype", None), "name", "")
    specs = fmt.frame_fields(pos_dtype if pos_dtype in fmt.POSITION_MISSING else "int16")
    for spec in specs:
        ds, where = group[spec.name], f"/frames/{spec.name}"
        kinds = "f" if np.dtype(spec.dtype).kind == "f" else "iu"
        if not _is_dataset(ds):
            problem = "is not a dataset"
        elif ds.dtype.kind not in kinds or ds.dtype.names is not None:
            problem = f"is {ds.dtype}, not {_KIND_WORDS[kinds]} values"
        elif not _shape_ok(ds.shape, spec.shape, particles):
            problem = f"has shape {ds.shape}, not {_shape_text(spec.shape, particles)}"
        else:
            continue
        out.append(Defect("frames", spec.name, f"{where} {problem}"))
    if _is_dataset(pos) and pos_dtype not in fmt.POSITION_MISSING and not any(
            d.name == "positions" for d in out):
        out.append(Defect("frames", "positions", f"/frames/positions is {pos_dtype}, not "
                                                 "int16 or int32"))
    if _is_dataset(pos) and not any(d.name == "positions" for d in out):
        try:
            offset = np.asarray(pos.attrs["offset_um"])
            ok = offset.shape == (2,) and offset.dtype.kind in "iu"
        except (KeyError, OSError, TypeError, ValueError):
            ok = False
        if not ok:
            out.append(Defect("frames", "positions", "/frames/positions has no offset_um "
                                                     "attribute of 2 integers"))
    return out


def table_defects(h5) -> list[Defect]:
    """The exits and events tables: 1-D datasets of compound rows with the spec's fields; the
    state a dataset."""
    out = [] if _is_dataset(h5["state"]) else [Defect("state", "state", "/state is not a "
                                                                        "dataset")]
    for name, fields in TABLE_FIELDS.items():
        ds = h5[name]
        want = ", ".join(f for f, _ in fields)
        if not _is_dataset(ds):
            out.append(Defect(name, name, f"/{name} is not a dataset"))
            continue
        names = ds.dtype.names or ()
        bad = [f for f, kinds in fields if f not in names or ds.dtype[f].kind not in kinds]
        if ds.ndim != 1 or bad:
            out.append(Defect(name, name, f"/{name} is {ds.dtype} {ds.shape}, not a table of "
                                          f"rows ({want})"))
    return out


def plain(value):
    """Attribute values as Python objects: str for bytes, list for arrays, int/float scalars;
    invalid UTF-8 (which h5py hands over as surrogate escapes) as replacement characters."""
    if isinstance(value, bytes):
        return value.decode("utf-8", errors="replace")
    if isinstance(value, str):
        try:
            value.encode("utf-8")
        except UnicodeEncodeError:
            try:
                data = value.encode("utf-8", "surrogateescape")
            except UnicodeEncodeError:
                data = value.encode("utf-8", "replace")
            return data.decode("utf-8", "replace")
    if isinstance(value, np.ndarray):
        return [plain(v) for v in value.tolist()]
    if isinstance(value, np.generic):
        return value.item()
    return value


def _no_constant(name: str):
    raise ValueError(f"{name} is not a number JSON allows")


def json_object(text):
    """The JSON value of a text, or None if it is not JSON: not JSON at all, nested too
    deeply for the parser (a RecursionError), or holding NaN or Infinity, which JSON (RFC 8259,
    as schemas/log-v1.md asks) does not have and swarm never writes."""
    try:
        return json.loads(text, parse_constant=_no_constant) if isinstance(text, str) else None
    except (ValueError, RecursionError):
        return None


def _shape_ok(shape: tuple, spec: tuple, particles: int | None) -> bool:
    if len(shape) != 1 + len(spec):
        return False
    return all(want == "N" and (particles is None or got == particles) or got == want
               for got, want in zip(shape[1:], spec, strict=True))


def _shape_text(spec: tuple, particles: int | None) -> str:
    dims = ["frames", *(str(particles if s == "N" and particles else s) for s in spec)]
    return f"({', '.join(dims)})" if spec else "(frames,)"


def _is_dataset(obj) -> bool:
    return all(hasattr(obj, a) for a in ("dtype", "shape", "chunks", "ndim"))


def _is_int(v) -> bool:
    return isinstance(v, int) and not isinstance(v, bool)


def _is_number(v) -> bool:
    return isinstance(v, int | float) and not isinstance(v, bool)


def _utf8(value) -> bool:
    if isinstance(value, str):
        try:
            value.encode("utf-8")
        except UnicodeEncodeError:  # h5py hands invalid UTF-8 over as surrogate escapes
            return False
        return True
    if isinstance(value, bytes):
        try:
            value.decode("utf-8")
        except UnicodeDecodeError:
            return False
        return True
    if isinstance(value, np.ndarray) and value.dtype.kind in "OSU":
        return all(_utf8(v) for v in value.ravel().tolist())
    return True


def _describe(value) -> str:
    if value is None:
        return "missing"
    if isinstance(value, str):
        return f"the string {_clip(value)!r}"
    if isinstance(value, list):
        return f"a list {_clip(repr(value))}"
    return f"{type(value).__name__} {_clip(repr(value))}"


def _clip(text: str, limit: int = 40) -> str:
    return text if len(text) <= limit else text[:limit - 3] + "..."
