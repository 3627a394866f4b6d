"""Soak of a logged live session: resident memory and the major loop's jitter over a long run.

Starts ``swarm steer`` as a child process: a live session (the real-time loop, one major step
per 50 ms of wall time, with the view's status lines on a file since there is no terminal),
logged with ``--log`` into the output folder, steered by a gradient script (``--input
script:FILE``: 500 mT/m turning 90 degrees per second, rows every 50 ms for the whole trial),
trials back to back (``--trials`` large: each trial ends at its time limit or when no chain is
left, and the next starts at once). The soak's clock starts when the child says it is logging;
after ``--minutes`` it sends SIGTERM (the way a supervisor ends a session: exit 143, the log
closed with the reason) and reads the log.

While it runs, the child's resident memory (RSS: psutil, else /proc/PID/status VmRSS) is
sampled every ``--sample`` seconds. Afterwards the frames' ``wall_time`` (the writer's clock at
each frame) gives the period of every major step (the start frame of each trial is left out:
it is written in the same tick as the step before it), and the ``overrun`` events the ticks
that ran past their deadline. Reported per window (``--window``, default a minute on runs of
ten minutes or more): RSS, mean period, p99 and largest jitter (|period - 50 ms|), overruns.
Verdicts:

- length: the log spans the time asked at 20 Hz (at most 2 % short: the kernels load first);
- memory: growth of the last window's RSS over the first window after warm-up (the first
  window) under 5 %;
- jitter drift: p99 jitter of the last third of the run minus that of the first third at most
  ``--drift-ms`` (1 ms);
- the log closed cleanly and the child ended by the soak's signal.

The load average is printed before and after: the loop is as punctual as the scheduler lets it
be (bench/realtime.py), so a busy machine shows as jitter that is not swarm's. The exit status
is 0 when every verdict passes, 1 otherwise.

    python bench/soak.py                  # 30 minutes, 500 chains in tree5
    python bench/soak.py --minutes 2 --json
"""

from __future__ import annotations

import argparse
import json
import math
import os
import shutil
import signal
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import numpy as np

PERIOD_S = 0.050  # the live loop's major period
GROWTH_LIMIT = 0.05  # memory growth allowed, last window over the first after warm-up
LAST_FRAME_S = 1.0  # the last frame at most this long before the signal (s)
RATE_TOLERANCE = 0.01  # the major steps' rate within 1 % of 20 Hz
LOGGING = "swarm: logging to "


# -- pure parts (tests/test_soak_bench.py) ----------------------------------------------------

def script_rows(duration_s: float, period_s: float = PERIOD_S, amplitude_mT: float = 500.0,
                turn_deg_per_s: float = 90.0) -> list[tuple[float, float, float]]:
    """(t_s, gx, gy) rows of a gradient script: ``amplitude_mT`` mT/m turning at
    ``turn_deg_per_s``, one row per major period from 0 up to and including ``duration_s``."""
    rows = []
    for k in range(int(math.floor(duration_s / period_s + 1e-9)) + 1):
        t = k * period_s
        a = 0.3 + math.radians(turn_deg_per_s) * t
        rows.append((round(t, 6), amplitude_mT * math.cos(a), amplitude_mT * math.sin(a)))
    return rows


def write_script(path: Path, duration_s: float) -> Path:
    """The gradient script of ``script_rows`` as swarm's CSV (``--input script:FILE``)."""
    path.write_text("t_s,gx_mT_per_m,gy_mT_per_m\n" + "".join(
        f"{t:.3f},{gx:.3f},{gy:.3f}\n" for t, gx, gy in script_rows(duration_s)))
    return path


