"""What an actuator is: currents out to a rig's coils, one call per major step, zero last.

``Actuator`` owns the rules every actuator keeps, built-in or plugin, so that no path skips
them: currents are checked (one finite number per coil, in amperes) before anything goes out;
seq numbers only grow; after a failed send nothing but the final zero is sent again; and
``close`` sends zero currents last, with a seq of its own, on every way out (``__exit__``
calls it for a normal end, an exception, KeyboardInterrupt and SIGTERM or SIGHUP alike). A
subclass writes one set of currents (``transmit``) and lets go of its connection
(``release``); it raises ``DeviceLostError`` with one line when the rig did not take them.

While it is open (``with``), an actuator in a process that SIGTERM or SIGHUP would kill at
once (their default actions, which run no ``finally`` block and no ``__exit__``) turns them
into ``swarmcli.signals.Terminated``, as swarm's sessions do, so that the zero still goes
out; a process that handles them already (a swarm session) keeps its own handlers. The zero
itself is sent inside ``signals.deferred``: a signal does not cut it in two.
"""

from __future__ import annotations

import abc
import contextlib
import math
import signal
import threading
from collections.abc import Sequence
from typing import Any

import numpy as np

from swarmcli import signals
from swarmcli.errors import DeviceError, DeviceLostError, ParameterError

MAX_COILS = 256


def check_coils(coils: Sequence[str]) -> tuple[str, ...]:
    """The coils' names as a tuple: 1 to MAX_COILS distinct, non-empty strings."""
    names = tuple(coils) if not isinstance(coils, str) else ()
    if not (1 <= len(names) <= MAX_COILS) or not all(isinstance(n, str) and n for n in names):
        raise ParameterError(f"actuator coils {coils!r}: allowed: a list of 1 to {MAX_COILS} "
                             "coil names (non-empty strings)")
    if len(set(names)) != len(names):
        raise ParameterError(f"actuator coils {list(names)!r}: each name once")
    return names


class Actuator(abc.ABC):
    """Currents out to the coils ``coils`` (see the module docstring); a context manager.

    Subclasses implement ``transmit`` and ``describe``, and ``release`` where they hold a
    connection. ``round_trip_s`` is the time the last ``transmit`` took to be acknowledged
    (None for an actuator that gets no acknowledgement)."""

    def __init__(self, coils: Sequence[str]):
        self.coils = check_coils(coils)
        self.round_trip_s: float | None = None
        self.sent = 0  # lines transmitted, the final zero included
        self.zeroed = False  # whether the final zero currents went out (and were acknowledged)
        self._seq: int | None = None
        self._t = 0.0
        self._failure: str | None = None
        self._closed = False
        self._signals: contextlib.ExitStack | None = None

    # -- what a subclass does -----------------------------------------------------------------

    @abc.abstractmethod
    def transmit(self, t_s: float, seq: int, currents_A: np.ndarray, final: bool) -> None:
        """Send one line of currents (checked: float64, one per coil, finite) and return once
        the rig took it; raise DeviceLostError with one line when it did not. ``final``: the
        zero currents of ``close`` (a connection lost earlier may be opened again for it)."""

    def release(self) -> None:
        """Let go of the connection or file, after the final zero (default: nothing)."""
        return None

    @abc.abstractmethod
    def describe(self) -> str:
        """One line for the operator: where the currents go."""

    # -- the rules ----------------------------------------------------------------------------

    def send(self, t_s: float, seq: int, currents_A: Any) -> None:
        """Send the currents (A, one per coil, in the order of ``coils``) of time ``t_s`` (s)
        as line ``seq`` (an int above the last one). Raises ParameterError for currents or a
        seq that cannot be sent (nothing goes out), DeviceLostError when the rig did not take
        them (and on every later call: only ``close``'s zero is sent after a failure)."""
        if self._closed:
            raise DeviceError(f"{self.describe()}: the actuator is closed")
        if self._failure is not None:
            raise DeviceLostError(f"{self._failure} (the actuator stopped there)")
        currents = self._checked(currents_A)
        if not (isinstance(t_s, (int, float, np.floating, np.integer)) and math.isfinite(t_s)):
            raise ParameterError(f"actuator time {t_s!r}: allowed: a finite number of seconds")
        if isinstance(seq, bool) or not isinstance(seq, (int, np.integer)) or seq < 0:
            raise ParameterError(f"actuator seq {seq!r}: allowed: an int, 0 or above")
        if self._seq is not None and seq <= self._seq:
            raise ParameterError(f"actuator seq {seq}: allowed: above the last one, {self._seq}")
        self._seq, self._t = int(seq), float(t_s)
        try:
            self.transmit(self._t, self._seq, currents, False)
        except Exception as e:  # a plugin's own error too: no currents after it but the zero
            self._failure = str(e) if isinstance(e, DeviceLostError) else (
                f"{self.describe()}: {type(e).__name__}: {e}")
            raise
        self.sent += 1

    def _checked(self, currents_A: Any) -> np.ndarray:
        try:
            currents = np.array(currents_A, dtype=np.float64, ndmin=1)
        except (TypeError, ValueError):
            currents = np.array([np.nan])
        n = len(self.coils)
        if currents.shape != (n,) or not np.isfinite(currents).all():
            shown = np.array2string(np.asarray(currents).ravel()[:8], separator=",")
            raise ParameterError(f"actuator currents {shown} (shape {currents.shape}): "
                                 f"allowed: {n} finite numbers in A, one per coil")
        return currents

    def close(self) -> None:
        """Send zero currents as the last line (seq: one above the last sent, t: the last
        sent), then release the connection; idempotent. Raises DeviceLostError when the zero
        could not be sent or was not acknowledged (``zeroed`` stays False)."""
        if self._closed:
            return
        self._closed = True
        seq = 0 if self._seq is None else self._seq + 1
        try:
            with signals.deferred():  # a signal does not cut the zero in two; it is raised after it
                try:
                    self.transmit(self._t, seq, np.zeros(len(self.coils)), True)
                    self.sent += 1
                    self.zeroed = True
                except DeviceLostError:
                    raise
                except Exception as e:  # a plugin's bug: still the one error of a lost zero
                    raise DeviceLostError(f"{self.describe()}: the zero currents could not be "
                                          f"sent: {type(e).__name__}: {e}") from e
                finally:
                    self.release()
        finally:
            self._restore_signals()

    # -- the context manager ------------------------------------------------------------------

    def __enter__(self) -> Actuator:
        self._catch_signals()
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        try:
            self.close()
        except DeviceLostError:
            if exc is None:
                raise  # nothing else went wrong: the zero that did not go out is the news
            # else the exception that stopped the caller is the one to report

    def _catch_signals(self) -> None:
        if self._signals is not None or threading.current_thread() is not threading.main_thread():
            return
        fatal = tuple(s for s in (getattr(signal, n, None) for n in ("SIGTERM", "SIGHUP"))
                      if s is not None and signal.getsignal(s) is signal.SIG_DFL)
        if fatal:
            stack = contextlib.ExitStack()
            stack.enter_context(signals.terminate_on_signals(fatal))
            self._signals = stack

    def _restore_signals(self) -> None:
        stack, self._signals = self._signals, None
        if stack is not None:
            stack.close()
