"""``swarm replay``: play a session log back in the steer view, or re-run it (``--verify``).

On a terminal the player (``replay/player.py``) shows each frame in the same view as ``swarm
steer``, paced by the recorded times (a 3-D session's log, version 4: the three-plane view,
``cli/replay_tubes.py``); when stdout is not a terminal the events and the summary are
printed as plain text. ``--verify`` re-runs the simulation from the log
(``session/verify.py``; 3-D: ``session/verify3d.py``, a CFD table's session too: the table
found where the log says or given with ``--flow-field``, checked by its SHA-256) and exits 1
when the recording is not reproduced exactly.
"""

from __future__ import annotations

import json
import math
import sys
from pathlib import Path
from typing import Annotated

import typer

from swarmcli.cli.options import NO_CACHE_OPTION, reports_errors, solve_progress, warn
from swarmcli.errors import EXIT_FAILURE, ParameterError

PLAY = "Playback"
VERIFY = "Verify"
LOG_ARG = typer.Argument(help="session log (HDF5, schemas/log-v1.md; a 3-D session's: "
                         "log-v4.md) or experiment log (swarm track, schemas/log-v2.md)",
                         show_default=False)


@reports_errors
def replay(
    log: Annotated[Path, LOG_ARG],
    speed: Annotated[float, typer.Option(
        "--speed", help="playback speed, x real time (+/- or up/down double and halve it "
        "while playing)", rich_help_panel=PLAY)] = 1.0,
    start_at: Annotated[float | None, typer.Option(
        "--start-at", help="start at this session time, s (the frame in force then)",
        rich_help_panel=PLAY, show_default=False)] = None,
    until: Annotated[float | None, typer.Option(
        "--until", help="stop at this session time, s", rich_help_panel=PLAY,
        show_default=False)] = None,
    loop: Annotated[bool, typer.Option(
        "--loop", help="Play the window again and again (until q).", rich_help_panel=PLAY)
    ] = False,
    start_paused: Annotated[bool, typer.Option(
        "--start-paused", help="Show the first frame and wait for space.",
        rich_help_panel=PLAY)] = False,
    follow: Annotated[bool, typer.Option(
        "--follow", help="At the end of a log that is still being recorded, wait for its new "
        "frames and play them (until its writer closes it).", rich_help_panel=PLAY)] = False,
    verify: Annotated[bool, typer.Option(
        "--verify", help="Re-run the simulation from the log's parameters, seed, flow field "
        "and inputs and compare every frame; exit 1 unless the largest position difference "
        "is 0.", rich_help_panel=VERIFY)] = False,
    flow_field: Annotated[Path | None, typer.Option(
        "--flow-field", help="--verify: the flow-field file the session used, when it is not "
        "in the flow cache and cannot be solved again (an imported field); a 3-D session's "
        "CFD table when it is no longer where the log says (its SHA-256 must be the log's)",
        rich_help_panel=VERIFY, show_default=False)] = None,
    no_cache: Annotated[bool, NO_CACHE_OPTION] = False,
    as_json: Annotated[bool, typer.Option(
        "--json", help="Print one JSON object (the events and summary, or the verify "
        "result) instead of text.")] = False,
) -> None:
    """Play a session log back in the view of swarm steer, paced by its recorded times.

    Keys: space pause, . one frame (paused), left/right seek 1 s, +/- speed, [ ] previous/next
    event or trial, r from the start, q quit. When stdout is not a terminal, print the log's
    events and summary. --verify re-runs the session and compares it with the recording.
    An experiment log (swarm track) plays its video's track: the mask, the spread ellipse,
    the centroid and its track.
    """
    from swarmcli.replay.experiment import is_experiment

    if is_experiment(log):
        session_only = [name for name, on in (("--verify", verify), ("--follow", follow),
                                              ("--flow-field", flow_field is not None),
                                              ("--no-cache", no_cache)) if on]
        if session_only:
            raise ParameterError(f"{', '.join(session_only)}: for session logs; {log} is an "
                                 "experiment log (a tracked video, written whole: nothing to "
                                 "re-run or follow)")
        _check_options(speed, start_at, until)
        from swarmcli.cli.replay_experiment import replay_experiment

        replay_experiment(log, speed=speed, start_at=start_at, until=until, loop=loop,
                          start_paused=start_paused, as_json=as_json)
        return
    if verify:
        given = [name for name, on in (("--speed", speed != 1.0), ("--start-at", start_at),
                                       ("--until", until), ("--loop", loop),
                                       ("--start-paused", start_paused), ("--follow", follow))
                 if on is not None and on is not False]
        if given:
            raise ParameterError(f"--verify re-runs the whole log; it takes no playback options "
                                 f"(got {', '.join(given)})")
        _verify(log, flow_field, not no_cache, as_json)
        return
    if flow_field is not None:
        raise ParameterError("--flow-field is for --verify")
    _check_options(speed, start_at, until)
    from swarmcli.replay.reader import LogReader

    with LogReader(log) as reader:
        from swarmcli.view.terminal import console as make_console

        console = make_console()
        if reader.frames and start_at is not None and start_at > reader.times[-1] and not follow:
            raise ParameterError(f"--start-at {start_at:g} s is after the log's last frame "
                                 f"({reader.times[-1]:g} s); allowed: 0 to "
                                 f"{reader.times[-1]:g} s")
        if not console.is_terminal:
            typer.echo(json.dumps(plain_json(reader, start_at, until), allow_nan=False)
                       if as_json else plain_text(reader, start_at, until))
            return
        result = play(reader, console, speed=speed, start_at=start_at, until=until, loop=loop,
                      start_paused=start_paused, follow=follow)
    typer.echo(f"swarm: replay of {log} {'quit' if result.quit else 'ended'} at frame "
               f"{result.last_index}", err=True)


