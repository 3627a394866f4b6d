"""``swarm steer``: a live session in the terminal view, or one headless trial.

Parses the options, checks the log request before anything is set up, and hands the trial to
``session.steering`` (live) or ``session.headless``; prints what comes back.
"""

from __future__ import annotations

import json
import math
import sys
from pathlib import Path
from typing import Annotated, Any

import typer

from swarmcli.cli.camera_options import camera_request, open_feed, with_camera_options
from swarmcli.cli.options import (
    LOG_FULL_OPTION,
    LOG_SAMPLE_OPTION,
    LOG_THRESHOLD_OPTION,
    NO_CACHE_OPTION,
    Actuator,
    AllowExtrapolation,
    Backend,
    CoilTau,
    Config,
    MaxCurrent,
    RigSpec,
    RigTarget,
    StartFrom,
    check_log_scale,
    param_option,
    reports_errors,
    solve_progress,
    trial_options,
    warn,
    with_physics_options,
    with_trial_options,
)
from swarmcli.errors import ParameterError

LOG = "Session log"
FALCON = "Falcon"


def with_backend(settings, backend: str):
    """The settings with a backend, checked (cuda: a usable GPU) before anything is set up."""
    from dataclasses import replace

    from swarmcli.core.engine.backend import check_backend

    return replace(settings, backend=check_backend(backend))


@reports_errors
@with_physics_options
@with_trial_options()
@with_camera_options
def steer(
    headless: Annotated[bool, typer.Option(
        "--headless", help="Run one trial as fast as the machine allows, without the view "
        "(default: live, in real time, in the terminal view).")] = False,
    input: Annotated[str | None, typer.Option(
        "--input", help="falcon | mock (a simulated Falcon) | keyboard | none | constant:GX,GY "
        "(mT/m) | script:FILE (CSV t_s,gx_mT_per_m,gy_mT_per_m) | autopilot[:NAME] (none, greedy, "
        "expert, operator[:KEY=VALUE,...]: a simulated person) [default: a "
        "Falcon if one is connected, else the keyboard on a terminal, else none]",
        show_default=False)] = None,
    trials: Annotated[int | None, typer.Option(
        "--trials", min=1, help="live: end the session after N trials [default: 1; with the "
        "keyboard until q, with a Falcon until Ctrl-C]", show_default=False)] = None,
    seed: Annotated[int | None, param_option("seed")] = None,
    start_from: StartFrom = None,
    trial_values: dict[str, Any] | None = None,  # with_trial_options
    no_cache: Annotated[bool, NO_CACHE_OPTION] = False,
    config: Config = None,
    as_json: Annotated[bool, typer.Option(
        "--json", help="Print exactly one JSON object with the outcome on stdout.")] = False,
    log: Annotated[Path | None, typer.Option(
        "--log", help="session log to write (HDF5, schemas/log-v1.md) [default: "
        "sessions/<date>-<time>-<network>.h5]", rich_help_panel=LOG, show_default=False)
    ] = None,
    no_log: Annotated[bool, typer.Option(
        "--no-log", help="Do not write a session log.", rich_help_panel=LOG)] = False,
    participant: Annotated[str, typer.Option(
        "--participant", help="participant label, stored in the log", rich_help_panel=LOG,
        show_default=False)] = "",
    trial: Annotated[str, typer.Option(
        "--trial", help="trial label, stored in the log", rich_help_panel=LOG,
        show_default=False)] = "",
    note: Annotated[str, typer.Option(
        "--note", help="free-text note, stored in the log", rich_help_panel=LOG,
        show_default=False)] = "",
    log_sample: Annotated[int, LOG_SAMPLE_OPTION] = 2000,
    log_threshold: Annotated[int, LOG_THRESHOLD_OPTION] = 20000,
    log_full: Annotated[bool, LOG_FULL_OPTION] = False,
    real_time: Annotated[bool, typer.Option(
        "--real-time", help="Pace the headless trial at real time (one major step per 50 ms "
        "of wall time), as the live loop does.")] = False,
    haptics: Annotated[str, typer.Option(
        "--haptics", help="Falcon force: spring (to the neutral position) | guide (the spring "
        "plus a gentle pull toward the autopilot's choice) | off", rich_help_panel=FALCON)
    ] = "spring",
    max_force: Annotated[float, typer.Option(
        "--max-force", help="the largest force the Falcon renders, N (the spring's force at "
        "the workspace edge); at most 9", rich_help_panel=FALCON)] = 4.0,
    firmware: Annotated[Path | None, typer.Option(
        "--firmware", help="Falcon firmware image to load if none runs [default: "
        "$SWARM_FALCON_FIRMWARE]", rich_help_panel=FALCON, show_default=False)] = None,
    falcon: Annotated[str | None, typer.Option(
        "--falcon", help="which Falcon: INDEX (0, 1, ...) or SERIAL [default: the first]",
        rich_help_panel=FALCON, show_default=False)] = None,
    backend: Backend = "cpu",
    rig: RigSpec = None,
    max_current: MaxCurrent = None,
    coil_tau: CoilTau = None,
    rig_target: RigTarget = None,
    allow_extrapolation: AllowExtrapolation = False,
    actuator: Actuator = None,
    camera_values: dict[str, Any] | None = None,  # with_camera_options
    physics: dict[str, Any] | None = None,  # with_physics_options
) -> None:
    """Steer the swarm through a network: live in the terminal view, or headless.

    Live, the major loop runs every 50 ms of wall time and the view shows the vessels, the
    swarm, the goal, the input and gauges; with the keyboard, arrows or WASD steer, +/- set
    the size, space starts and stops a trial, r starts a new one, p pauses, q quits.
    """
    from swarmcli.device.scripted import parse_input
    from swarmcli.session.settings import resolve

    options = dict(trial_options(locals()), input=input, seed=seed)
    from swarmcli.device.falcon.input import HapticSettings

    device = HapticSettings(haptics, max_force, None if firmware is None else str(firmware),
                            falcon)
    settings = with_backend(resolve(options, config), backend)
    settings = with_rig(settings, rig, max_current, coil_tau, rig_target, allow_extrapolation)
    if start_from is not None:
        settings = _seeded(settings, start_from)
    camera = camera_request(camera_values, settings)  # opened last, before the log
    check_log_scale(log_sample, log_threshold)  # nonsense is refused, logged or not
    request = _log_request(log, no_log, participant, trial, note)
    if request is not None:
        request = _log_scale(request, log_sample, log_threshold, log_full)
    from swarmcli.session.settings import is_3d

    if is_3d(settings):  # a network of tubes in space (session.tubes3d)
        _steer_3d(settings, headless, real_time, trials, as_json, request, not no_cache,
                  actuator, camera, device)
        return
    _refuse_3d_input(settings)
    _check_mode(settings, headless, real_time, trials)
    if not headless:
        _run_live(settings, trials, request, not no_cache, as_json, device, actuator, camera)
        return
    source = parse_input(settings.input, limit_T_per_m=settings.params.gradient_limit_T_per_m)
    _warn_over_limit(source, settings.params.gradient_limit_T_per_m)
    _run_headless(settings, source, as_json, use_cache=not no_cache, log=request,
                  real_time=real_time, actuator=actuator, camera=camera)


