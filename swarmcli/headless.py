"""Headless trials: build network, grid, flow and engine from settings, and run one trial.

This is the wiring between the settings, the core and an input; the CLI prints what it returns.
"""

from __future__ import annotations

import contextlib
import time
from collections.abc import Callable
from dataclasses import dataclass, replace
from pathlib import Path

from swarmcli.core.engine import Outcome, Simulation
from swarmcli.core.flow import FlowField
from swarmcli.core.grid import Raster, rasterise
from swarmcli.core.network import load_network
from swarmcli.core.params import Params
from swarmcli.errors import ParameterError
from swarmcli.settings import TrialSettings


@dataclass(frozen=True)
class HeadlessResult:
    outcome: Outcome
    wall_s: float  # wall time of the trial loop, without setup
    setup_s: float  # network raster, flow field and start positions
    major_steps: int
    clipped_steps: int
    log_path: Path | None = None  # the session log written, if any
    log_frames: int = 0
    overruns: int = 0  # real time only: major steps that ended after their deadline
    flow_model: str = ""  # of the field used (a field file's model, e.g. "imported")
    flow_m_per_s: float = 0.0  # its inlet centre-line speed
    flow_cached: bool = False  # the field came from the solve cache


def build_simulation(settings: TrialSettings, use_cache: bool = True,
                     progress: Callable[[str], None] | None = None,
                     warn: Callable[[str], None] | None = None) -> Simulation:
    """Load the network, rasterise it, get the flow field and place the particles."""
    raster, flow, params = prepare_flow(settings, use_cache, progress, warn, check_start=True)
    return Simulation(params, raster, flow, start=settings.start, goal=settings.goal,
                      backend=settings.backend)


def prepare_flow(settings: TrialSettings, use_cache: bool = True,
                 progress: Callable[[str], None] | None = None,
                 warn: Callable[[str], None] | None = None,
                 check_start: bool = False) -> tuple[Raster, FlowField, Params]:
    """The raster and flow field of a trial, and its parameters with the field's inlet speed.

    The flow field is a field file (``settings.flow_field``; its own network unless one is
    given), a cached solve or a fresh one (``use_cache=False``: neither read nor kept).
    """
    from swarmcli import flowstore

    path = settings.flow_field
    if path is not None and "network" not in settings.given:
        network = flowstore.field_network(path)
    else:
        network = load_network(settings.network)
    if check_start:  # an unknown goal or start fails before the raster is built
        network.check_goal(network.goal if settings.goal is None else settings.goal)
        network.start_plan(settings.start)
    params = settings.params
    raster = rasterise(network, params.grid_spacing_m)
    if path is None:
        flow = flowstore.cached_flow(raster, flowstore.spec_of(settings), use_cache, progress,
                                     warn)
        return raster, flow, params
    for key in ("flow-model", "mesh-size", "fluid-density"):
        if key in settings.given:
            raise ParameterError(f"{key} and flow-field exclude each other: {key} is a setting "
                                 "of the flow solve, and the field file is the flow")
    flow = flowstore.load_field(path, raster)
    speed = flow.inlet_speed_m_per_s
    # an imported table's inlet speed is its interpolated centre line: within 1%
    if "flow" in settings.given and abs(params.flow_m_per_s - speed) > 1e-9 + 0.01 * speed:
        raise ParameterError(
            f"flow = {params.flow_m_per_s:g} m/s, but flow field {path} has an inlet speed of "
            f"{speed:.6g} m/s; allowed: within 1% of it (or leave out flow)"
        )
    solved_with = flow.info.get("viscosity_Pa_s")
    if warn and solved_with and abs(solved_with - params.viscosity_Pa_s) > 1e-12:
        warn(f"flow field {path} was solved with viscosity {solved_with:g} Pa*s; the drag "
             f"uses {params.viscosity_Pa_s:g} Pa*s")
    return raster, flow, replace(params, flow_m_per_s=speed)


