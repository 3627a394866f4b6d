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


def _lamp(width: int, height: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(rows, cols, base): pixel-centre grids and the uneven background (a gradient and a
    vignette), grey 0-1."""
    rows, cols = np.mgrid[0:height, 0:width] + 0.5
    base = 0.55 + 0.15 * cols / width - 0.1 * rows / height
    vignette = 1 - 0.25 * (((cols - width / 2) / width) ** 2
                           + ((rows - height / 2) / height) ** 2)
    return rows, cols, base * vignette


def _discs(pts: np.ndarray, rows: np.ndarray, cols: np.ndarray, r: float) -> np.ndarray:
    """The darkness (0-1) of small Gaussian discs of radius ``r`` at ``pts`` (col, row)."""
    height, width = rows.shape
    dark = np.zeros((height, width))
    for cx, cy in pts:
        c0, c1 = int(max(cx - 3 * r, 0)), int(min(cx + 3 * r + 1, width))
        r0, r1 = int(max(cy - 3 * r, 0)), int(min(cy + 3 * r + 1, height))
        if c0 >= c1 or r0 >= r1:
            continue
        sub = ((cols[r0:r1, c0:c1] - cx) ** 2 + (rows[r0:r1, c0:c1] - cy) ** 2) / r ** 2
        dark[r0:r1, c0:c1] = np.maximum(dark[r0:r1, c0:c1], np.exp(-sub))
    return dark


def render(scene: Scene) -> tuple[np.ndarray, np.ndarray]:
    """(frames uint8 (n, h, w), truth (n, 2): the cloud's centre of mass in (col, row),
    continuous coordinates with pixel centres at +0.5)."""
    s = scene
    rng = np.random.default_rng(s.seed)
    rows, cols, base = _lamp(s.width, s.height)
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
        dark = _discs(pts, rows, cols, s.radius_px)
        bg = base * (1 + s.brighten * k / max(s.frames - 1, 1))
        img = bg * (1 - s.darkness * dark)
        img[30:34, 260:264] *= 0.5  # a speck of dust on the sensor: never moves
        img = img + rng.normal(0.0, s.noise, img.shape)
        out[k] = np.clip(np.round(img * 255), 0, 255).astype(np.uint8)
        w = bg * s.darkness * dark  # the darkness the cloud casts, without noise
        mass = float(w.sum())  # 0 once the cloud has left the frame: its truth is NaN
        truth[k] = ((float((w * cols).sum()) / mass, float((w * rows).sum()) / mass) if mass
                    else (np.nan, np.nan))
    return out, truth


@dataclass
class NetworkScene:
    """A filmed trial in a network (tree5 by default), seen from above: the camera's frame
    covers ``view_mm`` (x0, y0, x1, y1 in the network's mm) at ``mm_per_px``; the vessels
    are drawn a little darker than the slide (``vessel_shade``); a cloud of ``particles``
    starts around ``start_mm`` along the first route, rests for ``still`` frames, then each
    particle runs along its route (``routes``: node paths with their shares of the
    particles), each at its own steady speed so that all arrive at frame ``arrive``, and
    comes to rest ``rest_mm`` (a range) before the route's end (a negative distance: past
    its end cap, out through the outlet), or, for a route given a stop (mm along it), about
    there."""

    network: str = "tree5"
    view_mm: tuple[float, float, float, float] = (-1.0, -8.5, 20.0, 14.0)
    mm_per_px: float = 0.07
    frames: int = 50
    fps: float = 25.0
    still: int = 5
    particles: int = 400
    start_mm: float = 1.8  # along the route, the cloud's centre at rest
    cloud_mm: float = 0.35  # the cloud's spread along the route (SD)
    arrive: int = 38  # the frame where every particle has come to rest
    rest_mm: tuple[float, float] = (-3.0, 0.8)  # before the route's end (< 0: past its
    #                                              cap, out of the network), where they stop
    routes: tuple[tuple[tuple[str, ...], float, float | None], ...] = (
        (("in", "b1", "b3", "b4", "o4"), 0.6, None),
        (("in", "b1", "b2", "o2"), 0.25, None),
        (("in", "b1", "b2", "o2"), 0.15, 7.5),  # stuck half way along b1-b2
    )
    radius_px: float = 1.5
    darkness: float = 0.45
    vessel_shade: float = 0.06
    noise: float = 0.012
    brighten: float = 0.05
    seed: int = 11

    @property
    def size(self) -> tuple[int, int]:
        x0, y0, x1, y1 = self.view_mm
        even = [2 * round(v / self.mm_per_px / 2) for v in (x1 - x0, y1 - y0)]  # H.264: even
        return even[0], even[1]

    def to_px(self, x: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Network mm to continuous image coordinates (col, row; rows down)."""
        x0, _, _, y1 = self.view_mm
        return (np.asarray(x) - x0) / self.mm_per_px, (y1 - np.asarray(y)) / self.mm_per_px

    def register(self, pixels=((20, 20), (250, 30), (30, 290), (260, 280))) -> str:
        """``--register`` text: pixel (col, row) to network mm pairs of this view."""
        x0, _, _, y1 = self.view_mm
        pairs = []
        for c, r in pixels:  # a named pixel is its centre
            x, y = x0 + (c + 0.5) * self.mm_per_px, y1 - (r + 0.5) * self.mm_per_px
            pairs.append(f"{c},{r}:{x:.6f},{y:.6f}")
        return ";".join(pairs)


def render_network(scene: NetworkScene) -> tuple[np.ndarray, dict]:
    """(frames uint8 (n, h, w), truth): ``truth["routes"]`` the routes' shares of the
    darkness-weighted mass at the last frame (the weights the tracker uses), and
    ``truth["stop"]`` per route where it ends (an outlet's name, or the vessel it stops in)."""
    from swarmcli.core.network.vessels import load_network

    s = scene
    net = load_network(s.network)
    nodes = {k: np.asarray(v) * 1e3 for k, v in net.nodes.items()}  # mm
    width, height = s.size
    rng = np.random.default_rng(s.seed)
    rows, cols, base = _lamp(width, height)
    # the vessels, a shade darker than the slide: the median background keeps them
    xs, ys = s.view_mm[0] + cols * s.mm_per_px, s.view_mm[3] - rows * s.mm_per_px
    import shapely

    inside = shapely.contains_xy(net.polygon, xs * 1e-3, ys * 1e-3)
    base = base * (1 - s.vessel_shade * inside)
    counts = np.floor(np.array([share for _, share, _ in s.routes]) * s.particles).astype(int)
    route_of = np.repeat(np.arange(len(s.routes)), counts)
    n = len(route_of)
    along0 = s.start_mm + rng.normal(0.0, s.cloud_mm, n)
    across = rng.uniform(-0.38, 0.38, n)  # mm from the centre line: inside a 1 mm vessel
    polylines = [np.array([nodes[k] for k in path]) for path, _, _ in s.routes]
    lengths = [np.r_[0.0, np.cumsum(np.hypot(*np.diff(p, axis=0).T))] for p in polylines]
    stop = np.empty(n)
    for k, (_, _, at) in enumerate(s.routes):
        mine = route_of == k
        if at is None:
            stop[mine] = lengths[k][-1] - rng.uniform(*s.rest_mm, mine.sum())
        else:
            stop[mine] = at + rng.normal(0.0, 0.3, mine.sum())
    out = np.zeros((s.frames, height, width), np.uint8)
    weights = np.zeros(len(s.routes))
    for f in range(s.frames):
        progress = min(1.0, max(0, f - s.still) / (s.arrive - s.still))
        along = along0 + (stop - along0) * progress
        pts = np.empty((n, 2))
        for k in range(len(s.routes)):
            mine = route_of == k
            pts[mine] = _on_polyline(polylines[k], lengths[k], along[mine], across[mine])
        cx, cy = s.to_px(pts[:, 0], pts[:, 1])
        bg = base * (1 + s.brighten * f / max(s.frames - 1, 1))
        dark = _discs(np.column_stack([cx, cy]), rows, cols, s.radius_px)
        img = bg * (1 - s.darkness * dark)
        img[12:15, 40:43] *= 0.5  # a speck of dust on the sensor
        img = img + rng.normal(0.0, s.noise, img.shape)
        out[f] = np.clip(np.round(img * 255), 0, 255).astype(np.uint8)
        if f == s.frames - 1:
            for k in range(len(s.routes)):
                mine = route_of == k
                w = bg * s.darkness * _discs(np.column_stack([cx[mine], cy[mine]]), rows,
                                             cols, s.radius_px)
                weights[k] = w.sum()
    ends = []
    for k, (path, _, at) in enumerate(s.routes):
        if at is None:
            ends.append(path[-1])
        else:
            j = int(np.searchsorted(lengths[k], at)) - 1
            ends.append(f"{path[j]}-{path[j + 1]}")
    return out, {"routes": weights / weights.sum(), "stop": ends}


def _on_polyline(poly: np.ndarray, cum: np.ndarray, along: np.ndarray,
                 across: np.ndarray) -> np.ndarray:
    """Points ``along`` the polyline (mm of its length), ``across`` mm to its left."""
    k = np.clip(np.searchsorted(cum, along, side="right") - 1, 0, len(poly) - 2)
    seg = poly[k + 1] - poly[k]
    unit = seg / np.hypot(*seg.T)[:, None]
    normal = np.column_stack([-unit[:, 1], unit[:, 0]])
    return poly[k] + unit * (along - cum[k])[:, None] + normal * across[:, None]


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
