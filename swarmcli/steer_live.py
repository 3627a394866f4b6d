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

LIVE_KINDS = "keyboard, none, constant:GX,GY (mT/m), script:FILE, autopilot[:NAME]"


def choose_input(settings: TrialSettings, stdin_is_terminal: bool) -> tuple[str, str]:
    """The input spec to use and why: --input if given, else the keyboard on a terminal."""
    if "input" in settings.given:
        return settings.input, "as asked"
    if stdin_is_terminal:
        return "keyboard", "no --input given and no Falcon support yet; stdin is a terminal"
    return "none", "no --input given and stdin is not a terminal"


def make_input(spec: str, limit_T_per_m: float):
    """An input object: the keyboard (interactive) or one of the scripted inputs."""
    if spec == "keyboard":
        from swarmcli.device.keyboard import KeyboardInput

        return KeyboardInput(limit_T_per_m), True
    if spec.partition(":")[0] == "keyboard":
        raise InputSpecError(f"--input {spec!r}: keyboard takes no argument; allowed: "
                             f"{LIVE_KINDS}")
    from swarmcli.device.scripted import parse_input

    return parse_input(spec, allowed=LIVE_KINDS, limit_T_per_m=limit_T_per_m), False


def run_live(settings: TrialSettings, *, trials: int | None, log=None, use_cache: bool = True,
             console=None, stdin_is_terminal: bool | None = None,
             progress: Callable[[str], None] | None = None,
             warn: Callable[[str], None] | None = None,
             say: Callable[[str], None] = lambda s: print(s, file=sys.stderr),
             clock: Callable[[], float] = time.perf_counter,
             sleep: Callable[[float], None] = time.sleep) -> SessionResult:
    """One live session; returns the outcomes of its trials."""
    from dataclasses import replace

    from swarmcli.headless import prepare_flow
    from swarmcli.replay.signals import terminate_on_signals
    from swarmcli.view import LiveView

    if stdin_is_terminal is None:
        stdin_is_terminal = sys.stdin.isatty()
    spec, why = choose_input(settings, stdin_is_terminal)
    settings = replace(settings, input=spec)
    source, interactive = make_input(spec, settings.params.gradient_limit_T_per_m)
    if trials is None and not interactive:
        trials = 1
    say(f"swarm: input {spec} ({why})")
    raster, flow, params = prepare_flow(settings, use_cache, progress, warn, check_start=True)
    with terminate_on_signals(), contextlib.ExitStack() as stack:
        writer = None
        if log is not None:
            from swarmcli.core.engine import Simulation
            from swarmcli.headless import open_log

            # a trial's Simulation describes the session (network, flow, parameters, start)
            probe = Simulation(params, raster, flow, start=settings.start, goal=settings.goal)
            writer = stack.enter_context(open_log(probe, settings, source, log, "live"))
            say(f"swarm: logging to {writer.path}")
        if hasattr(source, "__enter__"):
            stack.enter_context(source)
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
