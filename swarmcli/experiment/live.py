"""The camera in, live: a camera's, a stream's or a video's frames tracked as ``swarm track``
tracks them, for ``swarm steer --camera SOURCE`` (the ``session.camera.CameraFeed`` it takes).

Sources: a video file, a folder of frames or a multi-page TIFF (``device.camera.open_frames``);
a camera index N (Linux: ``/dev/videoN`` through ffmpeg's v4l2 input); a stream URL
(``rtsp://``, ``http://``, ``udp://``, ...: ffmpeg). The scale (``--mm-per-px``, ``--scale-bar``,
``--register``) and the tracking options are ``swarm track``'s (``experiment.scale``,
``track.TrackOptions``). The background is computed once, as ``swarm track`` computes it
(``track.background_of``): a video's median over the whole video, or its first frame, or an
image; a camera's or a stream's median over its first ``LIVE_BACKGROUND_FRAMES`` frames.

Each frame is measured by ``track.track_frame`` (what ``swarm track`` measures each frame of a
video with) against a state prepared once (``track.prepare``: the options checked, the region,
the mask, the background), so that every option means what it means to ``swarm track`` and a
frame's centroid is the one ``swarm track`` gives it; a frame is seen when it has particles and
its threshold keeps at most ``track.WHOLE_FRAME_SHARE`` of the region. The mask of the
tracked particles, when asked for, becomes start positions as ``--start-from`` makes them
(``experiment.seed``: each pixel a quad in network mm), its pixels weighed alike.

Two feeds: ``VideoFeed`` (headless): the video frame whose time is the latest at or before the
trial time, decoded in order in this process (deterministic; skipped frames count as dropped);
``live_feed.LiveFeed``: a worker process reads the source (a video at its own rate from
``start``), keeps the newest frame (one a newer one replaces before a major step took it is
dropped, and counted) and tracks it when the loop asks, so that neither decoding nor tracking
ever holds the real-time loop (nor its interpreter lock); the loop takes the newest result it
has and asks for the next, never waiting.
"""

from __future__ import annotations

import math
import re
import subprocess
from collections.abc import Iterator
from dataclasses import dataclass, replace
from pathlib import Path
from types import SimpleNamespace
from typing import Any

import numpy as np

from swarmcli.device.camera import Frames, open_frames
from swarmcli.errors import ParameterError, TrackError
from swarmcli.experiment import scale as scales
from swarmcli.experiment.track import (
    TrackOptions,
    background_of,
    prepare,
    track_frame,
)
from swarmcli.session.camera import TrackedFrame

LIVE_BACKGROUND_FRAMES = 41  # a camera's median background: its first frames
READY_S = 120.0  # the worker's probe and background, at most (a long video's median)
STREAM = re.compile(r"^[A-Za-z][A-Za-z0-9+.-]*://")
ALLOWED = "a camera index (0, 1, ...), a video file (or a folder of frames) or a stream URL"


@dataclass(frozen=True)
class CameraSpec:
    """``--camera SOURCE`` and the options that track it (picklable: the worker gets it)."""

    source: str
    options: TrackOptions = TrackOptions()
    mm_per_px: float | None = None
    scale_bar: str | None = None
    register: str | None = None
    register_model: str | None = None
    fps: float | None = None

    @property
    def kind(self) -> str:
        """camera (an index), stream (a URL) or file."""
        if self.source.isdigit() and len(self.source) <= 4:
            return "camera"
        return "stream" if STREAM.match(self.source) else "file"


class _Clip(Frames):
    """Frames held in memory (a camera's first frames)."""

    def __init__(self, like: Frames, images: list[np.ndarray]):
        super().__init__(like.path, "folder", like.width, like.height, like.fps, len(images))
        self._images = images

    def frames(self, every: int = 1) -> Iterator[np.ndarray]:
        yield from self._images[::every]


def _fail(spec: CameraSpec, why: str) -> ParameterError:
    return ParameterError(f"--camera {spec.source}: {why}; allowed: {ALLOWED}")


def probe(spec: CameraSpec) -> Frames:
    """The source's frames (size, rate); one line naming it when it cannot be opened."""
    if spec.kind == "file":
        try:
            return open_frames(spec.source, spec.fps)
        except TrackError as e:  # its words are swarm track's: --fps is --camera-fps here
            raise ParameterError(f"--camera {str(e).replace('--fps', '--camera-fps')}"
                                 ) from None
    if spec.kind == "camera":
        device = Path(f"/dev/video{int(spec.source)}")
        if not device.exists():
            raise _fail(spec, f"no camera {int(spec.source)} on this machine ({device} does "
                              "not exist)")
        return _probe_ffmpeg(spec, ["-f", "v4l2", "-i", str(device)], device)
    return _probe_ffmpeg(spec, ["-i", spec.source], Path(spec.source))


