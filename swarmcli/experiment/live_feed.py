"""The live camera feed of ``swarm steer --camera``: a worker process reads and tracks the
source, the real-time loop takes the newest result and never waits (``experiment.live``
says how frames are tracked).

The worker (``_serve``, started by ``LiveFeed`` with the spawn method: no fork of a process
whose threads hold locks) opens the source, computes its background and answers ``ready`` (or
the error's one line, which ``LiveFeed`` raises: nothing of the session has started). On
``go`` (the session's first trial) a reader thread puts every frame the source gives into a
hand-over slot (``_Newest``; a video is released at its own rate, frame k at k / fps after go):
a frame that a newer one replaces before it was taken is dropped, and counted. On each
``track`` request (one per major step, the next only once the last was answered) the worker
tracks the newest frame (or answers with the last one again, its counts updated, when no new
frame came) and sends the ``TrackedFrame`` back, with its mask only when asked (an
assimilation is due). The loop's side (``LiveFeed.frame``) reads what has arrived without
blocking and asks for the next: the frame a step logs is one or two major periods old, and
its time says so.
"""

from __future__ import annotations

import itertools
import os
import threading
import time
from collections.abc import Iterator
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np

from swarmcli.device.camera import Frames
from swarmcli.errors import ParameterError, SwarmError
from swarmcli.experiment.live import (
    READY_S,
    CameraSpec,
    FrameTracker,
    _ffmpeg_frames,
    probe,
    status_line,
)
from swarmcli.session.camera import TrackedFrame

WORKER_NICE = 10  # the camera's process runs this much nicer than the session's


class LiveFeed:
    """A worker process that reads and tracks the source (see the module)."""

    def __init__(self, spec: CameraSpec, ready_s: float = READY_S):
        import multiprocessing as mp

        self.spec = spec
        probe(spec)  # a source that cannot be opened: one line, before a process starts
        ctx = mp.get_context("spawn")  # no fork of a process with threads (numba, h5py)
        self._conn, child = ctx.Pipe()
        self._proc = ctx.Process(target=_serve, args=(child, spec), name="swarm-camera",
                                 daemon=True)
        self._proc.start()
        child.close()
        self._latest: TrackedFrame | None = None
        self._asked = False
        self._lost = False
        try:
            if not self._conn.poll(ready_s):
                raise ParameterError(f"--camera {spec.source}: not ready after {ready_s:g} s")
            kind, info = self._conn.recv()
        except (EOFError, OSError):
            self.close()
            raise ParameterError(f"--camera {spec.source}: the camera's process ended while "
                                 "it opened the source") from None
        except BaseException:
            self.close()
            raise
        if kind == "error":
            self.close()
            raise ParameterError(info)
        self._info = info
        # the worker's scale, made again here once: the mask's pixels become positions here
        like = Frames(Path(spec.source), "folder", info["width"], info["height"], info["fps"], 0)
        self._tracker = FrameTracker(spec, like, np.zeros((1, 1), np.float32))

    def start(self) -> None:
        self._conn.send(("go",))

    def frame(self, trial_time_s: float, want_mask: bool = False) -> TrackedFrame | None:
        if self._lost:
            return self._latest
        try:
            while self._conn.poll():
                kind, rec = self._conn.recv()
                if kind == "frame":
                    self._latest, self._asked = rec, False
            if not self._asked:
                self._conn.send(("track", want_mask))
                self._asked = True
        except (EOFError, OSError):  # the worker died: the session goes on without it
            self._lost = True
            if self._latest is not None:
                self._latest = replace(self._latest, ended=True)
        return self._latest

    def positions(self, frame: TrackedFrame, raster: Any, n: int, seed: int):
        return self._tracker.positions(frame, raster, n, seed)

    def describe(self) -> dict:
        return {**self._info, "feed": "newest frame (live)"}

    def status(self) -> str:
        return status_line(self.spec.source, self._latest)

    def close(self) -> None:
        try:
            self._conn.send(("stop",))
        except (OSError, ValueError):
            pass
        self._proc.join(2.0)
        if self._proc.is_alive():
            self._proc.kill()
            self._proc.join()
        self._conn.close()

    def __enter__(self) -> LiveFeed:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


class _Newest:
    """The reader thread's hand-over: the newest frame, and the counts."""

    def __init__(self) -> None:
        self.lock = threading.Lock()
        self.frame: tuple[int, float, np.ndarray] | None = None
        self.taken = True
        self.received = self.dropped = 0
        self.ended = False
        self.t0 = 0.0

    def put(self, index: int, t: float, image: np.ndarray) -> None:
        with self.lock:
            if not self.taken:
                self.dropped += 1
            self.frame, self.taken = (index, t, image), False
            self.received += 1

    def take(self) -> tuple[tuple[int, float, np.ndarray] | None, bool]:
        with self.lock:
            fresh = not self.taken
            self.taken = True
            return self.frame, fresh

    def fps(self) -> float:
        wall = time.monotonic() - self.t0
        return self.received / wall if wall > 0 and self.received > 1 else 0.0


def _read(newest: _Newest, images: Iterator[np.ndarray], fps: float, paced: bool,
          stop: threading.Event) -> None:
    """The reader thread: every frame of the source into ``newest``; a video at its rate."""
    try:
        for k, image in enumerate(images):
            if stop.is_set():
                return
            if paced:
                wait = newest.t0 + k / fps - time.monotonic()
                if wait > 0 and stop.wait(wait):
                    return
            t = k / fps if paced else time.monotonic() - newest.t0
            newest.put(k, t, image)
    except SwarmError:
        pass
    finally:
        newest.ended = True


def _serve(conn: Any, spec: CameraSpec) -> None:
    """The worker process: open, answer ready (or the error's line), then track on request.
    Ctrl-C reaches the whole process group: the session decides, and closes the feed."""
    import signal

    signal.signal(signal.SIGINT, signal.SIG_IGN)
    try:  # the real-time loop first: where both want a core, the camera waits (its decoder too)
        os.nice(WORKER_NICE)
    except (AttributeError, OSError):
        pass
    try:
        frames = probe(spec)
        images = frames.frames() if spec.kind == "file" else _ffmpeg_frames(spec, frames)
        tracker = FrameTracker.of(spec, frames, images)
        # the decoder started now, not at the first trial: its start (a process, its
        # libraries) would compete with the loop's first ticks for the processor
        first = next(images, None)
        images = itertools.chain(() if first is None else [first], images)
    except SwarmError as e:
        conn.send(("error", str(e)))
        return
    conn.send(("ready", tracker.describe()))
    try:
        message = conn.recv()
        if message[0] != "go":
            return
        newest, stop = _Newest(), threading.Event()
        newest.t0 = time.monotonic()
        reader = threading.Thread(target=_read, args=(newest, images, frames.fps,
                                                      spec.kind == "file", stop), daemon=True)
        reader.start()
        last: TrackedFrame | None = None
        while (message := conn.recv())[0] == "track":
            got, fresh = newest.take()
            counts: dict[str, Any] = {"received": newest.received, "dropped": newest.dropped,
                      "fps": frames.fps if spec.kind == "file" else newest.fps(),
                      "ended": newest.ended and not fresh}
            if got is None:
                conn.send(("frame", None))
                continue
            index, t, image = got
            if last is not None and last.index == index and (not message[1]
                                                             or last.mask is not None):
                last = replace(last, **counts)
            else:
                last = tracker.measure(image, index, t, bool(message[1]), **counts)
            conn.send(("frame", replace(last, mask=last.mask if message[1] else None)))
        stop.set()
    except (EOFError, OSError, KeyboardInterrupt):
        return
