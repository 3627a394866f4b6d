"""What an input is: the protocols the loops call, a base class with no-op defaults, the chooser.

A headless trial (and a sweep) needs a ``GradientSource``: ``gradient_at(t_s)``, the gradient
(gx, gy) in T/m at simulated trial time t, and ``observe(sim)``, called before each major step
so that an input that plays the operator (an autopilot, the Falcon's guide force) sees the
particles. The live loop needs a ``LiveInput``, which adds what an operator's device has: a
context (opened before the session's log, closed after it), a check before anything is set up
(``preflight``), one line about itself (``describe``), ``poll`` once per major step (the
gradient and the operator's commands), the raw device reading for the log (``raw_input``) and
the texts and defaults of the view (``keys_help``, ``start_hint``, ``default_trials``). An
``interactive`` input waits for the operator to start each trial; the others run their trials
back to back. The loops call every member unconditionally, so a new input (a gamepad, a
network socket) is one class: subclass ``Input`` and override what differs.

``chooser`` picks and builds the input of an ``--input`` spec.
"""

from __future__ import annotations

import contextlib
from collections.abc import Callable
from typing import Any, NamedTuple, Protocol, runtime_checkable

Gradient = tuple[float, float]  # (gx, gy), T/m

class RawInput(NamedTuple):
    """What a device reported for one frame: position (m), button bits, force sent (N)."""

    position_m: tuple[float, float, float]
    buttons: int = 0
    force_N: tuple[float, float, float] = (0.0, 0.0, 0.0)


@runtime_checkable
class GradientSource(Protocol):
    """What a headless trial, a sweep and ``replay --verify`` ask of an input."""

    kind: str  # stored in the log as input_kind: none, constant, script, autopilot, ...

    def gradient_at(self, t_s: float) -> Gradient:
        """The commanded gradient (T/m) at simulated trial time ``t_s``."""
        ...

    def observe(self, sim: Any) -> None:
        """See the running trial's ``engine.Simulation`` before its next major step."""
        ...


@runtime_checkable
class LiveInput(GradientSource, Protocol):
    """What the live loop asks of an input besides a headless trial's needs."""

    interactive: bool  # True: trials start on the operator's command; False: back to back
    default_trials: int | None  # trials of a session without --trials (None: until quit)
    start_hint: str  # the view's message before the first trial (interactive inputs)
    keys_help: str  # the view's key line ("" for inputs that take no keys)

    def preflight(self, find: Callable[[], list] | None = None) -> None:
        """Raise before anything is set up if the input cannot work (a missing device)."""
        ...

    def __enter__(self) -> Any: ...

    def __exit__(self, *exc: object) -> None: ...

    def describe(self) -> str:
        """One line for the operator once the input is open ("" for nothing to say)."""
        ...

    def poll(self, trial_t_s: float) -> tuple[Gradient, list[str]]:
        """Once per major step: the gradient (T/m) and the commands since the last poll
        (toggle, reset, pause, marker, quit). ``trial_t_s`` is the running trial's time; an
        interactive input keeps its own clock (held keys, the grip)."""
        ...

    def raw_input(self) -> RawInput | None:
        """The device's reading for this frame's log entry (None: no device)."""
        ...


class Input:
    """An input with every member of ``LiveInput``: no device, no keys, trials back to back.

    Subclasses override ``gradient_at`` (or, for an interactive device, ``poll``) and what
    else differs; the defaults do nothing.
    """

    kind = "input"
    interactive = False
    default_trials: int | None = 1
    start_hint = "press space to start trial 1"
    keys_help = ""

    @property
    def peak_T_per_m(self) -> float:
        """The largest gradient this input may command (T/m), for the clipping warning."""
        return 0.0

    def gradient_at(self, t_s: float) -> Gradient:
        raise NotImplementedError(f"{type(self).__name__} gives no gradient_at(t); an "
                                  "interactive input is polled instead")

    def observe(self, sim: Any) -> None:
        return None

    def preflight(self, find: Callable[[], list] | None = None) -> None:
        return None

    def __enter__(self) -> Input:
        return self

    def __exit__(self, *exc: object) -> None:
        return None

    def describe(self) -> str:
        return ""

    def poll(self, trial_t_s: float) -> tuple[Gradient, list[str]]:
        return self.gradient_at(trial_t_s), []

    def raw_input(self) -> RawInput | None:
        return None


class WithKeyCommands(Input):
    """A Falcon on a terminal: the keyboard's commands (space, r, p, m, q) join the grip
    buttons'; its steering keys are ignored, the grip steers. Everything else is the device's."""

    interactive = True
    keys_help = ("grip centre: start/stop  plus: mark  minus: pause | space start/stop  r new  "
                 "p pause  q quit")
    start_hint = "press the grip's centre button or space to start trial 1"

    def __init__(self, device: Input, keyboard: Input):
        self.device, self.keyboard = device, keyboard
        self.kind = device.kind
        self.default_trials = device.default_trials
        self._stack: contextlib.ExitStack | None = None

    @property
    def peak_T_per_m(self) -> float:
        return self.device.peak_T_per_m

    def __enter__(self) -> WithKeyCommands:
        with contextlib.ExitStack() as stack:
            stack.enter_context(self.device)
            stack.enter_context(self.keyboard)
            self._stack = stack.pop_all()
        return self

    def __exit__(self, *exc: object) -> None:
        stack, self._stack = self._stack, None
        if stack is not None:
            stack.close()

    def preflight(self, find: Callable[[], list] | None = None) -> None:
        self.device.preflight(find)

    def describe(self) -> str:
        return self.device.describe()

    def observe(self, sim: Any) -> None:
        self.device.observe(sim)

    def poll(self, trial_t_s: float) -> tuple[Gradient, list[str]]:
        gradient, commands = self.device.poll(trial_t_s)
        _, keys = self.keyboard.poll(trial_t_s)
        return gradient, commands + keys

    def raw_input(self) -> RawInput | None:
        return self.device.raw_input()
