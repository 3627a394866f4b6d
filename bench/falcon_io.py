"""Benchmark of the Falcon's haptic I/O loop while the simulation runs: rate and period jitter.

Two live sessions of N = 500 chains in tree5 (default 10 s; --seconds), each with the terminal
view (rendered into an in-memory terminal at 10 Hz) and the session log, in this process:

1. baseline: the major loop steered by a constant input, next to a plain 1 ms loop in a
   thread (deadline-paced ``time.sleep``, no I/O) - the best any 1 kHz Python thread can do
   on this machine while the simulation runs;
2. falcon: the major loop steered by ``--input mock`` (the real driver, the fake USB Falcon,
   kinematics, spring force, buttons), whose I/O thread is paced the same way.

3. alone: the falcon I/O loop with no simulation in the process (for reference).

For each: the loop rate over the trial (target >= 900 Hz sustained), the median, 99th
percentile and largest period (target p99 < 2 ms), the periods over the 20 ms watchdog limit,
and the major loop's own jitter and overruns. The fake answers at once, so the 1 kHz pace comes
from the sleeps alone; a real Falcon adds about 1 ms of USB latency inside the period.

    python bench/falcon_io.py
    python bench/falcon_io.py --seconds 20 --particles 2000 --json
"""

from __future__ import annotations

import argparse
import io
import json
import tempfile
import threading
import time
from pathlib import Path

import numpy as np

WARMUP_S = 1.0  # the mock presses its button at 0.6 s; the trial runs from then on


class SleepLoop:
    """A thread that does nothing but keep a deadline-paced 1 kHz beat (the baseline)."""

    def __init__(self, period_s: float = 0.001):
        self.period = period_s
        self.starts: list[float] = []
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)

    def _run(self) -> None:
        deadline = time.perf_counter()
        while not self._stop.is_set():
            self.starts.append(time.perf_counter())
            deadline += self.period
            now = time.perf_counter()
            if now - deadline > 5 * self.period:
                deadline = now
            elif deadline > now:
                time.sleep(deadline - now)

    def __enter__(self):
        import sys

        self._switch = sys.getswitchinterval()
        sys.setswitchinterval(min(self._switch, 0.0005))  # as the haptic loop does
        self._thread.start()
        return self

    def __exit__(self, *exc) -> None:
        import sys

        self._stop.set()
        self._thread.join()
        sys.setswitchinterval(self._switch)


def period_stats(starts: list[float]) -> dict:
    t = np.asarray(starts)
    t = t[t >= t[0] + WARMUP_S]
    p = np.diff(t) * 1e3
    return {"rate_hz": round((len(t) - 1) / (t[-1] - t[0]), 1),
            "period_median_ms": round(float(np.median(p)), 3),
            "period_p99_ms": round(float(np.percentile(p, 99)), 3),
            "period_max_ms": round(float(p.max()), 2),
            "periods_over_2ms": int((p > 2.0).sum()),
            "periods_over_20ms": int((p > 20.0).sum()), "cycles": int(len(p))}


