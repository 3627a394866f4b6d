"""Frames in: a lab camera's recording as greyscale frames, whatever form it was saved in.

``open_frames(path)`` reads a video file (MP4/H.264, AVI, MOV, MKV: decoded by ffmpeg, the one
on PATH or the imageio-ffmpeg wheel's, straight to 8-bit grey so that no RGB frame is ever
made), a folder of PNG or TIFF frames (in the natural order of their names: frame2 before
frame10), or a multi-page TIFF (tifffile). Every source gives ``Frames``: the frame size, the
frame rate (the container's, or ``fps`` where the caller overrides a wrong one; a folder or a
TIFF has none of its own, so there ``fps`` is required), the number of frames where it is
known before decoding, and an iterator of frames in grey levels of 255 (rows top to bottom,
as the camera wrote them): uint8 arrays as decoded for 8-bit sources (no copy, no
conversion), float32 for others (a 16-bit frame scaled by 255 / 65535, RGB averaged).

A video is decoded once per pass; ``Frames.frames(every=k)`` decodes every k-th frame only
where the caller needs a sample (the median background). Errors are ``TrackError``: one line
naming the file and what is wrong.
"""

from __future__ import annotations

import io
import queue
import re
import subprocess
import threading
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from swarmcli.errors import TrackError
from swarmcli.fileio import refuse_special_file

VIDEO_SUFFIXES = (".mp4", ".m4v", ".mov", ".avi", ".mkv", ".webm", ".mpg", ".mpeg", ".wmv")
IMAGE_SUFFIXES = (".png", ".tif", ".tiff", ".jpg", ".jpeg", ".bmp")
MAX_FPS = 100_000.0
READ_AHEAD = 8  # decoded frames a video's reader thread keeps ready


@dataclass
class Frames:
    """A recording's frames and what is known of them before they are decoded."""

    path: Path
    kind: str  # "video", "folder", "tiff"
    width: int
    height: int
    fps: float
    count: int | None  # frames, where known before decoding (a folder, a TIFF; not a video)
    codec: str = ""
    files: tuple[Path, ...] = ()  # a folder's frames, in order
    duration_s: float | None = None  # the container's, where it says

    @property
    def estimated_count(self) -> int | None:
        """The number of frames, or the container's duration times the frame rate."""
        if self.count is not None:
            return self.count
        return None if not self.duration_s else int(round(self.duration_s * self.fps))

    def frames(self, every: int = 1) -> Iterator[np.ndarray]:
        """The frames in order (every ``every``-th one), grey levels of 255, rows top down."""
        if self.kind == "video":
            yield from _video_frames(self.path, self.width, self.height, every)
        else:
            yield from self._stills(every)

    def key_frames(self) -> Iterator[np.ndarray]:
        """A video's key frames alone (decoded without the frames between them: quick), in
        order; a folder's or a TIFF's frames are all key frames."""
        if self.kind == "video":
            yield from _video_frames(self.path, self.width, self.height, 1, keys_only=True)
        else:
            yield from self._stills(1)

    def _stills(self, every: int) -> Iterator[np.ndarray]:
        if self.kind == "folder":
            for f in self.files[::every]:
                yield _grey(_read_image(f), f, (self.height, self.width))
        else:
            tifffile = _library("tifffile")

            with tifffile.TiffFile(self.path) as tif:
                for page in tif.pages[::every]:
                    yield _grey(page.asarray(), self.path, (self.height, self.width))


def open_frames(path: str | Path, fps: float | None = None) -> Frames:
    """The frames of a video file, a folder of images or a multi-page TIFF (see the module)."""
    path = Path(path)
    if fps is not None and not (0.0 < fps <= MAX_FPS):
        raise TrackError(f"--fps {fps:g}; allowed: a frame rate above 0 and at most "
                         f"{MAX_FPS:g} frames per second")
    if path.is_dir():
        return _folder(path, fps)
    if not path.exists():
        raise TrackError(f"{path}: no such video file or folder of frames")
    refuse_special_file(path, allowed="a video, a TIFF or a folder of frames",
                        error=TrackError)
    suffix = path.suffix.lower()
    if suffix in (".tif", ".tiff"):
        return _tiff(path, fps)
    if suffix in IMAGE_SUFFIXES:
        raise TrackError(f"{path}: a single image; allowed: a video, a multi-page TIFF or a "
                         "folder of frames")
    return _video(path, fps)


def _natural_key(p: Path) -> list:
    return [int(t) if t.isdigit() else t.lower() for t in re.split(r"(\d+)", p.name)]


