"""Benchmark of ``swarm track``'s pipeline: frames per second, decode included.

Renders a filmed trial (tests/experiment/render.py: a dark particle cloud on a noisy, uneven,
brightening background) at 1920x1080 and at 640x480, 450 frames (15 s at 30 fps), writes
each as H.264 MP4 (yuv420p, constant quality 23, a key frame every second, as cameras do),
and times, in this process, (a) the whole tracking (``experiment.track.track``:
probe, median background, every frame decoded to grey and measured) against (b) the
baseline: a plain loop over the same decoded frames (imageio-ffmpeg, grey) with
``skimage.filters.threshold_otsu`` and ``scipy.ndimage.center_of_mass`` per frame. The
goals (issue 30): at least 60 frames/s at 1080p (2x a 30 fps camera's real time) and 300
frames/s at 640x480 on the 2-core machine. The load average is printed before and after.

Each video is tracked twice: ``cold``, the process's first track (scipy.ndimage's and
scikit-image's imports, about 3 s on the loaded machine, and the numba kernels' load, about
1 s, included: what the issue first measured), and ``warm``, the same video again in the same
process (what every further video of a batch or a session costs: the frames/s to compare
with the goals). The baseline loop runs after both (its imports are done by then).

    python bench/track.py [--frames N] [--json]
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))


def baseline(path: Path) -> tuple[float, int]:
    """Seconds and frames of the plain loop: decode to grey, Otsu, centre of mass."""
    import imageio_ffmpeg
    import numpy as np
    from scipy import ndimage
    from skimage.filters import threshold_otsu

    t0 = time.perf_counter()
    gen = imageio_ffmpeg.read_frames(str(path), pix_fmt="gray", bits_per_pixel=8)
    meta = next(gen)
    w, h = meta["size"]
    n = 0
    for buf in gen:
        f = np.frombuffer(buf, np.uint8).reshape(h, w).astype(np.float32) / 255
        dark = 1.0 - f
        t = threshold_otsu(dark)
        ndimage.center_of_mass(np.where(dark > t, dark, 0.0))
        n += 1
    return time.perf_counter() - t0, n


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=450)
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()
    from swarmcli.device.camera import open_frames
    from swarmcli.experiment import scale as scales
    from swarmcli.experiment.track import TrackOptions, track
    from tests.experiment.render import Scene, render, write_mp4

    report: dict = {"load_before": os.getloadavg()}
    with tempfile.TemporaryDirectory() as tmp:
        for name, (w, h) in (("1080p", (1920, 1080)), ("480p", (640, 480))):
            k = w / 320
            # the swarm stays in the frame to the end: it crosses half the width
            scene = Scene(width=w, height=h, frames=args.frames, fps=30.0, still=10,
                          speed_px=0.5 * w / args.frames, start=(80.0 * k, 150.0 * k),
                          spread_px=9.0 * k, radius_px=1.6 * k, particles=300)
            frames, _ = render(scene)
            # as a camera writes it: constant quality 23, a key frame every second
            path = write_mp4(frames, scene.fps, Path(tmp) / f"{name}.mp4", crf=23, gop=30)
            del frames
            times = []
            for _ in ("cold", "warm"):
                t0 = time.perf_counter()
                tr = track(open_frames(path), scales.plain(0.01, h), TrackOptions())
                times.append(time.perf_counter() - t0)
            cold, ours = times
            base, n = baseline(path)
            report[name] = {"frames": n, "cold_s": round(cold, 3),
                            "cold_fps": round(len(tr.time_s) / cold, 1),
                            "track_s": round(ours, 3),
                            "track_fps": round(len(tr.time_s) / ours, 1),
                            "baseline_s": round(base, 3),
                            "baseline_fps": round(n / base, 1),
                            "track_over_baseline": round(ours / base, 2)}
    report["load_after"] = os.getloadavg()
    if args.json:
        print(json.dumps(report))
        return
    print(f"load average before {report['load_before'][0]:.2f}, after "
          f"{report['load_after'][0]:.2f}")
    for name in ("1080p", "480p"):
        r = report[name]
        print(f"{name:>6}: track {r['track_fps']:7.1f} frames/s ({r['frames']} frames in "
              f"{r['track_s']:.2f} s, background included; the process's first track "
              f"{r['cold_fps']:.1f} frames/s, {r['cold_s']:.2f} s); baseline loop "
              f"{r['baseline_fps']:7.1f} frames/s; track/baseline time {r['track_over_baseline']}")


if __name__ == "__main__":
    main()
