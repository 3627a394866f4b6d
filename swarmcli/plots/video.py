"""Session videos (``swarm export LOG --video FILE``): one drawn frame per log frame.

Each frame shows the vessel outline, the particles still in the network, the goal outlet (in
green), the input gradient as a magenta arrow from the swarm's centre (length in proportion to
the gradient limit) and the time; a 3-D session's frame, its three projections (``video3d``).
MP4 is written by piping raw RGB frames to ffmpeg: the one on PATH, else the binary the
imageio-ffmpeg wheel ships (``pip install 'swarmcli[video]'``); GIF through pillow (no ffmpeg
needed; pillow keeps the frames in memory, so a GIF is limited to ``MAX_GIF_FRAMES``). Output
goes to a temporary file next to the target that is renamed at the end (removed if writing
fails, so an old file there stays as it was); a video never replaces its log nor any HDF5
file (``fileio.is_hdf5``: one with a user block too), ``force`` or not.
"""

from __future__ import annotations

import math
import subprocess
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from swarmcli.device.camera import find_ffmpeg
from swarmcli.errors import LogFileError, ParameterError, SwarmError
from swarmcli.fileio import atomic_path, check_new_output, refuse_log_as_output
from swarmcli.plots import pyplot

FORMATS = (".mp4", ".gif")
MAX_GIF_FRAMES = 1000
MAX_DRAWN = 20_000  # particles drawn per frame (the first ones by index)
ARROW_MM = 3.0  # arrow length at the gradient limit
WIDTH_RANGE = (160, 3840)
FPS_RANGE = (0.0, 60.0)


@dataclass(frozen=True)
class VideoResult:
    path: Path
    frames: int
    fps: float
    size: tuple[int, int]  # width, height in pixels
    writer: str  # "ffmpeg" or "pillow"


def write_video(log_path: str | Path, out: str | Path, *, fps: float = 20.0, every: int = 1,
                width: int = 640, force: bool = False,
                progress: Callable[[int, int], None] | None = None) -> VideoResult:
    """Draw every ``every``-th frame of a session log into an MP4 or GIF at ``fps``."""
    from swarmcli.replay.reader import LogReader

    out = Path(out)
    # before anything else: whatever its name or the options
    refuse_log_as_output(Path(log_path), out, "a video", "choose another file",
                         error=LogFileError)
    kind = out.suffix.lower()
    if kind not in FORMATS:
        raise ParameterError(f"--video {out}: unknown video type {out.suffix or '(none)'!r}; "
                             f"allowed: {', '.join(FORMATS)}")
    if not (math.isfinite(fps) and FPS_RANGE[0] < fps <= FPS_RANGE[1]):
        raise ParameterError(f"--fps {fps:g}; allowed: > 0 and <= {FPS_RANGE[1]:g}")
    if every < 1:
        raise ParameterError(f"--every {every} is not allowed; allowed: 1 or more")
    if not WIDTH_RANGE[0] <= width <= WIDTH_RANGE[1]:
        raise ParameterError(f"--width {width}; allowed: {WIDTH_RANGE[0]} to {WIDTH_RANGE[1]} "
                             "pixels")
    ffmpeg = find_ffmpeg() if kind == ".mp4" else None
    if kind == ".mp4" and ffmpeg is None:
        raise ParameterError(f"--video {out}: writing MP4 needs ffmpeg, found neither on PATH "
                             "nor from imageio-ffmpeg; pip install 'swarmcli[video]' or put "
                             f"ffmpeg on PATH, or write a GIF (--video {out.with_suffix('.gif')})")
    with LogReader(log_path) as log:
        check_new_output(out, "--video", kind="a video file", force=force, error=LogFileError)
        picked = range(0, log.frames, every)
        if not picked:
            raise LogFileError(f"log {log.path} has no frames to draw")
        if kind == ".gif" and len(picked) > MAX_GIF_FRAMES:
            k = math.ceil(log.frames / MAX_GIF_FRAMES)
            raise ParameterError(
                f"--video {out}: {len(picked)} frames; a GIF holds at most {MAX_GIF_FRAMES} "
                f"(pillow keeps them in memory): add --every {k} or write an MP4")
        if log.dims == 3:  # a 3-D session: its three projections (plots.video3d)
            from swarmcli.plots.video3d import Renderer3D

            renderer: _Renderer | Renderer3D = Renderer3D(log, width)
        else:
            renderer = _Renderer(log, width)
        try:
            frames = _frames(log, every, renderer, progress, len(picked))
            if ffmpeg is not None:
                _write_ffmpeg(ffmpeg, out, frames, renderer.size, fps)
            else:
                _write_gif(out, frames, fps)
        finally:
            renderer.close()
    return VideoResult(out, len(picked), fps, renderer.size,
                       "ffmpeg" if ffmpeg is not None else "pillow")


