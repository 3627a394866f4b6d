"""What every trial shares before it runs: the raster and flow field, the engine, the log.

Headless trials, live sessions, sweeps and ``replay --verify`` all build their trial here, so
a trial is set up the same way whichever command runs it.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, replace
from typing import TYPE_CHECKING, Any

from swarmcli.core.flow.field import FlowField
from swarmcli.core.grid.raster import Raster, grid_of, rasterise
from swarmcli.core.model.params import Params
from swarmcli.core.network.vessels import Network, load_network
from swarmcli.device.inputs import GradientSource
from swarmcli.errors import ParameterError
from swarmcli.replay.meta import LogRequest
from swarmcli.session.settings import TrialSettings

if TYPE_CHECKING:  # the engine (numba) loads when a trial is built, not for a flow look-up
    from swarmcli.core.engine.simulation import Simulation


@dataclass(frozen=True)
class CheckedTrial:
    """A trial's network, and its field file as read (``doc``; None without one), checked."""

    network: Network
    doc: dict | None = None


def check_trial(settings: TrialSettings) -> CheckedTrial:
    """The trial's inputs that take a fraction of a second to check, checked before anything
    slow starts (the kernels' compile, a flow solve): the network or the field file and the
    network it holds, the goal, the start and the grid (a network too narrow for the grid
    spacing). ``prepare_flow(checked=...)`` goes on from it without reading anything again."""
    from swarmcli.session import flowstore

    doc = None  # the field file, read once (it may be large): for its network and its field
    if settings.flow_field is not None and "network" not in settings.given:
        doc = flowstore.read_field(settings.flow_field)
        network = flowstore.field_network(settings.flow_field, doc)
    else:
        network = load_network(settings.network)
    network.check_goal(network.goal if settings.goal is None else settings.goal)
    if settings.start_from is None:
        network.start_plan(settings.start)
    else:  # a start seeded from a filmed frame: registered to this network, in its lumen
        settings.start_from.check(network)
    grid_of(network, settings.params.grid_spacing_m)
    if settings.rig is not None:  # the network within the calibrated volume
        settings.rig.drive(settings.params, network)
    return CheckedTrial(network, doc)


def build_simulation(settings: TrialSettings, use_cache: bool = True,
                     progress: Callable[[str], None] | None = None,
                     warn: Callable[[str], None] | None = None, *,
                     checked: CheckedTrial | None = None) -> Simulation:
    """Load the network, rasterise it, get the flow field and place the particles
    (``checked``: what ``check_trial`` loaded already)."""
    raster, flow, params = prepare_flow(settings, use_cache, progress, warn, check_start=True,
                                        checked=checked)
    return trial_simulation(settings, raster, flow, params)


def trial_simulation(settings: TrialSettings, raster: Raster, flow: FlowField, params: Params,
                     trial: int = 1) -> Simulation:
    """The simulation of a session's trial (1, 2, ...): new start positions from seed +
    trial - 1 on the session's raster and flow field (drawn from the start configuration,
    or from the filmed frame of ``settings.start_from``)."""
    from swarmcli.core.engine.simulation import Simulation

    params = replace(params, seed=params.seed + trial - 1)
    seeded = settings.start_from
    drive = None if settings.rig is None else settings.rig.drive(params, raster.network)
    if seeded is None:
        return Simulation(params, raster, flow, start=settings.start, goal=settings.goal,
                          backend=settings.backend, drive=drive)
    return Simulation(params, raster, flow, start=seeded.label, goal=settings.goal,
                      positions=seeded.draw(raster, params.particles, params.seed),
                      backend=settings.backend, drive=drive)


