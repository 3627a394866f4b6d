"""``swarm rig ping``: currents sent at a steady rate for a while, the round trips measured.

Lines go out against absolute deadlines (t0 + k periods); a late one is followed by the next
deadline still ahead, never by a burst (as the live loop does). The clock and the sleep are
injected, so a test runs a minute of pings in no time.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from swarmcli.device.actuators.base import Actuator
from swarmcli.errors import ParameterError

DEFAULT_RATE_HZ = 20.0  # the major loop's rate
MAX_SECONDS = 86_400.0


@dataclass(frozen=True)
class PingResult:
    """What ``ping`` measured: lines sent (the final zero not counted) in ``elapsed_s``,
    and the round trip of each acknowledged one (s; empty where nothing acknowledges)."""

    lines: int
    elapsed_s: float
    round_trips_s: tuple[float, ...]

    def summary(self) -> dict:
        """Counts and round-trip statistics in ms (None without acknowledgements)."""
        rtt = np.asarray(self.round_trips_s) * 1e3
        stats = ({"median": float(np.median(rtt)), "p99": float(np.percentile(rtt, 99)),
                  "max": float(rtt.max())} if rtt.size else None)
        rate = (self.lines - 1) / self.elapsed_s if self.lines > 1 and self.elapsed_s > 0 else 0
        return {"lines": self.lines, "seconds": self.elapsed_s, "rate_hz": rate,
                "acknowledged": int(rtt.size), "round_trip_ms": stats}


def check_seconds(seconds: float) -> float:
    if not (math.isfinite(seconds) and 0 < seconds <= MAX_SECONDS):
        raise ParameterError(f"--seconds {seconds!r}: allowed: above 0 and at most "
                             f"{MAX_SECONDS:g}")
    return float(seconds)


def ping(actuator: Actuator, currents_A: np.ndarray, seconds: float, *,
         rate_hz: float = DEFAULT_RATE_HZ, clock: Callable[[], float] = time.perf_counter,
         sleep: Callable[[float], None] = time.sleep) -> PingResult:
    """Send ``currents_A`` every 1/rate_hz s for ``seconds`` (seq 0, 1, ...; t the time since
    the first line); the caller's ``with`` sends the zeros after. Raises what ``send`` raises."""
    seconds = check_seconds(seconds)
    period = 1.0 / rate_hz
    count = max(1, round(seconds * rate_hz))
    trips: list[float] = []
    start = clock()
    tick = 0  # the deadline of a line is start + tick * period, its t is tick / rate_hz
    for seq in range(count):
        actuator.send(tick / rate_hz, seq, currents_A)
        if actuator.round_trip_s is not None:
            trips.append(actuator.round_trip_s)
        now = clock()
        tick = max(tick + 1, math.ceil((now - start) / period))  # late: no burst
        if seq + 1 < count:
            sleep(max(0.0, start + tick * period - now))
    return PingResult(count, clock() - start, tuple(trips))
