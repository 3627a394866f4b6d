"""Keyboard input for live steering: arrow keys or WASD steer, read next to the view.

Keys: arrows and w/a/s/d steer (up = +y, right = +x), + (or =) and - (or _) change the magnitude
by ``step_fraction`` of the limit (clamped to [0, limit]), space starts and stops a trial, r resets
to a new trial, p pauses, m drops a marker, q quits. In a 3-D network (``dims=3``) PgUp or e
steer up (+z) and PgDn or c down (-z), held like the direction keys; in 2-D they do nothing.

A terminal reports key presses only, never releases: holding a key sends one press, then, after
the auto-repeat delay (typically 250-600 ms), a repeat every 30-50 ms. So "the keys held" is a
model. A direction key counts as held from a press until

- ``hold_s`` after that press while no repeat has come (long enough for the auto-repeat to start),
- ``repeat_hold_s`` after its latest repeat once repeats come (a few repeat intervals: letting go
  stops the swarm after about ``repeat_hold_s``).

A press of a key that is still held counts as a repeat; a press of a key that is no longer held is
a new press. The commanded gradient points along the normalised sum of the unit vectors of the
held directions (opposite keys cancel; up + right is 45 degrees), with the current magnitude as
its size; nothing held gives (0, 0). Most terminals auto-repeat only the key pressed last, so a
diagonal lasts as long as both keys keep being pressed or repeated (tapping one while holding the
other works).

A POSIX terminal is put in cbreak mode once (no echo, no line buffering, ISIG kept, so Ctrl-C
still raises KeyboardInterrupt) and restored with TCSANOW, so type-ahead is never discarded
(readchar switches with TCSAFLUSH on every read and loses keys); a Windows console is read through
msvcrt, its arrows turned into the same bytes (``key_source``). A daemon thread waits for keys
with a short timeout, reads what is there and feeds it to an incremental decoder; the live loop
calls ``poll`` once per major step. Tests call ``feed`` and ``poll`` directly with their own clock.
Without a terminal (or a console) entering the input raises DeviceError.
"""

from __future__ import annotations

import math
import sys
import threading
import time
from collections.abc import Callable
from contextlib import ExitStack

from swarmcli.device.inputs import Input
from swarmcli.device.key_source import KeySource, key_source, unavailable
from swarmcli.errors import DeviceError, ParameterError

__all__ = ["KEYS_HELP", "KeyDecoder", "KeyboardInput"]

ESC = 0x1B
DIRECTIONS = {"up": (0.0, 1.0), "down": (0.0, -1.0), "left": (-1.0, 0.0), "right": (1.0, 0.0)}
DIRECTIONS_3D = {**{k: (x, y, 0.0) for k, (x, y) in DIRECTIONS.items()},
                 "rise": (0.0, 0.0, 1.0), "sink": (0.0, 0.0, -1.0)}
VERTICAL = ("rise", "sink")  # PgUp/e and PgDn/c: the vertical gradient of a 3-D network
COMMANDS = ("toggle", "reset", "pause", "quit", "marker")
_PLAIN = {
    **dict.fromkeys(b"wW", "up"), **dict.fromkeys(b"sS", "down"),
    **dict.fromkeys(b"aA", "left"), **dict.fromkeys(b"dD", "right"),
    **dict.fromkeys(b"+=", "more"), **dict.fromkeys(b"-_", "less"),
    ord(" "): "toggle", **dict.fromkeys(b"rR", "reset"), **dict.fromkeys(b"pP", "pause"),
    **dict.fromkeys(b"qQ", "quit"), **dict.fromkeys(b"mM", "marker"),
    **dict.fromkeys(b"eE", "rise"), **dict.fromkeys(b"cC", "sink"),
}
_TILDE = {b"5": "rise", b"6": "sink"}  # CSI 5 ~ (PgUp), CSI 6 ~ (PgDn)
_ARROWS = {ord("A"): "up", ord("B"): "down", ord("C"): "right", ord("D"): "left"}
_MAX_SEQUENCE = 32  # longer "escape sequences" are garbage; drop them rather than wait forever
_READ_TIMEOUT_S = 0.05  # the reader thread's wait for keys: how fast it notices a stop
KEYS_HELP = "arrows/WASD steer  +/- size  space start/stop  r new trial  p pause  m mark  q quit"
KEYS_HELP_3D = ("arrows/WASD steer  PgUp/e up  PgDn/c down  +/- size  space start/stop  "
                "r new  p pause  q quit")


