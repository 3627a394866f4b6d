"""Where key presses come from: a POSIX terminal in cbreak mode, or a Windows console (msvcrt).

Both give the bytes a POSIX terminal sends (an arrow as ESC [ A..D), so that one decoder
(``keyboard.KeyDecoder``) reads either. ``key_source(fd)`` picks by platform when it is called,
not on import: no POSIX-only module (termios, tty, fcntl) is needed to import this on Windows.
A source is a context manager (it owns the terminal mode) with ``wait(timeout_s)`` (whether a
key is there to read, waiting up to that long) and ``read()`` (the bytes of the keys there;
None once the terminal is gone).
"""

from __future__ import annotations

import os
import select
import sys
import time
from collections.abc import Iterator
from contextlib import ExitStack, contextmanager
from types import ModuleType
from typing import Protocol

from swarmcli.device.scripted import HEADLESS_KINDS
from swarmcli.errors import EXIT_BAD_INPUT, DeviceError

try:  # POSIX only; the error is raised when a terminal is used, not on import
    import termios
except ImportError:  # non-POSIX systems
    termios = None  # type: ignore[assignment]

# msvcrt.getwch gives one of these, then the key's code, for the arrows and function keys.
_CONSOLE_PREFIXES = ("\x00", "\xe0")
_CONSOLE_ARROWS = {"H": b"\x1b[A", "P": b"\x1b[B", "M": b"\x1b[C", "K": b"\x1b[D"}
_CONSOLE_POLL_S = 0.01  # msvcrt cannot block with a timeout: kbhit is polled this often


class KeyboardUnavailableError(DeviceError):
    """The keyboard cannot be an input here (no terminal, no console): the choice of input is
    at fault, so it is bad input (exit 2), not a device that failed (exit 3)."""

    exit_code = EXIT_BAD_INPUT


def unavailable(reason: str) -> DeviceError:
    return KeyboardUnavailableError(f"keyboard input {reason}; allowed instead: --input "
                                    f"{HEADLESS_KINDS}")


class KeySource(Protocol):
    def __enter__(self) -> KeySource: ...
    def __exit__(self, *exc: object) -> None: ...
    def wait(self, timeout_s: float) -> bool: ...
    def read(self) -> bytes | None: ...


def on_windows() -> bool:
    return sys.platform == "win32"


def key_source(fd: int) -> KeySource:
    """The keys of the terminal on fd: the Windows console there, a POSIX terminal elsewhere."""
    return ConsoleKeys(fd) if on_windows() else TerminalKeySource(fd)


def _check_terminal(fd: int) -> None:
    try:
        is_tty = os.isatty(fd)
    except (OSError, ValueError, TypeError):
        is_tty = False
    if not is_tty:
        raise unavailable(f"needs a terminal (descriptor {fd} is not one)")


@contextmanager
def cbreak(fd: int) -> Iterator[None]:
    """Put the terminal on fd in cbreak mode; restore its saved attributes afterwards, always.

    No echo, no line buffering (VMIN = 1, VTIME = 0), signals kept. Entering and restoring use
    TCSANOW: keys typed ahead stay readable, and a stopped output (Ctrl-S) cannot block the exit.
    """
    if termios is None:
        raise unavailable("is unavailable on this system (it needs a POSIX terminal)")
    _check_terminal(fd)
    try:
        saved = termios.tcgetattr(fd)
        mode = termios.tcgetattr(fd)
        mode[3] &= ~(termios.ECHO | termios.ICANON)
        mode[6][termios.VMIN] = 1
        mode[6][termios.VTIME] = 0
        termios.tcsetattr(fd, termios.TCSANOW, mode)
    except termios.error as e:
        raise unavailable(f"cannot set up the terminal ({e})") from None
    try:
        yield
    finally:
        try:
            termios.tcsetattr(fd, termios.TCSANOW, saved)
        except (termios.error, OSError):
            pass  # the terminal is gone: nothing left to restore, and the first error matters


class TerminalKeySource:
    """A POSIX terminal in cbreak mode: select on the descriptor, then read what is there."""

    def __init__(self, fd: int):
        self.fd = fd
        self._stack: ExitStack | None = None

    def __enter__(self) -> TerminalKeySource:
        with ExitStack() as stack:
            stack.enter_context(cbreak(self.fd))
            self._stack = stack.pop_all()
        return self

    def __exit__(self, *exc: object) -> None:
        stack, self._stack = self._stack, None
        if stack is not None:
            stack.close()

    def wait(self, timeout_s: float) -> bool:
        return bool(select.select([self.fd], [], [], max(timeout_s, 0.0))[0])

    def read(self) -> bytes | None:
        try:
            data = os.read(self.fd, 1024)
        except OSError:
            return None  # EIO: the terminal hung up
        return data or None  # end of file: the terminal is gone


class ConsoleKeys:
    """A Windows console through msvcrt, its keys turned into terminal bytes.

    The console needs no mode: msvcrt reads key presses unbuffered and unechoed, and Ctrl-C
    still reaches Python as SIGINT (getwch never returns it). ``msvcrt`` is imported on
    entering (tests pass a stand-in).
    """

    def __init__(self, fd: int, msvcrt: ModuleType | None = None,
                 poll_s: float = _CONSOLE_POLL_S):
        self.fd, self.poll_s = fd, poll_s
        self._msvcrt = msvcrt

    def __enter__(self) -> ConsoleKeys:
        _check_terminal(self.fd)
        if self._msvcrt is None:
            try:
                import msvcrt
            except ImportError:
                raise unavailable("is unavailable on this system (no msvcrt console)") from None
            self._msvcrt = msvcrt
        return self

    def __exit__(self, *exc: object) -> None:
        pass

    def wait(self, timeout_s: float) -> bool:
        assert self._msvcrt is not None, "enter the source first"
        deadline = time.monotonic() + timeout_s
        while not self._msvcrt.kbhit():
            left = deadline - time.monotonic()
            if left <= 0:
                return False
            time.sleep(min(self.poll_s, left))
        return True

    def read(self) -> bytes | None:
        assert self._msvcrt is not None, "enter the source first"
        m, out = self._msvcrt, bytearray()
        while m.kbhit():
            ch = m.getwch()
            # A special key's code is there at once; "\xe0" alone is a typed a-grave.
            if ch in _CONSOLE_PREFIXES and m.kbhit():
                out += _CONSOLE_ARROWS.get(m.getwch(), b"")  # other special keys: dropped
            elif ch.isascii():
                out += ch.encode("ascii")
        return bytes(out)