def step_periods(wall_s: np.ndarray, trial: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(wall time at the end of each period, period) between consecutive step frames of a log:
    every frame but the first of each trial (its start state, written in the same tick as the
    previous trial's last step, or just before the first step)."""
    wall_s, trial = np.asarray(wall_s, dtype=float), np.asarray(trial)
    if len(wall_s) != len(trial):
        raise ValueError(f"{len(wall_s)} wall times but {len(trial)} trial numbers")
    start = np.ones(len(trial), dtype=bool)
    start[1:] = trial[1:] != trial[:-1]
    steps = wall_s[~start & np.isfinite(wall_s)]
    return steps[1:], np.diff(steps)


def p99(values: np.ndarray) -> float:
    return float(np.percentile(values, 99)) if len(values) else math.nan


def window_table(end_s: float, width_s: float, period_t: np.ndarray, periods: np.ndarray,
                 rss_t: np.ndarray, rss_bytes: np.ndarray, overrun_t: np.ndarray = (),
                 nominal_s: float = PERIOD_S) -> list[dict]:
    """One row per window [k width, (k + 1) width) of the log's clock, up to ``end_s`` (a last
    window shorter than half a width joins the one before): periods (mean, jitter p99 and max,
    ms), overruns, RSS (median of the samples in it, MB; None without a sample)."""
    if width_s <= 0:
        raise ValueError(f"window width {width_s} s: must be above 0")
    period_t, periods = np.asarray(period_t, dtype=float), np.asarray(periods, dtype=float)
    rss_t, rss_bytes = np.asarray(rss_t, dtype=float), np.asarray(rss_bytes, dtype=float)
    overrun_t = np.asarray(overrun_t, dtype=float)
    n = max(1, int(math.floor(end_s / width_s)))
    if end_s - n * width_s >= width_s / 2:
        n += 1
    edges = [k * width_s for k in range(n)] + [math.inf]
    rows = []
    for k in range(n):
        lo, hi = edges[k], edges[k + 1]
        p = periods[(period_t >= lo) & (period_t < hi)]
        r = rss_bytes[(rss_t >= lo) & (rss_t < hi)]
        jitter = np.abs(p - nominal_s) * 1e3
        rows.append({
            "start_s": lo, "end_s": min(hi, end_s), "periods": int(len(p)),
            "period_mean_ms": float(np.mean(p) * 1e3) if len(p) else math.nan,
            "jitter_p99_ms": p99(jitter),
            "jitter_max_ms": float(np.max(jitter)) if len(p) else math.nan,
            "overruns": int(np.count_nonzero((overrun_t >= lo) & (overrun_t < hi))),
            "rss_mb": float(np.median(r) / 2**20) if len(r) else None,
        })
    return rows


def memory_growth(rows: list[dict], warmup_windows: int = 1) -> float:
    """Last window's RSS over the first window after warm-up, minus 1 (NaN without two such
    windows with samples)."""
    after = [r["rss_mb"] for r in rows[warmup_windows:] if r["rss_mb"] is not None]
    if len(after) < 2:
        return math.nan
    return after[-1] / after[0] - 1.0


def rss_slope_mb_per_min(rss_t: np.ndarray, rss_bytes: np.ndarray, after_s: float) -> float:
    """Least-squares slope of the RSS samples from ``after_s`` on, MB per minute (NaN with
    fewer than three)."""
    rss_t, rss_bytes = np.asarray(rss_t, dtype=float), np.asarray(rss_bytes, dtype=float)
    keep = rss_t >= after_s
    if np.count_nonzero(keep) < 3:
        return math.nan
    return float(np.polyfit(rss_t[keep] / 60, rss_bytes[keep] / 2**20, 1)[0])


def jitter_drift_ms(period_t: np.ndarray, periods: np.ndarray, start_s: float, end_s: float,
                    nominal_s: float = PERIOD_S) -> tuple[float, float]:
    """(p99 jitter of the first third of [start, end], of the last third), ms."""
    period_t, periods = np.asarray(period_t, dtype=float), np.asarray(periods, dtype=float)
    third = (end_s - start_s) / 3
    jitter = np.abs(periods - nominal_s) * 1e3
    first = jitter[period_t < start_s + third]
    last = jitter[period_t >= end_s - third]
    return p99(first), p99(last)


def default_window_s(seconds: float) -> float:
    """A minute on runs of ten minutes or more; shorter runs get about a dozen windows."""
    return min(60.0, max(10.0, seconds / 12))


def verdicts(*, first_s: float, last_s: float, signal_s: float, periods: np.ndarray,
             growth: float, drift: tuple, drift_limit_ms: float, closed: bool,
             exit_code: int | None,
             growth_limit: float = GROWTH_LIMIT) -> dict[str, tuple[bool, str]]:
    """Each check: (passed, one line). Times on the log's clock: its first and last frames,
    the soak's signal; ``periods``: those of the major steps (s)."""
    span = last_s - first_s
    periods = np.asarray(periods, dtype=float)
    rate = len(periods) / float(np.sum(periods)) if len(periods) else 0.0
    gap = signal_s - last_s
    out = {
        "length": (gap <= LAST_FRAME_S and abs(rate * PERIOD_S - 1) < RATE_TOLERANCE,
                   f"frames from {first_s:.1f} s (the kernels loading) to {last_s:.1f} s, the "
                   f"signal at {signal_s:.1f} s: the loop ran {span:.1f} s, {len(periods) + 1} "
                   f"major steps at {rate:.3f} Hz"),
        "memory": (math.isfinite(growth) and growth < growth_limit,
                   f"RSS growth {growth * 100:+.2f} % (last window over the first after "
                   f"warm-up; limit {growth_limit * 100:.0f} %)"),
    }
    first, last = drift
    d = last - first
    out["jitter drift"] = (math.isfinite(d) and d <= drift_limit_ms,
                           f"p99 jitter {first:.2f} ms in the first third, {last:.2f} ms in "
                           f"the last ({d:+.2f} ms; limit +{drift_limit_ms:g} ms)")
    out["exit"] = (closed and exit_code in (143, -signal.SIGTERM),
                   f"child exit {exit_code}, log "
                   f"{'closed cleanly' if closed else 'NOT closed cleanly'}")
    return out


# -- the run ----------------------------------------------------------------------------------

def vmrss_bytes(pid: int) -> int | None:
    """Resident memory of process ``pid`` from /proc/PID/status (None once it is gone)."""
    try:
        for line in Path(f"/proc/{pid}/status").read_text().splitlines():
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) * 1024  # kB
    except (OSError, ValueError, IndexError):
        return None
    return None


def rss_bytes(pid: int) -> int | None:
    """Resident memory of process ``pid``: psutil where installed, else /proc."""
    try:
        import psutil
    except ImportError:
        return vmrss_bytes(pid)
    try:
        return int(psutil.Process(pid).memory_info().rss)
    except psutil.Error:
        return None


def swarm_command() -> list[str]:
    exe = Path(sys.executable).with_name("swarm")
    if exe.exists():
        return [str(exe)]
    found = shutil.which("swarm")
    return [found] if found else [sys.executable, "-m", "swarmcli"]


class Child:
    """``swarm steer`` in a child process: stderr read by a thread (the moment it starts
    logging noted on the monotonic clock), stdout (the status lines) to a file."""

    def __init__(self, argv: list[str], folder: Path):
        self.stderr_lines: list[str] = []
        self.logging_at: float | None = None
        self.signalled_at: float | None = None
        self._out = open(folder / "stdout.txt", "w")  # noqa: SIM115 (closed in wait)
        self.proc = subprocess.Popen(argv, stdin=subprocess.DEVNULL, stdout=self._out,
                                     stderr=subprocess.PIPE, text=True, cwd=folder)
        self.started = time.monotonic()
        self._reader = threading.Thread(target=self._read, daemon=True)
        self._reader.start()

    def _read(self) -> None:
        for line in self.proc.stderr:
            if self.logging_at is None and line.startswith(LOGGING):
                self.logging_at = time.monotonic()
            self.stderr_lines.append(line.rstrip("\n"))

    def stop(self, grace_s: float = 60.0) -> int:
        self.signalled_at = time.monotonic()
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGTERM)
        try:
            self.proc.wait(grace_s)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            self.proc.wait()
        self._reader.join(5)
        self._out.close()
        return self.proc.returncode


