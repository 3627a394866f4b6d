"""``swarm steer`` live: choose the input, open the log, the keyboard and the view, run trials.

Everything is opened in one ``ExitStack`` inside ``terminate_on_signals``: whichever way the
session ends (q, the last trial, Ctrl-C, SIGTERM, SIGHUP, an error), the view gives the terminal
back, the keyboard restores its mode and the log closes cleanly with the reason.
"""

from __future__ import annotations

import contextlib
import sys
import time
from collections.abc import Callable

from swarmcli.errors import InputSpecError
from swarmcli.live import LiveSession, SessionResult
from swarmcli.settings import TrialSettings

LIVE_KINDS = ("falcon, mock, keyboard, none, constant:GX,GY (mT/m), script:FILE, "
              "autopilot[:NAME]")


def _falcons_found(find: Callable[[], list] | None) -> tuple[int, str]:
    """How many Falcons are connected, and what happened when none is: (count, reason)."""
    from swarmcli.errors import SwarmError

    if find is None:
        from swarmcli.device.falcon.transport import find_falcons as find
    try:
        found = len(find())
    except SwarmError as e:  # no libusb, a bad SWARM_USB_BACKEND: no Falcon, and why
        return 0, f"no Falcon ({str(e).partition(';')[0]})"
    return found, "no Falcon found"


def choose_input(settings: TrialSettings, stdin_is_terminal: bool,
                 find: Callable[[], list] | None = None) -> tuple[str, str]:
    """The input spec to use and why: --input if given, else a Falcon if one is connected,
    else the keyboard on a terminal, else none. ``find`` lists the Falcons (for tests)."""
    if "input" in settings.given:
        return settings.input, "as asked"
    count, none_why = _falcons_found(find)
    if count:
        return "falcon", (f"no --input given; {count} Falcon{'s' * (count > 1)} connected"
                          f"{', using the first' if count > 1 else ''}")
    if stdin_is_terminal:
        return "keyboard", f"no --input given, {none_why}; stdin is a terminal"
    return "none", f"no --input given, {none_why}; stdin is not a terminal"


def make_input(spec: str, limit_T_per_m: float, haptics=None):
    """An input object and whether it is interactive: a Falcon (real or the mock), the
    keyboard, or one of the scripted inputs. ``haptics``: ``falcon.input.HapticSettings``."""
    kind, sep, _ = spec.partition(":")
    if kind in ("falcon", "mock"):
        if sep:
            raise InputSpecError(f"--input {spec!r}: {kind} takes no argument (choose the "
                                 f"device with --falcon); allowed: {LIVE_KINDS}")
        from swarmcli.device.falcon.input import FalconInput, HapticSettings, MockFalconInput

        haptics = haptics or HapticSettings()
        if kind == "mock":
            return MockFalconInput(limit_T_per_m, haptics), True
        return FalconInput(limit_T_per_m, haptics), True
    if spec == "keyboard":
        from swarmcli.device.keyboard import KeyboardInput

        return KeyboardInput(limit_T_per_m), True
    if kind == "keyboard":
        raise InputSpecError(f"--input {spec!r}: keyboard takes no argument; allowed: "
                             f"{LIVE_KINDS}")
    from swarmcli.device.scripted import parse_input

    return parse_input(spec, allowed=LIVE_KINDS, limit_T_per_m=limit_T_per_m), False


class WithKeyCommands:
    """A Falcon on a terminal: the keyboard's commands (space, r, p, m, q) join the grip
    buttons'; its steering keys are ignored, the grip steers. Everything else is the device's."""

    def __init__(self, device, keyboard):
        self.device, self.keyboard = device, keyboard
        self.keys_help = ("grip centre: start/stop  plus: mark  minus: pause | space start/"
                          "stop  r new  p pause  q quit")
        self.start_hint = "press the grip's centre button or space to start trial 1"

    def __getattr__(self, name: str):  # kind, raw_input, observe, describe, preflight, ...
        return getattr(self.device, name)

    def __enter__(self) -> WithKeyCommands:
        with contextlib.ExitStack() as stack:
            stack.enter_context(self.device)
            stack.enter_context(self.keyboard)
            self._stack = stack.pop_all()
        return self

    def __exit__(self, *exc: object) -> None:
        self._stack.close()

    def poll(self) -> tuple[tuple[float, float], list[str]]:
        gradient, commands = self.device.poll()
        _, keys = self.keyboard.poll()
        return gradient, commands + keys


