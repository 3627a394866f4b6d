"""A sweep's plan: the trial settings of every grid point, checked and with its flow fields
solved before any trial runs.

Settings are layered as in ``swarm steer``, with a preset below the config file: defaults <
preset < config file < options < the point's values. Every point is resolved and built once
in the parent (network, goal, start, step length), so a bad point fails before the sweep
starts, and every flow field the sweep needs is solved into the cache, so workers only read it.
The fields not in the cache yet are solved in parallel on the sweep's workers (processes or
Dask workers), one solve per cache key, each starting from the nearest solved speed.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

from swarmcli.core.flow.field import pulse_speeds
from swarmcli.device.autopilot import (
    autopilot_names,
    check_autopilot,
    operator_spec,
    split_operator,
)
from swarmcli.errors import ConfigError, ParameterError, SwarmError
from swarmcli.session.settings import TrialSettings, load_config, resolve
from swarmcli.sweep import grid
from swarmcli.sweep.executor import Backend
from swarmcli.sweep.worker import FlowJob, PointJob, flow_key, prepared, raster_of

DEFAULT_TRIALS = 10
LOG_SCALE = (2000, 20000, False)  # large-swarm logs: sample, threshold, full (as steer)


@dataclass(frozen=True)
class PlannedPoint:
    point: grid.Point
    controller: str
    options: dict[str, Any]  # the user-level settings, as options of swarm steer
    settings: TrialSettings


@dataclass(frozen=True)
class SweepPlan:
    axes: tuple[grid.Axis, ...]
    preset: str | None
    trials: int
    controller: str
    seed: int
    points: tuple[PlannedPoint, ...]
    fixed: dict[str, Any]  # every fixed setting, resolved (defaults included), user units
    logs: bool = True
    log_every: int = 1
    log_scale: tuple[int, int, bool] = LOG_SCALE  # large swarms: sample, threshold, full

    @property
    def total_trials(self) -> int:
        return len(self.points) * self.trials

    def settings(self) -> dict[str, Any]:
        """What makes two sweeps the same sweep (stored in the manifest, compared on resume)."""
        return {"controller": self.controller, "seed": self.seed, "trials": self.trials,
                "preset": self.preset, "axes": {a.key: list(a.values) for a in self.axes},
                "fixed": self.fixed, "logs": self.logs, "log_every": self.log_every,
                "log_scale": list(self.log_scale)}

    def seeds(self, p: PlannedPoint) -> list[tuple[int, int]]:
        return [(i, grid.trial_seed(self.seed, p.point.values, i)) for i in range(self.trials)]

    def job(self, p: PlannedPoint, trials, log_dir: str | None,
            numba_threads: int | None = None, batch: bool = True) -> PointJob:
        return PointJob(p.point.index, p.point.label, p.settings, p.controller, tuple(trials),
                        log_dir if self.logs else None, self.log_every, numba_threads,
                        self.log_scale, batch, str(p.point.values.get(PARTICIPANT, "")))


def resolved_user(settings: TrialSettings) -> dict[str, Any]:
    """Every setting of a trial in user units (no seed, no input)."""
    out = {"network": settings.network, "goal": settings.goal, "start": settings.start,
           "flow-model": settings.flow_model, "flow-field": settings.flow_field}
    out.update(settings.params.to_user())
    out.pop("seed")
    return out


def make_plan(options: dict[str, Any], config: str | Path | None = None, *,
              vary: list[str] | None = None, presets: list[str] | None = None,
              trials: int | None = None, controller: str | None = None,
              seed: int | None = None, logs: bool = True, log_every: int = 1,
              log_scale: tuple[int, int, bool] = LOG_SCALE,
              participants: int | None = None) -> SweepPlan:
    """The plan of a sweep from the options of ``swarm sweep`` (None: not given);
    ``participants``: a cohort of that many simulated participants (--controller operator),
    an axis of its own."""
    from swarmcli.core.control.autopilots import DEFAULT_AUTOPILOT

    preset = grid.preset_of(presets)
    given = {k.replace("_", "-"): v for k, v in options.items() if v is not None}
    axes = grid.axes_of(vary, preset, set(given))
    if participants is not None:
        if participants < 1:
            raise ParameterError(f"--participants {participants}; allowed: at least 1")
        if any(a.key == PARTICIPANT for a in axes):
            raise ParameterError("--participants and --vary participant conflict; allowed: "
                                 "one of them")
        axes = (grid.Axis(PARTICIPANT, tuple(participant_label(j)
                                            for j in range(1, participants + 1))), *axes)
    layered = dict(load_config(config)) if config is not None else {}
    if "input" in layered:
        kind, _, name = str(layered.pop("input")).partition(":")
        if kind != "autopilot":
            raise ConfigError(f"config file {config}: input = {kind!r}; a sweep's input is its "
                              "autopilot: allowed: autopilot[:NAME], or leave input out")
        controller = controller or name or None
    if seed is None:
        seed = int(layered.get("seed", 0))
    layered.pop("seed", None)
    controller = controller or DEFAULT_AUTOPILOT
    if controller.partition(":")[0] not in autopilot_names():
        raise ParameterError(f"--controller {controller!r} is unknown; allowed: "
                             f"{', '.join(autopilot_names())}")
    try:
        check_autopilot(controller)
    except ParameterError as e:
        raise ParameterError(f"--controller {controller!r}: {e}") from None
    trials = trials or (preset.trials if preset else DEFAULT_TRIALS)
    if trials < 1:
        raise ParameterError(f"--trials {trials}; allowed: at least 1")
    if log_every < 1:
        raise ParameterError(f"--log-every {log_every}; allowed: at least 1")
    if log_scale[0] < 1 or log_scale[1] < 0:
        raise ParameterError(f"--log-sample {log_scale[0]} / --log-threshold {log_scale[1]}; "
                             "allowed: a sample of at least 1 chain, a threshold >= 0")
    base = {**(preset.fixed if preset else {}), **layered, **given}
    planned = []
    for point in grid.points(axes, trials):
        values = point.values
        ctrl = values.pop("controller", controller)
        who = values.pop(PARTICIPANT, None)
        if who is not None:
            ctrl = with_participant(ctrl, who, int(seed), point.label)
        ctrl = with_operator(ctrl, values, point.label)
        opts = {**base, **values}
        try:
            settings = resolve({**opts, "input": f"autopilot:{ctrl}"})
        except SwarmError as e:
            raise type(e)(f"sweep point {point.label}: {e}") from None
        planned.append(PlannedPoint(point, ctrl, opts, settings))
    axis_keys = {a.key for a in axes}
    try:
        base_settings = resolve(base)
    except SwarmError:  # valid only with the points' values (e.g. a long duration, varied dt)
        base_settings = planned[0].settings
    fixed = {k: v for k, v in resolved_user(base_settings).items() if k not in axis_keys}
    return SweepPlan(axes, preset.name if preset else None, trials, controller, int(seed),
                     tuple(planned), fixed, logs, log_every, tuple(log_scale))


PARTICIPANT = "participant"  # the axis of --participants: p01, p02, ...


def participant_label(number: int) -> str:
    return f"p{number:02d}"


def with_participant(controller: str, who: str, seed: int, label: str) -> str:
    """The operator of simulated participant ``who`` (``p07``) of the sweep's cohort: its own
    drawn limits (device.operator.participant_settings), the point's settings over them."""
    from swarmcli.device.operator import participant_settings

    name, _, rest = controller.partition(":")
    if name != "operator":
        raise ParameterError(f"--participants draws simulated participants of --controller "
                             f"operator, not {name!r}; allowed: --controller operator")
    drawn = participant_settings(seed, int(who.lstrip("p")))
    drawn.update(split_operator(rest, controller))
    return operator_spec(drawn)