def soak(minutes: float, folder: Path, *, particles: int = 500, network: str = "tree5",
         sample_s: float = 2.0, startup_s: float = 600.0, window_s: float | None = None,
         drift_ms: float = 1.0) -> dict:
    asked_s = minutes * 60
    trial_s = 60.0
    script = write_script(folder / "turning.csv", trial_s)
    log = folder / "soak.h5"
    argv = [*swarm_command(), "steer", "--input", f"script:{script}", "--log", str(log),
            "--trials", "1000000", "--duration", f"{trial_s:g}", "--particles",
            str(particles), "--network", network]
    load_before = os.getloadavg()
    child = Child(argv, folder)
    samples: list[tuple[float, int]] = []  # (monotonic, rss)
    deadline = None
    ended_early = False
    while True:
        now = time.monotonic()
        if child.logging_at is not None and deadline is None:
            deadline = child.logging_at + asked_s
        if deadline is None and now - child.started > startup_s:
            break
        if deadline is not None and now >= deadline:
            break
        if child.proc.poll() is not None:
            ended_early = True
            break
        rss = rss_bytes(child.proc.pid)
        if rss is not None:
            samples.append((time.monotonic(), rss))
        wait = sample_s if deadline is None else min(sample_s, deadline - time.monotonic())
        time.sleep(max(0.0, wait))
    exit_code = child.stop()
    load_after = os.getloadavg()
    report = {"minutes": minutes, "particles": particles, "network": network,
              "argv": argv, "log": str(log), "exit_code": exit_code,
              "ended_before_the_signal": ended_early,
              "load_before": [round(x, 2) for x in load_before],
              "load_after": [round(x, 2) for x in load_after],
              "stderr_tail": child.stderr_lines[-5:]}
    if child.logging_at is None or not log.exists():
        report["error"] = (f"the child never started logging within {startup_s:g} s"
                           if not ended_early else "the child ended before it logged")
        return report
    t_log = np.array([t - child.logging_at for t, _ in samples])
    rss = np.array([r for _, r in samples], dtype=float)
    signal_s = child.signalled_at - child.logging_at
    report.update(analyse(log, asked_s, t_log, rss, signal_s=signal_s, exit_code=exit_code,
                          window_s=window_s, drift_ms=drift_ms))
    return report


