"""How one sweep job runs in a worker: a grid point's trials (``run_job``) or one flow solve
into the shared cache (``solve_flow_job``), each run headless by an autopilot.

Pure and picklable: a ``PointJob`` or ``FlowJob`` goes to whichever process ``executor``
chooses (this one, a pool process or a Dask worker) and a plain result comes back (row dicts,
a solve's record); nothing here touches the terminal, knows the backend or imports the rest
of the sweep. Each trial is built exactly as ``swarm steer --headless --input autopilot:NAME
--seed SEED`` builds it (the same raster, flow field, parameters and trial loop), so any row
can be re-run alone and gives the same outcome. In a 3-D network (``session.tubes3d``) each
trial is ``swarm steer --network NET --headless``'s: a ``TubeTrial`` steered by the route
follower (``device.autopilot3d``), with no flow field to prepare. A worker keeps the rasters
and flow fields it has loaded, so the trials of a point, and the points that share a network
and a flow, prepare them once.
"""

from __future__ import annotations

import functools
import time
from collections import OrderedDict
from collections.abc import Callable
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

from swarmcli.device.inputs import RawInput
from swarmcli.replay.recording import LogRecording, NoLog
from swarmcli.session.settings import TrialSettings, is_3d

KEEP_FIELDS = 4  # flow fields a worker keeps in memory (about 14 MB each for tree5)


@dataclass(frozen=True)
class PointJob:
    """Trials of one grid point: ``trials`` holds (trial index, seed) pairs."""

    point: int
    label: str  # the point's values, e.g. "flow=0.005 start=clump"
    settings: TrialSettings  # input is autopilot:<controller>; the seed is set per trial
    controller: str
    trials: tuple[tuple[int, int], ...]
    log_dir: str | None = None  # None: no logs
    log_every: int = 1
    log_scale: tuple[int, int, bool] = (2000, 20000, False)  # large-swarm logs: sample,
    #                                              threshold, full (schemas/log-v1.md)
    batch: bool = True  # without logs, run the trials as one batch (run_batch); False: in turn
    participant: str = ""  # a simulated participant of a cohort (--participants): its label


def trial_controller(job: PointJob, trial: int) -> str:
    """The job's autopilot for trial ``trial`` (0, 1, ...): a cohort's participant has done
    that many trials before (its learning: the operator's ``experience``)."""
    if not job.participant:
        return job.controller
    return f"{job.controller},experience={int(trial)}"


def log_name(point: int, trial: int) -> str:
    return f"p{point:04d}-t{trial:03d}.h5"


def run_job(job: PointJob) -> list[dict]:
    """Run the job's trials in order; one row per trial (see ``run_trial``; in a 3-D network
    ``run_trial_3d``, one after another)."""
    if is_3d(job.settings):
        return [run_trial_3d(job, trial, seed) for trial, seed in job.trials]
    from swarmcli.core.flow.fem import keep_setups

    keep_setups(False)  # the flow solves are over: their mesh's matrices are not needed
    raster, flow, params = prepared(job.settings)
    from swarmcli.session.warm import warm_once

    warm_once(job.settings)  # a worker's first trial does not pay for loading the kernels
    coils = job.settings.rig is not None and not job.settings.rig.ideal
    if job.batch and job.log_dir is None and len(job.trials) > 1 and not coils:
        return run_batch(job, raster, flow, params)
    return [run_trial(job, raster, flow, params, trial, seed) for trial, seed in job.trials]


def run_trial(job: PointJob, raster, flow, params, trial: int, seed: int) -> dict:
    """One trial: its outcome as a row (point, trial, seed, goal, success_percent, outlets,
    inlet, in_network, duration_s, wall_s, log)."""
    from swarmcli.core.engine.simulation import Simulation
    from swarmcli.device.scripted import parse_input
    from swarmcli.session.headless import trial_loop

    params = replace(params, seed=int(seed))
    settings = replace(job.settings, params=params,
                       input=f"autopilot:{trial_controller(job, trial)}")
    drive = None if settings.rig is None else settings.rig.drive(params, raster.network)
    sim = Simulation(params, raster, flow, start=settings.start, goal=settings.goal,
                     backend=settings.backend, drive=drive)  # a rig's: a trial of its own
    source = parse_input(f"autopilot:{trial_controller(job, trial)}",
                         limit_T_per_m=params.gradient_limit_T_per_m)
    t0 = time.perf_counter()
    log = ""
    if job.log_dir is None:
        trial_loop(sim, source, NoLog())
    else:
        log = _logged_trial(job, sim, settings, source, trial)
    return _row(job, trial, seed, sim, time.perf_counter() - t0, log)


