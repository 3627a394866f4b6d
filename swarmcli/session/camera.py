"""A camera beside a trial (``swarm steer --camera``): what it saw per major step, logged, drawn,
and, with ``--assimilate``, the simulated chains moved to where it saw the real ones.

The session layer does not track frames: that is ``experiment.live`` (above this layer), which
hands the loops a ``CameraFeed``. ``CameraLink`` is what the loops call: once per trial start
and once per major step, after the step and before the step's log frame. It asks the feed for
the frame of the moment (headless: the video frame whose time matches the trial time; live:
the newest frame tracked so far, never waiting for one), notes it for the log frame
(``logfile.SessionWriter.note_camera``) and, every ``assimilate_s`` seconds of trial time,
re-seeds the chains still in the network from the frame's tracked particles (``reseat``),
recorded as an ``assimilate`` event (``assimilate-skip`` when the frame shows no particles
in the lumen). Chains that have left the network stay counted where they left.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, Protocol

import numpy as np

from swarmcli.errors import ParameterError

NAN2 = (math.nan, math.nan)


@dataclass(frozen=True)
class TrackedFrame:
    """One camera frame as the tracker measured it (``swarm track``'s measures), and the
    camera's counts at that moment."""

    index: int  # the frame's index from the camera's first frame (0, 1, ...)
    time_s: float  # its time on the camera's clock (a video: index / fps)
    centroid_mm: tuple[float, float] = NAN2  # network mm; NaN: nothing seen
    spread_mm: tuple[float, float] = NAN2  # major, minor axis (standard deviations)
    orientation_deg: float = math.nan  # the major axis from +x, counterclockwise
    blobs: int = 0  # particles (connected blobs) found
    received: int = 0  # frames the camera gave so far
    dropped: int = 0  # ... of which no major step took (newer ones came first)
    fps: float = 0.0  # the rate frames arrive at (live: measured; a video: its own)
    ended: bool = False  # the camera gives no more frames (a video's end)
    mask: Any = None  # the tracked particles (for ``CameraFeed.positions``), when asked

    @property
    def detected(self) -> bool:
        return math.isfinite(self.centroid_mm[0])


class CameraFeed(Protocol):
    """Tracked frames for a session (``experiment.live`` makes them)."""

    def start(self) -> None:
        """The session's first trial starts: the camera's clock starts (a video plays)."""
        ...

    def frame(self, trial_time_s: float, want_mask: bool = False) -> TrackedFrame | None:
        """The frame for this moment (None: none yet); ``want_mask``: with its particles
        (live: a later frame may bring them)."""
        ...

    def positions(self, frame: TrackedFrame, raster: Any, n: int, seed: int
                  ) -> np.ndarray | None:
        """``n`` positions (m) inside the raster's lumen drawn from the frame's tracked
        particles (its mask), or None where too few of them lie in the lumen."""
        ...

    def describe(self) -> dict:
        """What the camera is, for the log's ``camera`` attribute (JSON)."""
        ...

    def status(self) -> str:
        """The view's camera line."""
        ...


def reseat(sim: Any, positions_m: np.ndarray) -> int:
    """Move the chains of ``sim`` still in the network to ``positions_m`` ((k, 2) m, k the
    number of them; ``Simulation.set_positions``); returns k."""
    if getattr(sim, "backend", "cpu") != "cpu":
        raise ParameterError("--assimilate needs the cpu backend (a trial's chains on the "
                             "host); allowed: --backend cpu")
    return int(sim.set_positions(positions_m))


class CameraLink:
    """The loops' side of a camera (see the module): log notes, assimilation, the view."""

    def __init__(self, feed: CameraFeed, writer: Any = None, assimilate_s: float | None = None):
        self.feed, self.writer, self.every = feed, writer, assimilate_s
        self.last: TrackedFrame | None = None
        self.assimilations = 0
        self._due = math.inf if assimilate_s is None else assimilate_s
        self._started = False
        self._ended = False

    def trial_started(self, sim: Any) -> None:
        """Before the trial's start frame is logged: the camera's frame at trial time 0."""
        if not self._started:
            self.feed.start()
            self._started = True
        self._due = math.inf if self.every is None else self.every
        self.last = self.feed.frame(0.0)
        self._note()

    def stepped(self, sim: Any, session_time_s: float,
                event: Callable[[float, str, str], None]) -> None:
        """After a major step, before its log frame: the frame of this moment, and the chains
        re-seeded from it when an assimilation is due. ``event(t, kind, text)`` logs."""
        t = float(sim.time_s)
        due = t >= self._due - 1e-9
        rec = self.feed.frame(t, want_mask=due)
        self.last = rec
        if rec is not None and rec.ended and not self._ended:
            self._ended = True
            event(session_time_s, "camera-end", f"the camera gave no more frames after frame "
                                                f"{rec.index} ({rec.received} received)")
        if due and rec is not None and (rec.mask is not None or not rec.detected):
            self._assimilate(sim, rec, session_time_s, event)
            while self._due <= t + 1e-9:
                self._due += self.every or math.inf
        self._note()

    def _assimilate(self, sim: Any, rec: TrackedFrame, session_time_s: float,
                    event: Callable[[float, str, str], None]) -> None:
        n = int(np.count_nonzero(np.asarray(sim.status) == 0))
        where = f"camera frame {rec.index} ({rec.time_s:.3f} s)"
        positions = None
        if rec.detected and n:
            seed = int(sim.params.seed) * 1009 + self.assimilations + 1
            positions = self.feed.positions(rec, sim.raster, n, seed)
        if positions is None:
            why = ("no chain is left in the network" if not n else "no particles were seen"
                   if not rec.detected else "too few of its particles lie in the lumen")
            event(session_time_s, "assimilate-skip", f"{where}: {why}")
            return
        reseat(sim, positions)
        self.assimilations += 1
        x, y = rec.centroid_mm
        event(session_time_s, "assimilate", f"{n} chains re-seeded from {where}: tracked "
                                            f"centroid ({x:.4f}, {y:.4f}) mm, "
                                            f"{rec.blobs} blobs")

    def _note(self) -> None:
        rec = self.last
        if self.writer is None or rec is None:
            return
        self.writer.note_camera(rec.index, rec.time_s, rec.centroid_mm, rec.spread_mm,
                                rec.blobs)

    def summary(self) -> dict:
        """The camera's part of a trial's report (--json)."""
        rec = self.last
        return {"source": self.feed.describe().get("source"),
                "frames_received": 0 if rec is None else rec.received,
                "frames_dropped": 0 if rec is None else rec.dropped,
                "fps": 0.0 if rec is None else rec.fps,
                "last_frame": None if rec is None else rec.index,
                "assimilations": self.assimilations}

    def view(self) -> tuple[tuple[float, float], tuple[float, float], float, str] | None:
        """What the view draws of the camera: (centroid m, spread m (major, minor),
        orientation deg, status line), or None before a frame."""
        rec = self.last
        line = self.feed.status()
        if rec is None or not rec.detected:
            return (NAN2, NAN2, math.nan, line)
        return ((rec.centroid_mm[0] * 1e-3, rec.centroid_mm[1] * 1e-3),
                (rec.spread_mm[0] * 1e-3, rec.spread_mm[1] * 1e-3), rec.orientation_deg, line)


def open_camera_log(sim: Any, settings: Any, source: Any, log: Any, mode: str,
                    feed: CameraFeed, assimilate_s: float | None):
    """The session log of ``setup.open_log``, with the camera's datasets and its attribute
    (the feed's description and ``assimilate_s``; log-camera.md)."""
    from swarmcli.session.setup import open_log

    return open_log(sim, settings, source, log, mode,
                    camera={**feed.describe(), "assimilate_s": assimilate_s})
