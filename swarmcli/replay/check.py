"""``swarm check``: read-only validation of a session log against schemas/log-v1.md.

``check_log(path)`` opens the file with the reader (an unreadable file raises LogFileError) and
returns every way in which it breaks the spec, and whether it was closed. Frames are checked in
chunk-aligned blocks, so large logs need little memory. A file whose attributes, frame
datasets or tables have the wrong types or shapes (``structure.py``) is reported as invalid,
with those defects; the checks that would read the damaged parts are left out.
"""

from __future__ import annotations

import datetime as dt
import hashlib
from dataclasses import dataclass, field

import numpy as np

from swarmcli.errors import LogFileError
from swarmcli.replay import format as fmt
from swarmcli.replay import scale, structure, trials
from swarmcli.replay.meta import MODES
from swarmcli.replay.reader import LogReader
from swarmcli.replay.summary import differences

MAX_LISTED = 20  # problems listed per file; the rest are counted
NEEDED_BY_FRAMES = {"particles", "outlets", "goal", "parameters", "major_period_s"}


@dataclass
class CheckResult:
    path: str
    state: str = ""
    frames: int = 0
    problems: list[str] = field(default_factory=list)  # breaks the spec
    unclean: list[str] = field(default_factory=list)  # not closed by its writer
    version: int = fmt.FORMAT_VERSION  # 3: steered through a rig (log-v3.md)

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
                f"v{self.version}, {self.frames} frames, state {self.state!r}")
        if self.ok:
            return head + (", closed cleanly" if self.state == "closed" else ", recovered copy")
        shown = self.unclean + self.problems
        lines = [head] + [f"  - {p}" for p in shown[:MAX_LISTED]]
        if len(shown) > MAX_LISTED:
            lines.append(f"  ... and {len(shown) - MAX_LISTED} more")
        return "\n".join(lines)


def check_log(path) -> CheckResult:
    """Validate a log; raises LogFileError if it cannot be read at all."""
    with LogReader(path, strict=False) as log:
        res = CheckResult(str(path), _text(log.state), log.frames, version=log.version)
        res.problems.extend(d.message for d in log.defects)
        parts = {d.part for d in log.defects}
        attributes = {d.name for d in log.defects if d.part == "attributes"}
        datasets = {d.name for d in log.defects if d.part in ("frames", "exits", "events")}
        # the frames can be checked unless they, or what reading them needs, are damaged
        readable = "frames" not in parts and attributes.isdisjoint(NEEDED_BY_FRAMES)
        sections = [(_check_attributes,), (_check_datasets, datasets)]
        if readable:
            sections.append((_check_frames, "exits" not in parts))
            if log.subsampled or any(f"frames/{k}" in log.h5 for k in scale.NAMES):
                sections.append((_check_scale,))
            if "events" not in parts:
                sections += [(_check_trials,), (_check_events,)]
        for check, *args in sections:
            _guarded(check, log, res.problems, *args)
        _check_close(log, res, summary=readable and parts.isdisjoint({"exits", "events"}))
    return res


def _guarded(check, log: LogReader, problems: list[str], *args) -> None:
    """Run one check; what the damaged file makes it trip over is a problem, not a crash."""
    try:
        check(log, problems, *args)
    except LogFileError:
        raise
    except (ArithmeticError, AttributeError, IndexError, KeyError, TypeError,
            ValueError) as e:
        problems.append(f"{check.__name__.removeprefix('_check_')}: cannot be checked "
                        f"({type(e).__name__}: {e})")


def _text(value) -> str:
    return value if isinstance(value, str) else repr(value)


def _check_attributes(log: LogReader, problems: list[str]) -> None:
    """What the reader's structural checks (types, JSON objects) leave to check."""
    a = log.attrs
    if isinstance(a["network"], str) and not isinstance(structure.json_object(a["network"]),
                                                        dict):
        problems.append("root attribute network is not a JSON object")
    if hashlib.sha256(str(a["network"]).encode()).hexdigest() != a["network_sha256"]:
        problems.append("network_sha256 does not match the network attribute")
    if isinstance(a["outlets"], list) and (not log.outlets or log.goal not in log.outlets):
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