def _check_options(speed: float, start_at: float | None, until: float | None) -> None:
    from swarmcli.replay.player import SPEED_MAX, SPEED_MIN

    if not (math.isfinite(speed) and SPEED_MIN <= speed <= SPEED_MAX):
        raise ParameterError(f"--speed {speed:g}; allowed: a number > 0, from {SPEED_MIN:g} "
                             f"to {SPEED_MAX:g} (x real time; 1 = real time)")
    for name, v in (("--start-at", start_at), ("--until", until)):
        if v is not None and not (math.isfinite(v) and v >= 0):
            raise ParameterError(f"{name} {v:g}; allowed: a session time >= 0 s")
    if start_at is not None and until is not None and until < start_at:
        raise ParameterError(f"--until {until:g} s is before --start-at {start_at:g} s; "
                             "allowed: --until >= --start-at")


def _verify(log: Path, flow_field: Path | None, use_cache: bool, as_json: bool) -> None:
    from swarmcli.experiment.seed import from_label
    from swarmcli.session.verify import verify_log

    result = verify_log(log, flow_field=flow_field, use_cache=use_cache,
                        progress=solve_progress(), warn=warn, seeded_start=from_label)
    typer.echo(json.dumps(result.to_dict(), allow_nan=False) if as_json else result.text())
    if not result.ok:
        raise typer.Exit(EXIT_FAILURE)


# -- plain text: events and summary ---------------------------------------------------------

def _events_in(reader, start_at: float | None, until: float | None):
    lo = -math.inf if start_at is None else start_at - 1e-9
    hi = math.inf if until is None else until + 1e-9
    return [e for e in reader.events() if lo <= e.time_s <= hi]


def plain_json(reader, start_at: float | None = None, until: float | None = None) -> dict:
    events = [{"time_s": e.time_s, "kind": e.kind, "text": e.text}
              for e in _events_in(reader, start_at, until)]
    return {"log": str(reader.path), "frames": reader.frames, "events": events,
            "summary": reader.summary}


def plain_text(reader, start_at: float | None = None, until: float | None = None) -> str:
    """The log's events (in the window) and its summary, trial by trial: no escape codes."""
    from swarmcli.view.terminal import _clean

    a, s = reader.attrs, reader.summary
    lines = [f"{_clean(reader.path)}: {_clean(a['network_name'])}, {reader.particles} chains, "
             f"goal {_clean(reader.goal)}, input {_clean(a['input'])}; {reader.frames} frames, "
             f"{reader.duration_s:.2f} s, {reader.state}"]
    events = _events_in(reader, start_at, until)
    lines.append(f"events ({len(events)}):")
    lines += [f"  {e.time_s:8.2f} s  {_clean(e.kind):<12} {_clean(e.text)}" for e in events]
    lines.append("summary:")
    for t in s.get("trials") or reader.trials:
        outlets = ", ".join(f"{_clean(k)} {v}" for k, v in t["outlets"].items())
        why = f" ({_clean(t['stop_reason'])})" if t.get("stop_reason") else ""
        lines.append(f"  trial {t['trial']}: {t['success_percent']:.1f}% through "
                     f"{_clean(reader.goal)} in {t['duration_s']:.2f} s{why}; {outlets}; "
                     f"inlet {t['inlet']}, inside {t['in_network']}")
    lines.append(f"  last trial: {s['success_percent']:.1f}% through {_clean(reader.goal)}, "
                 f"{s['clipped_frames']} clipped frames")
    return "\n".join(lines)


