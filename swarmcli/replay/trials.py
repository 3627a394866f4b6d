"""Trials of a session log: frames grouped by ``/frames/trial``, each trial's outcome and stop.

Pure numpy, shared by the writer (which keeps a ``TrialBook`` as frames arrive) and by the
reader, ``swarm check`` and ``swarm recover`` (which derive the same list from the datasets),
so that the stored summary and the recomputed one agree. schemas/log-v1.md, "Trials".
"""

from __future__ import annotations

import json
import math
import re
from dataclasses import dataclass

import numpy as np

from swarmcli.replay import format as fmt

# A trial-start event's text begins with "trial N" (the writer's begin_trial sees to it); a
# trial-stop event's text is the reason, then the trial's outcome as compact JSON.
START_TEXT = re.compile(r"^trial (\d+)\b")
OUTCOME_TEXT = re.compile(r'\{"trial":(\d+)\b')
TIME_TOL_S = 1e-9


def same_time(a: float, b: float) -> bool:
    return abs(a - b) <= TIME_TOL_S + 1e-12 * max(abs(a), abs(b))


@dataclass
class Span:
    """The frames of one trial: [first_frame, first_frame + frames), their first and last
    simulated times; for the writer also its rows of the exits table [exit0, exit1) and, once
    a later trial has begun, the statuses of its last frame."""

    trial: int
    first_frame: int
    frames: int
    start_time_s: float
    last_time_s: float
    exit0: int = 0
    exit1: int = 0
    last_status: np.ndarray | None = None

    @property
    def end(self) -> int:
        return self.first_frame + self.frames


def runs(numbers: np.ndarray, times: np.ndarray) -> list[Span]:
    """The trials of a log: the runs of equal numbers in /frames/trial (a valid log's numbers
    never decrease, so each run is a whole trial)."""
    numbers = np.asarray(numbers)
    if numbers.size == 0:
        return []
    starts = np.flatnonzero(np.diff(numbers) != 0) + 1
    firsts = np.concatenate([[0], starts])
    ends = np.concatenate([starts, [numbers.size]])
    return [Span(int(numbers[a]), int(a), int(b - a), float(times[a]), float(times[b - 1]))
            for a, b in zip(firsts, ends, strict=True)]


def exit_frames(times: np.ndarray, exit_times: np.ndarray) -> np.ndarray:
    """The frame in which each exit occurred: the first frame at or after its time (an exit
    lies in (time[k-1], time[k]] of its frame k), clipped to the log's frames."""
    if len(times) == 0:
        return np.zeros(len(exit_times), dtype=np.int64)
    k = np.searchsorted(times, np.asarray(exit_times, dtype=np.float64) - TIME_TOL_S, "left")
    return np.clip(k, 0, len(times) - 1)


def outcome(status: np.ndarray | None, outlets, goal: str, particles: int) -> dict:
    """Counts of the statuses of a trial's last frame, and the success (percent)."""
    if status is None:
        status = np.zeros(particles, dtype=np.int16)
    counts = np.bincount(np.asarray(status, dtype=np.int64).clip(0),
                         minlength=fmt.FIRST_OUTLET + len(outlets))
    by_outlet = {name: int(counts[fmt.FIRST_OUTLET + j]) for j, name in enumerate(outlets)}
    return {"outlets": by_outlet, "inlet": int(counts[fmt.INLET]),
            "in_network": int(counts[fmt.ACTIVE]),
            "success_percent": 100.0 * by_outlet.get(goal, 0) / particles if particles else 0.0}


def start_text(number: int, text: str) -> str:
    """The text of a trial-start event: ``trial N: TEXT`` (TEXT as given if it says so)."""
    text = str(text)
    m = START_TEXT.match(text)
    if m is not None and int(m[1]) == number:
        return text
    return f"trial {number}: {text}" if text else f"trial {number}"


