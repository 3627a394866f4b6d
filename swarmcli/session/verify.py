"""Digital-shadow check of a session log: run the engine again from what the log recorded.

``verify_log`` rebuilds the session from the log alone: the network (its file's text), the
parameters, the start, the goal, the flow field (from the solve cache, or solved again from the
same spec, or a given field file, each checked against the recorded flow key) and, per trial,
the seed (the one its trial-start event names, else seed + trial - 1, as the live loop does).
It places the chains, then runs one major step per recorded frame under the frame's recorded
gradient, and compares every frame's positions (rounded to whole micrometres as the log stores
them) and statuses with the recording (a subsampled log: the sample's, and every chain's counts
per frame). On the same software version and machine the largest
difference is exactly zero; anything else means the log, the software or the machine differ.
A 3-D session's log (version 4) is re-run by ``verify3d``, compared by the same
``frame_check``.
"""

from __future__ import annotations

import re
from collections.abc import Callable
from dataclasses import replace
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from swarmcli.errors import FlowFieldError, LogFileError
from swarmcli.session.frame_check import (
    TrialCheck,
    VerifyResult,
    _compare,
    _gradient_T_per_m,
    _seeds,
    logged_setup,
    refuse_thinned,
)

if TYPE_CHECKING:
    from swarmcli.session.settings import SeededStart


def _rig(r):
    """The rig a version-3 log was steered through (session.coils.TrialRig), read again from
    its source and options; refused where the calibration there is not the one recorded
    (its SHA-256). None for a log without a rig."""
    rig = r.rig
    if rig is None:
        return None
    from swarmcli.session.coils import trial_rig

    again = trial_rig(str(rig.get("source")), rig.get("max_current_A"), rig.get("coil_tau_s"),
                      rig.get("target"), bool(rig.get("allow_extrapolation")))
    if again is None or again.calibration.sha256 != rig.get("sha256"):
        raise LogFileError(f"log {r.path} was steered through rig {rig.get('source')!r} "
                           f"(sha256 {str(rig.get('sha256'))[:12]}...), which is not the "
                           "calibration found there now; allowed: the same calibration")
    return again


def verify_log(path: str | Path, *, flow_field: str | Path | None = None,
               use_cache: bool = True, progress: Callable[[str], None] | None = None,
               warn: Callable[[str], None] | None = None,
               seeded_start: Callable[[str, Path], SeededStart] | None = None) -> VerifyResult:
    """Re-run the session of the log at ``path`` and compare it frame by frame.
    ``seeded_start(start, folder)``: the start a session seeded from a filmed frame recorded
    (``experiment.seed.from_label``, given by the CLI: the experiment layer is above this
    one); without it such a session is refused by its start's name."""
    from swarmcli.core.engine.simulation import Simulation
    from swarmcli.replay.reader import LogReader

    with LogReader(path) as r:
        if r.frames == 0:
            raise LogFileError(f"log {r.path} has no frames to verify")
        if r.dims == 3:  # a session in a 3-D network (log-v4.md): a TubeTrial re-run
            from swarmcli.session.verify3d import verify_tubes

            return verify_tubes(r, flow_field=flow_field)
        params, raster = _setup(r)
        refuse_thinned(r, params.major_period_s)  # before a flow is solved for nothing
        flow, where = _flow(r, raster, params, flow_field, use_cache, progress, warn)
        if params.pulse_amplitude > 0.0 and flow.model == "navier-stokes":
            from swarmcli.core.flow.field import FlowSpec
            from swarmcli.session import flowstore

            spec = FlowSpec(flow.model, flow.inlet_speed_m_per_s, params.mesh_size_m,
                            params.viscosity_Pa_s, params.fluid_density_kg_m3)
            flow = flowstore.with_pulse_fields(raster, flow, spec, params, use_cache, progress,
                                               warn)
        result = VerifyResult(r.path, where, str(r.attrs.get("software_version", "?")))
        seeds = _seeds(r, params.seed)
        dtype, offset = r.encoding
        start = str(r.attrs["start"])
        seeded = (seeded_start(start, r.path.parent)
                  if seeded_start is not None and start.startswith("experiment:") else None)
        rig = _rig(r)
        for span in r.spans():
            seed = seeds.get(span.trial, params.seed + span.trial - 1)
            positions = None if seeded is None else seeded.draw(raster, params.particles, seed)
            trial_params = replace(params, seed=seed)
            sim = Simulation(trial_params, raster, flow, start=start, goal=r.goal,
                             positions=positions,
                             drive=None if rig is None else rig.drive(trial_params,
                                                                      raster.network))
            check = TrialCheck(span.trial, seed, span.frames)
            result.trials.append(check)
            t0 = span.start_time_s
            encoded = np.empty((r.columns, 2), dtype=dtype)
            # a subsampled log: the sample's positions and statuses, every chain's counts
            names = ("time", "gradient", "positions", "status",
                     *(("counts",) if r.subsampled else ()))
            for i0, block in r.blocks(span.first_frame, span.end, names=names):
                for k in range(len(block["time"])):
                    i = i0 + k
                    if i > span.first_frame:
                        gx, gy = _gradient_T_per_m(block["gradient"][k])
                        sim.major_step((gx, gy))
                    _compare(check, i, sim, block, k, t0, offset, dtype, encoded, r.sample)
        return result