def _input_args(spec: CameraSpec) -> list[str]:
    if spec.kind == "camera":
        return ["-f", "v4l2", "-i", f"/dev/video{int(spec.source)}"]
    return ["-i", spec.source]


def _probe_ffmpeg(spec: CameraSpec, args: list[str], path: Path) -> Frames:
    """A camera or a stream as ffmpeg sees it: its size and frame rate."""
    from swarmcli.device import camera as cam

    exe = cam.find_ffmpeg()
    if exe is None:
        raise _fail(spec, "reading a camera needs ffmpeg (pip install 'swarmcli[video]')")
    try:  # -t 0: open the source, print its streams, read nothing
        run = subprocess.run([exe, "-hide_banner", *args, "-t", "0", "-f", "null", "-"],
                             capture_output=True, text=True, errors="replace", timeout=20)
    except (OSError, subprocess.TimeoutExpired) as e:
        raise _fail(spec, f"cannot be opened ({type(e).__name__})") from None
    found = cam._STREAM.search(run.stderr)
    if found is None:
        last = (run.stderr.strip().splitlines() or ["no video stream"])[-1]
        raise _fail(spec, f"cannot be opened ({last[:120]})")
    rate = cam._FPS.search(run.stderr[found.start():].splitlines()[0])
    fps = spec.fps or (float(rate.group(1)) if rate else 0.0)
    if not 0.0 < fps <= cam.MAX_FPS:
        raise _fail(spec, "its frame rate is not known; give --camera-fps")
    return Frames(path, spec.kind, int(found.group(2)), int(found.group(3)), fps, None)


def _ffmpeg_frames(spec: CameraSpec, frames: Frames) -> Iterator[np.ndarray]:
    """A camera's or a stream's frames, grey, as ffmpeg gives them (until it stops)."""
    from swarmcli.device.camera import find_ffmpeg

    cmd = [str(find_ffmpeg()), "-hide_banner", "-loglevel", "error", *_input_args(spec),
           "-f", "rawvideo", "-pix_fmt", "gray", "-"]
    size = frames.width * frames.height
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.DEVNULL)
    try:
        assert proc.stdout is not None
        while len(buf := proc.stdout.read(size)) == size:
            yield np.frombuffer(buf, np.uint8).reshape(frames.height, frames.width)
    finally:
        proc.kill()
        proc.wait()


class FrameTracker:
    """One frame at a time, measured by ``track.track_frame`` (see the module)."""

    def __init__(self, spec: CameraSpec, frames: Frames, background: np.ndarray):
        self.spec, self.frames = spec, frames
        self.scale = scales.choose(frames.height, spec.mm_per_px, spec.scale_bar,
                                   spec.register, spec.register_model)
        self.background = np.asarray(background, np.float32)
        self._options = replace(spec.options, start_s=None, end_s=None)
        self._state = None  # a tracker for its scale only (the feed's side) has no background
        if self.background.shape == (frames.height, frames.width):
            self._state = prepare(frames, self.scale, self._options,
                                  background=self.background)

    @classmethod
    def of(cls, spec: CameraSpec, frames: Frames, images: Iterator[np.ndarray] | None = None
           ) -> FrameTracker:
        """The tracker of a source: its background as ``swarm track`` takes it (a live
        source's from its first frames, taken from ``images``)."""
        from swarmcli.experiment.track import _image, _region

        how = spec.options.background
        scales.choose(frames.height, spec.mm_per_px, spec.scale_bar, spec.register,
                      spec.register_model)  # a bad scale, region or mask before a median
        _region(frames, spec.options.roi)
        if spec.options.mask is not None:
            _image(spec.options.mask, frames, "--mask")
        if frames.kind in ("camera", "stream") and how in ("median", "first"):
            from itertools import islice

            first = list(islice(images or iter(()), 1 if how == "first" else
                                LIVE_BACKGROUND_FRAMES))
            if not first:
                raise ParameterError(f"--camera {spec.source}: gave no frames")
            return cls(spec, frames, background_of(_Clip(frames, first), how,
                                                   spec.options.dark))
        return cls(spec, frames, background_of(frames, how, spec.options.dark))

    def measure(self, frame: np.ndarray, index: int, time_s: float, with_mask: bool,
                **counts: Any) -> TrackedFrame:
        """The frame's centroid, spread and blobs (and its mask, ``with_mask``)."""
        if self._state is None:
            raise ParameterError(f"--camera {self.spec.source}: a tracker without its "
                                 "background measures no frame")
        m = track_frame(self._state, frame, mask=with_mask)
        if not m.detected or m.whole:  # nothing seen, or a threshold that keeps the frame
            return TrackedFrame(index, time_s, **counts)
        return TrackedFrame(index, time_s, m.centroid_mm, m.spread_mm, m.orientation_deg,
                            m.blobs, mask=m.mask, **counts)

    def positions(self, frame: TrackedFrame, raster: Any, n: int, seed: int
                  ) -> np.ndarray | None:
        """``n`` positions (m) in the lumen from the frame's mask (``experiment.seed``'s
        quads, weighed alike), or None where too few lie in the lumen."""
        from swarmcli.experiment.seed import _mask_start
        from swarmcli.session.settings import SeededStart

        if frame.mask is None or not np.any(frame.mask):
            return None
        exp = SimpleNamespace(frames={"masks": [frame.mask]})
        _, centres, cells, w = _mask_start(exp, 0, self.scale, {"roi": self.spec.options.roi},
                                           "uniform", None)
        try:
            return SeededStart("camera", centres, cells, w).draw(raster, n, seed)
        except ParameterError:
            return None

    def describe(self) -> dict:
        f = self.frames
        return {"source": self.spec.source, "kind": self.spec.kind, "width": f.width,
                "height": f.height, "fps": f.fps, "tracking": self.spec.options.describe(),
                "scale": self.scale.describe()}