def run_trial_3d(job: PointJob, trial: int, seed: int) -> dict:
    """One trial in a 3-D network, built and stepped as ``swarm steer --network NET --headless
    --input autopilot:NAME --seed SEED`` does (``session.tubes3d``: ``engine.tubes.TubeTrial``,
    the route follower of ``device.autopilot3d``, one frame of a version-4 log per major
    step); its row as ``run_trial`` gives one."""
    from swarmcli.session.tubes3d import (
        check_tube_trial,
        parse_input_3d,
        tube_trial,
        tube_trial_loop,
    )

    spec = f"autopilot:{trial_controller(job, trial)}"
    params = replace(job.settings.params, seed=int(seed))
    settings = replace(job.settings, params=params, input=spec)
    sim = tube_trial(settings, check_tube_trial(settings))  # trial 1: the seed as it is
    source = parse_input_3d(spec, params.gradient_limit_T_per_m)
    t0 = time.perf_counter()
    log = ""
    if job.log_dir is None:
        tube_trial_loop(sim, source, NoLog())
    else:
        def record(request) -> None:
            from swarmcli.session.tubes3d import open_tube_log

            with open_tube_log(sim, settings, source, request, "sweep") as writer:
                tube_trial_loop(sim, source, _thinned_tubes(writer, job.log_every))

        log = _logged(job, trial, record)
    return _row(job, trial, seed, sim, time.perf_counter() - t0, log)


@functools.cache
def _thinned_tubes_class() -> type:
    from swarmcli.session.tubes3d import TubeRecording

    class ThinnedTubes(Thinned, TubeRecording):
        """``Thinned`` frames of a 3-D trial, to a version-4 log."""

    return ThinnedTubes


def _thinned_tubes(writer, every: int) -> LogRecording:
    return _thinned_tubes_class()(writer, every)


def _row(job: PointJob, trial: int, seed: int, sim, wall: float, log: str) -> dict:
    out = sim.outcome()
    return {"point": job.point, "trial": int(trial), "seed": int(seed), "goal": out.goal,
            "success_percent": out.success_percent, "outlets": dict(out.outlets),
            "inlet": out.inlet, "in_network": out.in_network, "duration_s": out.duration_s,
            "wall_s": wall, "log": log}


def run_batch(job: PointJob, raster, flow, params) -> list[dict]:
    """The job's trials as one batch (no logs): one kernel call (cpu) or launch (cuda) per
    major step for all of them, each trial with its own autopilot, stepped as
    ``headless.trial_loop`` steps one; the same rows as ``run_trial`` gives one by one (the
    batch's wall time is shared out equally)."""
    from swarmcli.core.engine.simulation import Simulation
    from swarmcli.device.scripted import parse_input

    t0 = time.perf_counter()
    seeds = [int(seed) for _, seed in job.trials]
    sims = Simulation.batch(params, raster, flow, seeds, start=job.settings.start,
                            goal=job.settings.goal, backend=job.settings.backend)
    sources = [parse_input(f"autopilot:{trial_controller(job, trial)}",
                           limit_T_per_m=params.gradient_limit_T_per_m) for trial, _ in job.trials]
    while not all(s.finished for s in sims):
        gradients = []
        for sim, source in zip(sims, sources, strict=True):
            if sim.finished:
                gradients.append((0.0, 0.0))
                continue
            source.observe(sim)
            gradients.append(source.gradient_at(sim.time_s))
        Simulation.step_batch(sims, gradients)
    wall = (time.perf_counter() - t0) / len(sims)
    return [_row(job, trial, seed, sim, wall, "")
            for (trial, seed), sim in zip(job.trials, sims, strict=True)]