class KeyDecoder:
    """Incremental decoder of terminal bytes into key names; bytes may arrive split anywhere.

    Arrows come as CSI (ESC [ A..D, also with modifier parameters such as ESC [ 1 ; 2 A) or SS3
    (ESC O A..D). Any other escape sequence, an Alt+key (ESC x) and any unmapped byte are dropped
    whole. A lone ESC waits for the next bytes; ``flush`` drops it once no more bytes came.
    ``vertical``: PgUp/e and PgDn/c are the keys rise and sink (a 3-D network); otherwise they
    are dropped as unmapped keys are.
    """

    def __init__(self, vertical: bool = False) -> None:
        self._pending = bytearray()
        self._vertical = vertical

    def feed(self, data: bytes) -> list[str]:
        self._pending += data
        keys: list[str] = []
        buf = self._pending
        i = 0
        while i < len(buf):
            b = buf[i]
            if b != ESC:
                if b in _PLAIN and (self._vertical or _PLAIN[b] not in VERTICAL):
                    keys.append(_PLAIN[b])
                i += 1
                continue
            used, key = _escape(buf, i)
            if used == 0:  # incomplete: wait for more bytes
                break
            if key is not None and (self._vertical or key not in VERTICAL):
                keys.append(key)
            i += used
        del buf[:i]
        return keys

    def flush(self) -> list[str]:
        """Drop whatever is pending (a lone ESC, or a sequence cut off); it is not a key."""
        self._pending.clear()
        return []

    @property
    def pending(self) -> bool:
        return bool(self._pending)


def _escape(buf: bytearray, i: int) -> tuple[int, str | None]:
    """Decode the escape sequence at buf[i] (an ESC): (bytes used, key or None); 0 = incomplete."""
    n = len(buf)
    if i + 1 >= n:
        return 0, None
    intro = buf[i + 1]
    if intro == ord("["):  # CSI: parameters 0x30-0x3F, intermediates 0x20-0x2F, final 0x40-0x7E
        j = i + 2
        while j < n and 0x20 <= buf[j] <= 0x3F:
            j += 1
            if j - i > _MAX_SEQUENCE:
                return j - i, None
        if j >= n:
            return 0, None
        final = buf[j]
        if final == ord("~"):
            return j + 1 - i, _TILDE.get(bytes(buf[i + 2:j]))
        if 0x40 <= final <= 0x7E:
            return j + 1 - i, _ARROWS.get(final)
        return j - i, None  # broken off (a control byte or another ESC): drop the start
    if intro == ord("O"):  # SS3: one final byte
        if i + 2 >= n:
            return 0, None
        final = buf[i + 2]
        if 0x40 <= final <= 0x7E:
            return 3, _ARROWS.get(final)
        return 2, None
    if intro == ESC:  # ESC ESC: the first one is a lone ESC; the second starts again
        return 1, None
    return 2, None  # Alt+key or another two-byte sequence


class _Key:
    """Press timing of one direction key (times in the injected clock's seconds)."""

    __slots__ = ("held_until",)

    def __init__(self) -> None:
        self.held_until = -math.inf

    def press(self, now: float, hold_s: float, repeat_hold_s: float) -> None:
        repeat = now < self.held_until
        self.held_until = now + (repeat_hold_s if repeat else hold_s)