def _check_mode(settings, headless: bool, real_time: bool, trials) -> None:
    """The options that only a live session or only a headless trial takes, refused in the
    other (one line, exit 2)."""
    if not headless:
        if real_time:
            raise ParameterError("--real-time is for --headless trials; live steering always "
                                 "runs in real time")
        return
    if trials not in (None, 1):
        raise ParameterError(f"--trials {trials} needs the live loop (leave out --headless); "
                             "a headless run is one trial")
    if settings.input == "keyboard":
        raise ParameterError("--input keyboard needs the live view (leave out --headless)")


def _warn_over_limit(source, limit_T_per_m: float) -> None:
    """One warning when a scripted or constant input asks for more than the gradient limit
    (it is clipped to it); autopilots stay within it themselves."""
    if source.kind != "autopilot" and source.peak_T_per_m > limit_T_per_m * (1 + 1e-9):
        typer.echo(f"swarm: warning: the input asks for up to {source.peak_T_per_m * 1e3:g} "
                   f"mT/m, more than gradient-limit = {limit_T_per_m * 1e3:g} mT/m; it is "
                   "clipped to the limit", err=True)


def _refuse_3d_input(settings) -> None:
    """A constant or script of three components (GX, GY, GZ) for a 2-D network: one line."""
    from swarmcli.device.scripted import check_dims, parse_input

    if settings.input.partition(":")[0] in ("constant", "script"):
        limit = settings.params.gradient_limit_T_per_m
        check_dims(parse_input(settings.input, limit_T_per_m=limit), settings.network, False)


