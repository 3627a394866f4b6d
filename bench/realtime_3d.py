"""Benchmark of the 3-D live loop in real time (issue 33's speed goal): 500 chains in tree5-3d,
the three-plane view drawn every major step into an in-memory 160x48 terminal, the version-4
session log written, for --seconds of wall time (default 60).

Each major step ends by sleeping until its absolute deadline; the period error of a step is
how late the next one starts (its wake-up minus its deadline, 0 when a step overran: then the
overrun is counted instead). Reported: the median and 99th percentile of the period error,
the overruns, and the step's own cost (median and p99 of the work between wake-ups). Target:
p99 under 1 ms, no overruns. The baseline, measured in the same process just before, is how
late a plain ``time.sleep`` of 45 ms wakes up (100 sleeps, bench/realtime.py): the loop cannot
be more punctual than the machine's scheduler.

The input is the 3-D autopilot (``autopilot``: it follows the route, so the chains move
through bends and junctions all the time), one trial whose time limit is --seconds.

    python bench/realtime_3d.py
    python bench/realtime_3d.py --seconds 20 --particles 2000 --json
"""

from __future__ import annotations

import argparse
import io
import json
import os
import statistics
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from realtime import sleep_baseline  # noqa: E402


def run(particles: int, seconds: float, folder: Path | None) -> dict:
    """One live trial of ``seconds`` (its duration) in real time; the period errors."""
    from swarmcli.core.network.tubes import load_any
    from swarmcli.replay.meta import LogRequest
    from swarmcli.session.live3d import run_live_3d
    from swarmcli.session.settings import resolve
    from swarmcli.session.tubes3d import parse_input_3d

    settings = resolve({"network": "tree5-3d", "particles": particles, "input": "autopilot",
                        "duration": seconds})
    late: list[float] = []
    work: list[float] = []
    woke: list[float] = []

    def sleep(dt: float) -> None:
        now = time.monotonic()
        if woke:
            work.append((now - woke[-1]) * 1e3)
        target = now + dt
        time.sleep(dt)
        woke.append(time.monotonic())
        late.append((woke[-1] - target) * 1e3)

    source = parse_input_3d("autopilot", settings.params.gradient_limit_T_per_m)
    out = io.StringIO()
    request = None if folder is None else LogRequest(path=folder / "live3d.h5")
    result = run_live_3d(settings, load_any("tree5-3d"), 1, request, out=out, size=(160, 48),
                         sleep=sleep, source=source)
    late.sort()
    work.sort()
    return {"particles": particles, "seconds": seconds, "steps": result.ticks,
            "period_error_median_ms": round(statistics.median(late), 3),
            "period_error_p99_ms": round(late[int(0.99 * (len(late) - 1))], 3),
            "period_error_max_ms": round(late[-1], 3),
            "step_work_median_ms": round(statistics.median(work), 3),
            "step_work_p99_ms": round(work[int(0.99 * (len(work) - 1))], 3),
            "overruns": result.overruns, "view_bytes": len(out.getvalue())}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--seconds", type=float, default=60.0)
    ap.add_argument("--particles", type=int, default=500)
    ap.add_argument("--json", action="store_true")
    a = ap.parse_args()
    from swarmcli.core.engine.tubes import run_tube_trial
    from swarmcli.core.model.params import Params
    from swarmcli.core.network.tubes import load_any

    run_tube_trial(Params(particles=10, duration_s=0.2), load_any("tree5-3d"),
                   (0.0, 0.0, 0.0))  # compile before the clock starts
    base = sleep_baseline()
    with tempfile.TemporaryDirectory() as tmp:
        r = run(a.particles, a.seconds, Path(tmp))
    r.update(base)
    r["load_average"] = [round(x, 2) for x in os.getloadavg()]
    if a.json:
        print(json.dumps(r))
        return
    print(f"3-D live loop, {r['particles']} chains in tree5-3d, view 160x48 and log, "
          f"{r['seconds']:g} s ({r['steps']} steps), load {r['load_average']}")
    print(f"  period error: median {r['period_error_median_ms']} ms, p99 "
          f"{r['period_error_p99_ms']} ms, max {r['period_error_max_ms']} ms; overruns "
          f"{r['overruns']}")
    print(f"  step work (step, view, log): median {r['step_work_median_ms']} ms, p99 "
          f"{r['step_work_p99_ms']} ms of the 50 ms period")
    print(f"  baseline time.sleep(45 ms) late: median {r['sleep_late_median_ms']} ms, p99 "
          f"{r['sleep_late_p99_ms']} ms")


if __name__ == "__main__":
    main()
