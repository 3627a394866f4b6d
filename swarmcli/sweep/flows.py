"""A sweep's flow fields: which it needs, which are missing, and the check of every point.

Part of the plan (what to run), computed once per sweep and handed on: ``field_groups`` groups
the points that share a field (their pulse companions too); ``missing`` turns the finite
element fields of those groups that are not in the cache into ``worker.FlowJob``s, one per
cache key, in the order that lets each solve start from a solved neighbour; a ``Solves``
takes each job's record (the executor's callback) and says it; ``check_points`` then reads
every field (solving here those still missing) and builds every point's trial once, so a bad
network, goal, start or step length fails before any trial runs. Nothing here runs a job on
a worker: ``study`` hands the FlowJobs to ``executor.run_tasks``.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field, replace
from typing import Any

from swarmcli.core.flow.field import pulse_speeds
from swarmcli.device.autopilot import autopilot_names
from swarmcli.errors import ParameterError, SwarmError
from swarmcli.session.settings import TrialSettings, is_3d
from swarmcli.sweep.plan import PlannedPoint, SweepPlan
from swarmcli.sweep.worker import (
    FlowJob,
    field_document,
    flow_key,
    prepared,
    raster_of,
)

Say = Callable[[str], None]
Group = list[PlannedPoint]  # points that share one flow field; groups are numbered from 1


def check_names(plan: SweepPlan) -> None:
    """Every point's network loads and names its goal and start, its flow model is known and
    its flow-field file is one (before any flow is solved, and before a line is said)."""
    from swarmcli.core.flow.field import FLOW_MODELS
    from swarmcli.core.network.vessels import load_network

    networks: dict[str, Any] = {}
    fields: set[str] = set()
    for p in plan.points:
        s = p.settings
        if is_3d(s):
            _checked(p, lambda p=p: check_tube_point(p))
            continue
        if s.flow_field is not None and s.flow_field not in fields:
            _checked(p, lambda s=s: field_document(s.flow_field))
            fields.add(s.flow_field)
        elif s.flow_field is None and s.flow_model not in FLOW_MODELS:
            _checked(p, lambda s=s: _unknown_model(s.flow_model, FLOW_MODELS))
        if s.flow_field is None or "network" in s.given:
            def names(s=s):
                if s.network not in networks:
                    networks[s.network] = load_network(s.network)
                net = networks[s.network]
                net.check_goal(net.goal if s.goal is None else s.goal)
                net.start_plan(s.start)
            _checked(p, names)


def check_tube_point(p: PlannedPoint) -> None:
    """A point in a 3-D network: what a 3-D trial cannot take refused in one line, as ``swarm
    steer`` refuses it (``session.tubes3d.check_tube_trial``: a rig, the cuda backend, a flow
    model, a start other than the clump, an outlet the network lacks as the goal; the
    engine: floor friction, too long a minor step), and an autopilot with no 3-D counterpart
    (greedy, operator and so a cohort)."""
    from swarmcli.device.autopilot3d import NAMES_3D

    tube_check_trial(p.settings)
    if p.controller not in NAMES_3D:
        name = p.controller.partition(":")[0]  # a cohort's operator: its name, not its limits
        allowed = [n for n in NAMES_3D if n in autopilot_names()]
        raise ParameterError(f"--controller {name!r}: network {p.settings.network!r} is 3-D; "
                             f"allowed: {', '.join(allowed)} (the route's centre line; greedy "
                             "and operator, and so --participants, are 2-D only)")


def tube_check_trial(s: TrialSettings):
    """The ``TubeTrial`` of a 3-D point with at most 64 chains, built to check what only the
    engine refuses (floor-friction, a minor step too long for the narrowest lumen)."""
    from swarmcli.session.tubes3d import check_tube_trial, tube_trial

    few = replace(s, params=replace(s.params, particles=min(s.params.particles, 64)))
    return tube_trial(few, check_tube_trial(few))


def check_tube_points(plan: SweepPlan, say: Say | None = None) -> list[str]:
    """The outlets of the sweep's 3-D networks, in order; the first 3-D point's trial (checked
    by ``check_names``) takes a major step, so that the 3-D minor loop is compiled (or loaded
    from numba's cache) here, once, before the workers need it."""
    from swarmcli.core.network.tubes import load_any

    outlets: list[str] = []
    networks: dict[str, Any] = {}
    for p in plan.points:
        s = p.settings
        if not is_3d(s):
            continue
        if not networks:  # the first 3-D point: its trial compiles the minor loop
            if say is not None:
                flow = ("resistance-network Poiseuille flow in its tubes"
                        if s.flow_field is None else f"the 3-D CFD table {s.flow_field}")
                say(f"3-D network {s.network}: {flow} (no flow field to solve)")
            _checked(p, lambda s=s: tube_check_trial(s)).major_step((0.0, 0.0, 0.0))
        if s.network not in networks:  # each network once: its points were checked
            networks[s.network] = _checked(p, lambda s=s: load_any(s.network))
        outlets += [name for name in networks[s.network].outlets if name not in outlets]
    return outlets


def _unknown_model(model: str, known: tuple[str, ...]) -> None:
    raise ParameterError(f"flow model {model!r} is not known; allowed: {', '.join(known)}")


def field_groups(plan: SweepPlan) -> list[Group]:
    """The plan's points (and their pulse companions) grouped by the flow field they need;
    points in a 3-D network need none (``check_tube_points``)."""
    groups: dict[tuple, Group] = {}
    flat = tuple(p for p in plan.points if not is_3d(p.settings))
    for p in [*flat, *pulse_companions(flat)]:
        groups.setdefault(flow_key(p.settings), []).append(p)
    return list(groups.values())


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


@dataclass
class Solves:
    """The missing finite element fields of the groups as FlowJobs (``jobs``: one per cache
    key, each numbered by the first group that needs it; ``serves``: job number -> every group
    it serves), and what their records have told: called with each record (``worker.
    solve_flow_job``), it says the field's line and raises a failed solve's error with its
    point; ``done``: the groups solved so far."""

    groups: list[Group]
    jobs: list[FlowJob]
    serves: dict[int, list[int]]
    say: Say | None = None
    warn: Say | None = None
    done: set[int] = field(default_factory=set)

    def __call__(self, record: dict) -> None:
        k = record["index"]
        if record.get("error") is not None:  # as the serial path says it: with the point
            e = record["error"]
            raise type(e)(f"sweep point {self.groups[k - 1][0].point.label}: {e}") from None
        for text in record["warnings"]:
            if self.warn is not None:
                self.warn(text)
        if self.say is not None:
            s, n = self.groups[k - 1][0].settings, len(self.groups)
            how = (f": {record['newton_steps']} Newton steps from "
                   f"{_start_words(record['newton_start'])}"
                   if record.get("newton_steps") is not None else "")
            verb = "solved" if record["solved"] else "found in the cache"
            also = [f"{j}/{n}" for j in self.serves[k][1:]]
            same = f" (and {', '.join(also)}, the same field)" if also else ""
            self.say(f"flow field {k}/{n}{same}: {field_words(s, self.groups)} in "
                     f"{s.network}: {verb} in "
                     f"{record['seconds']:.1f} s by worker process {record['pid']}{how}")
        self.done.update(self.serves[k])

    def in_cache(self) -> set[int]:
        """The groups done whose field this machine's cache holds now (a remote cluster that
        does not share the cache leaves the others to solve here)."""
        from swarmcli.session import flowstore

        out = set()
        for k in self.done:
            s = self.groups[k - 1][0].settings
            if flowstore.cache_path(raster_of(s), flowstore.spec_of(s)).is_file():
                out.add(k)
        return out


def missing(groups: list[Group], workers: int | None = None, say: Say | None = None,
            warn: Say | None = None) -> Solves:
    """The finite element fields of the groups not in the cache, one job per cache key
    (``FlowSpec.key``) however many groups need it, in ``continuation_order`` for ``workers``
    (None: as many as fields); ``say`` and ``warn`` get the lines of their records."""
    from swarmcli.core.flow.fem import solver_reynolds_number
    from swarmcli.core.flow.field import FEM_MODELS
    from swarmcli.session import flowstore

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
            first[key] = (p, solver_reynolds_number(spec.inlet_speed_m_per_s,
                                                    spec.viscosity_Pa_s, spec.density_kg_m3))
    keys = continuation_order(first, workers or len(first)) if first else []
    jobs = [FlowJob(wanted[key][0], first[key][0].settings) for key in keys]
    return Solves(groups, jobs, {wanted[key][0]: wanted[key] for key in keys}, say, warn)


def check_points(groups: list[Group], solved: set[int], say: Say | None = None,
                 progress: Say | None = None, warn: Say | None = None) -> list[str]:
    """Read every group's field (``solved``: the groups whose field was just solved into the
    cache, read quietly; the others are said, and solved here if missing, one after another,
    with ``progress``), then build every point's trial once. Returns the outlets of the
    sweep's networks, in order."""
    from swarmcli.core.engine.simulation import Simulation

    outlets: list[str] = []
    for k, group in enumerate(groups, 1):
        s = group[0].settings
        if k in solved:  # said when it was solved; read from the cache, quietly
            _checked(group[0], lambda s=s: prepared(s, None, warn))
        else:
            if say is not None:
                source = s.flow_field or field_words(s, groups)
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


def field_words(s: TrialSettings, groups: list[Group]) -> str:
    """A field of the groups in words: its model and speed, and its grid and mesh where the
    groups' fields differ in them (a sensitivity study solves several at one speed)."""
    p = s.params
    varied = [(name, attr, scale, unit) for name, attr, scale, unit in FIELD_SETTINGS
              if len({getattr(g[0].settings.params, attr) for g in groups}) > 1]
    more = [f"{name} {getattr(p, attr) * scale:g} {unit}" for name, attr, scale, unit in varied]
    return f"{s.flow_model} at {p.flow_m_per_s:g} m/s" + (f" ({', '.join(more)})" if more
                                                          else "")


def _start_words(start: str | None) -> str:
    return "Stokes" if start in (None, "stokes") else f"the field at {start}"


def continuation_order(first: dict[str, tuple[PlannedPoint, float]], workers: int) -> list[str]:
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
