"""Steering in a 3-D network (issue 33 item 4): a trial of ``engine.tubes.TubeTrial``, headless.

``swarm steer --network tree5-3d`` (or any version-2 network file) comes here instead of
``setup``/``headless``, which build the 2-D engine: ``check_tube_trial`` refuses in one line
what a 3-D trial cannot do yet (a rig, an actuator, a flow model, a start other than the
clump, ``--start-from``, a camera, the cuda backend), ``parse_input_3d`` reads the
input (a constant or a script of three components, GZ = 0 where two are given; the 3-D
autopilot of ``device.autopilot3d``), and ``run_headless_3d`` steps the trial to its end, one
frame of a version-4 session log (schemas/log-v4.md: positions (N, 3), gradients (3,)) per
major step, as ``headless.trial_loop`` does in 2-D. ``--flow-field TABLE`` takes the flow
from a 3-D CFD table (``session.table3d``: COMSOL, ParaView, OpenFOAM, Fluent) in place of
the tubes' Poiseuille flow; its inlet speed is the trial's flow, as a 2-D field file's is.
"""

from __future__ import annotations

import contextlib
import time
from collections.abc import Callable
from dataclasses import replace
from pathlib import Path
from typing import Any

from swarmcli.core.network.tubes import TubeNetwork, load_any
from swarmcli.errors import ParameterError
from swarmcli.replay.meta import TUBE_FLOW_MODEL, LogRequest
from swarmcli.replay.recording import LogRecording, NoLog
from swarmcli.session.headless import HeadlessResult
from swarmcli.session.settings import TrialSettings

MT = 1e-3  # T/m -> mT/m is 1 / MT


def check_tube_trial(settings: TrialSettings, *, actuator: str | None = None,
                     camera: Any = None) -> TubeNetwork:
    """The 3-D network, and every setting a 3-D trial cannot take refused in one line."""
    where = f"network {settings.network!r} is 3-D"
    refused = [
        (settings.backend != "cpu", f"--backend {settings.backend}", "cpu (the 3-D minor loop "
         "runs on the CPU)"),
        (settings.rig is not None, "--rig", "the ideal rig (leave out --rig and its options)"),
        (actuator is not None, "--actuator", "none (a rig's coils are 2-D only)"),
        (camera is not None, "--camera", "none (the tracker sees a plane)"),
        ("flow-model" in settings.given, f"flow-model {settings.flow_model}",
         f"none ({TUBE_FLOW_MODEL}: the resistance network's Poiseuille tubes)"),
        (settings.start_from is not None, "--start-from", "none (the clump)"),
        (settings.start != "clump", f"start {settings.start!r}", "clump"),
    ]
    for bad, what, allowed in refused:
        if bad:
            raise ParameterError(f"{what}: {where}; allowed: {allowed}")
    net = load_any(settings.network)
    assert isinstance(net, TubeNetwork)  # names_3d said so
    goal = settings.goal
    if goal is not None and goal not in net.outlets:
        raise ParameterError(f"goal {goal!r} is not an outlet of network {net.name!r}; "
                             f"allowed: {', '.join(net.outlets)}")
    if settings.flow_field is not None:
        _table_params(settings, net)  # read and checked now: a bad table fails first
    return net


def _table_params(settings: TrialSettings, network: TubeNetwork):
    """The CFD table's field of a 3-D trial, and the parameters with its inlet speed (a
    ``flow`` given must agree within 1%, as with a 2-D field file)."""
    from swarmcli.session.table3d import table_field

    assert settings.flow_field is not None
    field = table_field(settings.flow_field, network)
    p, speed = settings.params, field.inlet_speed_m_per_s
    if "flow" in settings.given and abs(p.flow_m_per_s - speed) > 1e-9 + 0.01 * speed:
        raise ParameterError(
            f"flow = {p.flow_m_per_s:g} m/s, but flow field {settings.flow_field} has an "
            f"inlet speed of {speed:.6g} m/s; allowed: within 1% of it (or leave out flow)")
    return field, replace(p, flow_m_per_s=speed)


def parse_input_3d(spec: str, limit_T_per_m: float):
    """An ``--input`` for a 3-D trial: none, constant:GX,GY[,GZ], script:FILE (3 or 4
    columns), autopilot[:expert|:none]."""
    kind = spec.partition(":")[0]
    if kind == "autopilot":
        from swarmcli.device.autopilot3d import parse_autopilot_3d

        return parse_autopilot_3d(spec, limit_T_per_m)
    from swarmcli.device.scripted import parse_input

    return parse_input(spec, "none, constant:GX,GY[,GZ] (mT/m), script:FILE, "
                             "autopilot[:expert|:none]", limit_T_per_m)


def gradient_3d(g) -> tuple[float, float, float]:
    """A gradient of two components (GZ = 0) or three, as three floats (T/m)."""
    values = tuple(float(v) for v in g)
    return (*values, 0.0) if len(values) == 2 else values  # type: ignore[return-value]


def tube_trial(settings: TrialSettings, network: TubeNetwork, trial: int = 1):
    """The ``TubeTrial`` of a session's trial (1, 2, ...): its seed is seed + trial - 1."""
    from swarmcli.core.engine.tubes import TubeTrial

    field, params = None, settings.params
    if settings.flow_field is not None:
        field, params = _table_params(settings, network)
    params = replace(params, seed=params.seed + trial - 1)
    return TubeTrial(params, network, start=settings.start, goal=settings.goal, field=field)