def _steer_3d(settings, headless: bool, real_time: bool, trials, as_json: bool, request,
              use_cache: bool, actuator: str | None, camera, haptics=None) -> None:
    """``swarm steer`` in a 3-D network: a headless trial (session.tubes3d)."""
    from swarmcli.session.tubes3d import check_tube_trial, parse_input_3d

    network = check_tube_trial(settings, actuator=actuator, camera=camera)
    _check_mode(settings, headless, real_time, trials)
    if not headless:
        _run_live_3d(settings, network, trials, request, as_json, haptics)
        return
    limit = settings.params.gradient_limit_T_per_m
    source = parse_input_3d(settings.input, limit)
    _warn_over_limit(source, limit)
    _run_headless(settings, source, as_json, use_cache=use_cache, log=request,
                  real_time=real_time, network=network)


def _run_live_3d(settings, network, trials, request, as_json: bool, haptics=None) -> None:
    """Live steering in a 3-D network: the three-plane view (session.live3d)."""
    from swarmcli.session.live3d import live_input, run_live_3d
    from swarmcli.session.tubes3d import parse_input_3d
    from swarmcli.signals import Terminated, terminate_on_signals

    if settings.input == "keyboard" and "input" in settings.given and not sys.stdin.isatty():
        from swarmcli.device.key_source import unavailable

        raise unavailable("needs a terminal (standard input is not one)")
    if settings.input not in ("keyboard", "falcon", "mock"):
        parse_input_3d(settings.input, settings.params.gradient_limit_T_per_m)  # bad: exit 2
    source = live_input(settings, haptics)
    source.preflight()  # a Falcon that is not there: one line, before the log
    from swarmcli.session.warm import KernelWarmup, announce

    # the 3-D kernels compiled (or loaded) before the view opens, a compile said on stderr
    announce(KernelWarmup(settings), _stderr, terminal=sys.stderr.isatty())
    try:
        with terminate_on_signals():
            result = run_live_3d(settings, network, trials, request, source=source)
    except Terminated as e:
        typer.echo(f"swarm: terminated by {e.name}; the log is closed", err=True)
        raise typer.Exit(e.exit_code) from None
    lines = []
    for k, o in enumerate(result.outcomes, start=1):
        d = o.to_dict()
        lines.append(f"trial {k}: {d['success_percent']:.1f}% through {d['goal']} in "
                     f"{d['duration_s']:.2f} s; " + ", ".join(
                         f"{name} {n}" for name, n in d["outlets"].items())
                     + f"; inlet {d['inlet']}, inside {d['in_network']}")
    lines.append(f"{result.ticks} major steps, {result.overruns} overruns")
    _finish_live(result, as_json, {"major_steps": result.ticks, "overruns": result.overruns,
                                   "dimensions": 3}, lines)


def with_rig(settings, rig: str | None, max_current: float | None, coil_tau: float | None,
             target: str | None, allow_extrapolation: bool):
    """The settings with the rig of --rig and its options, checked (one line, exit 2)."""
    from dataclasses import replace

    from swarmcli.session.coils import trial_rig

    return replace(settings, rig=trial_rig(rig, max_current, coil_tau, target,
                                           allow_extrapolation, settings.backend))


def _seeded(settings, text: str):
    """The settings with chains seeded from an experiment log (``--start-from``)."""
    from dataclasses import replace

    from swarmcli.experiment.seed import seeded_start

    if "start" in settings.given:
        raise ParameterError("--start-from and --start (or a config file's start) exclude each "
                             "other; allowed: one of them")
    return replace(settings, start_from=seeded_start(text, warn=warn))


def _actuated(stack, spec: str | None, settings):
    """The step hook that sends the currents to ``--actuator SPEC`` (opened into ``stack``,
    which closes it last: zero currents), or None without one."""
    from swarmcli.session.actuation import CoilSender, open_for

    actuator = open_for(spec, settings)
    if actuator is None:
        return None
    stack.enter_context(actuator)
    typer.echo(f"swarm: currents to {actuator.describe()}", err=True)
    return CoilSender(actuator)


