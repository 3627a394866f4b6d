"""Benchmark of the live loop in real time: period error, overruns, the largest real-time N.

1. N = 500 chains in tree5 for 60 s of wall time (default; --seconds), with the terminal view
   (rendered at 10 Hz into an in-memory 160x48 terminal) and the session log: the median and
   99th percentile of the major-loop period error (tick start minus its absolute deadline) and
   the number of overruns. Target: p99 at most 2 ms, no overruns.
2. Without the view, with the log: 10 s sessions at growing N; the largest N with no overrun.
   Target: at least 10^5.

The gradient (500 mT/m) turns 90 degrees per second so that the chains keep moving. The
baseline, measured in the same process just before each run, is how late a plain
``time.sleep`` of 45 ms wakes up (100 sleeps): the loop cannot be more punctual than the
machine's scheduler, and on a shared machine that varies from minute to minute.

    python bench/realtime.py
    python bench/realtime.py --seconds 20 --sizes 50000,100000,150000 --json
"""

from __future__ import annotations

import argparse
import io
import json
import math
import os
import statistics
import tempfile
import time
from pathlib import Path

from swarmcli.device.inputs import Input


class Turning(Input):
    """A 500 mT/m gradient whose direction turns 90 degrees per second."""

    kind = "script"

    def gradient_at(self, t: float) -> tuple[float, float]:
        a = 0.3 + t * math.pi / 2
        return (0.5 * math.cos(a), 0.5 * math.sin(a))


def sleep_baseline(count: int = 100) -> dict:
    """How late time.sleep(45 ms) returns: median and p99, ms."""
    late = []
    for _ in range(count):
        t = time.perf_counter()
        time.sleep(0.045)
        late.append((time.perf_counter() - t - 0.045) * 1e3)
    late.sort()
    return {"sleep_late_median_ms": round(statistics.median(late), 3),
            "sleep_late_p99_ms": round(late[int(0.99 * (count - 1))], 3)}


def run(n: int, seconds: float, with_view: bool, folder: Path) -> dict:
    from rich.console import Console

    from swarmcli.core.engine.simulation import Simulation
    from swarmcli.replay.logfile import SessionWriter
    from swarmcli.replay.meta import from_simulation
    from swarmcli.session.realtime import LiveSession
    from swarmcli.session.settings import resolve
    from swarmcli.session.setup import prepare_flow
    from swarmcli.view.terminal import LiveView

    baseline = sleep_baseline()
    settings = resolve(dict(particles=n, duration=seconds, input="script:bench",
                            flow=0.001))
    raster, flow, params = prepare_flow(settings)
    meta = from_simulation(Simulation(params, raster, flow), "bench: turning 500 mT/m",
                           "script", mode="live")
    path = folder / f"bench-{n}-{int(with_view)}-{seconds:g}s.h5"
    console = Console(file=io.StringIO(), width=160, height=48, force_terminal=True)
    with SessionWriter(path, meta, n) as writer:
        view = LiveView(console) if with_view else None
        if view is not None:
            view.__enter__()
        try:
            session = LiveSession(settings, Turning(), raster=raster, flow=flow,
                                  params=params, trials=1, writer=writer, view=view)
            result = session.run()
        finally:
            if view is not None:
                view.__exit__(None, None, None)
    errors = [abs(e) * 1e3 for e in list(result.stats.all_errors)[1:]]
    errors.sort()
    return {"particles": n, "seconds": seconds, "view": with_view,
            "ticks": result.stats.ticks, "overruns": result.stats.overruns,
            "period_error_median_ms": round(statistics.median(errors), 3),
            "period_error_p99_ms": round(errors[int(0.99 * (len(errors) - 1))], 3),
            "kernel_ms_mean": round(result.stats.kernel_ms, 2),
            "log_bytes": path.stat().st_size, **baseline}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=60.0)
    parser.add_argument("--sizes", default="50000,100000,150000,200000")
    parser.add_argument("--scan-seconds", type=float, default=10.0)
    parser.add_argument("--json", action="store_true")
    args = parser.parse_args()
    os.environ.setdefault("SWARM_CACHE_DIR", tempfile.mkdtemp(prefix="swarm-bench-rt-"))
    folder = Path(tempfile.mkdtemp(prefix="swarm-bench-rt-logs-"))
    t = time.perf_counter()
    run(500, 1.0, True, folder)  # warm up: compile, solve the flow once
    report = {"warmup_s": round(time.perf_counter() - t, 1),
              "live_500": run(500, args.seconds, True, folder), "scan": []}
    largest = 0
    for n in (int(float(s)) for s in args.sizes.split(",")):
        r = run(n, args.scan_seconds, False, folder)
        report["scan"].append(r)
        if r["overruns"] == 0:
            largest = max(largest, n)
    report["largest_real_time_particles"] = largest
    if args.json:
        print(json.dumps(report))
        return
    live = report["live_500"]
    print(f"N = 500, view and log, {live['seconds']:g} s: {live['ticks']} ticks, "
          f"{live['overruns']} overruns, period error median {live['period_error_median_ms']} "
          f"ms, p99 {live['period_error_p99_ms']} ms (of a 50 ms period: "
          f"{live['period_error_p99_ms'] / 50 * 100:.1f}%), kernel {live['kernel_ms_mean']} ms; "
          f"baseline: a plain 45 ms sleep wakes {live['sleep_late_median_ms']} ms late "
          f"(median), {live['sleep_late_p99_ms']} ms (p99)")
    for r in report["scan"]:
        print(f"N = {r['particles']:>7}, log, no view, {r['seconds']:g} s: {r['overruns']:>3} "
              f"overruns, p99 error {r['period_error_p99_ms']} ms, kernel "
              f"{r['kernel_ms_mean']} ms ({r['kernel_ms_mean'] / 50 * 100:.0f}% of the period); "
              f"sleep p99 late {r['sleep_late_p99_ms']} ms")
    print(f"largest N without overruns: {largest:,}")


if __name__ == "__main__":
    main()