class _Renderer:
    """One matplotlib figure, redrawn per frame into an RGB array of a fixed size."""

    def __init__(self, log, width: int):
        from matplotlib.patches import FancyArrowPatch

        from swarmcli.core.network.vessels import parse_network

        self.plt = plt = pyplot()
        net = parse_network(log.attrs["network"], str(log.attrs.get("network_source", "")))
        self.goal = log.goal
        self.outlets = log.outlets
        self.particles = log.particles
        self.limit = float(log.parameters.get("gradient-limit", 500.0)) or 500.0
        x0, y0, x1, y1 = (b * 1e3 for b in net.polygon.bounds)
        x0, y0, x1, y1 = x0 - 1.0, y0 - 1.0, x1 + 1.0, y1 + 2.0  # room for the text on top
        w = width - width % 2
        h = max(2, round(w * (y1 - y0) / (x1 - x0)))
        h -= h % 2  # even sizes for yuv420p
        self.size = (w, h)
        self.fig = fig = plt.figure(figsize=(w / 100, h / 100), dpi=100)
        ax = fig.add_axes((0, 0, 1, 1))
        ax.set_xlim(x0, x1)
        ax.set_ylim(y0, y1)
        ax.set_aspect("auto")
        ax.set_axis_off()
        poly = net.polygon
        for ring in (poly.exterior, *poly.interiors):
            x, y = np.asarray(ring.coords).T * 1e3
            ax.plot(x, y, color="black", linewidth=1.0)
        for label, cap in zip(net.cap_labels, net.caps, strict=True):
            ends = np.array([cap.a, cap.b]) * 1e3
            mid = ends.mean(axis=0) + 0.5 * np.asarray(cap.outward)
            is_goal = label == self.goal
            if is_goal:
                ax.plot(ends[:, 0], ends[:, 1], color="tab:green", linewidth=4)
            ax.annotate(label, mid, ha="center", va="center", fontsize=7,
                        color="tab:green" if is_goal else "0.4",
                        fontweight="bold" if is_goal else "normal")
        self.inlet = np.mean([net.caps[0].a, net.caps[0].b], axis=0) * 1e3
        self.dots = ax.scatter([], [], s=4, color="tab:blue", linewidths=0)
        self.arrow = FancyArrowPatch((0, 0), (1, 0), arrowstyle="-|>", mutation_scale=14,
                                     color="magenta", linewidth=2)
        ax.add_patch(self.arrow)
        self.text = ax.text(x0 + 0.3, y1 - 0.3, "", ha="left", va="top", fontsize=8,
                            family="monospace")

    def draw(self, time_s: float, gradient: np.ndarray, xy_mm: np.ndarray, status: np.ndarray,
             trial: int) -> np.ndarray:
        active = status == 0
        shown = xy_mm[active][:MAX_DRAWN]
        self.dots.set_offsets(shown if len(shown) else np.zeros((0, 2)))
        g = float(np.hypot(*gradient))
        start = shown.mean(axis=0) if len(shown) else self.inlet
        if g > 0:
            tip = start + np.asarray(gradient, dtype=float) / self.limit * ARROW_MM
            self.arrow.set_positions(tuple(start), tuple(tip))
        self.arrow.set_visible(g > 0)
        goal = int(np.count_nonzero(status == 2 + self.outlets.index(self.goal))) \
            if self.goal in self.outlets else 0
        self.text.set_text(f"t = {time_s:7.2f} s   trial {trial}   |grad B| = {g:5.0f} mT/m"
                           f"   in network {int(active.sum())}   {self.goal}: {goal}/"
                           f"{self.particles}")
        self.fig.canvas.draw()
        rgb = np.asarray(self.fig.canvas.buffer_rgba())[..., :3]
        w, h = self.size
        out = np.full((h, w, 3), 255, dtype=np.uint8)  # pixel rounding: crop or pad to size
        hh, ww = min(h, rgb.shape[0]), min(w, rgb.shape[1])
        out[:hh, :ww] = rgb[:hh, :ww]
        return out

    def close(self) -> None:
        self.plt.close(self.fig)