class TubeRecording(LogRecording):
    """A ``TrialLog`` of a 3-D trial to a version-4 session writer (no inlet speed, no
    coils: neither is logged in 3-D)."""

    def start_trial(self, number: int, sim: Any, t0_s: float, text: str) -> None:
        self.writer.begin_trial(number, t0_s, text)
        self.writer.frame(t0_s + sim.time_s, (0.0, 0.0, 0.0), sim.positions, sim.status)

    def frame_of(self, sim: Any, t0_s: float, gradient_mT_per_m, raw_input=None) -> None:
        self.writer.frame(t0_s + sim.time_s, gradient_mT_per_m, sim.positions, sim.status,
                          exit_time=sim.exit_time + t0_s if t0_s else sim.exit_time,
                          raw_input=raw_input)


def open_tube_log(trial, settings: TrialSettings, source, request: LogRequest, mode: str):
    """The version-4 session log of a 3-D session (every chain's positions are kept)."""
    from swarmcli.replay.logfile import SessionWriter
    from swarmcli.replay.meta import default_log_path, from_tube_trial

    meta = from_tube_trial(trial, settings.input, source.kind, participant=request.participant,
                           trial_label=request.trial, note=request.note, mode=mode)
    path = request.path
    if path is None:
        path = default_log_path(trial.network.name)
        path.parent.mkdir(parents=True, exist_ok=True)
    return SessionWriter(path, meta, trial.params.particles, dims=3)


def tube_trial_loop(trial, source, log, on_step: Callable[[Any], None] | None = None,
                    pace: Callable[[float], None] | None = None) -> None:
    """Major steps until the trial ends, each logged as a frame (``headless.trial_loop`` in
    3-D); ``pace(t)`` is called after each step (real time), t the step's session time."""
    t0 = log.next_trial_start_s
    number = log.trial + 1 if log.frames else 1
    log.start_trial(number, trial, t0, f"trial {number}: {trial.params.particles} particles, "
                    f"input {log.input_spec}")
    while not trial.finished:
        source.observe(trial)
        g = gradient_3d(source.gradient_at(trial.time_s))
        trial.major_step(g)
        log.frame_of(trial, t0, tuple(v / MT for v in g))
        if on_step is not None:
            on_step(trial)
        if pace is not None:
            pace(t0 + trial.time_s)
    why = "no particle left in the network" if trial.active == 0 else "time limit reached"
    log.end_trial(t0 + trial.time_s, why)


class _Pace:
    """Real time: one major step per major period of wall time, absolute deadlines; a step
    that ends after its deadline is an overrun (counted and logged), never caught up."""

    def __init__(self, period_s: float, log, clock, sleep):
        self.period, self.log = period_s, log
        self.clock, self.sleep = clock, sleep
        self.start = clock()
        self.steps = 0
        self.overruns = 0

    def __call__(self, t_s: float) -> None:
        self.steps += 1
        deadline = self.start + self.steps * self.period
        late = self.clock() - deadline
        if late > 0:
            self.overruns += 1
            self.log.event(t_s, "overrun",
                           f"major step {self.steps} ended {late * 1e3:.1f} ms late")
            self.start += late  # never caught up: the next deadlines move on
        else:
            self.sleep(-late)


def run_headless_3d(settings: TrialSettings, source, on_step=None,
                    clock: Callable[[], float] = time.perf_counter, *, log=None,
                    on_log_open: Callable[[Path], None] | None = None, real_time: bool = False,
                    sleep: Callable[[float], None] = time.sleep, network: TubeNetwork | None = None,
                    write: Callable[[str], None] | None = None, terminal: bool = False,
                    **ignored) -> HeadlessResult:
    """One 3-D trial of ``source`` (``gradient_at(t)``: two or three components, T/m), as fast
    as the machine allows or paced at real time; ``log`` (a LogRequest) records it to a
    version-4 session log. The 3-D kernels compile (or load) while the trial is set up (a
    CFD table read), and ``write`` (stderr) hears of a compile (``warm.announce``), as in
    2-D; neither counts in ``wall_s``."""
    from swarmcli.session.warm import KernelWarmup, announce

    t0 = clock()
    net = network if network is not None else check_tube_trial(settings)
    kernels = KernelWarmup(settings)
    trial = tube_trial(settings, net)
    t_setup = clock() - t0
    compiled = announce(kernels, write, terminal=terminal)
    t1 = clock()
    overruns = 0
    with contextlib.ExitStack() as stack:
        writer = None
        if log is not None:
            writer = stack.enter_context(open_tube_log(
                trial, settings, source, log, "real-time" if real_time else "headless"))
            if on_log_open is not None:
                on_log_open(writer.path)
        recording = NoLog() if writer is None else TubeRecording(writer)
        pace = (_Pace(trial.params.major_period_s, recording, clock, sleep)
                if real_time else None)
        tube_trial_loop(trial, source, recording, on_step, pace)
        overruns = 0 if pace is None else pace.overruns
        t2 = clock()
    return HeadlessResult(trial.outcome(), t2 - t1, t_setup, trial.major_steps,
                          trial.clipped_steps, None if writer is None else writer.path,
                          0 if writer is None else writer.frames, overruns,
                          getattr(trial.field, "model", TUBE_FLOW_MODEL),
                          trial.params.flow_m_per_s, False, compile_s=compiled.seconds,
                          kernels_compiled=compiled.compiled)
