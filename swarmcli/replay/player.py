"""The replay player: the one clock loop that paces frames, reads keys and follows live logs.

``Player.run`` keeps a playback position in session seconds that advances at ``speed`` times
the wall clock while playing. The frames still to come are a chain of the pure transforms of
``transforms.py`` (window, decimate, speed) started at the current frame; every command (pause,
step, seek, speed, marks) rebuilds the chain from where it lands, which is cheap because the
chain holds frame references, not frames. Each tick shows the last frame that is due, so a slow
display skips frames rather than falls behind. With ``follow`` the end of the log is not the
end while its writer is still recording (SWMR): the player waits for new frames and plays them
at their recorded pace. Clock, sleep and keys are injected: tests play in zero wall time.

Keys (``device.replay_keys`` decodes terminal bytes): space/p pause, ``.`` one frame while paused,
left/right seek 1 s, +/- or up/down speed x2 / /2, ``[``/``]`` previous/next event or trial
start, r from the start, q quit.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from swarmcli.errors import LogFileError
from swarmcli.replay import transforms as tf

SPEED_MIN, SPEED_MAX = 1 / 64, 64.0
SEEK_S = 1.0
PREVIOUS_GRACE_S = 0.5  # [ within this long after a mark goes to the one before it
MAX_FPS = 30.0  # frames drawn per wall second at most; faster playback skips frames
POLL_S = 0.05  # how long the loop waits for keys when no frame is due sooner
REFRESH_S = 0.25  # following: how often to look for new frames


@dataclass(frozen=True)
class PlayerState:
    """What the view shows besides the frame: where playback is and how."""

    index: int  # the frame shown
    position_s: float  # playback position (session time, s)
    speed: float
    paused: bool
    ended: bool  # at the end of the window (held there: q quits, seeking back plays again)
    waiting: bool  # following a log still being recorded, at its end for now
    message: str = ""

    @property
    def label(self) -> str:
        """e.g. 'replay x2, paused' (for the view)."""
        how = ("ended" if self.ended else "waiting for frames" if self.waiting
               else "paused" if self.paused else "playing")
        return f"replay x{self.speed:g}, {how}"


@dataclass
class PlayResult:
    quit: bool  # q (or the terminal went away) ended it, not the end of the log
    shown: int  # how many times a frame was shown
    last_index: int
    loops: int


class LogSource:
    """What the player needs of a log: frame times, marks, refresh (a ``LogReader``)."""

    def __init__(self, reader):
        self.reader = reader
        self._marks: list[float] | None = None

    @property
    def times(self) -> np.ndarray:
        return self.reader.times

    @property
    def marks(self) -> list[float]:
        if self._marks is None:
            starts = [s.start_time_s for s in self.reader.spans()] if self.reader.frames else []
            events = [(e.time_s, e.kind) for e in self.reader.events()]
            self._marks = tf.marks(starts, events)
        return self._marks

    @property
    def recording(self) -> bool:
        return self.reader.state == "recording"

    def refresh(self) -> None:
        self.reader.refresh()
        self._marks = None


def applied_gradient(recorded_mT_per_m, limit_mT_per_m: float) -> tuple[float, ...]:
    """A frame's recorded gradient as the engine applied it: scaled down to the limit when it
    was larger (the view shows what moved the chains)."""
    g = tuple(float(v) for v in recorded_mT_per_m)
    size = math.hypot(*g)
    if size > limit_mT_per_m > 0:
        g = tuple(v * limit_mT_per_m / size for v in g)
    return g


def event_message(reader, ps: PlayerState) -> str:
    """The player's message, else the last event up to the playback position (no overruns)."""
    if ps.message:
        return ps.message
    last = [e for e in reader.events() if e.time_s <= ps.position_s + 1e-9
            and e.kind not in ("overrun",)]
    return f"{last[-1].kind}: {last[-1].text}" if last else ""


