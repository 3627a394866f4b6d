"""``swarm check``: read-only validation of a session log against schemas/log-v1.md.

``check_log(path)`` opens the file with the reader (an unreadable file raises LogFileError) and
returns every way in which it breaks the spec, and whether it was closed. Frames are checked in
chunk-aligned blocks, so large logs need little memory.
"""

from __future__ import annotations

import datetime as dt
import hashlib
import json
from dataclasses import dataclass, field

import numpy as np

from swarmcli.replay import format as fmt
from swarmcli.replay.reader import LogReader
from swarmcli.replay.session import MODES
from swarmcli.replay.summary import differences

MAX_LISTED = 20  # problems listed per file; the rest are counted


@dataclass
class CheckResult:
    path: str
    state: str = ""
    frames: int = 0
    problems: list[str] = field(default_factory=list)  # breaks the spec
    unclean: list[str] = field(default_factory=list)  # not closed by its writer

    @property
    def valid(self) -> bool:
        return not self.problems

    @property
    def ok(self) -> bool:
        return self.valid and not self.unclean

    def to_dict(self) -> dict:
        return {"path": self.path, "valid": self.valid, "closed": not self.unclean,
                "state": self.state, "frames": self.frames, "problems": self.problems,
                "unclean": self.unclean}

    def text(self) -> str:
        head = (f"{self.path}: {'valid' if self.valid else 'INVALID'} {fmt.FORMAT_NAME} "
                f"v{fmt.FORMAT_VERSION}, {self.frames} frames, state {self.state!r}")
        if self.ok:
            return head + (", closed cleanly" if self.state == "closed" else ", recovered copy")
        shown = self.unclean + self.problems
        lines = [head] + [f"  - {p}" for p in shown[:MAX_LISTED]]
        if len(shown) > MAX_LISTED:
            lines.append(f"  ... and {len(shown) - MAX_LISTED} more")
        return "\n".join(lines)


def check_log(path) -> CheckResult:
    """Validate a log; raises LogFileError if it cannot be read at all."""
    with LogReader(path) as log:
        res = CheckResult(str(path), log.state, log.frames)
        _check_attributes(log, res.problems)
        _check_datasets(log, res.problems)
        first_exit, last_status = _check_frames(log, res.problems)
        _check_exits(log, first_exit, last_status, res.problems)
        _check_events(log, res.problems)
        _check_close(log, res)
    return res


def _check_attributes(log: LogReader, problems: list[str]) -> None:
    a = log.attrs
    for key, (kind, _) in fmt.ROOT_ATTRS.items():
        ok = isinstance(a[key], kind) or (kind is float and isinstance(a[key], int))
        if not ok or isinstance(a[key], bool):
            problems.append(f"root attribute {key} is {type(a[key]).__name__}, not "
                            f"{kind.__name__}")
    for key in ("parameters", "parameter_units", "flow_info", "network"):
        try:
            if not isinstance(json.loads(str(a[key])), dict):
                problems.append(f"root attribute {key} is not a JSON object")
        except ValueError:
            problems.append(f"root attribute {key} is not valid JSON")
    if hashlib.sha256(str(a["network"]).encode()).hexdigest() != a["network_sha256"]:
        problems.append("network_sha256 does not match the network attribute")
    if not log.outlets or log.goal not in log.outlets:
        problems.append(f"goal {log.goal!r} is not one of the outlets {list(log.outlets)}")
    if log.particles < 1 or log.parameters.get("particles") != log.particles:
        problems.append(f"particles = {log.particles} disagrees with the parameters' "
                        f"{log.parameters.get('particles')!r}")
    if a["mode"] not in MODES:
        problems.append(f"mode {a['mode']!r} is not one of {', '.join(MODES)}")
    try:
        dt.datetime.fromisoformat(str(a["created_utc"]).replace("Z", "+00:00"))
    except ValueError:
        problems.append(f"created_utc {a['created_utc']!r} is not an ISO 8601 time")
    if not isinstance(a["major_period_s"], str) and not a["major_period_s"] > 0:
        problems.append(f"major_period_s = {a['major_period_s']!r} is not positive")


def _check_datasets(log: LogReader, problems: list[str]) -> None:
    n = log.particles
    for spec in fmt.frame_fields(log.encoding[0]):
        ds = log.dataset(spec.name)
        shape = spec.frame_shape(n)
        where = f"/frames/{spec.name}"
        if ds.dtype != np.dtype(spec.dtype) or ds.shape[1:] != shape:
            problems.append(f"{where} is {ds.dtype} {ds.shape[1:]} per frame, not "
                            f"{spec.dtype} {shape}")
        if ds.chunks is None or ds.maxshape[0] is not None:
            problems.append(f"{where} is not chunked and unlimited along time")
        if ds.attrs.get("units") != spec.units:
            problems.append(f"{where} has units {ds.attrs.get('units')!r}, not {spec.units!r}")
    for name, dtype in (("exits", fmt.EXIT_DTYPE), ("events", fmt.EVENT_DTYPE)):
        ds = log.dataset(name)
        if ds.dtype != dtype or ds.ndim != 1:
            problems.append(f"/{name} is {ds.dtype}, not {dtype}")
        if "units" not in ds.attrs:
            problems.append(f"/{name} has no units attribute")
    lengths = {k: log.dataset(k).shape[0] for k in fmt.FRAME_NAMES}
    if len(set(lengths.values())) > 1 and log.state != "recording":
        problems.append(f"frame datasets differ in length: {lengths}")