def _check_scale(log: LogReader, problems: list[str]) -> None:
    """The large-swarm extension: sample, counts against exits, density against counts."""
    problems.extend(scale.check(log))


def _check_datasets(log: LogReader, problems: list[str], damaged: set[str]) -> None:
    n = log.columns
    for spec in fmt.frame_fields(log.encoding[0], log.dims):
        if spec.name in damaged:
            continue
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
        if name in damaged:
            continue
        ds = log.dataset(name)
        if ds.dtype != dtype or ds.ndim != 1:
            problems.append(f"/{name} is {ds.dtype}, not {dtype}")
        if "units" not in ds.attrs:
            problems.append(f"/{name} has no units attribute")
    _check_rig(log, problems, damaged)
    names = fmt.FRAME_NAMES + (fmt.RIG_NAMES if log.version == fmt.RIG_VERSION else ())
    lengths = {k: log.dataset(k).shape[0] for k in names if k not in damaged}
    if len(set(lengths.values())) > 1 and log.state != "recording":
        problems.append(f"frame datasets differ in length: {lengths}")


def _check_rig(log: LogReader, problems: list[str], damaged: set[str]) -> None:
    """A version-3 log's rig attribute and datasets (log-v3.md); none in another."""
    present = [k for k in fmt.RIG_NAMES if f"frames/{k}" in log.h5]
    if log.version != fmt.RIG_VERSION:
        if present or "rig" in log.attrs:
            problems.append(f"a version {log.version} log holds a rig's data "
                            f"({', '.join(present) or 'the rig attribute'}); those are "
                            f"version {fmt.RIG_VERSION}'s")
        return
    rig = log.rig
    coils = rig.get("coils") if rig is not None else None
    if not isinstance(coils, list) or not coils:
        problems.append("root attribute rig is missing or not a JSON object with its coils")
        return
    missing = [k for k in fmt.RIG_NAMES if k not in present]
    if missing:
        problems.append(f"a version {fmt.RIG_VERSION} log without /frames/"
                        f"{', /frames/'.join(missing)}")
    for spec in fmt.rig_fields(len(coils)):
        if spec.name in missing or spec.name in damaged:
            continue
        ds = log.dataset(spec.name)
        if ds.dtype != np.dtype(spec.dtype) or ds.shape[1:] != spec.shape:
            problems.append(f"/frames/{spec.name} is {ds.dtype} {ds.shape[1:]} per frame, "
                            f"not {spec.dtype} {spec.shape} ({len(coils)} coils)")
        elif ds.attrs.get("units") != spec.units:
            problems.append(f"/frames/{spec.name} has units {ds.attrs.get('units')!r}, not "
                            f"{spec.units!r}")


