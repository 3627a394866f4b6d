"""Benchmark of the live loop with a camera beside it: p99 major-step jitter, camera or not.

The live loop (``session.realtime.LiveSession``: one major step per 50 ms of wall time) at
500 chains in the straight network, with the session log and the terminal view (rendered at
10 Hz into an in-memory 160x48 terminal), in rounds that alternate (so that a machine busy for
a while weighs on both alike): without a camera; with ``--camera`` (a rendered video,
tests/experiment/render.py, played at its real rate of 30 frames/s by the camera's worker
process, each major step taking the newest tracked frame); and with the camera and
``--assimilate 1`` (the chains re-seeded from the tracked mask every second). Reported per
variant: the 99th percentile and the largest |tick start - deadline| (the loop's jitter, ms)
over all its rounds, overruns, the camera's frames received, dropped and used. Goal: the
camera adds less than 1 ms to the p99 jitter. The load average is printed before and after:
the loop is as punctual as the scheduler lets it be (bench/realtime.py).

    python bench/camera_live.py                 # 3 rounds of 10 s each
    python bench/camera_live.py --rounds 2 --seconds 5 --json
"""

from __future__ import annotations

import argparse
import io
import json
import os
import sys
import tempfile
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

MM_PER_PX = 0.02
FPS = 30.0
# camera pixel (col, row) -> the straight network's mm: the cloud (row 120) in its middle
REGISTER = ";".join(f"{c},{r}:{(c + 0.5) * MM_PER_PX + 0.5:.6f},"
                    f"{(120 - r - 0.5) * MM_PER_PX:.6f}" for c, r in ((0, 0), (300, 0),
                                                                       (0, 200)))


def render_video(folder: Path, seconds: float) -> Path:
    from tests.experiment.render import Scene, render, write_mp4

    scene = Scene(width=320, height=240, frames=int(seconds * FPS) + 1, fps=FPS, still=10,
                  start=(60.0, 120.0), direction=(1.0, 0.0), speed_px=0.6, particles=100,
                  spread_px=6.0, growth=0.002)
    frames, _ = render(scene)
    return write_mp4(frames, FPS, folder / "camera.mp4")


def run(video: Path | None, seconds: float, assimilate: float | None, folder: Path,
        tag: str) -> dict:
    from rich.console import Console

    from swarmcli.core.engine.simulation import Simulation
    from swarmcli.device.scripted import parse_input
    from swarmcli.experiment.live import CameraSpec
    from swarmcli.experiment.live_feed import LiveFeed
    from swarmcli.replay.logfile import SessionWriter
    from swarmcli.replay.meta import from_simulation
    from swarmcli.session.camera import CameraLink
    from swarmcli.session.realtime import LiveSession
    from swarmcli.session.settings import resolve
    from swarmcli.session.setup import prepare_flow
    from swarmcli.view.terminal import LiveView

    settings = resolve(dict(network="straight", flow_model="poiseuille", flow=0.0005,
                            particles=500, duration=seconds, input="constant:100,0"))
    raster, flow, params = prepare_flow(settings)
    meta = from_simulation(Simulation(params, raster, flow), settings.input, "constant",
                           mode="live")
    feed = None if video is None else LiveFeed(CameraSpec(str(video), register=REGISTER))
    path = folder / f"{tag}.h5"
    console = Console(file=io.StringIO(), width=160, height=48, force_terminal=True)
    try:
        extra = {} if feed is None else {"camera": True, "attributes": {
            "camera": json.dumps(feed.describe())}}
        with SessionWriter(path, meta, 500, **extra) as writer, LiveView(console) as view:
            link = None if feed is None else CameraLink(feed, writer, assimilate)
            source = parse_input(settings.input, limit_T_per_m=params.gradient_limit_T_per_m)
            session = LiveSession(settings, source, raster=raster, flow=flow, params=params,
                                  trials=1, writer=writer, view=view, camera=link)
            result = session.run()
    finally:
        if feed is not None:
            feed.close()
    errors = np.abs(np.asarray(list(result.stats.all_errors)[1:])) * 1e3
    cam = result.camera or {}
    return {"errors_ms": errors.tolist(), "ticks": result.stats.ticks,
            "overruns": result.stats.overruns, "kernel_ms": result.stats.kernel_ms,
            "received": cam.get("frames_received", 0), "dropped": cam.get("frames_dropped", 0),
            "fps": cam.get("fps", 0.0), "assimilations": cam.get("assimilations", 0)}


