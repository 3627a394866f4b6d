"""SIGTERM and SIGHUP as exceptions, so that a logged session unwinds and closes its file.

Python turns SIGINT into KeyboardInterrupt already; the default SIGTERM and SIGHUP actions
kill the process without running ``finally`` blocks or ``__exit__``, which would leave a log
unclosed. ``terminate_on_signals()`` installs handlers that raise ``Terminated`` instead, and
restores the previous handlers when it ends (SIGINT included, so that it can be deferred).
``deferred()`` marks a section (a log write) that a signal must not cut in two: the signal's
exception is raised when the section ends.
"""

from __future__ import annotations

import contextlib
import signal
import threading
from collections.abc import Iterator

_state = {"depth": 0, "pending": None}


class Terminated(BaseException):  # noqa: N818 - like KeyboardInterrupt, not an error
    """The process received SIGTERM or SIGHUP; exit_code follows the shell's 128 + signal."""

    def __init__(self, signum: int):
        self.signum = signum
        self.name = signal.Signals(signum).name
        super().__init__(f"received {self.name}")

    @property
    def exit_code(self) -> int:
        return 128 + self.signum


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

    def handler(signum, _frame):
        if fired:
            return
        fired.append(signum)
        if _state["depth"]:
            _state["pending"] = signum
            return
        raise _exception(signum)

    # A signal the process was told to ignore (nohup, a background job) stays ignored.
    previous = {s: signal.signal(s, handler) for s in signums
                if signal.getsignal(s) is not signal.SIG_IGN}
    try:
        yield
    finally:
        for s, h in previous.items():
            signal.signal(s, h)
        _state["pending"] = None