def run_live(settings: TrialSettings, *, trials: int | None, log=None, use_cache: bool = True,
             console=None, stdin_is_terminal: bool | None = None,
             progress: Callable[[str], None] | None = None,
             warn: Callable[[str], None] | None = None,
             say: Callable[[str], None] = lambda s: print(s, file=sys.stderr),
             clock: Callable[[], float] = time.perf_counter,
             sleep: Callable[[float], None] = time.sleep, haptics=None,
             find_falcons: Callable[[], list] | None = None) -> SessionResult:
    """One live session; returns the outcomes of its trials. ``haptics``: the Falcon's
    ``HapticSettings`` (force model, limit, firmware, which device)."""
    from dataclasses import replace

    from swarmcli.headless import prepare_flow
    from swarmcli.replay.signals import terminate_on_signals
    from swarmcli.view import LiveView

    if stdin_is_terminal is None:
        stdin_is_terminal = sys.stdin.isatty()
    spec, why = choose_input(settings, stdin_is_terminal, find_falcons)
    settings = replace(settings, input=spec)
    source, interactive = make_input(spec, settings.params.gradient_limit_T_per_m, haptics)
    if stdin_is_terminal and getattr(source, "kind", "") in ("falcon", "mock"):
        from swarmcli.device.keyboard import KeyboardInput

        source = WithKeyCommands(source, KeyboardInput(settings.params.gradient_limit_T_per_m))
    if trials is None:  # interactive: until the operator quits (the mock: one trial)
        trials = getattr(source, "default_trials", None) if interactive else 1
    say(f"swarm: input {spec} ({why})")
    if hasattr(source, "preflight"):  # a Falcon that is not there fails before the flow field
        source.preflight(find_falcons)
    raster, flow, params = prepare_flow(settings, use_cache, progress, warn, check_start=True)
    with terminate_on_signals(), contextlib.ExitStack() as stack:
        if hasattr(source, "__enter__"):  # a device that cannot be opened leaves no log
            stack.enter_context(source)
            if hasattr(source, "describe"):
                say(f"swarm: {source.describe()}")
        writer = None
        if log is not None:
            from swarmcli.core.engine import Simulation
            from swarmcli.headless import open_log

            # a trial's Simulation describes the session (network, flow, parameters, start)
            probe = Simulation(params, raster, flow, start=settings.start, goal=settings.goal)
            writer = stack.enter_context(open_log(probe, settings, source, log, "live"))
            say(f"swarm: logging to {writer.path}")
        view = stack.enter_context(LiveView(console))
        session = LiveSession(settings, source, raster=raster, flow=flow, params=params,
                              trials=trials, interactive=interactive, writer=writer, view=view,
                              clock=clock, sleep=sleep)
        result = session.run()
    return result


def summary_lines(result: SessionResult) -> list[str]:
    """What the session did, for the terminal after the view has closed."""
    st = result.stats
    lines = [f"{len(result.outcomes)} trial{'s' * (len(result.outcomes) != 1)}, {st.ticks} "
             f"major steps, {st.overruns} overruns, jitter p99 {st.jitter_ms:.2f} ms"]
    for k, o in enumerate(result.outcomes, start=1):
        others = ", ".join(f"{n} {c}" for n, c in o.outlets.items() if n != o.goal)
        lines.append(f"  trial {k}: {o.success_percent:.1f}% through {o.goal} in "
                     f"{o.duration_s:.2f} s ({others}; inlet {o.inlet}, inside {o.in_network})")
    return lines