class Player:
    """Play a log's frames through ``show(state)`` (see the module docstring)."""

    def __init__(self, source, show: Callable[[PlayerState], None], *,
                 keys: Callable[[], list[str]] = lambda: [],
                 clock: Callable[[], float] = time.monotonic,
                 sleep: Callable[[float], None] = time.sleep, speed: float = 1.0,
                 start_at: float | None = None, until: float | None = None, loop: bool = False,
                 start_paused: bool = False, follow: bool = False, hold_at_end: bool = False,
                 max_fps: float = MAX_FPS, poll_s: float = POLL_S):
        if not (math.isfinite(speed) and speed > 0):
            raise ValueError(f"speed {speed!r}; allowed: a number > 0")
        self.source, self.show, self.keys = source, show, keys
        self.clock, self.sleep = clock, sleep
        self.speed = min(max(float(speed), SPEED_MIN), SPEED_MAX)
        self.start_at, self.until = start_at, until
        self.loop, self.follow, self.hold_at_end = loop, follow, hold_at_end
        self.paused = start_paused
        self.max_fps, self.poll_s = max_fps, poll_s
        self.ended = False
        self.message = ""
        self.current = 0
        self.loops = 0
        self._shown = 0
        self._last_shown: tuple | None = None
        self._pos0 = 0.0  # playback position at wall time _wall0
        self._wall0 = 0.0
        self._chain = iter(())
        self._next: tuple[float, tf.Timed] | None = None
        self._last_refresh = -math.inf

    # -- positions and the chain ----------------------------------------------------------

    @property
    def times(self) -> np.ndarray:
        return self.source.times

    def position(self, now: float | None = None) -> float:
        if self.paused or self.ended:
            return self._pos0
        now = self.clock() if now is None else now
        return self._pos0 + (now - self._wall0) * self.speed

    def _bounds(self) -> tuple[float, float]:
        """The first and last time of the window, within the frames there are."""
        t = self.times
        lo = float(t[0]) if self.start_at is None else float(t[tf.index_at(t, self.start_at)])
        hi = float(t[-1]) if self.until is None else min(float(t[-1]), self.until)
        return lo, max(lo, hi)

    def _first_index(self) -> int:
        return tf.index_at(self.times, self._bounds()[0])

    def _rebase(self, index: int, position: float | None = None) -> None:
        """Continue from frame ``index`` at playback ``position`` (default: its time), now."""
        t = self.times
        self.current = index
        self._pos0 = float(t[index]) if position is None else float(position)
        self._wall0 = self.clock()
        every = self.speed / self.max_fps if self.max_fps > 0 else 0.0
        chain = tf.window(tf.ticks(t, index + 1), until=self.until)
        self._chain = tf.speed(tf.decimate(chain, every, shown_s=float(t[index])), self.speed,
                               origin_s=self._pos0)
        self._next = next(self._chain, None)

    def _go(self, t_s: float) -> None:
        """Seek to playback time t_s (clamped to the window); playing on from there."""
        lo, hi = self._bounds()
        t_s = min(max(t_s, lo), hi)
        self.ended = False
        self._rebase(tf.index_at(self.times, t_s), t_s)

    # -- commands -------------------------------------------------------------------------

    def _command(self, command: str) -> bool:
        """Apply one command; False to quit."""
        now_pos = self.position()
        if command == "quit":
            return False
        if command == "pause":
            if self.ended:  # at the end: play again from the start
                self.ended, self.paused = False, False
                self._rebase(self._first_index())
                return True
            if not self.paused:
                self._pos0, self.paused = now_pos, True
                self.message = "paused"
            else:
                self.paused = False
                self._rebase(self.current, self._pos0)
                self.message = ""
        elif command == "step":
            if self.paused and not self.ended:
                nxt = self.current + 1
                if nxt < len(self.times) and self.times[nxt] <= self._bounds()[1] + tf.EPS_S:
                    self._rebase(nxt)
                    self.message = f"frame {nxt}"
        elif command in ("faster", "slower"):
            factor = 2.0 if command == "faster" else 0.5
            self.speed = min(max(self.speed * factor, SPEED_MIN), SPEED_MAX)
            if not (self.paused or self.ended):
                self._rebase(self.current, now_pos)
            self.message = f"speed x{self.speed:g}"
        elif command in ("forward", "back"):
            self._go(now_pos + (SEEK_S if command == "forward" else -SEEK_S))
        elif command in ("next", "previous"):
            marks = self.source.marks
            target = (tf.next_mark(marks, now_pos) if command == "next"
                      else tf.previous_mark(marks, now_pos - PREVIOUS_GRACE_S))
            if target is not None:
                self._go(target)
                self.message = f"at {target:.2f} s"
        elif command == "restart":
            self._go(self._bounds()[0])
        return True

    # -- the loop -------------------------------------------------------------------------

    def run(self) -> PlayResult:
        self._wait_for_frames()
        if self.start_at is not None and self.start_at > self.times[-1] + tf.EPS_S:
            raise LogFileError(f"--start-at {self.start_at:g} s is after the log's last frame "
                               f"({float(self.times[-1]):g} s)")
        self._rebase(self._first_index())
        while True:
            self._advance()
            for command in self.keys():
                if not self._command(command):
                    self._display()
                    return self._result(True)
            if (not (self.paused or self.ended) and self._next is None
                    and self.position() >= self._bounds()[1] - tf.EPS_S):
                self._display()  # the last frame, before looping or waiting
                if not self._at_end():
                    return self._result(False)
            self._display()
            self.sleep(self._timeout())

    def _advance(self) -> None:
        """Move on to the last frame that is due by now."""
        if self.paused or self.ended:
            return
        now = self.clock()
        while self._next is not None and self._wall0 + self._next[0] <= now + tf.EPS_S:
            self.current = self._next[1].index
            self._next = next(self._chain, None)

    def _at_end(self) -> bool:
        """The window is played out: follow, loop, hold or stop (False)."""
        if self.follow and (self.until is None or self.times[-1] < self.until):
            if self._refresh():  # new frames: play them at their pace from here
                self._rebase(self.current)
                return True
            if self.source.recording:  # none yet: wait for them
                return True
        if self.loop:
            self.loops += 1
            self._rebase(self._first_index())
            return True
        if self.hold_at_end:
            self.ended, self._pos0 = True, self._bounds()[1]
            return True
        return False

    def _refresh(self) -> bool:
        """Look for new frames (at most every REFRESH_S); True if there are more."""
        now = self.clock()
        if now - self._last_refresh < REFRESH_S:
            return False
        self._last_refresh = now
        before = len(self.times)
        self.source.refresh()
        return len(self.times) > before

    def _wait_for_frames(self) -> None:
        while len(self.times) == 0:
            if not (self.follow and self.source.recording):
                raise LogFileError("the log has no frames to play")
            for command in self.keys():
                if command == "quit":
                    raise KeyboardInterrupt
            self.source.refresh()
            self.sleep(REFRESH_S)

    def _timeout(self) -> float:
        if self.paused or self.ended or self._next is None:
            return self.poll_s
        due = self._wall0 + self._next[0] - self.clock()
        return min(max(due, 0.0), self.poll_s)

    def state(self) -> PlayerState:
        waiting = (self.follow and self._next is None and not self.ended
                   and self.source.recording)
        return PlayerState(self.current, self.position(), self.speed, self.paused, self.ended,
                           waiting, self.message)

    def _display(self) -> None:
        s = self.state()
        key = (s.index, s.speed, s.paused, s.ended, s.waiting, s.message)
        if key != self._last_shown:
            self._last_shown = key
            self._shown += 1
            self.show(s)

    def _result(self, quit_: bool) -> PlayResult:
        return PlayResult(quit_, self._shown, self.current, self.loops)