# -- the terminal view ----------------------------------------------------------------------

class ReplayScreen:
    """Turns a player state into the steer view's ViewState (network and route built once)."""

    def __init__(self, reader):
        from swarmcli.core.network.route import route_to
        from swarmcli.core.network.vessels import parse_network

        self.reader = reader
        self.network = parse_network(str(reader.attrs["network"]),
                                     source=str(reader.attrs["network_source"]))
        self.route = route_to(self.network, reader.goal)
        p = reader.parameters
        self.limit = float(p.get("gradient-limit", math.inf))
        self.duration = float(p.get("duration", 0.0))

    def view_state(self, ps):
        import numpy as np

        from swarmcli.device.replay_keys import KEYS_HELP
        from swarmcli.replay.player import applied_gradient, event_message
        from swarmcli.view.terminal import ViewState

        r, net = self.reader, self.network
        f = r.frame(ps.index)
        density = None
        if r.subsampled:  # every chain's counts and density; positions are the sample's
            counts = r.counts(ps.index, ps.index + 1)[0]
            density = (r.density(ps.index), *r.grid.centres_m())
        else:
            counts = np.bincount(f.status.astype(np.int64).clip(0),
                                 minlength=2 + len(net.outlets))
        active = f.positions_m[f.status == 0]
        step = max(1, len(active) // 2000)
        gx, gy = applied_gradient(f.gradient_mT_per_m, self.limit)
        span = next((s for s in r.spans() if s.trial == f.trial), None)
        t0 = span.start_time_s if span is not None else 0.0
        message = event_message(r, ps)
        return ViewState(
            network=net, positions=f.positions_m, status=f.status, goal=r.goal,
            next_junction=self.route.next_junction(active[::step]),
            gradient_mT_per_m=(gx, gy), limit_mT_per_m=self.limit,
            outlet_counts={o: int(counts[2 + j]) for j, o in enumerate(net.outlets)},
            inlet=int(counts[1]), in_network=int(counts[0]), particles=r.particles,
            trial_time_s=f.time_s - t0, duration_s=self.duration, trial_number=f.trial,
            trials_planned=len(r.spans()) or None,
            state="ended" if ps.ended else "paused" if ps.paused else "playing",
            loop_rate_hz=0.0, jitter_ms=0.0, overruns=0, kernel_ms=0.0,
            input_name=str(r.attrs.get("input", "")), log_path=str(r.path),
            message=f"{f.time_s:7.2f} s  frame {f.index}  {message}", keys_help=KEYS_HELP,
            replay=ps.label, density=density)


def play(reader, console, *, speed: float = 1.0, start_at: float | None = None,
         until: float | None = None, loop: bool = False, start_paused: bool = False,
         follow: bool = False):
    """Play the log in the terminal view; keys from stdin when it is a terminal."""
    import contextlib
    import time

    from swarmcli.device.replay_keys import TerminalKeys
    from swarmcli.replay.player import LogSource, Player
    from swarmcli.view.terminal import LiveView

    if reader.dims == 3:  # a 3-D session (log-v4.md): the three-plane view of swarm steer
        from swarmcli.cli.replay_tubes import play_tubes

        return play_tubes(reader, speed=speed, start_at=start_at, until=until, loop=loop,
                          start_paused=start_paused, follow=follow)
    screen = ReplayScreen(reader)
    with contextlib.ExitStack() as stack:
        keys = None
        if sys.stdin.isatty():
            keys = stack.enter_context(TerminalKeys(sys.stdin.fileno()))
        view = stack.enter_context(LiveView(console))
        player = Player(LogSource(reader), lambda ps: view.update(screen.view_state(ps)),
                        keys=keys.poll if keys else (lambda: []),
                        sleep=keys.wait if keys else time.sleep,
                        speed=speed, start_at=start_at, until=until, loop=loop,
                        start_paused=start_paused, follow=follow, hold_at_end=keys is not None)
        return player.run()
