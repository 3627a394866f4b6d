"""SIGTERM and SIGHUP as exceptions, so that a logged session unwinds and closes its file.

Python turns SIGINT into KeyboardInterrupt already; the default SIGTERM and SIGHUP actions
kill the process without running ``finally`` blocks or ``__exit__``, which would leave a log
unclosed. ``terminate_on_signals()`` installs handlers that raise ``Terminated`` instead, and
restores the previous handlers when it ends (SIGINT included, so that it can be deferred).
``deferred()`` marks a section (a log write) that a signal must not cut in two: the signal's
exception is raised when the section ends.

A signal that comes while the main thread is inside numba or llvmlite (a kernel compiled or
loaded from the cache, a finaliser of theirs that the garbage collector runs) raises nothing
there: an exception raised inside their ctypes callbacks and finalisers is swallowed ("Exception
ignored", and the session went on as if no signal had come) or leaves numba's compiler half way
(a RuntimeError and exit 1). The handler delivers the signal again a moment later
(RETRY_S), and raises it once the main thread is out of their code. A main thread still inside
them after UNSAFE_WAIT_S (waiting seconds for a compile in another thread) is ended at once
with the signal's line and exit code (``exit_now``): what the main thread compiles is a
trial's setup, before the log and the devices are opened, and a log already open stays
recoverable (``swarm recover``).
"""

from __future__ import annotations

import contextlib
import os
import signal
import sys
import threading
import time
from collections.abc import Iterator
from typing import Any, NoReturn

RETRY_S = 0.02  # a signal put off out of numba's code is delivered again after this long
UNSAFE_WAIT_S = 0.5  # and the process is ended at once when it is still there after this long
_UNSAFE_PACKAGES = ("numba", "llvmlite")

_state: dict[str, Any] = {"depth": 0, "pending": None}


class Terminated(BaseException):  # noqa: N818 - like KeyboardInterrupt, not an error
    """The process received SIGTERM or SIGHUP; exit_code follows the shell's 128 + signal."""

    def __init__(self, signum: int):
        self.signum = signum
        self.name = signal.Signals(signum).name
        super().__init__(f"received {self.name}")

    @property
    def exit_code(self) -> int:
        return exit_code_of(self.signum)


def reason_of(exc: BaseException | None) -> str:
    """Why a session ended, for the close event: finished, SIGINT, SIGTERM, error: ..."""
    if exc is None:
        return "finished"
    if isinstance(exc, KeyboardInterrupt):
        return "SIGINT"
    if isinstance(exc, Terminated):
        return exc.name
    return f"error: {type(exc).__name__}: {exc}"


def _exception(signum: int) -> BaseException:
    return KeyboardInterrupt() if signum == signal.SIGINT else Terminated(signum)


def exit_code_of(signum: int) -> int:
    """The exit code of a session a signal ended: 130 (SIGINT), 143 (SIGTERM), 129 (SIGHUP)."""
    return 128 + signum


def exit_now(code: int, line: str | None = None) -> NoReturn:
    """End the process with ``code`` at once, without the interpreter's finalisation (unsafe
    while a thread compiles kernels: ``session.warm``): ``line`` written to stderr, the kernel
    compile's helper process killed, stdout and stderr flushed, then ``os._exit``."""
    if line is not None:
        with contextlib.suppress(BaseException):
            sys.stderr.write(line + "\n")
    compile_module = sys.modules.get("swarmcli.core.compile")  # loaded: a compile may run
    if compile_module is not None:
        with contextlib.suppress(BaseException):
            compile_module.stop_helpers()
    for stream in (sys.stdout, sys.stderr):
        with contextlib.suppress(BaseException):  # closed, a pipe nobody reads, a 2nd signal
            if stream is not None:
                stream.flush()
    os._exit(code)


def _unsafe_folders() -> tuple[str, ...]:
    folders = []
    for name in _UNSAFE_PACKAGES:
        module = sys.modules.get(name)
        file = getattr(module, "__file__", None)
        if file:
            folders.append(os.path.dirname(file) + os.sep)
    return tuple(folders)


def in_unsafe_code(frame) -> bool:
    """Whether this frame, or one that called it, runs numba's or llvmlite's Python code."""
    folders = _unsafe_folders()
    while folders and frame is not None:
        if frame.f_code.co_filename.startswith(folders):
            return True
        frame = frame.f_back
    return False


def _line_of(signum: int) -> str:
    if signum == signal.SIGINT:
        return "swarm: interrupted"
    return f"swarm: terminated by {signal.Signals(signum).name}"


class deferred:  # noqa: N801 - used like a function: ``with deferred():``
    """A section that signals handled by terminate_on_signals() do not interrupt."""

    __slots__ = ()

    def __enter__(self) -> None:
        _state["depth"] += 1

    def __exit__(self, exc_type, exc, tb) -> None:
        _state["depth"] -= 1
        pending = _state["pending"]
        if pending is not None and _state["depth"] == 0:
            _state["pending"] = None
            if exc is None:
                raise _exception(pending)


# Windows has no SIGHUP: there the default is SIGINT and SIGTERM.
_SIGNUMS = tuple(getattr(signal, n) for n in ("SIGINT", "SIGTERM", "SIGHUP") if hasattr(signal, n))


@contextlib.contextmanager
def terminate_on_signals(signums=_SIGNUMS) -> Iterator[None]:
    """Raise KeyboardInterrupt (SIGINT) or Terminated on the first of these signals.

    Later signals are ignored while the first one unwinds (closing the log); SIGKILL still
    ends the process. Outside the main thread (where Python cannot install handlers) this
    does nothing.
    """
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    fired: list[int] = []
    # a signal put off out of numba's code (see the module's docstring): since when, whether
    # its delivery again is due, and the timer that delivers it
    put_off: dict = {"since": None, "retry": False, "timer": None}

    def handler(signum, frame):
        if fired and not put_off["retry"]:
            return
        if not fired:
            fired.append(signum)
        signum = fired[0]
        put_off["retry"] = False
        if _state["depth"]:
            _state["pending"] = signum
            return
        if in_unsafe_code(frame):
            now = time.monotonic()
            since = put_off["since"] = put_off["since"] or now
            if now - since >= UNSAFE_WAIT_S:
                exit_now(exit_code_of(signum), _line_of(signum))
            put_off["retry"] = True
            retry = put_off["timer"] = threading.Timer(RETRY_S, os.kill, (os.getpid(), signum))
            retry.daemon = True
            retry.start()
            return
        raise _exception(signum)

    # A signal the process was told to ignore (nohup, a background job) stays ignored.
    previous = {s: signal.signal(s, handler) for s in signums
                if signal.getsignal(s) is not signal.SIG_IGN}
    try:
        yield
    finally:
        if put_off["timer"] is not None:
            put_off["timer"].cancel()
        for s, h in previous.items():
            signal.signal(s, h)
        _state["pending"] = None