def _run_live(settings, trials, request, use_cache: bool, as_json: bool, device=None,
              actuator: str | None = None, camera=None) -> None:
    import contextlib

    from swarmcli.session.steering import run_live, summary_lines
    from swarmcli.signals import Terminated, terminate_on_signals

    if settings.input == "keyboard" and "input" in settings.given and not sys.stdin.isatty():
        # refused before anything starts (the kernels' compile, the flow field): exit 2
        from swarmcli.device.key_source import unavailable

        raise unavailable("needs a terminal (standard input is not one)")
    try:
        # SIGTERM and SIGHUP end the session's setup (the compile, a flow solve) as they end
        # its trials: by Terminated and the exit code 128 + the signal, not by the default
        # action that kills the process (run_live's own handlers take over for the trials)
        with terminate_on_signals(), contextlib.ExitStack() as stack:
            sender = _actuated(stack, actuator, settings)
            feed = open_feed(stack, camera, settings, live=True)
            result = run_live(settings, trials=trials, log=request, use_cache=use_cache,
                              progress=solve_progress(), warn=warn,
                              say=lambda line: typer.echo(line, err=True), haptics=device,
                              step_hook=sender, camera=feed,
                              assimilate_s=None if camera is None else camera.assimilate_s)
    except Terminated as e:  # the view, the keyboard and the log are closed already
        typer.echo(f"swarm: terminated by {e.name}; the log is closed", err=True)
        raise typer.Exit(e.exit_code) from None
    _finish_live(result, as_json, {"major_steps": result.stats.ticks,
                                   "overruns": result.stats.overruns,
                                   "jitter_p99_ms": result.stats.jitter_ms,
                                   "camera": result.camera}, summary_lines(result))


def _finish_live(result, as_json: bool, numbers: dict, lines: list[str]) -> None:
    """A live session's end, 2-D or 3-D: where its log went (stderr), then its trials and
    ``numbers`` as one JSON object (the trials first, the log last), or ``lines``."""
    if result.log_path is not None:
        typer.echo(f"swarm: log written: {result.log_path}", err=True)
    if as_json:
        typer.echo(json.dumps({
            "trials": [o.to_dict() for o in result.outcomes], **numbers,
            "log": None if result.log_path is None else str(result.log_path)},
            allow_nan=False))
        return
    typer.echo("\n".join(lines))


def _log_request(log: Path | None, no_log: bool, participant: str, trial: str, note: str):
    """Where steer logs to (None: --no-log), checked before anything is set up: refuses to
    overwrite a recorded session, a folder, and a file in a folder that does not exist."""
    from swarmcli.errors import LogFileError
    from swarmcli.fileio import check_new_output
    from swarmcli.replay.meta import LogRequest

    if no_log:
        if log is not None:
            raise LogFileError("--log and --no-log exclude each other")
        return None
    if log is not None:
        check_new_output(log, "--log", kind="a log file", example="session.h5",
                         hint="a recorded session is never overwritten: choose another file",
                         action="create log", error=LogFileError)
    return LogRequest(log, participant, trial, note)


def _log_scale(request, sample: int, threshold: int, full: bool):
    """The request with the large-swarm options, checked (schemas/log-v1.md, Large swarms)."""
    from dataclasses import replace

    check_log_scale(sample, threshold)
    return replace(request, sample=sample, threshold=threshold, full=full)