def _setup(r):
    """Parameters and raster of the logged session, with the network checked by its hash."""
    from swarmcli.core.grid.raster import rasterise
    from swarmcli.core.network.vessels import parse_network

    params, network = logged_setup(r, parse_network, "network")
    return params, rasterise(network, params.grid_spacing_m)


def _flow(r, raster, params, flow_field, use_cache, progress, warn):
    """The flow field of the logged session and where it came from; refused (one line) when
    it cannot be reproduced."""
    from swarmcli.core.flow.field import FEM_MODELS, FLOW_MODELS, FlowSpec
    from swarmcli.session import flowstore

    model = str(r.attrs.get("flow_model", ""))
    speed = float(r.attrs.get("flow_inlet_speed_m_per_s", 0.0))
    key = str(r.attrs.get("flow_key", ""))
    if flow_field is not None:
        flow = flowstore.load_field(flow_field, raster)
        got = str(flow.info.get("key", ""))
        if got != key or flow.model != model:
            raise FlowFieldError(f"flow field {flow_field} is not the field of log {r.path} "
                                 f"(key {got or 'none'!r}, model {flow.model!r}; the log's: key "
                                 f"{key or 'none'!r}, model {model!r})")
        return flow, f"from {flow_field}"
    cached = flowstore.cache_dir() / "flow" / f"{key}.npz"
    if key and use_cache and cached.is_file():
        try:
            flow = flowstore.load_field(cached, raster)
            if flow.model == model:
                return flow, f"{model}, from the cache ({cached.name})"
        except FlowFieldError as e:
            if warn:
                warn(f"ignoring a damaged cache file ({e})")
    spec = None
    if model in FLOW_MODELS:
        spec = FlowSpec(model, speed, params.mesh_size_m, params.viscosity_Pa_s,
                        params.fluid_density_kg_m3)
    if spec is not None and (spec.key(raster) == key or (not key and model not in FEM_MODELS)):
        flow = flowstore.cached_flow(raster, spec, use_cache, progress, warn)
        how = "built again" if model not in FEM_MODELS else "solved again"
        return flow, f"{model}, {how} from the recorded spec"
    source = r.parameters.get("flow-field") or _info_source(r)
    what = f" (it came from {source})" if source else ""
    raise FlowFieldError(
        f"log {r.path}: its flow field (model {model!r}, key {key or 'none'!r}) cannot be "
        f"reproduced{what}: it is not in the flow cache and its recorded spec does not give that "
        "key; pass the field file with --flow-field FILE")


def _info_source(r) -> str:
    info = r.attrs.get("flow_info", "")
    m = re.search(r'"source":\s*"([^"]*)"', str(info))
    return m[1] if m else ""