def check_frame(spec: CameraSpec, height: int, network: Any) -> None:
    """Refuse a plain scale (mm from the frame's corner) with a network that does not share
    the frame (``settings.check_shared_frame``, as ``--start-from`` does)."""
    from swarmcli.session.settings import check_shared_frame

    scale = scales.choose(height, spec.mm_per_px, spec.scale_bar, spec.register,
                          spec.register_model)
    if scale.kind == "scale":
        try:
            check_shared_frame(f"--camera {spec.source}", scale.mm_per_px, network)
        except ParameterError:
            um = f"{scale.mm_per_px * 1000:g}"
            raise ParameterError(
                f"--camera {spec.source}: a plain scale puts the tracked swarm in the frame's "
                f"mm ({um} um per pixel), and network {network.name!r} was not made by swarm "
                f"network from-image at {um} um per pixel; allowed: --register "
                "COL,ROW:X,Y;... onto the network's mm, or a network made from a whole frame "
                "of the camera") from None


class VideoFeed:
    """Headless: the video frame whose time matches the trial time (see the module)."""

    def __init__(self, spec: CameraSpec):
        if spec.kind != "file":
            raise ParameterError(f"--camera {spec.source} with --headless: a camera runs in "
                                 "real time; allowed: a video file (or leave out --headless)")
        self.frames = probe(spec)
        self.tracker = FrameTracker.of(spec, self.frames)
        self._images = self.frames.frames()
        self._k = -1
        self._image: np.ndarray | None = None
        self._ended = False
        self._used = 0
        self._last: TrackedFrame | None = None

    def start(self) -> None:
        return None

    def frame(self, trial_time_s: float, want_mask: bool = False) -> TrackedFrame | None:
        want = math.floor(trial_time_s * self.frames.fps + 1e-6)
        while self._k < want and not self._ended:
            try:
                self._image = next(self._images)
                self._k += 1
            except StopIteration:
                self._ended = True
        if self._image is None:
            return None
        last = self._last
        ended = self._ended and self._k < want
        if last is not None and last.index == self._k and (not want_mask or
                                                            last.mask is not None):
            self._last = replace(last, ended=ended)
            return self._last
        if last is None or last.index != self._k:
            self._used += 1
        received = self._k + 1
        self._last = self.tracker.measure(
            self._image, self._k, self._k / self.frames.fps, want_mask, received=received,
            dropped=received - self._used, fps=self.frames.fps, ended=ended)
        return self._last

    def positions(self, frame: TrackedFrame, raster: Any, n: int, seed: int):
        return self.tracker.positions(frame, raster, n, seed)

    def describe(self) -> dict:
        return {**self.tracker.describe(), "feed": "video time (headless)"}

    def status(self) -> str:
        return status_line(self.tracker.spec.source, self._last)

    def close(self) -> None:
        close = getattr(self._images, "close", None)
        if close is not None:
            close()

    def __enter__(self) -> VideoFeed:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def status_line(source: str, rec: TrackedFrame | None) -> str:
    """The view's camera line: rate, frames dropped, what the last frame showed."""
    if rec is None:
        return f"camera {source}: no frame yet"
    seen = (f"{rec.blobs} blobs at ({rec.centroid_mm[0]:.2f}, {rec.centroid_mm[1]:.2f}) mm"
            if rec.detected else "nothing seen")
    end = ", ended" if rec.ended else ""
    return (f"camera {rec.fps:.1f} fps, frame {rec.index}, dropped {rec.dropped}{end}: "
            f"{seen}")