def session(kind: str, seconds: float, particles: int, folder: Path) -> dict:
    from rich.console import Console

    from swarmcli.core.engine.simulation import Simulation
    from swarmcli.device.falcon.input import HapticSettings, MockFalconInput
    from swarmcli.device.scripted import ConstantInput
    from swarmcli.replay.logfile import SessionWriter
    from swarmcli.replay.meta import from_simulation
    from swarmcli.session.realtime import LiveSession
    from swarmcli.session.settings import resolve
    from swarmcli.session.setup import prepare_flow
    from swarmcli.view.terminal import LiveView

    spec = "mock" if kind == "falcon" else "constant:300,300"
    settings = resolve(dict(particles=particles, duration=seconds, input=spec, flow=0.001))
    raster, flow, params = prepare_flow(settings)
    limit = params.gradient_limit_T_per_m
    meta = from_simulation(Simulation(params, raster, flow), spec, kind, mode="live")
    console = Console(file=io.StringIO(), width=160, height=48, force_terminal=True)
    source = (MockFalconInput(limit, HapticSettings(), record=True) if kind == "falcon"
              else ConstantInput(0.3, 0.3))
    helper = SleepLoop() if kind == "baseline" else source
    path = folder / f"{kind}-{seconds:g}s.h5"
    with SessionWriter(path, meta, particles) as writer, helper, \
            LiveView(console) as view:
        result = LiveSession(settings, source, raster=raster, flow=flow, params=params,
                             trials=1, interactive=kind == "falcon", writer=writer,
                             view=view).run()
        starts = helper.starts if kind == "baseline" else list(source.loop.cycle_starts)
        extra = {} if kind == "baseline" else {
            "watchdog_zero_force_cycles": source.loop.watchdog,
            "no_reply": source.loop.no_reply}
    errors = np.abs(np.asarray(result.stats.all_errors)) * 1e3
    return {**period_stats(starts), **extra,
            "major_jitter_p99_ms": round(float(np.percentile(errors, 99)), 3),
            "major_overruns": result.stats.overruns, "major_steps": result.stats.ticks}


def idle(seconds: float) -> dict:
    """The falcon I/O loop with nothing else running in the process (for reference)."""
    from swarmcli.device.falcon.input import HapticSettings, MockFalconInput

    source = MockFalconInput(0.5, HapticSettings(), record=True)
    with source:
        t_end = time.perf_counter() + seconds
        while time.perf_counter() < t_end:
            source.poll()  # the heartbeat a major loop would give, every 50 ms
            time.sleep(0.05)
        starts = list(source.loop.cycle_starts)
    return period_stats(starts)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=10.0, help="trial length (s)")
    parser.add_argument("--particles", type=int, default=500)
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    args = parser.parse_args()
    with tempfile.TemporaryDirectory(prefix="swarm-bench-falcon-") as tmp:
        session("baseline", 2.0, args.particles, Path(tmp))  # warm up numba and the flow cache
        base = session("baseline", args.seconds, args.particles, Path(tmp))
        falcon = session("falcon", args.seconds, args.particles, Path(tmp))
        alone = idle(args.seconds)
    report = {"seconds": args.seconds, "particles": args.particles, "baseline": base,
              "falcon": falcon, "falcon_without_simulation": alone,
              "rate_ratio": round(falcon["rate_hz"] / base["rate_hz"], 3),
              "p99_ratio": round(falcon["period_p99_ms"] / base["period_p99_ms"], 3),
              "targets_met": falcon["rate_hz"] >= 900 and falcon["period_p99_ms"] < 2.0}
    if args.json:
        print(json.dumps(report))
        return
    print(f"{args.particles} chains, {args.seconds:g} s trials, view and log on")
    print(f"{'':>9} {'rate Hz':>8} {'median ms':>10} {'p99 ms':>7} {'max ms':>7} "
          f"{'>2 ms':>6} {'>20 ms':>6} {'MaL p99 ms':>10} {'overruns':>8}")
    for name, r in (("sleep 1ms", base), ("falcon", falcon), ("alone", alone)):
        major = (f"{r['major_jitter_p99_ms']:10.3f} {r['major_overruns']:8d}"
                 if "major_steps" in r else f"{'-':>10} {'-':>8}")
        print(f"{name:>9} {r['rate_hz']:8.1f} {r['period_median_ms']:10.3f} "
              f"{r['period_p99_ms']:7.3f} {r['period_max_ms']:7.2f} {r['periods_over_2ms']:6d} "
              f"{r['periods_over_20ms']:6d} {major}")
    print(f"falcon / baseline: rate {report['rate_ratio']:.3f}, p99 period "
          f"{report['p99_ratio']:.3f}; targets (>= 900 Hz, p99 < 2 ms) "
          f"{'met' if report['targets_met'] else 'NOT met'}")


if __name__ == "__main__":
    main()