def stop_text(reason: str, trial: int, result: dict) -> str:
    """The text of a trial-stop event: the reason, then the outcome as compact JSON."""
    data = {"trial": int(trial), "success_percent": round(result["success_percent"], 3),
            "outlets": result["outlets"], "inlet": result["inlet"],
            "in_network": result["in_network"]}
    body = json.dumps(data, separators=(",", ":"))
    return f"{reason} {body}" if reason else body


def stop_reason(text: str) -> str:
    """The reason of a trial-stop event, without the outcome JSON the writer appends."""
    m = OUTCOME_TEXT.search(text)
    return text[:m.start()].rstrip() if m else text


def stop_reasons(spans: list[Span], events: np.ndarray) -> list[str | None]:
    """Each trial's stop reason, from the first trial-stop event that belongs to it: the one
    whose outcome JSON names its number, else (older or hand-written texts) the one whose time
    falls between the trial's first frame and the next trial's; None if it never stopped."""
    out: list[str | None] = [None] * len(spans)
    if not spans:
        return out
    index = {}
    for i, s in enumerate(spans):
        index.setdefault(s.trial, i)
    starts = np.array([s.start_time_s for s in spans])
    for e in events:
        if _text(e["kind"]) != "trial-stop":
            continue
        text = _text(e["text"])
        m = OUTCOME_TEXT.search(text)
        if m:
            i = index.get(int(m[1]), -1)
        else:
            i = int(np.searchsorted(starts, float(e["time"]) + TIME_TOL_S, "right")) - 1
        if i >= 0 and out[i] is None:
            out[i] = stop_reason(text)
    return out


def entries(spans: list[Span], statuses: list[np.ndarray], events: np.ndarray, outlets,
            goal: str, particles: int) -> list[dict]:
    """The summary's ``trials``: one object per trial (statuses: of each trial's last frame)."""
    reasons = stop_reasons(spans, events)
    out = []
    for s, status, reason in zip(spans, statuses, reasons, strict=True):
        result = outcome(status, outlets, goal, particles)
        out.append({"trial": s.trial, "first_frame": s.first_frame, "frames": s.frames,
                    "start_time_s": s.start_time_s,
                    "duration_s": s.last_time_s - s.start_time_s,
                    "outlets": result["outlets"], "inlet": result["inlet"],
                    "in_network": result["in_network"],
                    "success_percent": result["success_percent"], "stop_reason": reason})
    return out


class ExitTable:
    """The writer's exits table: a particle whose status turns non-zero leaves, detected
    against the previous frame of the same trial; it leaves at most once a trial, so the
    table grows by N rows for each later trial."""

    def __init__(self, particles: int):
        self.status = np.zeros(particles, dtype=np.int16)  # of the trial's last frame
        self.left = np.zeros(particles, dtype=bool)
        self.rows = np.zeros(particles, dtype=fmt.EXIT_DTYPE)
        self.count = 0

    def find(self, status: np.ndarray, exit_time, t: float, t0: float):
        """The particles that leave in a frame at t (the previous frame at t0) and when;
        refuses exit times outside (t0, t]."""
        new = np.flatnonzero((self.status == fmt.ACTIVE) & (status != fmt.ACTIVE) & ~self.left)
        when = np.full(new.size, t) if exit_time is None else np.asarray(exit_time)[new]
        when = np.where(np.isfinite(when), when, t)
        bad = ~((when > t0 - TIME_TOL_S) & (when <= t + TIME_TOL_S))
        if bad.any():
            raise ValueError(f"exit time {float(when[bad][0])!r} s of particle "
                             f"{int(new[bad][0])} lies outside the major step ({t0!r}, {t!r}] "
                             "s; exit times are session times (a later trial adds its start "
                             "time to the engine's)")
        return new, when

    def add(self, new: np.ndarray, when: np.ndarray, status: np.ndarray) -> None:
        if new.size:
            if self.count + new.size > len(self.rows):
                grown = np.zeros(len(self.rows) + len(self.status), dtype=fmt.EXIT_DTYPE)
                grown[:self.count] = self.rows[:self.count]
                self.rows = grown
            self.left[new] = True
            rows = self.rows[self.count:self.count + new.size]
            rows["particle"], rows["time"] = new, when
            s = status[new].astype(np.int16)
            rows["outlet"] = np.where(s == fmt.INLET, fmt.EXIT_INLET, s - fmt.FIRST_OUTLET)
            self.count += new.size
        self.status[:] = status

    def reset(self) -> np.ndarray:
        """A new trial: every particle starts in the network again; returns the last statuses."""
        last = self.status.copy()
        self.status[:] = fmt.ACTIVE
        self.left[:] = False
        return last


