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
"""

from __future__ import annotations

import math
import re
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from swarmcli.errors import FlowFieldError, LogFileError

if TYPE_CHECKING:
    from swarmcli.session.settings import SeededStart

SEED_IN_TEXT = re.compile(r"\bseed (\d+)\b")


@dataclass
class TrialCheck:
    """How one trial's re-run compares with its recording."""

    trial: int
    seed: int
    frames: int
    max_diff_m: float = 0.0
    at_frame: int = -1  # where the largest difference is (-1: none)
    at_time_s: float = math.nan
    at_chain: int = -1
    status_mismatches: int = 0  # frames whose statuses differ
    first_status_frame: int = -1
    time_mismatches: int = 0  # frames whose recorded time is not the re-run's

    @property
    def ok(self) -> bool:
        return self.max_diff_m == 0 and self.status_mismatches == 0 and self.time_mismatches == 0

    def to_dict(self) -> dict:
        d = dict(self.__dict__)
        d["at_time_s"] = None if math.isnan(self.at_time_s) else self.at_time_s
        d["ok"] = self.ok
        return d


@dataclass
class VerifyResult:
    path: Path
    flow: str  # where the flow field came from
    software_version: str  # of the log
    trials: list[TrialCheck] = field(default_factory=list)

    @property
    def ok(self) -> bool:
        return all(t.ok for t in self.trials)

    @property
    def worst(self) -> TrialCheck | None:
        return max(self.trials, key=lambda t: t.max_diff_m, default=None)

    @property
    def max_diff_m(self) -> float:
        return max((t.max_diff_m for t in self.trials), default=0.0)

    def to_dict(self) -> dict:
        return {"log": str(self.path), "ok": self.ok, "max_diff_m": self.max_diff_m,
                "flow": self.flow, "software_version": self.software_version,
                "trials": [t.to_dict() for t in self.trials]}

    def text(self) -> str:
        lines = [f"verify {self.path}: re-ran {len(self.trials)} trial"
                 f"{'s' * (len(self.trials) != 1)} (recorded by swarm {self.software_version}; "
                 f"flow field {self.flow})"]
        for t in self.trials:
            line = (f"  trial {t.trial} (seed {t.seed}, {t.frames} frames): largest position "
                    f"difference {t.max_diff_m:.6g} m")
            if t.max_diff_m > 0:
                line += (f" ({t.max_diff_m * 1e6:.0f} um) at frame {t.at_frame} "
                         f"(t = {t.at_time_s:.3f} s), chain {t.at_chain}")
            if t.status_mismatches:
                line += (f"; statuses differ in {t.status_mismatches} frames, first at frame "
                         f"{t.first_status_frame}")
            if t.time_mismatches:
                line += f"; {t.time_mismatches} frame times differ"
            lines.append(line)
        w = self.worst
        if self.ok:
            lines.append("OK: the re-run reproduces the recording exactly (difference 0 m)")
        elif w is not None and w.max_diff_m > 0:
            lines.append(f"FAILED: largest position difference {w.max_diff_m:.6g} m in trial "
                         f"{w.trial}, frame {w.at_frame} (t = {w.at_time_s:.3f} s), chain "
                         f"{w.at_chain}")
        else:
            lines.append("FAILED: the re-run's statuses or times differ from the recording")
        return "\n".join(lines)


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
        params, raster = _setup(r)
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
                        sim.major_step(_gradient_T_per_m(block["gradient"][k]))
                    _compare(check, i, sim, block, k, t0, offset, dtype, encoded, r.sample)
        return result


def _setup(r):
    """Parameters and raster of the logged session, with the network checked by its hash."""
    from swarmcli.core.grid.raster import rasterise
    from swarmcli.core.model.params import Params
    from swarmcli.core.network.vessels import parse_network
    from swarmcli.errors import SwarmError

    values = {k: v for k, v in r.parameters.items() if v is not None}
    try:
        params = Params.from_user(values)
    except SwarmError as e:
        raise LogFileError(f"log {r.path}: its parameters cannot be used again ({e})") from None
    try:
        network = parse_network(str(r.attrs["network"]), source=str(r.attrs["network_source"]))
    except SwarmError as e:
        raise LogFileError(f"log {r.path}: its network cannot be rebuilt ({e})") from None
    recorded = str(r.attrs.get("network_sha256", ""))
    if recorded and network.content_hash != recorded:
        raise LogFileError(f"log {r.path}: its network text does not match its recorded "
                           "network_sha256")
    if params.particles != r.particles:
        raise LogFileError(f"log {r.path}: parameters say {params.particles} particles, the "
                           f"log holds {r.particles}")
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


def _seeds(r, base: int) -> dict[int, int]:
    """The seed each trial-start event names ('trial 2: ..., seed 7, ...'), by trial."""
    out: dict[int, int] = {}
    for e in r.events():
        if e.kind != "trial-start":
            continue
        m = re.match(r"trial (\d+)\b", e.text)
        s = SEED_IN_TEXT.search(e.text)
        if m and s:
            out[int(m[1])] = int(s[1])
    return out


def _gradient_T_per_m(recorded_mT: np.ndarray) -> tuple[float, float]:
    """The gradient (T/m) whose value in mT/m was recorded: of the doubles next to x / 1000,
    the one that gives back exactly the recorded number when multiplied by 1000, as the
    loops did when they logged it."""
    out = []
    for v in (float(x) for x in recorded_mT):
        g = v / 1e3
        if g * 1e3 != v:
            for c in (np.nextafter(g, -np.inf), np.nextafter(g, np.inf)):
                if float(c) * 1e3 == v:
                    g = float(c)
                    break
        out.append(g)
    return out[0], out[1]


def _compare(check: TrialCheck, i: int, sim, block: dict, k: int, t0: float, offset, dtype,
             encoded: np.ndarray, sample: np.ndarray | None = None) -> None:
    from swarmcli.replay import format as fmt

    positions, status = sim.positions, sim.status
    if sample is not None:  # the sample's chains; statuses also compared by their counts
        positions, status = positions[sample], status[sample]
    fmt.encode_positions(positions, offset, dtype, encoded)
    recorded = block["positions"][k]
    diff = np.abs(encoded.astype(np.int64) - recorded.astype(np.int64)).max(axis=1)
    j = int(np.argmax(diff)) if diff.size else 0
    d = float(diff[j]) * fmt.POSITION_SCALE_M if diff.size else 0.0
    t = float(block["time"][k])
    if d > check.max_diff_m:
        chain = j if sample is None else int(sample[j])
        check.max_diff_m, check.at_frame, check.at_time_s, check.at_chain = d, i, t, chain
    same = np.array_equal(status, block["status"][k])
    if sample is not None:
        codes = block["counts"].shape[1]
        counts = np.bincount(sim.status.astype(np.intp).clip(0), minlength=codes)[:codes]
        same = same and np.array_equal(counts, block["counts"][k])
    if not same:
        check.status_mismatches += 1
        if check.first_status_frame < 0:
            check.first_status_frame = i
    if abs(t - (t0 + sim.time_s)) > 1e-9:
        check.time_mismatches += 1
