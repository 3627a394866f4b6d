"""Which frames of a damaged log ``swarm recover`` keeps: those that follow the spec.

Pure numpy. ``order_verdicts(times, trials)`` keeps the frames whose times strictly increase
and whose trial numbers never decrease, as the longest such subsequence, so that one bad value
(a NaN, a time from a flipped bit) drops one frame, not the rest of the file. ``FrameFilter``
then judges the remaining frames one by one against the frame before them that was kept: a
gradient that is not finite, a status outside the codes, or a chain that had left within the
trial and changes its status drops the frame; a trial that no longer starts one major period
after the previous trial's last kept frame is where recover stops (``late_start``).
"""

from __future__ import annotations

import bisect
from collections import Counter

import numpy as np

from swarmcli.replay import format as fmt
from swarmcli.replay.trials import same_time

KEEP = 0
ORDER_REASONS = {1: "with a time that is not finite", 2: "with a trial number below 1",
                 3: "out of order (a time that does not increase, or a trial number that "
                    "decreases)"}


def longest_increasing(values: np.ndarray, strict: bool = True) -> np.ndarray:
    """Indices of a longest increasing (strictly, or never decreasing) subsequence."""
    values = np.asarray(values)
    n = len(values)
    steps = np.diff(values)
    if n < 2 or (steps > 0).all() or (not strict and (steps >= 0).all()):
        return np.arange(n)
    find = bisect.bisect_left if strict else bisect.bisect_right
    tails: list = []  # smallest last value of an increasing run of each length
    ends: list[int] = []  # index of that value
    before = np.full(n, -1, dtype=np.int64)
    for i, v in enumerate(values.tolist()):
        j = find(tails, v)
        if j == len(tails):
            tails.append(v)
            ends.append(i)
        else:
            tails[j], ends[j] = v, i
        before[i] = ends[j - 1] if j else -1
    out, i = [], ends[-1]
    while i >= 0:
        out.append(i)
        i = int(before[i])
    return np.array(out[::-1], dtype=np.int64)


def order_verdicts(times: np.ndarray, trials: np.ndarray) -> np.ndarray:
    """Per frame: KEEP, or the key in ORDER_REASONS of why it is dropped."""
    times = np.asarray(times, dtype=np.float64)
    trials = np.asarray(trials, dtype=np.int64)
    verdict = np.full(len(times), 3, dtype=np.int8)
    verdict[~np.isfinite(times)] = 1
    verdict[np.isfinite(times) & ((trials < 1) | (trials > fmt.MAX_TRIAL))] = 2
    idx = np.flatnonzero(verdict == 3)
    idx = idx[longest_increasing(times[idx], strict=True)]
    idx = idx[longest_increasing(trials[idx], strict=False)]
    verdict[idx] = KEEP
    return verdict


class FrameFilter:
    """Judges frames in order against the last one kept; counts what it drops."""

    def __init__(self, outlets: int, period_s: float):
        self.codes = fmt.FIRST_OUTLET + outlets
        self.period_s = float(period_s)
        self.dropped: Counter[str] = Counter()
        self.trial: int | None = None
        self.time = -np.inf
        self.status: np.ndarray | None = None

    def reject(self, trial: int, gradient: np.ndarray, status: np.ndarray) -> str | None:
        """Why this frame breaks the spec (and is dropped), or None."""
        if not np.isfinite(gradient).all():
            return "with a gradient that is not finite"
        if ((status < 0) | (status >= self.codes)).any():
            return f"with a status outside 0..{self.codes - 1}"
        if trial == self.trial and self.status is not None and (
                (self.status != fmt.ACTIVE) & (status != self.status)).any():
            return "in which a chain that had left changes its status"
        return None

    def late_start(self, t: float, trial: int) -> str | None:
        """Why a trial that begins with this frame cannot follow the frames kept before it."""
        if self.trial is None or trial == self.trial:
            return None
        gap = t - self.time
        if same_time(gap, self.period_s):
            return None
        return (f"trial {trial} would start {gap:.6g} s after the last kept frame of trial "
                f"{self.trial}, not one major period ({self.period_s:g} s)")

    def accept(self, t: float, trial: int, status: np.ndarray) -> None:
        self.trial, self.time, self.status = trial, t, status.copy()

    def drop(self, reason: str) -> None:
        self.dropped[reason] += 1

    def summary(self) -> str | None:
        """'N frames that break the spec: 2 with ..., 1 ...', or None."""
        total = sum(self.dropped.values())
        if not total:
            return None
        parts = ", ".join(f"{n} {why}" for why, n in self.dropped.items())
        one = total == 1
        return f"{total} frame{'' if one else 's'} that break{'s' if one else ''} the spec: {parts}"
