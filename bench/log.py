"""Benchmark of the session-log writer: bytes per particle-frame on disk, writer time per frame.

For each swarm size N, a real trial (tree5, flow 0.001 m/s, a 500 mT/m gradient that turns
once every 4 s, so the chains keep moving and press on walls) is simulated and logged frame by
frame, as in the headless loop; only the writer's calls are timed. At sizes where the writer
compresses in a worker thread (N >= ~13000) the same trial is run again with HDF5 compressing
in line, as the baseline. Reported: file size, bytes per particle-frame (against 18 bytes for
float64 x, y and an int16 status uncompressed, measured in the same run as "raw" ratio),
writer time per frame (mean, 99th percentile, max: the max is a chunk flush) and the mean as a
share of the 50 ms major-loop budget.

    python bench/log.py                       # N = 500 (60 s) and 1e5 (5 s)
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

from swarmcli.headless import build_simulation
from swarmcli.replay.logfile import SessionWriter
from swarmcli.replay.session import from_simulation
from swarmcli.settings import resolve

BUDGET_S = 0.050
RAW_BYTES = 2 * 8 + 2  # float64 x, y and an int16 status per particle and frame


def gradient_at(t: float) -> tuple[float, float]:
    a = 2 * math.pi * t / 4.0
    return (0.5 * math.cos(a), 0.5 * math.sin(a))


def bench(n: int, seconds: float, folder: Path, background: bool | None = None) -> dict:
    """Simulate and log one trial; only the writer's calls are timed."""
    settings = resolve({"network": "tree5", "particles": n, "flow": 0.001,
                        "flow-model": "poiseuille", "duration": seconds})
    sim = build_simulation(settings)
    path = folder / f"bench-{n}-{background}.h5"
    path.unlink(missing_ok=True)
    writer_s, step_s = [], []
    t_open = time.perf_counter()
    with SessionWriter(path, from_simulation(sim, "bench"), n, background=background) as w:
        opened = time.perf_counter() - t_open
        w.frame(0.0, (0.0, 0.0), sim.positions, sim.status)
        while not sim.finished:
            g = gradient_at(sim.time_s)
            a = time.perf_counter()
            sim.major_step(g)
            b = time.perf_counter()
            w.frame(sim.time_s, (g[0] * 1e3, g[1] * 1e3), sim.positions, sim.status,
                    exit_time=sim.exit_time)
            writer_s.append(time.perf_counter() - b)
            step_s.append(b - a)
        a = time.perf_counter()
    closed = time.perf_counter() - a
    frames = sim.major_steps + 1
    size = path.stat().st_size
    us = np.array(writer_s) * 1e6
    per = size / (frames * n)
    return {
        "particles": n, "frames": frames, "simulated_s": sim.time_s,
        "background_compression": bool(w._compressor is not None),
        "left_network": int(np.count_nonzero(sim.status)),
        "file_bytes": size, "bytes_per_particle_frame": per,
        "ratio_to_raw": per / RAW_BYTES,
        "writer_us_per_frame_mean": float(us.mean()),
        "writer_us_per_frame_p99": float(np.percentile(us, 99)),
        "writer_us_per_frame_max": float(us.max()),
        "share_of_budget_percent": float(us.mean() / (BUDGET_S * 1e6) * 100),
        "major_step_ms_mean": float(np.mean(step_s) * 1e3),
        "open_s": opened, "close_s": closed,
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sizes", default="500,100000")
    ap.add_argument("--seconds", type=float, default=60.0, help="simulated seconds at N <= 1e4")
    ap.add_argument("--large-seconds", type=float, default=5.0, help="simulated s at N > 1e4")
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for n in (int(float(s)) for s in args.sizes.split(",")):
            seconds = args.seconds if n <= 10_000 else args.large_seconds
            rows.append(bench(n, seconds, Path(tmp)))
            if rows[-1]["background_compression"]:  # the baseline: HDF5 compresses in line
                rows.append(bench(n, seconds, Path(tmp), background=False))
    if args.json:
        print(json.dumps(rows, indent=1))
        return
    print("| N | compression | frames | file | bytes/particle-frame | writer mean / p99 / max "
          "(us/frame) | mean share of 50 ms |")
    print("|---|---|---|---|---|---|---|")
    for r in rows:
        where = "worker thread" if r["background_compression"] else "in line"
        print(f"| {r['particles']} | {where} | {r['frames']} | {r['file_bytes'] / 1e6:.2f} MB | "
              f"{r['bytes_per_particle_frame']:.2f} | {r['writer_us_per_frame_mean']:.0f} / "
              f"{r['writer_us_per_frame_p99']:.0f} / {r['writer_us_per_frame_max']:.0f} | "
              f"{r['share_of_budget_percent']:.2f}% |")


if __name__ == "__main__":
    main()
