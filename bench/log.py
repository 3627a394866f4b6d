"""Benchmark of the session-log writer: bytes per particle-frame on disk, writer time per frame.

For each swarm size N, a real trial (tree5, flow 0.001 m/s, a 500 mT/m gradient that turns
once every 4 s, so the chains keep moving and press on walls) is simulated and logged frame by
frame, as in the headless loop; only the writer's calls are timed. At sizes where the writer
compresses in a worker thread (N >= ~13000) the same trial is run again with HDF5 compressing
in line, as the baseline, and above 20000 chains the subsampled log (2000 chains' positions,
every chain's counts and exits, a density grid), all fed the same frames in one run.
Reported: file size, bytes per particle-frame (against 18 bytes for
float64 x, y and an int16 status uncompressed, measured in the same run as "raw" ratio),
writer time per frame (mean, 99th percentile, max: the max is a chunk flush) and the mean as a
share of the 50 ms major-loop budget.

    python bench/log.py                       # N = 500 (60 s) and 1e5 (5 s)
    python bench/log.py --sizes 100000,1000000 --large-seconds 1
    python bench/log.py --json --sizes 500 --seconds 60
"""

from __future__ import annotations

import argparse
import json
import math
import tempfile
import time
from pathlib import Path

import numpy as np

from swarmcli.replay import scale
from swarmcli.replay.logfile import BACKGROUND_BYTES, SessionWriter
from swarmcli.replay.meta import from_simulation
from swarmcli.session.settings import resolve
from swarmcli.session.setup import build_simulation

BUDGET_S = 0.050
RAW_BYTES = 2 * 8 + 2  # float64 x, y and an int16 status per particle and frame


def gradient_at(t: float) -> tuple[float, float]:
    a = 2 * math.pi * t / 4.0
    return (0.5 * math.cos(a), 0.5 * math.sin(a))


def bench(n: int, seconds: float, folder: Path, sample: int = scale.DEFAULT_SAMPLE) -> list[dict]:
    """Simulate one trial and log every frame to several writers at once, each timed alone:
    full positions (compressed in a worker thread where the writer does so), full positions
    compressed in line (the baseline, only where the first uses the thread) and, above the
    threshold, the subsampled log (schemas/log-v1.md, Large swarms)."""
    settings = resolve({"network": "tree5", "particles": n, "flow": 0.001,
                        "flow-model": "poiseuille", "duration": seconds})
    sim = build_simulation(settings)
    meta = from_simulation(sim, "bench")
    plan = scale.plan(n, meta.bounds_m, meta.seed, sample=sample)
    modes = {"full": {}}
    if n * 2 * 2 * 20 >= BACKGROUND_BYTES:
        modes["full, in line"] = {"background": False}
    if plan is not None:
        modes["subsampled"] = {"scale": plan}
    writers, took, opened = {}, {}, {}
    for mode, kw in modes.items():
        path = folder / f"bench-{n}-{len(writers)}.h5"
        path.unlink(missing_ok=True)
        a = time.perf_counter()
        writers[mode] = SessionWriter(path, meta, n, **kw)
        opened[mode], took[mode] = time.perf_counter() - a, []
    for w in writers.values():
        w.frame(0.0, (0.0, 0.0), sim.positions, sim.status)
    step_s = []
    while not sim.finished:
        g = gradient_at(sim.time_s)
        a = time.perf_counter()
        sim.major_step(g)
        step_s.append(time.perf_counter() - a)
        for mode, w in writers.items():
            b = time.perf_counter()
            w.frame(sim.time_s, (g[0] * 1e3, g[1] * 1e3), sim.positions, sim.status,
                    exit_time=sim.exit_time)
            took[mode].append(time.perf_counter() - b)
    rows = []
    frames = sim.major_steps + 1
    for mode, w in writers.items():
        a = time.perf_counter()
        w.close()
        closed = time.perf_counter() - a
        size = w.path.stat().st_size
        us = np.array(took[mode]) * 1e6
        per = size / (frames * n)
        rows.append({
            "particles": n, "mode": mode, "frames": frames, "simulated_s": sim.time_s,
            "background_compression": bool(w._compressor is not None),
            "sample": plan.size if mode == "subsampled" else n,
            "left_network": int(np.count_nonzero(sim.status)),
            "file_bytes": size, "bytes_per_frame": size / frames,
            "bytes_per_particle_frame": per, "ratio_to_raw": per / RAW_BYTES,
            "writer_us_per_frame_mean": float(us.mean()),
            "writer_us_per_frame_p99": float(np.percentile(us, 99)),
            "writer_us_per_frame_max": float(us.max()),
            "share_of_budget_percent": float(us.mean() / (BUDGET_S * 1e6) * 100),
            "major_step_ms_mean": float(np.mean(step_s) * 1e3),
            "open_s": opened[mode], "close_s": closed,
        })
    return rows


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sizes", default="500,100000")
    ap.add_argument("--seconds", type=float, default=60.0, help="simulated seconds at N <= 1e4")
    ap.add_argument("--large-seconds", type=float, default=5.0, help="simulated s at N > 1e4")
    ap.add_argument("--sample", type=int, default=scale.DEFAULT_SAMPLE,
                    help="chains whose positions a subsampled log keeps")
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for n in (int(float(s)) for s in args.sizes.split(",")):
            seconds = args.seconds if n <= 10_000 else args.large_seconds
            rows += bench(n, seconds, Path(tmp), args.sample)
    if args.json:
        print(json.dumps(rows, indent=1))
        return
    print("| N | log | compression | frames | file | bytes/frame | bytes/particle-frame | "
          "writer mean / p99 / max (us/frame) | mean share of 50 ms |")
    print("|---|---|---|---|---|---|---|---|---|")
    for r in rows:
        where = "worker thread" if r["background_compression"] else "in line"
        print(f"| {r['particles']} | {r['mode']} | {where} | {r['frames']} | "
              f"{r['file_bytes'] / 1e6:.2f} MB | {r['bytes_per_frame'] / 1e3:.1f} kB | "
              f"{r['bytes_per_particle_frame']:.3f} | {r['writer_us_per_frame_mean']:.0f} / "
              f"{r['writer_us_per_frame_p99']:.0f} / {r['writer_us_per_frame_max']:.0f} | "
              f"{r['share_of_budget_percent']:.2f}% |")


if __name__ == "__main__":
    main()