def read_log(path: Path) -> dict:
    """The frames' wall times and trial numbers, the overrun events' wall times, and whether
    the log was closed cleanly, through swarm's own reader."""
    from swarmcli.replay.reader import LogReader

    with LogReader(path) as r:
        n = r.frames
        wall = np.asarray(r.dataset("wall_time")[:n], dtype=float)
        trial = np.asarray(r.trial_numbers)
        overruns = np.array([e.wall_time_s for e in r.events() if e.kind == "overrun"])
        return {"wall": wall, "trial": trial, "overruns": overruns,
                "closed": bool(r.closed_cleanly), "state": str(r.state),
                "trials": int(len(r.spans()))}


def analyse(log: Path, asked_s: float, rss_t: np.ndarray, rss: np.ndarray, *,
            signal_s: float, exit_code: int | None, window_s: float | None = None,
            drift_ms: float = 1.0) -> dict:
    """The windows and verdicts of a finished soak: its log, the time asked, the RSS samples
    (s on the log's clock, bytes), when the signal was sent (the log's clock) and the child's
    exit status."""
    data = read_log(log)
    wall, trial = data["wall"], data["trial"]
    period_t, periods = step_periods(wall, trial)
    finite = wall[np.isfinite(wall)]
    first, last = (float(finite[0]), float(finite[-1])) if len(finite) else (0.0, 0.0)
    width = default_window_s(asked_s) if window_s is None else window_s
    looping = np.asarray(rss)[np.asarray(rss_t) >= 0]
    rows = window_table(last, width, period_t, periods, rss_t, rss, data["overruns"])
    growth = memory_growth(rows)
    drift = jitter_drift_ms(period_t, periods, first, last)
    checks = verdicts(first_s=first, last_s=last, signal_s=signal_s, periods=periods,
                      growth=growth,
                      drift=drift, drift_limit_ms=drift_ms, closed=data["closed"],
                      exit_code=exit_code)
    return {"window_s": width, "windows": rows, "frames": int(len(wall)),
            "trials": data["trials"], "log_state": data["state"],
            "span_s": round(last - first, 3), "overruns": int(len(data["overruns"])),
            "rss_at_logging_mb": float(looping[0] / 2**20) if len(looping) else None,
            "rss_peak_mb": float(rss.max() / 2**20) if len(rss) else None,
            "memory_growth": growth,
            "rss_slope_mb_per_min": rss_slope_mb_per_min(rss_t, rss, width),
            "jitter_p99_first_third_ms": drift[0],
            "jitter_p99_last_third_ms": drift[1],
            "jitter_p99_ms": p99(np.abs(periods - PERIOD_S) * 1e3),
            "verdicts": {k: {"pass": ok, "line": line} for k, (ok, line) in checks.items()}}


