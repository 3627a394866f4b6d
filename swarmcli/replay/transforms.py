"""Replay as pure generator transforms over frames: source, window, seek, decimate, speed, marks.

Every transform takes an iterable of frame-likes (anything with ``index`` and ``time_s``, the
session time in s) and yields some of them, lazily and without reading a clock; only the player
(``player.py``) waits. The player feeds them ``Tick``s (index and time, no positions), so a
chain over a long log costs nothing until a frame is shown.
"""

from __future__ import annotations

from collections.abc import Iterable, Iterator, Sequence
from typing import NamedTuple, Protocol

import numpy as np

EPS_S = 1e-9  # times closer than this are the same time
SKIPPED_EVENTS = ("overrun", "close")  # not worth a jump: many, or at the very end


class Timed(Protocol):
    index: int
    time_s: float


class Tick(NamedTuple):
    """A frame by reference: its index in the log and its session time (s)."""

    index: int
    time_s: float


def ticks(times: Sequence[float] | np.ndarray, start: int = 0,
          stop: int | None = None) -> Iterator[Tick]:
    """The frames start..stop-1 of a log whose frame times are ``times``."""
    stop = len(times) if stop is None else min(stop, len(times))
    for i in range(max(start, 0), stop):
        yield Tick(i, float(times[i]))


def window(frames: Iterable[Timed], start_at: float | None = None,
           until: float | None = None) -> Iterator[Timed]:
    """The frames from the one in force at ``start_at`` (the last at or before it; the first
    frame if none is) to the last at or before ``until``; None: no bound."""
    held = None
    for f in frames:
        if until is not None and f.time_s > until + EPS_S:
            break
        if start_at is not None and f.time_s <= start_at + EPS_S:
            held = f  # in force at start_at unless a later one is
            continue
        if held is not None:
            yield held
            held = None
        start_at = None  # from here on everything passes
        yield f
    if held is not None:
        yield held


def seek(frames: Iterable[Timed], t_s: float) -> Iterator[Timed]:
    """The frames from the one in force at ``t_s`` on."""
    return window(frames, start_at=t_s)


def decimate(frames: Iterable[Timed], every_s: float,
             shown_s: float | None = None) -> Iterator[Timed]:
    """Drop frames less than ``every_s`` after the last one kept (or after ``shown_s``, the
    time of a frame shown before these); the first (without ``shown_s``) and the last frame
    are always kept (a display that cannot draw every frame still ends on the right one)."""
    if every_s <= 0:
        yield from frames
        return
    kept: float | None = shown_s
    pending = None
    for f in frames:
        if kept is None or f.time_s >= kept + every_s - EPS_S:
            kept = f.time_s
            pending = None
            yield f
        else:
            pending = f
    if pending is not None:
        yield pending


def speed(frames: Iterable[Timed], factor: float,
          origin_s: float | None = None) -> Iterator[tuple[float, Timed]]:
    """(due, frame): when each frame is due in playback seconds after ``origin_s`` (default:
    the first frame's time), its recorded time scaled by 1 / ``factor``."""
    if not factor > 0:
        raise ValueError(f"speed factor {factor!r}; allowed: > 0")
    for f in frames:
        if origin_s is None:
            origin_s = f.time_s
        yield (f.time_s - origin_s) / factor, f


# -- marks: events and trial starts, for [ and ] ---------------------------------------------

def marks(trial_starts: Iterable[float], event_times: Iterable[tuple[float, str]]) -> list[float]:
    """Sorted, distinct times to jump between: the first frame of every trial and every event
    (kind, time) but overruns and the close."""
    out = {float(t) for t in trial_starts}
    out.update(float(t) for t, kind in event_times if kind not in SKIPPED_EVENTS)
    merged: list[float] = []
    for t in sorted(out):
        if not merged or t > merged[-1] + EPS_S:
            merged.append(t)
    return merged


def next_mark(points: Sequence[float], t_s: float) -> float | None:
    """The first mark after ``t_s``, or None."""
    k = int(np.searchsorted(np.asarray(points, dtype=float), t_s + EPS_S, side="right"))
    return float(points[k]) if k < len(points) else None


def previous_mark(points: Sequence[float], t_s: float) -> float | None:
    """The last mark before ``t_s``, or None."""
    k = int(np.searchsorted(np.asarray(points, dtype=float), t_s - EPS_S, side="left")) - 1
    return float(points[k]) if k >= 0 else None


def index_at(times: Sequence[float] | np.ndarray, t_s: float) -> int:
    """The index of the frame in force at ``t_s`` (the last at or before it; clamped)."""
    k = int(np.searchsorted(np.asarray(times, dtype=float), t_s + EPS_S, side="right")) - 1
    return min(max(k, 0), len(times) - 1)
