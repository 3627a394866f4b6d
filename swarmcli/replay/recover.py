"""``swarm recover``: a clean copy of a damaged or unclosed log; the input is never modified.

The damaged file is read with the SWMR reader (which opens files whose writer died); every
complete, readable frame that follows the spec is copied through a new ``SessionWriter``
(``salvage.py`` picks them: a frame with a NaN time, a status of 77 or a chain that changes
its status after it left is dropped; the copy stops at an unreadable chunk of frames, or where
a trial would no longer start one major period after the last kept frame). Exits are derived
again from the statuses (at the recorded exit times where they fit, at frame times where
/exits is damaged), events are copied (those of unreadable chunks dropped, a missing
trial-start event rebuilt from the frames) and the summary is computed from the copied frames.
The copy's state is 'recovered'; the report says what was dropped and what was rebuilt.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from swarmcli.device.inputs import RawInput
from swarmcli.errors import LogFileError
from swarmcli.fileio import atomic_path, check_new_output, same_file
from swarmcli.replay import format as fmt
from swarmcli.replay import scale, trials
from swarmcli.replay.logfile import SessionWriter
from swarmcli.replay.meta import utc_now
from swarmcli.replay.reader import LogReader
from swarmcli.replay.salvage import ORDER_REASONS, FrameFilter, order_verdicts


@dataclass
class RecoverReport:
    source: str
    output: str
    frames: int = 0
    duration_s: float = 0.0
    exits: int = 0
    events: int = 0
    dropped: list[str] = field(default_factory=list)
    rebuilt: list[str] = field(default_factory=list)  # derived again, nothing lost
    unclosed: bool = False  # the source's writer never closed it
    partial: bool = False  # recorded data was damaged (unreadable, or breaking the spec)

    def text(self) -> str:
        lines = [f"recovered {self.source} -> {self.output}: {self.frames} frames "
                 f"({self.duration_s:.2f} s), {self.exits} exits, {self.events} events kept"]
        lines.append("dropped: " + ("; ".join(self.dropped) if self.dropped else "nothing"))
        if self.rebuilt:
            lines.append("rebuilt: " + "; ".join(self.rebuilt))
        if self.unclosed:
            lines.append("the source was never closed: frames its writer still held in memory "
                         "(at most its last second) were never written and cannot be recovered")
        return "\n".join(lines)

    def damaged(self, what: str) -> None:
        self.dropped.append(what)
        self.partial = True


def recover_log(source: str | Path, output: str | Path) -> RecoverReport:
    src, out = Path(source), Path(output)
    try:
        both = out.exists() and src.exists()
    except OSError as e:  # a name too long (ENAMETOOLONG), a loop of symlinks
        raise LogFileError(f"cannot write output {out}: {e.strerror or e}; allowed: a new "
                           "file name the file system accepts") from None
    if both and same_file(src, out):
        raise LogFileError(f"recover never writes in place: {out} is the input; choose a new "
                           "file")
    check_new_output(out, "output", kind="a log file", hint="recover never writes in place: "
                     "choose a new file", error=LogFileError)
    report = RecoverReport(str(src), str(out))
    with LogReader(src) as log, atomic_path(out, error=LogFileError) as tmp:
        _copy(log, tmp, report)
    return report


def _copy(log: LogReader, tmp: Path, report: RecoverReport) -> None:
    lengths = {k: log.dataset(k).shape[0] for k in fmt.FRAME_NAMES}
    report.unclosed = log.state == "recording"
    src_exits = _exits(log, report)
    events = _events(log, report)
    if log.state != "recording" and log.usable_summary is None:
        report.rebuilt.append("the summary, from the frames (the source's /summary cannot be "
                              "read)")
    attrs = {"recovered_from": str(log.path), "recovered_utc": utc_now()}
    coils = 0  # a version-3 log keeps its rig: the attribute and the coils' datasets
    if log.rig is not None and all(k in log.frame_names for k in fmt.RIG_NAMES):
        attrs["rig"] = str(log.attrs["rig"])
        coils = log.dataset(fmt.COIL_CURRENTS).shape[1]
    chunk = (log.dataset("time").chunks or (fmt.CHUNK_FRAMES,))[0]
    wall = [0.0]  # the copy's clock: the source's wall time, so added events fit in
    plan = None
    if log.subsampled:  # keep the sample, the counts and the density grid
        seed = int(log.h5["sample"].attrs.get("seed", 0))
        plan = scale.Plan(log.sample.astype(np.int32), log.grid, seed)
    with SessionWriter(tmp, log.meta(), log.particles, encoding=log.encoding,
                       chunk_frames=chunk, attributes=attrs, clock=lambda: wall[0],
                       max_delay_s=math.inf, scale=plan,
                       inlet_speed=fmt.INLET_SPEED.name in log.frame_names,
                       coils=coils, dims=log.dims) as w:  # dims 3: a version-4 log
        first_frames = _copy_frames(log, w, src_exits, wall, report)
        incomplete = max(lengths.values()) - log.frames
        if incomplete:
            report.dropped.append(f"{incomplete} incomplete frames after the last complete one "
                                  "(not flushed when the writer stopped)")
        report.frames = w.frames
        report.duration_s = w.summary()["duration_s"]
        t_last = w.summary()["start_time_s"] + report.duration_s if w.frames else 0.0
        kept = _kept_events(events, first_frames, t_last if w.frames else -math.inf, report)
        for e in kept:
            w.event(e[0], e[2], e[3], wall_time_s=e[1])
        report.events = len(kept)
        report.exits = w.exit_count
        unmatched = len(src_exits) - report.exits
        if unmatched > 0:
            report.dropped.append(f"{unmatched} exit rows without a matching status change")
        w.event(t_last, "recovered", "; ".join(report.dropped) or "nothing dropped")
        w.close("recovered", state="recovered")


def _inlet(b: dict, k: int) -> float | None:
    """Frame k's inlet speed (m/s), where the log has it."""
    speeds = b.get(fmt.INLET_SPEED.name)
    return None if speeds is None else float(speeds[k])