class TrialBook:
    """The writer's record of its trials, as frames arrive (see SessionWriter.begin_trial)."""

    def __init__(self, period_s: float):
        self.period_s = float(period_s)
        self.number = 1  # the trial the next frame belongs to
        self.begun = False  # begin_trial (or switch) has been called
        self.start_at: float | None = None  # begin_trial's time, until its first frame
        self.stopped = False  # end_trial of the current trial has been called
        self.spans: list[Span] = []
        self._fresh = True  # the next frame opens a new span

    @property
    def current(self) -> Span | None:
        """The span of the current trial, once it has a frame."""
        return None if self._fresh or not self.spans else self.spans[-1]

    def next_start(self, last_time_s: float | None) -> float:
        """When the next trial starts: one major period after the last frame, else at 0."""
        return 0.0 if last_time_s is None else last_time_s + self.period_s

    def check_begin(self, number: int, t_s: float, last_time_s: float | None) -> None:
        if (isinstance(number, bool) or not isinstance(number, int | np.integer)
                or not 1 <= number <= fmt.MAX_TRIAL):
            raise ValueError(f"trial number {number!r} is not allowed; allowed: a whole number "
                             f"from 1 to {fmt.MAX_TRIAL}")
        if (self.begun or self.spans) and number <= self.number:
            raise ValueError(f"trial {number} does not follow trial {self.number}: trial "
                             "numbers must increase")
        expected = self.next_start(last_time_s)
        if not (math.isfinite(t_s) and same_time(t_s, expected)):
            what = ("one major period after the last frame" if last_time_s is not None
                    else "at time 0 (the first trial)")
            raise ValueError(f"trial {number} starts at {t_s!r} s; a trial starts {what}, at "
                             f"{expected!r} s")

    def switch(self, number: int, start_at: float | None) -> None:
        """The following frames belong to trial ``number``, a new span."""
        self.number, self.begun, self.start_at = int(number), True, start_at
        self.stopped, self._fresh = False, True

    def check_frame(self, t_s: float) -> None:
        if self.stopped:
            raise ValueError(f"trial {self.number} has stopped (end_trial); begin_trial comes "
                             "before more frames")
        if self.start_at is not None and not same_time(t_s, self.start_at):
            raise ValueError(f"the first frame of trial {self.number} is its start state, at "
                             f"its start time {self.start_at!r} s, not at {t_s!r} s")

    def add_frame(self, index: int, t_s: float, exit0: int, exit1: int) -> None:
        if self._fresh:
            self.spans.append(Span(self.number, index, 0, t_s, t_s, exit0, exit0))
            self._fresh, self.start_at = False, None
        s = self.spans[-1]
        s.frames += 1
        s.last_time_s, s.exit1 = t_s, exit1

    def check_end(self, t_s: float) -> Span:
        s = self.current
        if self.stopped:
            raise ValueError(f"trial {self.number} has stopped already")
        if s is None:
            raise ValueError(f"trial {self.number} has no frames yet: its start frame comes "
                             "before end_trial")
        if not (s.start_time_s - TIME_TOL_S <= t_s <= s.last_time_s + TIME_TOL_S):
            raise ValueError(f"trial {self.number} ends at {t_s!r} s, outside its frames "
                             f"({s.start_time_s!r} .. {s.last_time_s!r} s): a trial ends at its "
                             "last frame")
        return s


def _text(raw) -> str:
    return raw.decode("utf-8", errors="replace") if isinstance(raw, bytes) else str(raw)