class KeyboardInput(Input):
    """Live keyboard input: arrow keys or WASD command a gradient; other keys give commands.

    Use as a context manager around the live loop (it owns the terminal mode and a reader
    thread), and call ``poll`` once per major step.
    """

    kind = "keyboard"
    interactive = True
    default_trials: int | None = None  # trials until the operator quits
    keys_help = KEYS_HELP

    def __init__(
        self,
        limit_T_per_m: float,
        *,
        fd: int | None = None,
        clock: Callable[[], float] = time.monotonic,
        hold_s: float = 0.6,
        repeat_hold_s: float = 0.15,
        start_fraction: float = 0.5,
        step_fraction: float = 0.1,
        dims: int = 2,
    ):
        _check("limit_T_per_m", limit_T_per_m, "> 0 T/m", lambda v: v > 0)
        _check("hold_s", hold_s, "> 0 s", lambda v: v > 0)
        _check("repeat_hold_s", repeat_hold_s, "> 0 s", lambda v: v > 0)
        _check("start_fraction", start_fraction, "0 to 1", lambda v: 0 <= v <= 1)
        _check("step_fraction", step_fraction, "> 0 and <= 1", lambda v: 0 < v <= 1)
        self._limit = float(limit_T_per_m)
        self._fd = fd
        self._clock = clock
        self._hold_s = float(hold_s)
        self._repeat_hold_s = float(repeat_hold_s)
        self._step = step_fraction * self._limit
        self._magnitude = start_fraction * self._limit
        self._lock = threading.Lock()
        self._decoder = KeyDecoder(vertical=dims == 3)
        if dims not in (2, 3):
            raise ParameterError(f"dims = {dims!r}; allowed: 2 or 3")
        self.dims = dims  # 3: a 3-D network's keyboard, with the vertical keys
        if dims == 3:
            self.keys_help = KEYS_HELP_3D
        self._keys = {name: _Key() for name in (DIRECTIONS if dims == 2 else DIRECTIONS_3D)}
        self._commands: list[str] = []
        self._error: str | None = None
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._stack: ExitStack | None = None

    # -- state shared with the reader thread --------------------------------------------------

    @property
    def peak_T_per_m(self) -> float:
        """The largest gradient this input may command (T/m)."""
        return self._limit

    @property
    def magnitude_T_per_m(self) -> float:
        """The size of the gradient a held direction commands (T/m)."""
        with self._lock:
            return self._magnitude

    @magnitude_T_per_m.setter
    def magnitude_T_per_m(self, value: float) -> None:
        with self._lock:
            self._set_magnitude(value)

    def _set_magnitude(self, value: float) -> None:
        value = min(max(float(value), 0.0), self._limit)
        tiny = 1e-9 * self._limit  # repeated +/- steps must land on 0 and the limit exactly
        if value < tiny:
            value = 0.0
        elif value > self._limit - tiny:
            value = self._limit
        self._magnitude = value

    def feed(self, data: bytes, now: float | None = None) -> None:
        """Take bytes read from the terminal (the reader thread calls this; tests do too)."""
        with self._lock:
            t = self._clock() if now is None else now
            for key in self._decoder.feed(data):
                self._apply(key, t)

    def _apply(self, key: str, now: float) -> None:
        if key in self._keys:
            self._keys[key].press(now, self._hold_s, self._repeat_hold_s)
        elif key == "more":
            self._set_magnitude(self._magnitude + self._step)
        elif key == "less":
            self._set_magnitude(self._magnitude - self._step)
        elif key in VERTICAL:  # 2-D: no vertical gradient
            return
        else:
            self._commands.append(key)

    def poll(self, trial_t_s: float = 0.0, *,
             now: float | None = None) -> tuple[tuple[float, float], list[str]]:
        """The gradient (gx, gy) in T/m for this major step and the commands since the last poll;
        held keys are timed on the input's own clock (``now``: a time on it, for tests)."""
        with self._lock:
            if self._error is not None:
                raise DeviceError(f"keyboard input failed: {self._error}")
            t = self._clock() if now is None else now
            if self.dims == 3:
                return self._poll_3d(t)  # type: ignore[return-value]
            sx = sy = 0.0
            for name, key in self._keys.items():
                if t < key.held_until:
                    ux, uy = DIRECTIONS[name]
                    sx += ux
                    sy += uy
            commands, self._commands = self._commands, []
            norm = math.hypot(sx, sy)
            if norm == 0.0 or self._magnitude == 0.0:
                return (0.0, 0.0), commands
            scale = self._magnitude / norm
            return (sx * scale, sy * scale), commands

    def _poll_3d(self, t: float) -> tuple[tuple[float, float, float], list[str]]:
        """``poll`` in 3-D (the lock held): (gx, gy, gz) along the held keys' summed unit
        vectors, the current magnitude long."""
        s = [0.0, 0.0, 0.0]
        for name, key in self._keys.items():
            if t < key.held_until:
                for k, u in enumerate(DIRECTIONS_3D[name]):
                    s[k] += u
        commands, self._commands = self._commands, []
        norm = math.hypot(*s)
        if norm == 0.0 or self._magnitude == 0.0:
            return (0.0, 0.0, 0.0), commands
        scale = self._magnitude / norm
        return (s[0] * scale, s[1] * scale, s[2] * scale), commands

    # -- terminal and reader thread -----------------------------------------------------------

    def __enter__(self) -> KeyboardInput:
        fd = self._fd
        if fd is None:
            try:
                fd = sys.stdin.fileno()
            except (AttributeError, OSError, ValueError):
                raise unavailable("needs a terminal (standard input is not one)") from None
        with ExitStack() as stack:
            source = stack.enter_context(key_source(fd))
            self._stop.clear()
            self._thread = threading.Thread(
                target=self._read_loop, args=(source,), name="swarm-keyboard", daemon=True
            )
            self._thread.start()
            stack.callback(self._stop_thread)
            self._stack = stack.pop_all()
        return self

    def __exit__(self, *exc: object) -> None:
        stack, self._stack = self._stack, None
        if stack is not None:
            stack.close()  # stops the reader first, then restores the terminal

    def _stop_thread(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=1.0)
            self._thread = None

    def _read_loop(self, source: KeySource) -> None:
        try:
            while not self._stop.is_set():
                if not source.wait(_READ_TIMEOUT_S):
                    with self._lock:  # no more bytes came: a pending ESC was a lone ESC
                        if self._decoder.pending:
                            self._decoder.flush()
                    continue
                data = source.read()
                if data is None:  # the terminal is gone: end the session so its log is kept
                    with self._lock:
                        self._commands.append("quit")
                    return
                self.feed(data)
        except Exception as e:  # reported to the live loop by the next poll
            with self._lock:
                self._error = " ".join(f"{type(e).__name__}: {e}".split())


def _check(name: str, value: float, allowed: str, ok: Callable[[float], bool]) -> None:
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise ParameterError(f"{name} = {value!r}; allowed: a number {allowed}") from None
    if not (math.isfinite(v) and ok(v)):
        raise ParameterError(f"{name} = {value!r}; allowed: {allowed}")