def with_operator(controller: str, values: dict[str, Any], label: str) -> str:
    """The point's autopilot with its ``operator.KEY`` values (taken out of ``values``) as
    the simulated operator's settings: ``operator:KEY=VALUE,...``."""
    mine = {k.removeprefix(grid.OPERATOR_PREFIX): values.pop(k) for k in list(values)
            if k.startswith(grid.OPERATOR_PREFIX)}
    if not mine:
        return controller
    name, _, rest = controller.partition(":")
    if name != "operator":
        raise ParameterError(f"sweep point {label}: operator.* values are for --controller "
                             f"operator, not {name!r}")
    settings = split_operator(rest, controller)
    settings.update({k: grid._text(v) for k, v in mine.items()})
    return operator_spec(settings)


def prepare(plan: SweepPlan, say: Callable[[str], None] | None = None,
            progress: Callable[[str], None] | None = None,
            warn: Callable[[str], None] | None = None,
            backend: Backend | None = None, pool: Any = None) -> list[str]:
    """Solve (or find in the cache) every flow field of the plan, then build every point's
    trial once to check its network, goal, start and step length. Returns the outlets of the
    sweep's networks, in order.

    With a ``backend`` of several workers, the fields not in the cache (two at least) are
    solved in parallel on its workers first (``solve_in_parallel``); else, and for the rest,
    one after another here (None: here, as one worker); ``pool``: the backend's open
    ``executor.local_pool``, if the caller holds one."""
    from swarmcli.core.engine.simulation import Simulation
    from swarmcli.core.network.vessels import load_network

    networks: dict[str, object] = {}
    for p in plan.points:  # goals and starts first: before any flow is solved
        s = p.settings
        if s.flow_field is None or "network" in s.given:
            def names(s=s):
                if s.network not in networks:
                    networks[s.network] = load_network(s.network)
                net = networks[s.network]
                net.check_goal(net.goal if s.goal is None else s.goal)
                net.start_plan(s.start)
            _checked(p, names)
    groups: dict[tuple, list[PlannedPoint]] = {}
    for p in [*plan.points, *pulse_companions(plan.points)]:
        groups.setdefault(flow_key(p.settings), []).append(p)
    solved = set()
    if backend is not None and backend.kind != "serial":
        solved = solve_in_parallel(list(groups.values()), backend, say, warn, pool)
    outlets: list[str] = []
    for k, group in enumerate(groups.values(), 1):
        s = group[0].settings
        if k in solved:  # said when it was solved; read from the cache, quietly
            _checked(group[0], lambda s=s: prepared(s, None, warn))
        else:
            if say is not None:
                source = s.flow_field or field_words(s, list(groups.values()))
                say(f"flow field {k}/{len(groups)}: {source} in {s.network}")
            _checked(group[0], lambda s=s: prepared(s, progress, warn))
        for p in group:
            def check(p=p):
                raster, flow, params = prepared(p.settings)
                Simulation(replace(params, particles=min(params.particles, 64)), raster, flow,
                           start=p.settings.start, goal=p.settings.goal)
                return raster.network.outlets
            for name in _checked(p, check):
                if name not in outlets:
                    outlets.append(name)
    return outlets


