"""How far a sweep is, on stderr: a rich progress bar with ETA on a terminal, else plain lines.

rich (through ``view``, its home module) is imported only when the bar is shown. The plain
tracker writes one line per finished grid point (its mean success) with the trials done and
the time left, for logs and CI.
"""

from __future__ import annotations

import statistics
import sys
import time
from collections.abc import Callable


def tracker_for(plan, stream=None, terminal: bool | None = None):
    """A rich bar on a terminal, plain lines otherwise."""
    stream = stream or sys.stderr
    if terminal is None:
        terminal = stream.isatty()
    return RichTracker(plan, stream) if terminal else LineTracker(plan, stream.write)


class _Points:
    """Trials done per grid point, to tell when a point is complete."""

    def __init__(self, plan):
        self.plan = plan
        self.labels = {p.point.index: p.point.label for p in plan.points}
        self.success: dict[int, list[float]] = {}

    def add(self, row: dict) -> list[float] | None:
        """Record a row; the point's successes once its trials are all done."""
        got = self.success.setdefault(row["point"], [])
        got.append(row["success_percent"])
        return got if len(got) == self.todo[row["point"]] else None

    def start(self, done_keys) -> None:
        self.todo = {i: self.plan.trials for i in self.labels}
        for point, _ in done_keys:
            self.todo[point] -= 1


class LineTracker:
    def __init__(self, plan, write: Callable[[str], object],
                 clock: Callable[[], float] = time.monotonic):
        self._points, self._write, self._clock = _Points(plan), write, clock

    def start(self, total: int, done: int, done_keys=()) -> None:
        self.total, self.done, self._first = total, done, done
        self._points.start(done_keys)
        self._t0 = self._clock()

    def advance(self, row: dict) -> None:
        self.done += 1
        got = self._points.add(row)
        if got is None:
            return
        elapsed = self._clock() - self._t0
        rate = (self.done - self._first) / elapsed if elapsed > 0 else 0.0
        left = (self.total - self.done) / rate if rate > 0 else float("nan")
        sd = f", SD {statistics.stdev(got):.1f}" if len(got) > 1 else ""
        self._write(f"sweep: {self.done}/{self.total} trials, {elapsed:.0f} s, about "
                    f"{_clock_text(left)} left; point {row['point']} "
                    f"({self._points.labels[row['point']]}): success {statistics.fmean(got):.1f}%"
                    f"{sd} over {len(got)} trial{'s' if len(got) != 1 else ''}\n")

    def close(self) -> None:
        pass


class RichTracker:
    def __init__(self, plan, stream):
        self._labels = {p.point.index: p.point.label for p in plan.points}
        self._stream, self._bar = stream, None

    def start(self, total: int, done: int, done_keys=()) -> None:
        from swarmcli.view.terminal import progress_bar

        self._bar = progress_bar(self._stream, "sweep", "trials")
        self._bar.start()
        self._task = self._bar.add_task("", total=total, completed=done)

    def advance(self, row: dict) -> None:
        label = self._labels[row["point"]]
        self._bar.update(self._task, advance=1,
                         description=f"last: {label}, {row['success_percent']:.1f}%")

    def close(self) -> None:
        if self._bar is not None:
            self._bar.stop()
            self._bar = None


def _clock_text(seconds: float) -> str:
    if seconds != seconds:  # NaN: no rate yet
        return "?"
    m, s = divmod(int(round(seconds)), 60)
    h, m = divmod(m, 60)
    return f"{h}:{m:02d}:{s:02d}" if h else f"{m}:{s:02d}"