def _coils(b: dict, k: int) -> dict:
    """Frame k's coil currents, realised field (T) and saturation, where the log has them."""
    if fmt.COIL_CURRENTS not in b:
        return {}
    sat = int(b[fmt.RIG_SATURATED][k])
    return {"coil_currents_A": b[fmt.COIL_CURRENTS][k],
            "rig_field_T": b[fmt.RIG_FIELD][k] * 1e-3,
            "rig_saturated": None if sat < 0 else bool(sat)}


def _copy_frames(log: LogReader, w: SessionWriter, src_exits: np.ndarray, wall: list,
                 report: RecoverReport) -> dict[int, tuple[float, float]]:
    """Copy the frames that follow the spec; returns trial -> (time, wall time) of the first
    frame of each trial copied."""
    limit, times, numbers = _readable(log, report)
    verdicts = order_verdicts(times, numbers)
    judge = FrameFilter(len(log.outlets), log.attrs["major_period_s"])
    exit_time = np.full(log.particles, math.nan)
    full = np.zeros(log.particles, dtype=np.int16)  # a subsampled log's statuses, from /exits
    next_exit = 0  # rows before this one have been handed to the writer
    first_frames: dict[int, tuple[float, float]] = {}
    t_prev, i0 = -math.inf, 0
    blocks = log.blocks(0, limit)
    while True:
        try:
            i0, b = next(blocks)
        except StopIteration:
            break
        except LogFileError as e:  # a corrupt chunk: keep what came before it
            report.damaged(f"frames from {i0} on: {e}")
            break
        for k in range(len(b["time"])):
            i = i0 + k
            if verdicts[i] != 0:
                judge.drop(ORDER_REASONS[int(verdicts[i])])
                continue
            t, trial, status = float(b["time"][k]), int(b["trial"][k]), b["status"][k]
            why = judge.reject(trial, b["gradient"][k], status)
            if why is not None:
                judge.drop(why)
                continue
            late = judge.late_start(t, trial)
            if late is not None:
                report.damaged(f"the {log.frames - i} frames from {i} on: {late}")
                limit = -1
                break
            wall[0] = float(b["wall_time"][k])
            if trial != judge.trial:  # a new trial: exits are detected afresh
                w.switch_trial(trial)
                first_frames[trial] = (t, wall[0])
                full[:] = fmt.ACTIVE
            judge.accept(t, trial, status)
            # the source's exit times of this step (each exit is in the step it occurs in)
            exit_time[:] = math.nan
            stop = next_exit
            while stop < len(src_exits) and src_exits["time"][stop] <= t + 1e-12:
                stop += 1
            rows = src_exits[next_exit:stop]
            rows = rows[rows["time"] > t_prev]
            exit_time[rows["particle"]] = rows["time"]
            next_exit = stop
            xy = fmt.decode_positions(b["positions"][k], log.offset_um)
            if log.subsampled:
                rows = rows[(rows["particle"] >= 0) & (full[rows["particle"]] == fmt.ACTIVE)]
                full[rows["particle"]] = scale.exit_codes(rows)
                left = (status != fmt.ACTIVE) & (full[log.sample] == fmt.ACTIVE)
                full[log.sample[left]] = status[left]  # exits lost from the table
                w.frame(t, b["gradient"][k], xy, full, _raw(b, k), exit_time,
                        density=b["density"][k], inlet_speed_m_per_s=_inlet(b, k),
                        **_coils(b, k))
            else:
                w.frame(t, b["gradient"][k], xy, status, _raw(b, k), exit_time,
                        inlet_speed_m_per_s=_inlet(b, k), **_coils(b, k))
            t_prev = t
        if limit < 0:  # stopped at a trial that cannot follow
            break
        i0 += len(b["time"])  # where the next block starts, should it fail
    spec = judge.summary()
    if spec is not None:
        report.damaged(spec)
    return first_frames


