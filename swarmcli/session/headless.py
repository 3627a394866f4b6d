"""Headless trials: one trial from settings and an input, as fast as the machine allows.

The trial is built by ``setup`` (as every trial is); ``trial_loop`` steps it to its end, one
log frame per major step. The CLI prints what ``run_headless`` returns.
"""

from __future__ import annotations

import contextlib
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

from swarmcli.core.engine.simulation import Outcome, Simulation
from swarmcli.device.inputs import GradientSource, LiveInput
from swarmcli.replay.recording import TrialLog, recording
from swarmcli.session.camera import CameraFeed, CameraLink, open_camera_log
from swarmcli.session.settings import TrialSettings
from swarmcli.session.setup import build_simulation, check_trial, open_log
from swarmcli.session.warm import KernelWarmup, announce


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
    compile_s: float = 0.0  # the kernels' compile (or cache load) before the trial, overlapped
    #                         with the setup; not part of wall_s
    kernels_compiled: int = 0  # kernels compiled for this trial (0: all from numba's cache)
    rig: dict | None = None  # steered through a rig's coils: their use (CoilDrive.summary)
    camera: dict | None = None  # a camera beside the trial (CameraLink.summary)


def _nothing(sim: Simulation) -> None:
    return None


def run_headless(settings: TrialSettings, source: LiveInput,
                 on_step: Callable[[Simulation], None] | None = None,
                 clock: Callable[[], float] = time.perf_counter, *,
                 log=None, on_log_open: Callable[[Path], None] | None = None,
                 real_time: bool = False, sleep: Callable[[float], None] = time.sleep,
                 write: Callable[[str], None] | None = None, terminal: bool = False,
                 camera: CameraFeed | None = None, assimilate_s: float | None = None,
                 **flow_options) -> HeadlessResult:
    """Run one trial of ``source`` (its ``gradient_at(t)``, T/m).

    As fast as the machine allows, or paced at real time by the live loop without a view
    (``realtime.LiveSession``: absolute deadlines, overruns counted and logged, never caught
    up). ``log`` (a ``replay.meta.LogRequest``) records the session to an HDF5 log, closed
    cleanly also when the trial is interrupted; ``on_log_open(path)`` is called once it is
    created. ``flow_options`` go to ``build_simulation`` (use_cache, progress, warn). The
    kernels compile while the flow field is prepared, once the inputs that are quick to check
    (network, field file, goal, start, grid: ``setup.check_trial``) have passed, so that a bad
    one is refused before any compile starts; ``write`` (stderr) hears of a compile
    (``warm.announce``), and neither it nor the setup counts in ``wall_s``. ``camera``: a
    feed of tracked frames beside the trial (``session.camera``; the frame whose time matches
    the trial time, or live the newest), logged with it, re-seeding the chains every
    ``assimilate_s`` seconds.
    """
    t0 = clock()
    checked = check_trial(settings)
    kernels = KernelWarmup(settings)
    sim = build_simulation(settings, checked=checked, **flow_options)
    t_setup = clock() - t0
    compiled = announce(kernels, write, terminal=terminal)
    t1 = clock()
    with contextlib.ExitStack() as stack:
        writer = None
        mode = "real-time" if real_time else "headless"
        if log is not None:
            writer = stack.enter_context(
                open_log(sim, settings, source, log, mode) if camera is None else
                open_camera_log(sim, settings, source, log, mode, camera, assimilate_s))
            if on_log_open is not None:
                on_log_open(writer.path)
        link = None if camera is None else CameraLink(camera, writer, assimilate_s)
        if real_time:
            from swarmcli.session.realtime import LiveSession

            session = LiveSession(settings, source, raster=sim.raster, flow=sim.flow,
                                  params=sim.params, trials=1, interactive=False,
                                  writer=writer, clock=clock, sleep=sleep, step_hook=on_step,
                                  first=sim, camera=link)
            overruns = session.run().stats.overruns
            sim = session.sim
        else:
            trial_loop(sim, source, recording(writer), on_step or _nothing, link)
            overruns = 0
        t2 = clock()
    return HeadlessResult(sim.outcome(), t2 - t1, t_setup, sim.major_steps, sim.clipped_steps,
                          None if writer is None else writer.path,
                          0 if writer is None else writer.frames, overruns, sim.flow.model,
                          sim.flow.inlet_speed_m_per_s, bool(sim.flow.info.get("cached")),
                          compiled.seconds, compiled.compiled,
                          None if sim.drive is None else sim.drive.summary(),
                          None if link is None else link.summary())


def trial_loop(sim: Simulation, source: GradientSource, log: TrialLog,
               on_step: Callable[[Simulation], None] = _nothing,
               camera: CameraLink | None = None) -> None:
    """Major steps, as fast as they run, until the trial ends, each logged as a frame.

    The trial is the log's next one (trial 1 in a new log), in the session's time: it starts
    at ``log.next_trial_start_s`` (0 for the first), which is added to the engine's times.
    With a ``camera``, each frame also holds what the camera saw (``session.camera``).
    """
    t0 = log.next_trial_start_s
    number = log.trial + 1 if log.frames else 1
    if camera is not None:
        camera.trial_started(sim)
    log.start_trial(number, sim, t0, f"trial {number}: {sim.params.particles} particles, "
                    f"input {log.input_spec}")
    while not sim.finished:
        source.observe(sim)  # an autopilot sees the particles
        gx, gy = source.gradient_at(sim.time_s)
        sim.major_step((gx, gy))
        if camera is not None:
            camera.stepped(sim, t0 + sim.time_s, log.event)
        log.frame_of(sim, t0, (gx * 1e3, gy * 1e3))
        on_step(sim)
    why = "no particle left in the network" if sim.active == 0 else "time limit reached"
    log.end_trial(t0 + sim.time_s, why)