def _logged_trial(job: PointJob, sim, settings, source, trial: int) -> str:
    """Run the trial into its log; the log gets its final name only once it is closed."""
    from swarmcli.session.headless import trial_loop
    from swarmcli.session.setup import open_log

    def record(request) -> None:
        with open_log(sim, settings, source, request, "sweep") as writer:
            trial_loop(sim, source, Thinned(writer, job.log_every))
        # the writer is closed here: only a closed log is renamed to its final name

    return _logged(job, trial, record)


def _logged(job: PointJob, trial: int, record: Callable[[Any], None]) -> str:
    """``record(request)`` runs the trial into the log of ``request`` (a LogRequest) and
    closes it; the log gets its final name only once it is closed."""
    from swarmcli.errors import DiskFullError, LogFileError
    from swarmcli.fileio import atomic_path, temporaries
    from swarmcli.replay.meta import LogRequest

    folder = Path(job.log_dir)
    name = log_name(job.point, trial)
    for stale in temporaries(folder, name):  # left by a killed run: this trial runs again
        stale.unlink(missing_ok=True)
    sample, threshold, full = job.log_scale
    try:
        with atomic_path(folder / name, f"log {folder / name}", error=LogFileError) as tmp:
            request = LogRequest(tmp, participant=job.participant,
                                 trial=f"point {job.point} trial {trial}",
                                 note=f"sweep point {job.point}: {job.label}"[:10_000],
                                 sample=sample, threshold=threshold, full=full)
            record(request)
    except DiskFullError as e:  # the unfinished log is removed: this trial runs again
        raise DiskFullError(f"{_without_frames(str(e))}; trial {trial} of point {job.point} "
                            "is not kept (it runs again on resume)") from None
    return f"{folder.name}/{name}"


# what a session log's DiskFullError says of its frames (replay.logfile): not so in a sweep,
# where the log of a trial that did not finish is removed
_LOG_TAILS = ("; the session stopped", "; nothing was recorded")


def _without_frames(message: str) -> str:
    """A log's DiskFullError line without what it says of the log's frames ('cannot write
    log PATH: REASON (ROOM)')."""
    for tail in _LOG_TAILS:
        message = message.split(tail, 1)[0]
    return message


class Thinned(LogRecording):
    """A session log that keeps the start frame, every k-th frame after it and the last.

    The frame held back is the latest one, and the engine is not stepped again before the
    next frame; so the one written at ``end_trial`` is the trial's end state. Exits keep their
    exact times: the writer takes them from the engine's exit times.
    """

    def __init__(self, writer, every: int):
        super().__init__(writer)
        self._every, self._calls, self._held = max(1, int(every)), 0, None

    def start_trial(self, number: int, sim, t0_s: float, text: str) -> None:
        super().start_trial(number, sim, t0_s, text)
        self._calls = 1  # the start frame is the first one kept

    def frame_of(self, sim, t0_s: float, gradient_mT_per_m: tuple[float, float],
                 raw_input: RawInput | None = None) -> None:
        keep = self._calls % self._every == 0
        self._calls += 1
        if keep:
            super().frame_of(sim, t0_s, gradient_mT_per_m, raw_input)
            self._held = None
        else:
            self._held = (sim, t0_s, gradient_mT_per_m, raw_input)

    def end_trial(self, t_s: float, reason: str) -> None:
        if self._held is not None:
            super().frame_of(*self._held)
            self._held = None
        super().end_trial(t_s, reason)


# -- rasters and flow fields, kept per process ------------------------------------------------

_rasters: dict[tuple, object] = {}
_flows: OrderedDict[tuple, object] = OrderedDict()


def flow_key(settings: TrialSettings) -> tuple:
    """What a trial's raster and flow field depend on (not the start, goal or gradient)."""
    p = settings.params
    return (settings.network, settings.flow_field, "network" in settings.given,
            settings.flow_model, p.grid_spacing_m, p.flow_m_per_s, p.mesh_size_m,
            p.viscosity_Pa_s, p.fluid_density_kg_m3)