def _check_frames(log: LogReader, problems: list[str], with_exits: bool = True) -> None:
    """Stream the frames, trial by trial: times, gradients, statuses, trial numbers; and the
    exits of each trial against its status changes (unless /exits is damaged)."""
    n, codes = log.columns, fmt.FIRST_OUTLET + len(log.outlets)
    rows = log.exits() if with_exits else np.zeros(0, dtype=fmt.EXIT_DTYPE)
    if log.subsampled:  # the statuses are the sample's: check the sample's exits against them
        rows = scale.sample_rows(rows, log.sample)
    row_frame = trials.exit_frames(log.times, rows["time"])
    exits = _ExitCheck(log, rows, problems, active=with_exits)
    prev = np.zeros(n, dtype=np.int16)
    first_exit = np.full(n, -1, dtype=np.int64)
    last_t, last_wall, last_trial, seg_first = -np.inf, -np.inf, None, 0
    found: dict[str, int] = {}

    def flag(key: str, count: int) -> None:
        found[key] = found.get(key, 0) + int(count)

    for i0, b in log.blocks():
        t, s, wall, tr = b["time"], b["status"], b["wall_time"], b["trial"]
        flag("times that are not finite", np.count_nonzero(~np.isfinite(t)))
        steps = np.diff(np.concatenate([[last_t], t]))
        flag("times that do not increase", np.count_nonzero(~(steps > 0)))
        walls = np.diff(np.concatenate([[last_wall], wall]))
        flag("wall times that decrease", np.count_nonzero(walls < 0))
        flag("gradients that are not finite", np.count_nonzero(~np.isfinite(b["gradient"])))
        flag("statuses outside 0.." + str(codes - 1), np.count_nonzero((s < 0) | (s >= codes)))
        flag("trial numbers below 1", np.count_nonzero(tr < 1))
        before_tr = tr[:1] if last_trial is None else np.array([last_trial], dtype=tr.dtype)
        flag("trial numbers that decrease",
             np.count_nonzero(np.diff(np.concatenate([before_tr, tr]).astype(np.int64)) < 0))
        # a new trial at the block's start or inside it: statuses start again from 0
        cuts = np.flatnonzero(np.diff(np.concatenate([before_tr, tr])) != 0)
        if last_trial is None:
            cuts = cuts[cuts > 0]
        for a, z in zip(np.concatenate([[0], cuts]), np.concatenate([cuts, [len(t)]]),
                        strict=True):
            if a == z:
                continue
            if a in cuts:  # trial ends at frame i0 + a
                exits.trial(first_exit, prev, row_frame, seg_first, i0 + a)
                prev = np.zeros(n, dtype=np.int16)
                first_exit = np.full(n, -1, dtype=np.int64)
                seg_first = i0 + a
            piece = np.vstack([prev[None, :], s[a:z]])
            before, after = piece[:-1], piece[1:]
            flag("particles that change status after leaving",
                 np.count_nonzero((before != fmt.ACTIVE) & (after != before)))
            k, p = np.nonzero((before == fmt.ACTIVE) & (after != fmt.ACTIVE))
            new = first_exit[p] < 0
            first_exit[p[new]] = i0 + a + k[new]
            prev = s[z - 1].copy()
        last_t, last_wall, last_trial = t[-1], wall[-1], tr[-1]
    exits.trial(first_exit, prev, row_frame, seg_first, log.frames)
    for key, count in found.items():
        if count:
            problems.append(f"frames: {count} {key}")
    exits.report()


class _ExitCheck:
    """The exits table against the statuses, one trial at a time: exactly one row per
    particle that left in the trial, agreeing with its last status, in the right step."""

    def __init__(self, log: LogReader, rows: np.ndarray, problems: list[str],
                 active: bool = True):
        self.log, self.rows, self.problems = log, rows, problems
        n, outlets = log.particles, len(log.outlets)
        p = rows["particle"]
        self.broken = not active or bool(np.any((p < 0) | (p >= n)) or np.any(
            (rows["outlet"] < -1) | (rows["outlet"] >= outlets)))
        if self.broken and active:
            problems.append("exits: particle or outlet out of range")
        self.counts = {"twice": 0, "disagree": 0, "missing": 0, "outside": 0}
        self.first_missing: int | None = None

    def trial(self, first_exit: np.ndarray, last: np.ndarray, row_frame: np.ndarray,
              first: int, end: int) -> None:
        if self.broken:
            return
        rows = self.rows[(row_frame >= first) & (row_frame < max(end, first + 1))]
        p = rows["particle"]
        if len(np.unique(p)) != len(p):
            self.counts["twice"] += 1
            return
        code = np.where(rows["outlet"] == fmt.EXIT_INLET, fmt.INLET,
                        rows["outlet"] + fmt.FIRST_OUTLET)
        self.counts["disagree"] += int(np.count_nonzero(last[p] != code))
        missing = np.setdiff1d(np.flatnonzero(last != fmt.ACTIVE), p)
        if missing.size and self.first_missing is None:
            self.first_missing = int(missing[0])
        self.counts["missing"] += missing.size
        times = self.log.times
        k = first_exit[p]
        seen = k >= 0
        hi = times[np.clip(k, 0, None)] if len(times) else np.zeros(len(k))
        lo = np.where(k > 0, times[np.clip(k - 1, 0, None)] if len(times) else 0.0, -np.inf)
        bad = seen & ~((rows["time"] > lo - 1e-9) & (rows["time"] <= hi + 1e-9))
        self.counts["outside"] += int(np.count_nonzero(bad))

    def report(self) -> None:
        c, out = self.counts, self.problems
        if c["twice"]:
            out.append("exits: a particle is listed more than once in a trial")
        if c["disagree"]:
            out.append(f"exits: {c['disagree']} rows disagree with the particles' last status")
        if c["missing"]:
            out.append(f"exits: {c['missing']} particles that left have no row "
                       f"(first: particle {self.first_missing})")
        if c["outside"]:
            out.append(f"exits: {c['outside']} exit times lie outside the major step in "
                       "which the status changed")