def summarise(runs: list[dict]) -> dict:
    errors = np.concatenate([np.asarray(r["errors_ms"]) for r in runs])
    return {"rounds": len(runs), "ticks": int(sum(r["ticks"] for r in runs)),
            "overruns": int(sum(r["overruns"] for r in runs)),
            "jitter_p99_ms": round(float(np.percentile(errors, 99)), 3),
            "jitter_median_ms": round(float(np.median(errors)), 3),
            "jitter_max_ms": round(float(errors.max()), 3),
            "kernel_ms": round(float(np.mean([r["kernel_ms"] for r in runs])), 3),
            "camera_fps": round(float(np.mean([r["fps"] for r in runs])), 1),
            "frames_received": int(sum(r["received"] for r in runs)),
            "frames_dropped": int(sum(r["dropped"] for r in runs)),
            "assimilations": int(sum(r["assimilations"] for r in runs))}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=10.0, help="each round's length")
    parser.add_argument("--rounds", type=int, default=3)
    parser.add_argument("--json", action="store_true")
    args = parser.parse_args()
    os.environ.setdefault("SWARM_CACHE_DIR", tempfile.mkdtemp(prefix="swarm-bench-cam-"))
    folder = Path(tempfile.mkdtemp(prefix="swarm-bench-cam-logs-"))
    load_before = os.getloadavg()
    video = render_video(folder, args.seconds + 5.0)
    run(None, 1.0, None, folder, "warm")  # compile, solve the flow once
    variants = {"no camera": (None, None), "camera 30 fps": (video, None),
                "camera 30 fps, --assimilate 1": (video, 1.0)}
    runs: dict[str, list[dict]] = {name: [] for name in variants}
    for k in range(args.rounds):
        for name, (source, every) in variants.items():
            runs[name].append(run(source, args.seconds, every, folder, f"{k}-{len(runs[name])}"
                                  f"-{name.split()[0]}-{every}"))
    report = {name: summarise(r) for name, r in runs.items()}
    base = report["no camera"]["jitter_p99_ms"]
    for name in report:
        report[name]["added_p99_ms"] = round(report[name]["jitter_p99_ms"] - base, 3)
    report["load_average"] = {"before": [round(v, 2) for v in load_before],
                              "after": [round(v, 2) for v in os.getloadavg()]}
    report["cores"] = os.cpu_count()
    report["goal"] = "camera adds < 1 ms to the p99 jitter"
    if args.json:
        print(json.dumps(report))
        return
    print(f"live loop, 500 chains, straight, log and view; {args.rounds} rounds of "
          f"{args.seconds:g} s per variant, alternating; {report['cores']} cores")
    for name in variants:
        r = report[name]
        cam = (f"; camera {r['camera_fps']} fps, {r['frames_received']} frames, "
               f"{r['frames_dropped']} dropped, {r['assimilations']} assimilations"
               if r["frames_received"] else "")
        print(f"  {name:<32} p99 {r['jitter_p99_ms']:6.3f} ms ({r['added_p99_ms']:+.3f}), "
              f"median {r['jitter_median_ms']:.3f}, max {r['jitter_max_ms']:.2f} ms, "
              f"{r['overruns']} overruns in {r['ticks']} ticks, kernel {r['kernel_ms']:.2f} ms"
              f"{cam}")
    la = report["load_average"]
    print(f"load average before {la['before']}, after {la['after']}")
    worst = max(report[n]["added_p99_ms"] for n in variants if n != "no camera")
    print(f"goal (< 1 ms added to the p99): {'met' if worst < 1.0 else 'NOT met'} (worst "
          f"{worst:+.3f} ms)")


if __name__ == "__main__":
    main()