def prepare_flow(settings: TrialSettings, use_cache: bool = True,
                 progress: Callable[[str], None] | None = None,
                 warn: Callable[[str], None] | None = None,
                 check_start: bool = False, checked: CheckedTrial | None = None,
                 ) -> tuple[Raster, FlowField, Params]:
    """The raster and flow field of a trial, and its parameters with the field's inlet speed.

    The flow field is a field file (``settings.flow_field``; its own network unless one is
    given), a cached solve or a fresh one (``use_cache=False``: neither read nor kept).
    ``checked``: the network and field file ``check_trial`` loaded and checked already.
    """
    from swarmcli.session import flowstore

    path = settings.flow_field
    if checked is None:
        if check_start:  # an unknown goal, start or grid fails before the raster is built
            checked = check_trial(settings)
        elif path is not None and "network" not in settings.given:
            doc = flowstore.read_field(path)
            checked = CheckedTrial(flowstore.field_network(path, doc), doc)
        else:
            checked = CheckedTrial(load_network(settings.network))
    network, doc = checked.network, checked.doc
    params = settings.params
    raster = rasterise(network, params.grid_spacing_m)
    if path is None:
        spec = flowstore.spec_of(settings)
        flow = flowstore.cached_flow(raster, spec, use_cache, progress, warn)
        return raster, flowstore.with_pulse_fields(raster, flow, spec, params, use_cache,
                                                   progress, warn), params
    for key in ("flow-model", "mesh-size", "fluid-density"):
        if key in settings.given:
            raise ParameterError(f"{key} and flow-field exclude each other: {key} is a setting "
                                 "of the flow solve, and the field file is the flow")
    flow = flowstore.load_field(path, raster, doc)
    speed = flow.inlet_speed_m_per_s
    # an imported table's inlet speed is its interpolated centre line: within 1%
    if "flow" in settings.given and abs(params.flow_m_per_s - speed) > 1e-9 + 0.01 * speed:
        raise ParameterError(
            f"flow = {params.flow_m_per_s:g} m/s, but flow field {path} has an inlet speed of "
            f"{speed:.6g} m/s; allowed: within 1% of it (or leave out flow)"
        )
    if warn and params.pulse_amplitude > 0 and flow.model == "navier-stokes":
        warn(f"flow field {path} is a Navier-Stokes field at one speed: the pulse scales it "
             "(without a field file, the fields at the pulse's speeds are solved)")
    solved_with = flow.info.get("viscosity_Pa_s")
    if warn and solved_with and abs(solved_with - params.viscosity_Pa_s) > 1e-12:
        warn(f"flow field {path} was solved with viscosity {solved_with:g} Pa*s; the drag "
             f"uses {params.viscosity_Pa_s:g} Pa*s")
    return raster, flow, replace(params, flow_m_per_s=speed)


def open_log(sim: Simulation, settings: TrialSettings, source: GradientSource, log: LogRequest,
             mode: str, camera: dict | None = None):
    """The session log a LogRequest asks for, described from ``sim`` (its network, flow,
    parameters and start), for a session of the given mode (headless, real-time, live);
    ``camera``: the camera's description (JSON), for a log with the camera's datasets and
    attribute (``swarm steer --camera``; log-camera.md)."""
    import json

    from swarmcli.replay import scale
    from swarmcli.replay.logfile import SessionWriter
    from swarmcli.replay.meta import default_log_path, from_simulation

    meta = from_simulation(sim, settings.input, source.kind,
                           participant=log.participant, trial=log.trial, note=log.note,
                           mode=mode)
    path = log.path
    if path is None:  # named after the network actually loaded (a flow field brings its own)
        path = default_log_path(sim.network.name)
        path.parent.mkdir(parents=True, exist_ok=True)
    n = sim.params.particles
    plan = scale.plan(n, meta.bounds_m, meta.seed, sample=log.sample, threshold=log.threshold,
                      full=log.full)
    coils: dict[str, Any] = {}
    if sim.drive is not None and settings.rig is not None:  # a version-3 log (log-v3.md)
        coils = {"coils": len(settings.rig.coils),
                 "attributes": {"rig": settings.rig.to_json()}}
    if camera is not None:
        coils.setdefault("attributes", {})["camera"] = json.dumps(camera, allow_nan=False)
    return SessionWriter(path, meta, n, scale=plan,
                         inlet_speed=sim.params.pulse_amplitude > 0.0, camera=camera is not None,
                         **coils)
