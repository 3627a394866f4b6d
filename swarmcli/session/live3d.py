"""Live steering in a 3-D network (issue 33 items 4 and 5): the three-plane view in real time.

``swarm steer --network tree5-3d`` without ``--headless`` runs here: one major step every
major period of wall time (absolute deadlines; a late step is an overrun, counted and logged,
never caught up), the input polled once per step, and the frame drawn by ``view.planes`` (top,
front and, with room, side projections and a depth gauge) on the terminal's alternate screen.
A Falcon (``device.falcon3d``: x, y, z of the grip to GX, GY, GZ) runs trials until Ctrl-C,
its buttons pausing and marking as in 2-D. The keyboard (``device.keyboard`` with
``dims=3``: arrows/WASD in the x-y plane, PgUp/e and PgDn/c for the vertical gradient, +/-
the size) runs trials until q: space starts and stops a trial, p pauses, r starts a new one. A
constant, a script or the autopilot runs its trials back to back (``--trials``, default 1).
Every frame goes to the session's version-4 log, as headless.
"""

from __future__ import annotations

import contextlib
import shutil
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any, TextIO

from swarmcli.core.engine.simulation import Outcome
from swarmcli.replay.recording import NoLog
from swarmcli.session.settings import TrialSettings
from swarmcli.session.tubes3d import (
    MT,
    TubeRecording,
    _Pace,
    gradient_3d,
    open_tube_log,
    parse_input_3d,
    tube_trial,
)

ENTER, LEAVE = "\x1b[?1049h\x1b[?25l", "\x1b[?25h\x1b[?1049l"  # alternate screen, cursor
HOME, CLEAR_EOL = "\x1b[H", "\x1b[K"


@dataclass
class LiveResult3D:
    outcomes: list[Outcome] = field(default_factory=list)
    ticks: int = 0
    overruns: int = 0
    log_path: Any = None


def live_input(settings: TrialSettings, haptics=None):
    """The keyboard (the default on a terminal), a Falcon (``falcon``, ``mock``: its three
    axes, ``device.falcon3d``; ``haptics``: steer's HapticSettings) or a non-interactive
    input."""
    limit = settings.params.gradient_limit_T_per_m
    if settings.input in ("falcon", "mock"):
        from swarmcli.device.falcon.input import HapticSettings
        from swarmcli.device.falcon3d import FalconInput3D, MockFalconInput3D

        kind = FalconInput3D if settings.input == "falcon" else MockFalconInput3D
        return kind(limit, haptics or HapticSettings())
    if settings.input == "keyboard" or ("input" not in settings.given and sys.stdin.isatty()):
        from swarmcli.device.keyboard import KeyboardInput

        return KeyboardInput(limit, dims=3)
    return parse_input_3d(settings.input, limit)


def run_live_3d(settings: TrialSettings, network, trials: int | None, request, *,
                out: TextIO | None = None, size: tuple[int, int] | None = None,
                clock: Callable[[], float] = time.monotonic,
                sleep: Callable[[float], None] = time.sleep, source=None) -> LiveResult3D:
    """Trials in the three-plane view until the input's trials are done or q is pressed."""
    out = out or sys.stdout
    source = source if source is not None else live_input(settings)
    total = trials if trials is not None else getattr(source, "default_trials", 1)
    result = LiveResult3D()
    with contextlib.ExitStack() as stack:
        stack.enter_context(source)
        first = tube_trial(settings, network, 1)
        writer = None
        if request is not None:
            writer = stack.enter_context(open_tube_log(first, settings, source, request, "live"))
            result.log_path = writer.path
        log = NoLog() if writer is None else TubeRecording(writer)
        view = None  # drawn on a terminal (or at a given size): not into a pipe
        if size is not None or out.isatty():
            out.write(ENTER)
            out.flush()
            stack.callback(lambda: (out.write(LEAVE), out.flush()))
            view = _View(network, settings, out, size)
        number = 0
        quit_ = False
        while not quit_ and (total is None or number < total):
            number += 1
            trial = first if number == 1 else tube_trial(settings, network, number)
            quit_ = _run_trial(trial, number, source, log, view, result, clock, sleep)
            result.outcomes.append(trial.outcome())
    return result


def _run_trial(trial, number: int, source, log, view, result: LiveResult3D, clock,
               sleep) -> bool:
    """One trial in real time; True: the operator quit."""
    t0 = log.next_trial_start_s
    log.start_trial(number, trial, t0, f"trial {number}: {trial.params.particles} particles, "
                    f"input {log.input_spec}")
    pace = _Pace(trial.params.major_period_s, log, clock, sleep)
    paused, quit_, why = False, False, "time limit reached"
    # an interactive input (keyboard, Falcon) starts each trial on its command, as in 2-D
    waiting = bool(getattr(source, "interactive", False))
    g = (0.0, 0.0, 0.0)
    while not trial.finished:
        source.observe(trial)
        raw, commands = source.poll(trial.time_s)
        g = gradient_3d(raw)
        stop = False
        for c in commands:
            if c == "quit":
                quit_ = True
            elif c == "toggle" and waiting:
                waiting = False
            elif c == "toggle":
                stop, why = True, "stopped by the operator"
            elif c == "pause" and not waiting:
                paused = not paused
                log.event(t0 + trial.time_s, "pause" if paused else "resume")
            elif c == "reset":
                stop, why = True, "reset by the operator"
            elif c == "marker":
                log.event(t0 + trial.time_s, "marker")
        if quit_ or stop:
            break
        if not (paused or waiting):
            trial.major_step(g)
            log.frame_of(trial, t0, tuple(v / MT for v in g), source.raw_input())
        if view is not None:
            state = (getattr(source, "start_hint", "") if waiting else
                     "PAUSED" if paused else "")
            view.draw(trial, number, g, state, getattr(source, "keys_help", ""))
        result.ticks += 1
        pace(t0 + trial.time_s)  # absolute deadlines; an overrun counted and logged
    result.overruns += pace.overruns
    if quit_:
        why = "quit by the operator"
    elif trial.active == 0:
        why = "no particle left in the network"
    log.end_trial(t0 + trial.time_s, why)
    return quit_


class _View:
    """The three-plane view on the terminal, redrawn in place each major step."""

    def __init__(self, network, settings: TrialSettings, out: TextIO,
                 size: tuple[int, int] | None):
        from swarmcli.view import planes

        self.planes, self.network, self.out = planes, network, out
        self.limit = settings.params.gradient_limit_T_per_m
        self.size = size
        self._statics: Any = None
        self._for: tuple[int, int] | None = None

    def draw(self, trial, number: int, g, state: str, keys: str) -> None:
        cols, rows = self.size or shutil.get_terminal_size((80, 24))
        if self._for != (cols, rows):
            self._statics = self.planes.PlaneStatics(self.network,
                                                     self.planes.layout(cols, rows))
            self._for = (cols, rows)
            self.out.write("\x1b[2J")
        o = trial.outcome()
        head = [f"{self.network.name} trial {number}  t {trial.time_s:6.2f} s  goal {trial.goal}"
                f" {o.outlets[trial.goal]}  inside {o.in_network}"
                f"{'  ' + state if state else ''}",
                f"g ({g[0] / MT:+.0f}, {g[1] / MT:+.0f}, {g[2] / MT:+.0f}) mT/m  {keys}"]
        lines = self.planes.render(self._statics, trial.positions, trial.status, g,
                                   self.limit, head, cols)
        self.out.write(HOME + (CLEAR_EOL + "\n").join(lines) + CLEAR_EOL)
        self.out.flush()
