"""Digital-shadow check of a 3-D session's log (version 4): each trial's ``TubeTrial`` again.

``verify.verify_log`` hands a version-4 log here. The session is rebuilt from the log alone,
as ``session.tubes3d`` built it: the network from its recorded text (checked by its
``network_sha256``), the parameters, the start and the goal; the flow is the tubes' Poiseuille
field, which ``TubeTrial`` solves again from the network and parameters (a log of any other
flow model, an imported 3-D flow table, is refused: nothing here can rebuild it). Per trial
the seed is seed + trial - 1 (``tubes3d.tube_trial``), or the one its trial-start event
names. Each recorded frame after a trial's first is one major step under the frame's
recorded gradient, given back exactly as the loop had it before it logged ``g / 1e-3``; the
positions (whole micrometres, as stored), statuses and times are compared as in 2-D
(``frame_check._compare``). On the same software and machine the largest difference is exactly 0.
"""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np

from swarmcli.errors import FlowFieldError, LogFileError, ParameterError, SwarmError
from swarmcli.replay.meta import TUBE_FLOW_MODEL
from swarmcli.session.frame_check import (
    TrialCheck,
    VerifyResult,
    _compare,
    _gradient_T_per_m,
    _seeds,
)

MT = 1e-3  # session.tubes3d logs a gradient (T/m) as g / MT mT/m


def _logged_mT(g: float) -> float:
    return g / MT


def verify_tubes(r, *, flow_field: str | Path | None = None) -> VerifyResult:
    """Re-run the 3-D session of the open log ``r`` (a ``LogReader``, dims 3) frame by frame."""
    from swarmcli.core.engine.tubes import TubeTrial

    model = str(r.attrs.get("flow_model", ""))
    if model != TUBE_FLOW_MODEL:
        raise FlowFieldError(f"log {r.path}: its flow model {model!r} cannot be re-run by "
                             f"--verify yet; allowed: a 3-D log of flow model "
                             f"{TUBE_FLOW_MODEL!r}")
    if flow_field is not None:
        raise ParameterError(f"--flow-field {flow_field}: log {r.path} is of a 3-D session, "
                             f"whose flow ({TUBE_FLOW_MODEL}) is solved again from its "
                             "network; allowed: no --flow-field")
    params, network = _setup(r)
    result = VerifyResult(r.path, f"{TUBE_FLOW_MODEL}, solved again from the network",
                          str(r.attrs.get("software_version", "?")))
    seeds = _seeds(r, params.seed)
    dtype, offset = r.encoding
    encoded = np.empty((r.columns, 3), dtype=dtype)
    names = ("time", "gradient", "positions", "status")
    for span in r.spans():
        seed = seeds.get(span.trial, params.seed + span.trial - 1)
        try:
            trial = TubeTrial(replace(params, seed=seed), network, start=str(r.attrs["start"]),
                              goal=r.goal)
        except SwarmError as e:
            raise LogFileError(f"log {r.path}: its trial {span.trial} cannot be set up again "
                               f"({e})") from None
        check = TrialCheck(span.trial, seed, span.frames)
        result.trials.append(check)
        for i0, block in r.blocks(span.first_frame, span.end, names=names):
            for k in range(len(block["time"])):
                i = i0 + k
                if i > span.first_frame:
                    gx, gy, gz = _gradient_T_per_m(block["gradient"][k], _logged_mT)
                    trial.major_step((gx, gy, gz))
                _compare(check, i, trial, block, k, span.start_time_s, offset, dtype, encoded)
    return result


def _setup(r):
    """The logged session's parameters and 3-D network, the network checked by its hash."""
    from swarmcli.core.model.params import Params
    from swarmcli.core.network.tubes import parse_tubes

    values = {k: v for k, v in r.parameters.items() if v is not None}
    try:
        params = Params.from_user(values)
    except SwarmError as e:
        raise LogFileError(f"log {r.path}: its parameters cannot be used again ({e})") from None
    try:
        network = parse_tubes(str(r.attrs["network"]), source=str(r.attrs["network_source"]))
    except SwarmError as e:
        raise LogFileError(f"log {r.path}: its 3-D network cannot be rebuilt ({e})") from None
    recorded = str(r.attrs.get("network_sha256", ""))
    if recorded and network.content_hash != recorded:
        raise LogFileError(f"log {r.path}: its network text does not match its recorded "
                           "network_sha256")
    if params.particles != r.particles:
        raise LogFileError(f"log {r.path}: parameters say {params.particles} particles, the "
                           f"log holds {r.particles}")
    return params, network
