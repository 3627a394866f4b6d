"""A live steering session: choose the input, open it, the log and the view, run the trials.

Everything is opened in one ``ExitStack`` inside ``terminate_on_signals``: whichever way the
session ends (q, the last trial, Ctrl-C, SIGTERM, SIGHUP, an error), the view gives the terminal
back, the keyboard restores its mode and the log closes cleanly with the reason.
"""

from __future__ import annotations

import contextlib
import sys
import time
from collections.abc import Callable

from swarmcli.device.chooser import choose_input, make_input
from swarmcli.session.realtime import LiveSession, SessionResult
from swarmcli.session.settings import TrialSettings
from swarmcli.session.warm import KernelWarmup


def run_live(settings: TrialSettings, *, trials: int | None, log=None, use_cache: bool = True,
             console=None, stdin_is_terminal: bool | None = None,
             progress: Callable[[str], None] | None = None,
             warn: Callable[[str], None] | None = None,
             say: Callable[[str], None] = lambda s: print(s, file=sys.stderr),
             clock: Callable[[], float] = time.perf_counter,
             sleep: Callable[[float], None] = time.sleep, haptics=None,
             find_falcons: Callable[[], list] | None = None,
             step_hook: Callable | None = None, camera=None,
             assimilate_s: float | None = None) -> SessionResult:
    """One live session; returns the outcomes of its trials. ``haptics``: the Falcon's
    ``HapticSettings`` (force model, limit, firmware, which device); ``step_hook(sim)``:
    called after every major step (the currents out to a rig: session.actuation);
    ``camera``: an open ``session.camera.CameraFeed`` beside the trials, logged and drawn,
    re-seeding the chains every ``assimilate_s`` seconds of trial time."""
    from dataclasses import replace

    from swarmcli.session.setup import check_trial, prepare_flow
    from swarmcli.signals import terminate_on_signals
    from swarmcli.view.terminal import LiveView

    if stdin_is_terminal is None:
        stdin_is_terminal = sys.stdin.isatty()
    given = settings.input if "input" in settings.given else None
    spec, why = choose_input(given, stdin_is_terminal, find_falcons)
    settings = replace(settings, input=spec)
    guide = spec in ("falcon", "mock") and haptics is not None and haptics.mode == "guide"
    checked = check_trial(settings)  # a bad network, goal, start or grid: before the compile
    kernels = KernelWarmup(settings, guide=guide)  # compiles while the rest is set up
    source = make_input(spec, settings.params.gradient_limit_T_per_m, haptics,
                        keys_on_terminal=stdin_is_terminal)
    if trials is None:  # interactive: until the operator quits (the mock: one trial)
        trials = source.default_trials
    say(f"swarm: input {spec} ({why})")
    source.preflight(find_falcons)  # a Falcon that is not there fails before the flow field
    raster, flow, params = prepare_flow(settings, use_cache, progress, warn, checked=checked)
    with terminate_on_signals(), contextlib.ExitStack() as stack:
        stack.enter_context(source)  # a device that cannot be opened leaves no log
        line = source.describe()
        if line:
            say(f"swarm: {line}")
        writer = first = None
        if log is not None:
            from swarmcli.session.camera import open_camera_log
            from swarmcli.session.setup import open_log, trial_simulation

            # trial 1's Simulation describes the session (network, flow, parameters, start);
            # the session then runs it: its start positions and tables are built once
            first = trial_simulation(settings, raster, flow, params)
            writer = stack.enter_context(
                open_log(first, settings, source, log, "live") if camera is None else
                open_camera_log(first, settings, source, log, "live", camera, assimilate_s))
            say(f"swarm: logging to {writer.path}")
        view = stack.enter_context(LiveView(console))
        link = None
        if camera is not None:
            from swarmcli.session.camera import CameraLink

            link = CameraLink(camera, writer, assimilate_s)
        session = LiveSession(settings, source, raster=raster, flow=flow, params=params,
                              trials=trials, writer=writer, view=view,
                              clock=clock, sleep=sleep, kernels=kernels, first=first,
                              step_hook=step_hook, camera=link)
        result = session.run()
    return result


def summary_lines(result: SessionResult) -> list[str]:
    """What the session did, for the terminal after the view has closed."""
    st = result.stats
    lines = [f"{len(result.outcomes)} trial{'s' * (len(result.outcomes) != 1)}, {st.ticks} "
             f"major steps, {st.overruns} overruns, jitter p99 {st.jitter_ms:.2f} ms"]
    if result.camera is not None:
        c = result.camera
        lines.append(f"  camera {c['source']}: {c['frames_received']} frames at "
                     f"{c['fps']:.1f} fps, {c['frames_dropped']} dropped, "
                     f"{c['assimilations']} assimilations")
    for k, o in enumerate(result.outcomes, start=1):
        others = ", ".join(f"{n} {c}" for n, c in o.outlets.items() if n != o.goal)
        lines.append(f"  trial {k}: {o.success_percent:.1f}% through {o.goal} in "
                     f"{o.duration_s:.2f} s ({others}; inlet {o.inlet}, inside {o.in_network})")
    return lines