def _frames(log, every: int, renderer, progress, total: int
            ) -> Iterator[np.ndarray]:
    from swarmcli.replay import format as fmt

    names = ("time", "gradient", "positions", "status", "trial")
    done = 0
    for i0, b in log.blocks(names=names):
        idx = np.arange(i0, i0 + len(b["time"]))
        keep = idx % every == 0
        xy = fmt.decode_positions(b["positions"][keep], log.offset_um) * 1e3
        for j, k in enumerate(np.flatnonzero(keep)):
            yield renderer.draw(float(b["time"][k]), b["gradient"][k], xy[j], b["status"][k],
                                int(b["trial"][k]))
            done += 1
            if progress is not None:
                progress(done, total)


def _write_gif(out: Path, frames: Iterator[np.ndarray], fps: float) -> None:
    from PIL import Image

    images = [Image.fromarray(f).quantize(colors=128, method=Image.Quantize.FASTOCTREE)
              for f in frames]
    with atomic_path(out, error=LogFileError) as tmp:
        images[0].save(tmp, format="GIF", save_all=True, append_images=images[1:],
                       duration=max(10, round(1000 / fps)), loop=0, optimize=False)


def _write_ffmpeg(ffmpeg: str, out: Path, frames: Iterator[np.ndarray], size: tuple[int, int],
                  fps: float) -> None:
    with atomic_path(out, error=LogFileError) as tmp:
        w, h = size
        cmd = [ffmpeg, "-hide_banner", "-loglevel", "error", "-y", "-f", "rawvideo",
               "-pix_fmt", "rgb24", "-s", f"{w}x{h}", "-r", f"{fps:g}", "-i", "-", "-an",
               "-c:v", "libx264", "-pix_fmt", "yuv420p", "-movflags", "+faststart", str(tmp)]
        err_path = tmp.with_suffix(".log")
        try:
            with open(err_path, "w+b") as err:
                try:
                    proc = subprocess.Popen(cmd, stdin=subprocess.PIPE,
                                            stdout=subprocess.DEVNULL, stderr=err)
                except OSError as e:  # the binary, not the video file, is what failed
                    raise SwarmError(f"ffmpeg ({ffmpeg}) cannot be run: {e.strerror or e}; "
                                     "install ffmpeg on PATH or pip install "
                                     "'swarmcli[video]'") from None
                stdin = proc.stdin
                assert stdin is not None  # stdin=PIPE
                try:
                    for f in frames:
                        stdin.write(f.tobytes())
                    stdin.close()
                except BrokenPipeError:
                    pass
                except BaseException:
                    proc.kill()
                    proc.wait()
                    raise
                code = proc.wait()
                err.seek(0)
                why = err.read().decode(errors="replace").strip().splitlines()
        finally:
            err_path.unlink(missing_ok=True)
        if code != 0 or not tmp.is_file():
            raise SwarmError(f"ffmpeg ({ffmpeg}) failed writing {out} (exit {code}): "
                             f"{why[-1] if why else 'no message'}")