def finite_json(x):
    """``x`` with NaN and infinities as None and numpy scalars as Python's (strict JSON)."""
    if isinstance(x, dict):
        return {k: finite_json(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [finite_json(v) for v in x]
    if isinstance(x, np.generic):
        x = x.item()
    if isinstance(x, float) and not math.isfinite(x):
        return None
    return x


def _fmt(x, spec: str) -> str:
    return "-" if x is None or (isinstance(x, float) and not math.isfinite(x)) else format(x, spec)


def print_report(rep: dict) -> None:
    lb, la = rep["load_before"], rep["load_after"]
    print(f"swarm steer, live, {rep['particles']} chains in {rep['network']}, {rep['minutes']:g}"
          f" min; log {rep['log']}")
    print(f"load average before {lb[0]:.2f} {lb[1]:.2f} {lb[2]:.2f}, after {la[0]:.2f} "
          f"{la[1]:.2f} {la[2]:.2f}")
    if "error" in rep:
        print(f"FAILED: {rep['error']} (exit {rep['exit_code']})")
        for line in rep["stderr_tail"]:
            print(f"  {line}")
        return
    print(f"{rep['frames']} frames, {rep['trials']} trials, {rep['overruns']} overruns, log "
          f"{rep['log_state']}; RSS when logging began "
          f"{_fmt(rep['rss_at_logging_mb'], '.1f')} MB, peak {_fmt(rep['rss_peak_mb'], '.1f')} MB, "
          f"after warm-up {_fmt(rep['rss_slope_mb_per_min'], '+.3f')} MB a minute")
    print(f"{'window (s)':>14} {'periods':>8} {'mean ms':>8} {'p99 jit':>8} {'max jit':>8} "
          f"{'overrun':>8} {'RSS MB':>8}")
    for w in rep["windows"]:
        print(f"{w['start_s']:>6.0f}-{w['end_s']:<7.0f} {w['periods']:>8} "
              f"{_fmt(w['period_mean_ms'], '.3f'):>8} {_fmt(w['jitter_p99_ms'], '.2f'):>8} "
              f"{_fmt(w['jitter_max_ms'], '.2f'):>8} {w['overruns']:>8} "
              f"{_fmt(w['rss_mb'], '.1f'):>8}")
    for name, v in rep["verdicts"].items():
        print(f"{name}: {'pass' if v['pass'] else 'FAIL'}: {v['line']}")


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--minutes", type=float, default=30.0)
    parser.add_argument("--particles", type=int, default=500)
    parser.add_argument("--network", default="tree5")
    parser.add_argument("--sample", type=float, default=2.0, help="RSS sample interval, s")
    parser.add_argument("--window", type=float, default=None,
                        help="report window, s [default: 60, or a twelfth of a shorter run]")
    parser.add_argument("--drift-ms", type=float, default=1.0)
    parser.add_argument("--startup", type=float, default=600.0,
                        help="longest wait for the child to start logging, s")
    parser.add_argument("--out", type=Path, default=None,
                        help="folder for the log, script and child output [default: a new "
                             "temporary folder, kept]")
    parser.add_argument("--json", action="store_true")
    args = parser.parse_args()
    for name in ("minutes", "sample", "startup"):
        if not getattr(args, name) > 0:
            parser.error(f"--{name} {getattr(args, name)}: must be above 0")
    if args.window is not None and not args.window > 0:
        parser.error(f"--window {args.window}: must be above 0")
    if args.particles < 1:
        parser.error(f"--particles {args.particles}: must be at least 1")
    folder = args.out or Path(tempfile.mkdtemp(prefix="swarm-soak-"))
    folder.mkdir(parents=True, exist_ok=True)
    rep = soak(args.minutes, folder, particles=args.particles, network=args.network,
               sample_s=args.sample, startup_s=args.startup, window_s=args.window,
               drift_ms=args.drift_ms)
    if args.json:
        print(json.dumps(finite_json(rep), allow_nan=False))
    else:
        print_report(rep)
    ok = "error" not in rep and all(v["pass"] for v in rep["verdicts"].values())
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
