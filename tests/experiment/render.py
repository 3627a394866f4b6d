"""Filmed trials the tests render themselves: a dark cloud of small particles on a lab
camera's background, written as a camera writes it (H.264 MP4 by ffmpeg, or PNG frames).

The scene (pixels, rows down): an uneven background (a gradient and a vignette) that slowly
brightens, per-pixel noise, a fixed speck of dust, and a cloud of ``particles`` small dark
discs whose centre rests for ``still`` frames and then moves at ``speed_px`` pixels per frame
along ``direction`` while the cloud spreads. The truth returned is, per frame, the
darkness-weighted centre of the noise-free cloud (the centre of mass the tracker estimates).
"""

from __future__ import annotations

import subprocess
from dataclasses import dataclass
from pathlib import Path

import numpy as np


@dataclass
class Scene:
    width: int = 320
    height: int = 240
    frames: int = 60
    fps: float = 30.0
    still: int = 10
    speed_px: float = 2.0  # per frame, once moving
    direction: tuple[float, float] = (1.0, -0.3)  # (col, row) per unit; rows down
    start: tuple[float, float] = (80.0, 150.0)
    particles: int = 300
    spread_px: float = 9.0
    growth: float = 0.01  # relative growth of the spread per moving frame
    radius_px: float = 1.6
    darkness: float = 0.45  # of the background's grey at a particle's core
    noise: float = 0.012
    brighten: float = 0.06  # over the whole video
    seed: int = 3


def render(scene: Scene) -> tuple[np.ndarray, np.ndarray]:
    """(frames uint8 (n, h, w), truth (n, 2): the cloud's centre of mass in (col, row),
    continuous coordinates with pixel centres at +0.5)."""
    s = scene
    rng = np.random.default_rng(s.seed)
    rows, cols = np.mgrid[0:s.height, 0:s.width] + 0.5
    base = 0.55 + 0.15 * cols / s.width - 0.1 * rows / s.height
    vignette = 1 - 0.25 * (((cols - s.width / 2) / s.width) ** 2
                           + ((rows - s.height / 2) / s.height) ** 2)
    base = base * vignette
    offsets = rng.normal(0.0, 1.0, (s.particles, 2))
    d = np.asarray(s.direction, float)
    d = d / np.hypot(*d)
    out = np.zeros((s.frames, s.height, s.width), np.uint8)
    truth = np.zeros((s.frames, 2))
    for k in range(s.frames):
        moving = max(0, k - s.still)
        centre = np.asarray(s.start) + d * s.speed_px * moving
        spread = s.spread_px * (1 + s.growth * moving)
        pts = centre + offsets * spread
        dark = np.zeros((s.height, s.width))
        r = s.radius_px
        for cx, cy in pts:
            c0, c1 = int(max(cx - 3 * r, 0)), int(min(cx + 3 * r + 1, s.width))
            r0, r1 = int(max(cy - 3 * r, 0)), int(min(cy + 3 * r + 1, s.height))
            if c0 >= c1 or r0 >= r1:
                continue
            sub = ((cols[r0:r1, c0:c1] - cx) ** 2 + (rows[r0:r1, c0:c1] - cy) ** 2) / r ** 2
            dark[r0:r1, c0:c1] = np.maximum(dark[r0:r1, c0:c1], np.exp(-sub))
        bg = base * (1 + s.brighten * k / max(s.frames - 1, 1))
        img = bg * (1 - s.darkness * dark)
        img[30:34, 260:264] *= 0.5  # a speck of dust on the sensor: never moves
        img = img + rng.normal(0.0, s.noise, img.shape)
        out[k] = np.clip(np.round(img * 255), 0, 255).astype(np.uint8)
        w = bg * s.darkness * dark  # the darkness the cloud casts, without noise
        truth[k] = (float((w * cols).sum() / w.sum()), float((w * rows).sum() / w.sum()))
    return out, truth


def write_mp4(frames: np.ndarray, fps: float, path: Path, crf: int = 18,
              gop: int | None = None) -> Path:
    """H.264 (yuv420p) in MP4, as lab cameras write it (``gop``: frames between key frames,
    x264's own choice by default)."""
    from swarmcli.device.camera import find_ffmpeg

    n, h, w = frames.shape
    cmd = [find_ffmpeg(), "-y", "-hide_banner", "-loglevel", "error", "-f", "rawvideo",
           "-pix_fmt", "gray", "-s", f"{w}x{h}", "-r", f"{fps:g}", "-i", "-",
           "-c:v", "libx264", "-pix_fmt", "yuv420p", "-crf", str(crf),
           *([] if gop is None else ["-g", str(gop)]), str(path)]
    subprocess.run(cmd, input=frames.tobytes(), check=True)
    return path


def write_pngs(frames: np.ndarray, folder: Path) -> Path:
    import imageio.v3 as iio

    folder.mkdir(parents=True, exist_ok=True)
    for k, f in enumerate(frames):
        iio.imwrite(folder / f"frame{k}.png", f)
    return folder


if __name__ == "__main__":  # python -m tests.experiment.render demo.mp4: the README's video
    import sys

    scene = Scene()
    frames, _ = render(scene)
    print(write_mp4(frames, scene.fps, Path(sys.argv[1] if len(sys.argv) > 1 else "demo.mp4")))