FIELD_SETTINGS = (("grid", "grid_spacing_m", 1e6, "um"), ("mesh", "mesh_size_m", 1e3, "mm"))


def field_words(s: TrialSettings, groups: list[list[PlannedPoint]]) -> str:
    """A field of the groups in words: its model and speed, and its grid and mesh where the
    groups' fields differ in them (a sensitivity study solves several at one speed)."""
    p = s.params
    varied = [(name, attr, scale, unit) for name, attr, scale, unit in FIELD_SETTINGS
              if len({getattr(g[0].settings.params, attr) for g in groups}) > 1]
    more = [f"{name} {getattr(p, attr) * scale:g} {unit}" for name, attr, scale, unit in varied]
    return f"{s.flow_model} at {p.flow_m_per_s:g} m/s" + (f" ({', '.join(more)})" if more
                                                          else "")


def pulse_companions(points: tuple[PlannedPoint, ...]) -> list[PlannedPoint]:
    """The points' steady twins at the other inlet speeds their pulsatile Navier-Stokes
    inflows need (v_f (1 - A) and v_f (1 + A): engine.Pulse), so that those fields are solved
    with the sweep's others, in parallel, before any trial runs."""
    out = []
    for p in points:
        s, a = p.settings, p.settings.params.pulse_amplitude
        if a == 0.0 or s.flow_field is not None or s.flow_model != "navier-stokes":
            continue
        for speed in pulse_speeds(s.params.flow_m_per_s, a):
            if speed > 0.0:
                params = replace(s.params, flow_m_per_s=speed, pulse_amplitude=0.0)
                out.append(replace(p, settings=replace(s, params=params)))
    return out