def _folder(path: Path, fps: float | None) -> Frames:
    files = sorted((f for f in path.iterdir()
                    if f.suffix.lower() in IMAGE_SUFFIXES and f.is_file()), key=_natural_key)
    if not files:
        raise TrackError(f"{path}: a folder without PNG or TIFF frames")
    if fps is None:
        raise TrackError(f"{path}: a folder of frames has no frame rate; give --fps")
    first = _grey(_read_image(files[0]), files[0], None)
    return Frames(path, "folder", first.shape[1], first.shape[0], fps, len(files),
                  files=tuple(files))


def _tiff(path: Path, fps: float | None) -> Frames:
    tifffile = _library("tifffile")

    try:
        with tifffile.TiffFile(path) as tif:
            pages = len(tif.pages)
            if pages == 0:
                raise TrackError(f"{path}: a TIFF without frames")
            first = _grey(tif.pages[0].asarray(), path, None)
    except TrackError:
        raise
    except Exception as e:  # tifffile's errors for a damaged or foreign file
        raise TrackError(f"{path}: not a readable TIFF ({e})") from None
    if fps is None:
        raise TrackError(f"{path}: a TIFF stack has no frame rate; give --fps")
    return Frames(path, "tiff", first.shape[1], first.shape[0], fps, pages)


def _library(name: str):
    """An optional reader library (the extra swarmcli[track]), or one line saying so."""
    import importlib

    try:
        return importlib.import_module(name)
    except ImportError:
        raise TrackError(f"reading frames needs {name.split('.')[0]}: pip install "
                         "'swarmcli[track]'") from None


def find_ffmpeg() -> str | None:
    """ffmpeg on PATH, else the binary of the imageio-ffmpeg wheel (imported only here: the
    extra is optional), else None."""
    import shutil

    found = shutil.which("ffmpeg")
    if found is not None:
        return found
    try:
        import imageio_ffmpeg
    except ImportError:
        return None
    try:
        return str(imageio_ffmpeg.get_ffmpeg_exe())
    except (RuntimeError, OSError):  # the wheel without a binary for this platform
        return None


def _ffmpeg() -> str:
    exe = find_ffmpeg()
    if exe is None:
        raise TrackError("reading a video needs ffmpeg: install it, or pip install "
                         "'swarmcli[video]' (the imageio-ffmpeg wheel ships one)")
    return exe


_STREAM = re.compile(r"Stream #\S+.*?Video: (\w+).*?, (\d{2,6})x(\d{2,6})")
_FPS = re.compile(r"([\d.]+) (?:fps|tbr)")
_DURATION = re.compile(r"Duration: (\d+):(\d\d):(\d\d(?:\.\d+)?)")


def _video(path: Path, fps: float | None) -> Frames:
    """Probe a video with ffmpeg: its codec, size and frame rate (``ffmpeg -i`` prints them)."""
    exe = _ffmpeg()
    try:
        probe = subprocess.run([exe, "-hide_banner", "-i", str(path)], capture_output=True,
                               text=True, errors="replace", timeout=60)
    except (OSError, subprocess.TimeoutExpired) as e:
        raise TrackError(f"cannot run {exe} to read {path}: {e}") from None
    found = _STREAM.search(probe.stderr)
    if found is None:
        raise TrackError(f"{path}: not a video ffmpeg can read (no video stream)")
    codec, width, height = found.group(1), int(found.group(2)), int(found.group(3))
    if fps is None:
        line = probe.stderr[found.start():].splitlines()[0]
        rate = _FPS.search(line)
        fps = float(rate.group(1)) if rate else 0.0
        if not 0.0 < fps <= MAX_FPS:
            raise TrackError(f"{path}: its frame rate is not recorded; give --fps")
    dur = _DURATION.search(probe.stderr)
    duration = (int(dur.group(1)) * 3600 + int(dur.group(2)) * 60 + float(dur.group(3))
                if dur else None)
    return Frames(path, "video", width, height, fps, None, codec=codec, duration_s=duration)