def _run_headless(settings, source, as_json: bool, use_cache: bool = True, log=None,
                  real_time: bool = False, actuator: str | None = None, camera=None,
                  network=None) -> None:
    """One headless trial; ``network``: a 3-D network (``session.tubes3d``), checked."""
    import contextlib
    import functools

    from swarmcli.session.actuation import chained
    from swarmcli.session.headless import run_headless
    from swarmcli.signals import Terminated, terminate_on_signals

    run = run_headless
    if network is not None:
        from swarmcli.session.tubes3d import run_headless_3d

        run = functools.partial(run_headless_3d, network=network)

    progress = _Progress(settings.params.duration_s) if sys.stderr.isatty() else None
    opened: list[Path] = []

    def log_opened(path: Path) -> None:
        opened.append(path)
        typer.echo(f"swarm: logging to {path}", err=True)

    try:
        with terminate_on_signals(), contextlib.ExitStack() as stack:
            sender = _actuated(stack, actuator, settings)
            feed = open_feed(stack, camera, settings, live=real_time)
            result = run(
                settings, source, on_step=chained(progress, sender), use_cache=use_cache,
                progress=solve_progress(), warn=warn, log=log, real_time=real_time,
                on_log_open=log_opened, write=_stderr, terminal=sys.stderr.isatty(),
                camera=feed, assimilate_s=None if camera is None else camera.assimilate_s)
    except BaseException as e:  # interrupted or failed: the log has been closed, say where
        if progress is not None:
            progress.close()
        if opened:
            typer.echo(f"swarm: log closed: {opened[0]}", err=True)
        if isinstance(e, Terminated):
            typer.echo(f"swarm: terminated by {e.name}", err=True)
            raise typer.Exit(e.exit_code) from None
        raise
    if progress is not None:
        progress.close()
    if result.log_path is not None:
        size = result.log_path.stat().st_size
        typer.echo(f"swarm: log written: {result.log_path} ({result.log_frames} frames, "
                   f"{size / 1e3:.0f} kB)", err=True)
    from swarmcli.core.model.params import physics_changes

    outcome = result.outcome
    report = outcome.to_dict()
    report.update(
        input=settings.input,
        flow_m_per_s=result.flow_m_per_s,
        flow_model=result.flow_model,
        flow_cached=result.flow_cached,
        field_mT=settings.params.to_user()["field"],
        gradient_limit_mT_per_m=settings.params.to_user()["gradient-limit"],
        physics=physics_changes(settings.params),
        major_steps=result.major_steps,
        clipped_steps=result.clipped_steps,
        wall_s=result.wall_s,
        setup_s=result.setup_s,
        compile_s=result.compile_s,
        kernels_compiled=result.kernels_compiled,
        rig=None if settings.rig is None else {**settings.rig.describe(),
                                                **(result.rig or {})},
        camera=result.camera,
        log=None if result.log_path is None else str(result.log_path),
    )
    if network is not None:
        report["dimensions"] = 3
    if as_json:
        typer.echo(json.dumps(report, allow_nan=False))
        return
    typer.echo(_summary(report))


def _rig_line(rig: dict) -> str:
    """The summary's line of the rig: its name, and its coils' use (if steered through)."""
    if "peak_current_A" not in rig:
        return f"rig {rig['source']} (ideal: one field and gradient)"
    peak = max(rig["peak_current_A"], default=0.0)
    return (f"rig {rig['source']} ({len(rig['coils'])} coils, target {rig['target']}): peak "
            f"{peak:.2f} of {rig['max_current_A']:g} A, {rig['saturated_steps']} of "
            f"{rig['steps']} steps saturated")


def _stderr(text: str) -> None:
    sys.stderr.write(text)
    sys.stderr.flush()


def _summary(r: dict) -> str:
    speed = r["duration_s"] / r["wall_s"] if r["wall_s"] > 0 else math.inf
    pace = f"{speed:.0f}" if speed >= 100 else f"{speed:.3g}"
    lines = [
        f"{r['network']}: {r['particles']} particles from {r['start']}, goal {r['goal']}, "
        f"seed {r['seed']}",
        f"input {r['input']}, flow {r['flow_m_per_s']:g} m/s ({r['flow_model']}), field "
        f"{r['field_mT']:g} mT, limit {r['gradient_limit_mT_per_m']:g} mT/m",
        *(["physics: " + ", ".join(f"{k} {v}" for k, v in r["physics"].items())]
          if r.get("physics") else []),
        f"simulated {r['duration_s']:.2f} s in {r['wall_s']:.2f} s ({pace}x real time)",
        *([_rig_line(r["rig"])] if r.get("rig") else []),
        f"success: {r['success_percent']:.1f}% through {r['goal']}",
    ]
    for name, count in r["outlets"].items():
        t = r["exit_time_s"][name]
        when = "" if t is None else (f"  (first {t['first']:.2f} s, mean {t['mean']:.2f} s, "
                                     f"last {t['last']:.2f} s)")
        mark = " <- goal" if name == r["goal"] else ""
        lines.append(f"  {name:>8}: {count:>8}{when}{mark}")
    lines.append(f"  {'inlet':>8}: {r['inlet']:>8}")
    lines.append(f"  {'inside':>8}: {r['in_network']:>8}  (still in the network)")
    return "\n".join(lines)


class _Progress:
    """A one-line progress display on stderr for headless trials (only on a terminal)."""

    def __init__(self, duration_s: float):
        import time

        self._clock = time.monotonic
        self._duration = duration_s
        self._last = 0.0

    def __call__(self, sim) -> None:
        now = self._clock()
        if now - self._last < 0.25:
            return
        self._last = now
        sys.stderr.write(f"\rsimulated {sim.time_s:7.2f} / {self._duration:g} s, "
                         f"{sim.active} particles in the network ")
        sys.stderr.flush()

    def close(self) -> None:
        if self._last:
            sys.stderr.write("\r\033[K")
            sys.stderr.flush()