def solve_in_parallel(groups: list[list[PlannedPoint]], backend: Backend,
                      say: Callable[[str], None] | None = None,
                      warn: Callable[[str], None] | None = None,
                      pool: Any = None) -> set[int]:
    """Solve the finite element fields of the groups (points that share a flow field, numbered
    from 1) that are not in the cache, on the backend's workers, each into the cache; one
    solve per cache key (``FlowSpec.key``), however many groups need it. Fewer than two such
    fields: nothing is done here. Returns the numbers of the groups whose field is now in the
    cache (a remote cluster that does not share this machine's cache leaves them to solve
    here). Each field's line is said when it is done."""
    from swarmcli.core.flow.field import FEM_MODELS
    from swarmcli.session import flowstore
    from swarmcli.sweep.executor import solve_flows

    wanted: dict[str, list[int]] = {}  # cache key -> groups
    first: dict[str, tuple[PlannedPoint, float]] = {}  # cache key -> a point, its Re (1 mm)
    for k, group in enumerate(groups, 1):
        p = group[0]
        s = p.settings
        if s.flow_field is not None or s.flow_model not in FEM_MODELS:
            continue
        spec = flowstore.spec_of(s)
        raster = _checked(p, lambda s=s: raster_of(s))
        key = spec.key(raster)
        if key not in wanted and flowstore.cache_path(raster, spec).is_file():
            continue
        wanted.setdefault(key, []).append(k)
        if key not in first:
            re = spec.density_kg_m3 * spec.inlet_speed_m_per_s / spec.viscosity_Pa_s
            first[key] = (p, re)
    if len(wanted) < 2:
        return set()
    keys = _continuation_order(first, backend.workers or len(first))
    jobs = [FlowJob(wanted[key][0], first[key][0].settings) for key in keys]
    number = {job.index: key for job, key in zip(jobs, keys, strict=True)}
    if say is not None:
        say(f"flow fields: {len(jobs)} of {len(groups)} not in the cache; solving them in "
            f"parallel on {backend.describe()}")
    done: set[int] = set()

    def on_solved(job: FlowJob, record: dict) -> None:
        if record.get("error") is not None:  # as the serial path says it: with the point
            e = record["error"]
            label = groups[job.index - 1][0].point.label
            raise type(e)(f"sweep point {label}: {e}") from None
        for text in record["warnings"]:
            if warn is not None:
                warn(text)
        if say is not None:
            s = job.settings
            how = (f": {record['newton_steps']} Newton steps from "
                   f"{_start_words(record['newton_start'])}"
                   if record.get("newton_steps") is not None else "")
            verb = "solved" if record["solved"] else "found in the cache"
            also = [f"{k}/{len(groups)}" for k in wanted[number[job.index]][1:]]
            same = f" (and {', '.join(also)}, the same field)" if also else ""
            say(f"flow field {job.index}/{len(groups)}{same}: {field_words(s, groups)} in "
                f"{s.network}: {verb} in "
                f"{record['seconds']:.1f} s by worker process {record['pid']}{how}")
        done.update(wanted[number[job.index]])

    solve_flows(jobs, backend, on_solved, pool)
    shared = set()
    for k in done:
        s = groups[k - 1][0].settings
        if flowstore.cache_path(raster_of(s), flowstore.spec_of(s)).is_file():
            shared.add(k)
    if say is not None and len(shared) < len(done):
        say(f"flow fields: {len(done) - len(shared)} solved by the workers are not in this "
            f"machine's cache ({flowstore.cache_dir()}); solving them here")
    return shared


def _start_words(start: str | None) -> str:
    return "Stokes" if start in (None, "stokes") else f"the field at {start}"


def _continuation_order(first: dict[str, tuple[PlannedPoint, float]], workers: int) -> list[str]:
    """The order to hand out the solves so that each can start from a solved neighbour: per
    network and mesh, the speeds in order, cut into one run per worker, taken in turns (the
    workers start at the head of each run and go on along it)."""
    by_mesh: dict[tuple, list[str]] = {}
    for key, (p, _) in first.items():
        s = p.settings
        by_mesh.setdefault((s.network, s.params.grid_spacing_m, s.params.mesh_size_m),
                           []).append(key)
    runs: list[list[str]] = []
    for keys in by_mesh.values():
        keys.sort(key=lambda key: first[key][1])
        n = max(1, min(workers, len(keys)))
        size = -(-len(keys) // n)
        runs += [keys[i:i + size] for i in range(0, len(keys), size)]
    order = []
    for i in range(max(len(r) for r in runs)):
        order += [r[i] for r in runs if i < len(r)]
    return order


def _checked(p: PlannedPoint, work):
    try:
        return work()
    except SwarmError as e:
        raise type(e)(f"sweep point {p.point.label}: {e}") from None
