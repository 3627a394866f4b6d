"""``swarm recover``: a clean copy of a damaged or unclosed log; the input is never modified.

The damaged file is read with the SWMR reader (which opens files whose writer died); every
complete, readable frame is copied through a new ``SessionWriter``, exits are derived again
from the statuses (at the recorded exit times where they fit), events are copied, and the
summary is computed from the copied frames. The copy's state is 'recovered'.
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from swarmcli.errors import LogFileError
from swarmcli.replay import format as fmt
from swarmcli.replay.logfile import SessionWriter
from swarmcli.replay.reader import LogReader
from swarmcli.replay.session import RawInput, utc_now


@dataclass
class RecoverReport:
    source: str
    output: str
    frames: int = 0
    duration_s: float = 0.0
    exits: int = 0
    events: int = 0
    dropped: list[str] = field(default_factory=list)
    unclosed: bool = False  # the source's writer never closed it
    partial: bool = False  # readable-looking data could not be read (corrupt chunks)

    def text(self) -> str:
        lines = [f"recovered {self.source} -> {self.output}: {self.frames} frames "
                 f"({self.duration_s:.2f} s), {self.exits} exits, {self.events} events kept"]
        lines.append("dropped: " + ("; ".join(self.dropped) if self.dropped else "nothing"))
        if self.unclosed:
            lines.append("the source was never closed: frames its writer still held in memory "
                         "(at most its last second) were never written and cannot be recovered")
        return "\n".join(lines)


def recover_log(source: str | Path, output: str | Path) -> RecoverReport:
    src, out = Path(source), Path(output)
    if out.exists() or out.is_symlink():
        same = src.exists() and out.exists() and os.path.samefile(src, out)
        raise LogFileError(f"recover never writes in place: {out} "
                           f"{'is the input' if same else 'exists already'}; choose a new file")
    report = RecoverReport(str(src), str(out))
    with LogReader(src) as log:
        tmp = out.with_name(f".{out.name}.{os.getpid()}.partial")
        tmp.unlink(missing_ok=True)
        try:
            _copy(log, tmp, report)
        except BaseException:
            tmp.unlink(missing_ok=True)
            raise
    os.replace(tmp, out)
    return report


def _copy(log: LogReader, tmp: Path, report: RecoverReport) -> None:
    lengths = {k: log.dataset(k).shape[0] for k in fmt.FRAME_NAMES}
    report.unclosed = log.state == "recording"
    src_exits = log.exits()
    src_exits = src_exits[np.argsort(src_exits["time"], kind="stable")]
    exit_time = np.full(log.particles, math.nan)
    next_exit = 0  # rows before this one have been handed to the writer
    meta = log.meta()
    attrs = {"recovered_from": str(log.path), "recovered_utc": utc_now()}
    chunk = log.dataset("time").chunks[0]
    wall = [0.0]  # the copy's clock: the source's wall time, so added events fit in
    with SessionWriter(tmp, meta, log.particles, encoding=log.encoding, chunk_frames=chunk,
                       attributes=attrs, clock=lambda: wall[0], max_delay_s=math.inf) as w:
        t_prev, trial = -math.inf, None
        blocks = log.blocks()
        while True:
            try:
                i0, b = next(blocks)
            except StopIteration:
                break
            except LogFileError as e:  # a corrupt chunk: keep what came before it
                report.partial = True
                report.dropped.append(f"frames from {report.frames} on: {e}")
                break
            for k in range(len(b["time"])):
                t, wall[0] = float(b["time"][k]), float(b["wall_time"][k])
                if int(b["trial"][k]) != trial:  # a new trial: exits are detected afresh
                    trial = int(b["trial"][k])
                    w.switch_trial(trial)
                # the source's exit times of this step (each exit is in the step it occurs in)
                exit_time[:] = math.nan
                stop = next_exit
                while stop < len(src_exits) and src_exits["time"][stop] <= t + 1e-12:
                    stop += 1
                rows = src_exits[next_exit:stop]
                rows = rows[rows["time"] > t_prev]
                exit_time[rows["particle"]] = rows["time"]
                next_exit = stop
                w.frame(t, b["gradient"][k],
                        fmt.decode_positions(b["positions"][k], log.offset_um),
                        b["status"][k], _raw(b, k), exit_time)
                t_prev = t
            report.frames = i0 + len(b["time"])
        incomplete = max(lengths.values()) - log.frames
        if incomplete:
            report.dropped.append(f"{incomplete} incomplete frames after the last complete one "
                                  "(not flushed when the writer stopped)")
        kept = w.frames
        report.duration_s = w.summary()["duration_s"]
        t_last = w.summary()["start_time_s"] + report.duration_s if kept else 0.0
        events = log.events_array()
        late = events["time"] > t_last + 1e-9 if kept else np.zeros(len(events), bool)
        for e in events[~late]:
            w.event(float(e["time"]), e["kind"].decode(), e["text"].decode("utf-8", "replace"),
                    wall_time_s=float(e["wall_time"]))
        report.events = int(np.count_nonzero(~late))
        if late.any():
            report.dropped.append(f"{int(late.sum())} events after the last kept frame")
        report.exits = w.exit_count
        unmatched = len(src_exits) - report.exits
        if unmatched > 0:
            report.dropped.append(f"{unmatched} exit rows without a matching status change")
        w.event(t_last, "recovered", "; ".join(report.dropped) or "nothing dropped")
        w.close("recovered", state="recovered")


def _raw(b: dict, k: int) -> RawInput | None:
    pos = b["device_position"][k]
    if not np.isfinite(pos).any():
        return None
    return RawInput(tuple(pos), int(b["device_buttons"][k]), tuple(b["device_force"][k]))