def _check_frames(log: LogReader, problems: list[str]):
    """Stream the frames; returns each particle's first non-active frame and last status."""
    n, codes = log.particles, fmt.FIRST_OUTLET + len(log.outlets)
    prev = np.zeros(n, dtype=np.int16)
    first_exit = np.full(n, -1, dtype=np.int64)
    last_t, last_wall = -np.inf, -np.inf
    found: dict[str, int] = {}

    def flag(key: str, count: int) -> None:
        found[key] = found.get(key, 0) + int(count)

    for i0, b in log.blocks():
        t, s, wall = b["time"], b["status"], b["wall_time"]
        flag("times that are not finite", np.count_nonzero(~np.isfinite(t)))
        steps = np.diff(np.concatenate([[last_t], t]))
        flag("times that do not increase", np.count_nonzero(~(steps > 0)))
        walls = np.diff(np.concatenate([[last_wall], wall]))
        flag("wall times that decrease", np.count_nonzero(walls < 0))
        flag("gradients that are not finite", np.count_nonzero(~np.isfinite(b["gradient"])))
        flag("statuses outside 0.." + str(codes - 1), np.count_nonzero((s < 0) | (s >= codes)))
        rows = np.vstack([prev[None, :], s])
        before, after = rows[:-1], rows[1:]
        flag("particles that change status after leaving",
             np.count_nonzero((before != fmt.ACTIVE) & (after != before)))
        k, p = np.nonzero((before == fmt.ACTIVE) & (after != fmt.ACTIVE))
        new = first_exit[p] < 0
        first_exit[p[new]] = i0 + k[new]
        prev, last_t, last_wall = s[-1].copy(), t[-1], wall[-1]
    for key, count in found.items():
        if count:
            problems.append(f"frames: {count} {key}")
    return first_exit, prev


def _check_exits(log: LogReader, first_exit: np.ndarray, last: np.ndarray,
                 problems: list[str]) -> None:
    rows = log.exits()
    n, outlets = log.particles, len(log.outlets)
    p = rows["particle"]
    if np.any((p < 0) | (p >= n)) or np.any((rows["outlet"] < -1) | (rows["outlet"] >= outlets)):
        problems.append("exits: particle or outlet out of range")
        return
    if len(np.unique(p)) != len(p):
        problems.append("exits: a particle is listed more than once")
        return
    code = np.where(rows["outlet"] == fmt.EXIT_INLET, fmt.INLET,
                    rows["outlet"] + fmt.FIRST_OUTLET)
    if np.any(last[p] != code):
        problems.append(f"exits: {np.count_nonzero(last[p] != code)} rows disagree with the "
                        "particles' last status")
    left = np.flatnonzero(last != fmt.ACTIVE)
    missing = np.setdiff1d(left, p)
    if missing.size:
        problems.append(f"exits: {missing.size} particles that left have no row "
                        f"(first: particle {int(missing[0])})")
    times = log.times
    k = first_exit[p]
    seen = k >= 0
    hi = times[np.clip(k, 0, None)] if len(times) else np.zeros(len(k))
    lo = np.where(k > 0, times[np.clip(k - 1, 0, None)] if len(times) else 0.0, -np.inf)
    bad = seen & ~((rows["time"] > lo - 1e-9) & (rows["time"] <= hi + 1e-9))
    if np.any(bad):
        problems.append(f"exits: {np.count_nonzero(bad)} exit times lie outside the major "
                        "step in which the status changed")


def _check_events(log: LogReader, problems: list[str]) -> None:
    rows = log.events_array()
    kinds = [k.decode("ascii", errors="replace") for k in rows["kind"]]
    odd = sorted({k for k in kinds if not fmt.KIND_PATTERN.match(k)})
    if odd:
        problems.append(f"events: kinds {odd} are not lower-case words")
    for r in rows:
        try:
            r["text"].decode("utf-8")
        except UnicodeDecodeError:
            problems.append(f"events: the text of a {r['kind'].decode()!r} event is not UTF-8")
            break


def _check_close(log: LogReader, res: CheckResult) -> None:
    if log.state not in fmt.STATES:
        res.problems.append(f"state {log.state!r} is not one of {', '.join(fmt.STATES)}")
        return
    lengths = {log.dataset(k).shape[0] for k in fmt.FRAME_NAMES}
    if log.state == "recording":
        res.unclean.append(
            f"not closed: the writer is still running or died (state 'recording'); "
            f"{log.frames} complete frames (and {max(lengths) - log.frames} incomplete ones "
            "after them); `swarm recover` writes a clean copy")
        return
    stored = log.stored_summary
    if stored is None:
        res.problems.append(f"state is {log.state!r} but /summary is empty or not JSON")
        return
    res.problems.extend(differences(stored, log.computed_summary()))
    if "close" not in stored.get("events", {}):
        res.problems.append("a closed log has no close event")