def run_headless(settings: TrialSettings, source,
                 on_step: Callable[[Simulation], None] | None = None,
                 clock: Callable[[], float] = time.perf_counter, *,
                 log=None, on_log_open: Callable[[Path], None] | None = None,
                 real_time: bool = False, sleep: Callable[[float], None] = time.sleep,
                 **flow_options) -> HeadlessResult:
    """Run one trial; ``source`` has ``gradient_at(t)`` (T/m).

    As fast as the machine allows, or paced at real time by the live loop without a view
    (``live.LiveSession``: absolute deadlines, overruns counted and logged, never caught up).
    ``log`` (a ``replay.session.LogRequest``) records the session to an HDF5 log, closed
    cleanly also when the trial is interrupted; ``on_log_open(path)`` is called once it is
    created. ``flow_options`` go to ``build_simulation`` (use_cache, progress, warn).
    """
    t0 = clock()
    sim = build_simulation(settings, **flow_options)
    t1 = clock()
    with contextlib.ExitStack() as stack:
        writer = None
        if log is not None:
            writer = stack.enter_context(
                open_log(sim, settings, source, log, "real-time" if real_time else "headless"))
            if on_log_open is not None:
                on_log_open(writer.path)
        if real_time:
            from swarmcli.live import LiveSession

            session = LiveSession(settings, source, raster=sim.raster, flow=sim.flow,
                                  params=sim.params, trials=1, writer=writer, clock=clock,
                                  sleep=sleep, step_hook=on_step)
            overruns = session.run().stats.overruns
            sim = session.sim
        else:
            trial_loop(sim, source, writer, on_step)
            overruns = 0
        t2 = clock()
    return HeadlessResult(sim.outcome(), t2 - t1, t1 - t0, sim.major_steps, sim.clipped_steps,
                          None if writer is None else writer.path,
                          0 if writer is None else writer.frames, overruns, sim.flow.model,
                          sim.flow.inlet_speed_m_per_s, bool(sim.flow.info.get("cached")))


def open_log(sim: Simulation, settings: TrialSettings, source, log, mode: str):
    """The session log a LogRequest asks for, described from ``sim`` (its network, flow,
    parameters and start), for a session of the given mode (headless, real-time, live)."""
    from swarmcli.replay import scale
    from swarmcli.replay.logfile import SessionWriter
    from swarmcli.replay.session import default_log_path, from_simulation

    meta = from_simulation(sim, settings.input, getattr(source, "kind", None),
                           participant=log.participant, trial=log.trial, note=log.note,
                           mode=mode)
    path = log.path
    if path is None:  # named after the network actually loaded (a flow field brings its own)
        path = default_log_path(sim.network.name)
        path.parent.mkdir(parents=True, exist_ok=True)
    n = sim.params.particles
    plan = scale.plan(n, meta.bounds_m, meta.seed, sample=log.sample, threshold=log.threshold,
                      full=log.full)
    return SessionWriter(path, meta, n, scale=plan)


def trial_loop(sim: Simulation, source, writer, on_step) -> None:
    """Major steps, as fast as they run, until the trial ends, each logged as a frame.

    The trial is the log's next one (trial 1 in a new log), in the session's time: it starts
    at ``writer.next_trial_start_s`` (0 for the first), which is added to the engine's times.
    """
    t0 = 0.0
    if writer is not None:
        t0 = writer.next_trial_start_s
        number = writer.trial + 1 if writer.frames else 1
        writer.begin_trial(number, t0, f"trial {number}: {sim.params.particles} particles, "
                           f"input {writer.meta.input}")
        writer.frame(t0 + sim.time_s, (0.0, 0.0), sim.positions, sim.status)
    observe = getattr(source, "observe", None)  # an autopilot sees the particles
    while not sim.finished:
        if observe is not None:
            observe(sim)
        gx, gy = source.gradient_at(sim.time_s)
        sim.major_step((gx, gy))
        if writer is not None:
            writer.frame(t0 + sim.time_s, (gx * 1e3, gy * 1e3), sim.positions, sim.status,
                         exit_time=sim.exit_time + t0 if t0 else sim.exit_time)
        if on_step is not None:
            on_step(sim)
    if writer is not None:
        why = "no particle left in the network" if sim.active == 0 else "time limit reached"
        writer.end_trial(t0 + sim.time_s, why)