def _check_trials(log: LogReader, problems: list[str]) -> None:
    """Each trial after the first begins with a trial-start event at its first frame (the
    first may lack one: a log written without begin_trial), numbered as the trial; no other
    trial-start event comes before the last frame; later trials start one major period after
    the previous trial's last frame."""
    spans = log.spans()
    starts = [e for e in log.events() if e.kind == "trial-start"]
    period = log.attrs["major_period_s"]
    for prev, s in zip(spans, spans[1:], strict=False):
        gap = s.start_time_s - prev.last_time_s
        if isinstance(period, float | int) and not trials.same_time(gap, period):
            problems.append(f"trials: trial {s.trial} starts {gap:.6g} s after the last frame "
                            f"of trial {prev.trial}, not one major period ({period:g} s)")
    used = set()
    for s in spans:
        match = [i for i, e in enumerate(starts) if trials.same_time(e.time_s, s.start_time_s)]
        if not match:
            if s is not spans[0]:
                problems.append(f"trials: trial {s.trial} has no trial-start event at its "
                                f"first frame ({s.start_time_s:.6g} s)")
            continue
        used.add(match[0])
        m = trials.START_TEXT.match(starts[match[0]].text)
        if m and int(m[1]) != s.trial:
            problems.append(f"trials: the trial-start event at {s.start_time_s:.6g} s names "
                            f"trial {m[1]}, but its frames are trial {s.trial}")
    last = spans[-1].last_time_s if spans else -np.inf
    stray = [e for i, e in enumerate(starts) if i not in used and e.time_s <= last + 1e-9]
    if stray:
        problems.append(f"trials: {len(stray)} trial-start events are not at the first frame "
                        f"of a trial (first at {stray[0].time_s:.6g} s)")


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


def _check_close(log: LogReader, res: CheckResult, summary: bool = True) -> None:
    """The state, and a closed file's stored summary against the datasets (left out when
    parts of the file are damaged: the summary cannot be computed then)."""
    if log.state not in fmt.STATES:
        res.problems.append(f"state {log.state!r} is not one of {', '.join(fmt.STATES)}")
        return
    lengths = [getattr(log.dataset(k), "shape", ()) for k in fmt.FRAME_NAMES]
    lengths = [shape[0] for shape in lengths if shape] or [0]
    if log.state == "recording":
        res.unclean.append(
            f"not closed: the writer is still running or died (state 'recording'); "
            f"{log.frames} complete frames (and {max(lengths) - log.frames} incomplete ones "
            "after them); `swarm recover` writes a clean copy")
        return
    stored = log.stored_summary
    if stored is None:
        res.problems.append(f"state is {log.state!r} but /summary is empty, unreadable or not "
                            "a JSON object")
        return
    if summary:
        _guarded(_check_summary, log, res.problems, stored)
    events = stored.get("events")
    if not isinstance(events, dict) or "close" not in events:
        res.problems.append("a closed log has no close event")


def _check_summary(log: LogReader, problems: list[str], stored: dict) -> None:
    problems.extend(differences(stored, log.computed_summary()))