def _readable(log: LogReader, report: RecoverReport):
    """(frames, their times, their trial numbers) before the first chunk whose times or
    trial numbers cannot be read."""
    times, numbers, end = [np.zeros(0)], [np.zeros(0, dtype=np.int64)], 0
    blocks = log.blocks(0, None, ("time", "trial"))
    while True:
        try:
            _, b = next(blocks)
        except StopIteration:
            break
        except LogFileError as e:
            report.damaged(f"frames from {end} on: {e}")
            break
        times.append(b["time"])
        numbers.append(b["trial"])
        end += len(b["time"])
    return end, np.concatenate(times), np.concatenate(numbers)


def _exits(log: LogReader, report: RecoverReport) -> np.ndarray:
    """The source's exits table, sorted by time; what cannot be read is derived again."""
    lost: list[tuple[int, int]] = []
    try:
        rows = log.exits(lost)
    except LogFileError as e:  # not a table at all
        report.damaged(f"/exits ({_reason(e, log)}): every exit derived again from the "
                       "statuses, at frame times")
        return np.zeros(0, dtype=fmt.EXIT_DTYPE)
    if lost:
        report.damaged(f"{_rows(lost)} of /exits in unreadable chunks: those exits derived "
                       "again from the statuses, at frame times")
    rows = rows[rows["particle"] < log.particles]
    return rows[np.argsort(rows["time"], kind="stable")]


def _events(log: LogReader, report: RecoverReport) -> np.ndarray:
    lost: list[tuple[int, int]] = []
    try:
        rows = log.events_array(lost)
    except LogFileError as e:
        report.damaged(f"every event (/events {_reason(e, log)})")
        return np.zeros(0, dtype=fmt.EVENT_DTYPE)
    if lost:
        report.damaged(f"{_rows(lost)} of /events in unreadable chunks")
    return rows


def _kept_events(events: np.ndarray, first_frames: dict[int, tuple[float, float]],
                 t_last: float, report: RecoverReport) -> list[tuple]:
    """(time, wall time, kind, text) of the events to copy, in time order: those up to the
    last kept frame, of kinds that are lower-case words, and of the trial-start events those
    at the first frame of a kept trial; a kept trial after the first without one gets one."""
    late = odd = stray = 0
    out, started = [], set()
    by_time = {t: n for n, (t, _) in first_frames.items()}
    for e in events:
        t, kind = float(e["time"]), e["kind"].decode("utf-8", "replace")
        text = e["text"].decode("utf-8", "replace")
        if t > t_last + 1e-9:
            late += 1
            continue
        if not fmt.KIND_PATTERN.match(kind):
            odd += 1
            continue
        if kind == "trial-start":
            n = next((n for s, n in by_time.items() if trials.same_time(s, t)), None)
            m = trials.START_TEXT.match(text)
            if n is None or n in started or (m and int(m[1]) != n):
                stray += 1
                continue
            started.add(n)
        out.append((t, float(e["wall_time"]), kind, text))
    if late:
        report.dropped.append(f"{late} events after the last kept frame")
    if odd:
        report.damaged(f"{odd} events of a kind that is not a lower-case word")
    if stray:
        report.dropped.append(f"{stray} trial-start events not at the first frame of a kept "
                              "trial")
    added = [n for n in sorted(first_frames)[1:] if n not in started]
    for n in added:
        t, wall = first_frames[n]
        out.append((t, wall, "trial-start", trials.start_text(n, "rebuilt by swarm recover")))
    if added:
        report.rebuilt.append(f"the trial-start events of trial{'s' * (len(added) > 1)} "
                              f"{', '.join(map(str, added))}, from the frames")
    out.sort(key=lambda e: e[0])
    return out


def _rows(lost: list[tuple[int, int]]) -> str:
    count = sum(b - a for a, b in lost)
    spans = ", ".join(f"{a}-{b - 1}" for a, b in lost)
    return f"{count} row{'s' * (count != 1)} ({spans})"


def _reason(e: LogFileError, log: LogReader) -> str:
    return str(e).removeprefix(f"log {log.path}: ").removeprefix("/exits ").removeprefix(
        "/events ")


def _raw(b: dict, k: int) -> RawInput:
    """The device columns of frame k as stored (NaN where there was no device)."""
    return RawInput(tuple(b["device_position"][k]), int(b["device_buttons"][k]),
                    tuple(b["device_force"][k]))