def raster_of(settings: TrialSettings):
    """The raster of a trial's network and grid (not for a field file's own network), kept."""
    from swarmcli.core.grid.raster import rasterise
    from swarmcli.core.network.vessels import load_network

    rkey = (settings.network, settings.params.grid_spacing_m)
    raster = _rasters.get(rkey)
    if raster is None:
        raster = _rasters[rkey] = rasterise(load_network(settings.network),
                                            settings.params.grid_spacing_m)
    return raster


def prepared(settings: TrialSettings, progress=None, warn=None):
    """The raster, flow field and parameters of a trial, as ``setup.prepare_flow`` gives
    them; the flow comes from the solve cache (solved and cached on a miss)."""
    from swarmcli.session import flowstore
    from swarmcli.session.setup import prepare_flow

    # a pulse's fields (engine.Pulse) depend on its amplitude: kept with it
    key = (*flow_key(settings), settings.params.pulse_amplitude)
    if key in _flows:
        _flows.move_to_end(key)
        raster, flow = _flows[key]
    elif settings.flow_field is not None:
        checked = None
        if "network" not in settings.given:  # the file's own network: its read, kept
            from swarmcli.session.setup import CheckedTrial

            checked = CheckedTrial(*field_document(settings.flow_field))
        raster, flow, _ = prepare_flow(settings, True, progress, warn, checked=checked)
    else:
        raster = raster_of(settings)
        spec = flowstore.spec_of(settings)
        flow = flowstore.with_pulse_fields(
            raster, flowstore.cached_flow(raster, spec, True, progress, warn), spec,
            settings.params, True, progress, warn)
    _flows[key] = (raster, flow)
    while len(_flows) > KEEP_FIELDS:
        _flows.popitem(last=False)
    params = settings.params
    if settings.flow_field is not None:  # the field file's inlet speed, as prepare_flow does
        params = replace(params, flow_m_per_s=flow.inlet_speed_m_per_s)
    return raster, flow, params


_documents: dict[str, tuple[tuple, Any, Any]] = {}  # field file -> (stat, network, document)


def field_document(path: str) -> tuple[Any, Any]:
    """A flow-field file's network and document, read once per process while the file stays
    as it was (its size and modification time): the sweep's check and its trials share it."""
    import os

    from swarmcli.session.flowstore import field_network, read_field

    try:
        st = os.stat(path)
        sig: tuple = (st.st_size, st.st_mtime_ns, st.st_ino)
    except OSError:
        sig = ()
    kept = _documents.get(path)
    if kept is not None and sig and kept[0] == sig:
        return kept[1], kept[2]
    doc = read_field(path)
    network = field_network(path, doc)
    _documents.clear()  # one field file's arrays at a time
    _documents[path] = (sig, network, doc)
    return network, doc


@dataclass(frozen=True)
class FlowJob:
    """One flow field to solve into the shared solve cache, in a worker (``solve_flow_job``):
    the settings of a grid point that needs it (only their flow part matters)."""

    index: int  # the field's number in the sweep's list of flow fields (1, 2, ...)
    settings: TrialSettings


def solve_flow_job(job: FlowJob) -> dict:
    """Solve a job's flow field into the cache (or find it there, solved meanwhile by another
    sweep); the record of it: index, key, solved, seconds, newton_steps, newton_start, pid
    (the process that did it), warnings and error (a swarm error, for the parent to raise with
    the point it belongs to). The field itself stays in the cache (and in this process, to
    start the next solve from: ``core.flow.build_flow``)."""
    import os

    from swarmcli.core.flow.fem import keep_setups
    from swarmcli.errors import SwarmError
    from swarmcli.session import flowstore

    keep_setups()  # the next job on this worker is likely the next speed on the same mesh
    t0 = time.perf_counter()
    warnings: list[str] = []
    record: dict = {"index": job.index, "pid": os.getpid(), "warnings": warnings, "error": None}
    try:
        flow = flowstore.cached_flow(raster_of(job.settings), flowstore.spec_of(job.settings),
                                     True, None, warnings.append)
    except SwarmError as e:
        return {**record, "error": e, "seconds": time.perf_counter() - t0}
    return {**record, "key": flow.info["key"], "solved": not flow.info["cached"],
            "seconds": time.perf_counter() - t0, "newton_steps": flow.info.get("newton_steps"),
            "newton_start": flow.info.get("newton_start")}