def _video_frames(path: Path, width: int, height: int, every: int,
                  keys_only: bool = False) -> Iterator[np.ndarray]:
    exe = _ffmpeg()
    vf = [] if every == 1 else ["-vf", f"select=not(mod(n\\,{every}))",
                                "-fps_mode", "passthrough"]
    # key frames alone, each once: without passthrough, ffmpeg's constant-rate output
    # repeats each key frame until the next (a frame for every frame of the video)
    keys = ["-skip_frame", "nokey"] if keys_only else []
    if keys_only and every == 1:
        vf = ["-fps_mode", "passthrough"]
    cmd = [exe, "-hide_banner", "-loglevel", "error", *keys, "-i", str(path), *vf,
           "-f", "rawvideo", "-pix_fmt", "gray", "-"]
    size = width * height
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, bufsize=0)
    _widen_pipe(proc.stdout, size)
    # a thread reads ahead, so that ffmpeg decodes the next frames while this one is measured
    # (with the pipe's 64 kB alone, ffmpeg would wait for every read)
    ahead: queue.Queue = queue.Queue(maxsize=READ_AHEAD)

    def pump() -> None:
        try:
            out = proc.stdout
            assert isinstance(out, io.RawIOBase)  # bufsize=0: the pipe's file, unbuffered
            while True:
                buf = bytearray(size)
                view, got = memoryview(buf), 0
                while got < size and (k := out.readinto(view[got:])):
                    got += k
                if got < size:
                    break
                ahead.put(buf)
        except (OSError, ValueError):  # the pipe closed under it: the reader stopped
            pass
        finally:
            ahead.put(None)

    reader = threading.Thread(target=pump, name="swarm-frames", daemon=True)
    reader.start()
    try:
        while (buf := ahead.get()) is not None:
            yield np.frombuffer(buf, np.uint8).reshape(height, width)
    finally:
        proc.kill()
        while reader.is_alive():  # let it put its end (the queue may be full)
            try:
                ahead.get(timeout=0.05)
            except queue.Empty:
                pass
        reader.join()
        if proc.stdout:
            proc.stdout.close()
        err = proc.stderr.read().decode(errors="replace") if proc.stderr else ""
        proc.wait()
        if proc.stderr:
            proc.stderr.close()
    if proc.returncode not in (0, -9) and err.strip():
        raise TrackError(f"{path}: ffmpeg could not decode it: {err.strip().splitlines()[-1]}")


def _widen_pipe(pipe, frame_bytes: int) -> None:
    """Let ffmpeg write a few whole frames ahead into the pipe (Linux: F_SETPIPE_SZ, up to
    the system's pipe-max-size), so that the reader takes a frame in a few reads, each
    of which waits for the interpreter's lock, not in one read per 64 kB."""
    try:
        import fcntl
    except ImportError:  # Windows: the pipe as it is
        return
    want = 4 * frame_bytes
    for size in (want, 1 << 20):
        try:
            fcntl.fcntl(pipe.fileno(), getattr(fcntl, "F_SETPIPE_SZ", 1031), min(want, size))
            return
        except OSError:  # above pipe-max-size, or not a pipe of Linux
            continue


def read_still(path: Path) -> np.ndarray:
    """One image file (a background, a mask) as a frame is read: grey levels of 255."""
    return _grey(_read_image(path), path, None)


def _read_image(path: Path) -> np.ndarray:
    if path.suffix.lower() in (".tif", ".tiff"):
        tifffile = _library("tifffile")

        try:
            return tifffile.imread(path)
        except Exception as e:
            raise TrackError(f"{path}: not a readable TIFF ({e})") from None
    iio = _library("imageio.v3")

    try:
        return np.asarray(iio.imread(path))
    except Exception as e:  # imageio's errors for a damaged or foreign file
        raise TrackError(f"{path}: not a readable image ({e})") from None


def _grey(image: np.ndarray, path: Path, shape: tuple[int, int] | None) -> np.ndarray:
    """A frame in grey levels of 255: uint8 as it is; RGB(A) averaged; other integer types
    scaled by 255 over their range; floats taken as 0-1."""
    a = np.asarray(image)
    if a.ndim == 3 and a.shape[-1] in (3, 4):
        a = a[..., :3].astype(np.float32).mean(axis=-1) * np.float32(_to_255(image.dtype))
    elif a.ndim == 2:
        if a.dtype != np.uint8:
            a = a.astype(np.float32) * np.float32(_to_255(a.dtype))
    else:
        raise TrackError(f"{path}: a frame of shape {a.shape}; allowed: a grey or RGB image")
    if shape is not None and a.shape != shape:
        raise TrackError(f"{path}: a frame of {a.shape[1]}x{a.shape[0]} pixels among frames of "
                         f"{shape[1]}x{shape[0]}")
    if a.dtype != np.uint8 and not np.isfinite(a).all():
        raise TrackError(f"{path}: a frame with NaN or infinite pixels")
    return a


def _to_255(dtype: np.dtype) -> float:
    return 255.0 / float(np.iinfo(dtype).max) if np.dtype(dtype).kind in "ui" else 255.0
