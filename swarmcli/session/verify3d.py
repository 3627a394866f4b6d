"""Digital-shadow check of a 3-D session's log (version 4): each trial's ``TubeTrial`` again.

``verify.verify_log`` hands a version-4 log here. The session is rebuilt from the log alone,
as ``session.tubes3d`` built it: the network from its recorded text (checked by its
``network_sha256``), the parameters, the start and the goal. The flow is the tubes'
Poiseuille field, which ``TubeTrial`` solves again from the network and parameters, or, for a
log of flow model ``cfd-table-3d``, the CFD table the session read (``session.table3d``):
the file at the log's recorded ``source`` (as recorded, from the current folder, then from
the log's folder) when its SHA-256 is the log's, or the file given as ``--flow-field``, whose
SHA-256 must be the log's; it is read with the units and solution the log recorded, and the
trial's flow is its inlet speed, as ``tubes3d`` made it. Any other flow model is refused.
Per trial the seed is seed + trial - 1 (``tubes3d.tube_trial``), or the one its trial-start
event names. Each recorded frame after a trial's first is one major step under the frame's
recorded gradient, given back exactly as the loop had it before it logged ``g / 1e-3``; the
positions (whole micrometres, as stored), statuses and times are compared as in 2-D
(``frame_check._compare``). On the same software and machine the largest difference is exactly 0.
"""

from __future__ import annotations

import json
from dataclasses import replace
from pathlib import Path

import numpy as np

from swarmcli.core.flow.cfd_grid3d import MODEL as TABLE_MODEL
from swarmcli.errors import FlowFieldError, LogFileError, ParameterError, SwarmError
from swarmcli.replay.meta import TUBE_FLOW_MODEL
from swarmcli.session.frame_check import (
    TrialCheck,
    VerifyResult,
    _compare,
    _gradient_T_per_m,
    _seeds,
    logged_setup,
    refuse_thinned,
)

MT = 1e-3  # session.tubes3d logs a gradient (T/m) as g / MT mT/m


def _logged_mT(g: float) -> float:
    return g / MT


def verify_tubes(r, *, flow_field: str | Path | None = None) -> VerifyResult:
    """Re-run the 3-D session of the open log ``r`` (a ``LogReader``, dims 3) frame by frame."""
    from swarmcli.core.engine.tubes import TubeTrial

    model = str(r.attrs.get("flow_model", ""))
    if model not in (TUBE_FLOW_MODEL, TABLE_MODEL):
        raise FlowFieldError(f"log {r.path}: its flow model {model!r} cannot be re-run by "
                             f"--verify yet; allowed: a 3-D log of flow model "
                             f"{TUBE_FLOW_MODEL!r} or {TABLE_MODEL!r}")
    if flow_field is not None and model == TUBE_FLOW_MODEL:
        raise ParameterError(f"--flow-field {flow_field}: log {r.path} is of a 3-D session, "
                             f"whose flow ({TUBE_FLOW_MODEL}) is solved again from its "
                             "network; allowed: no --flow-field")
    params, network = _setup(r)
    field, where = None, f"{TUBE_FLOW_MODEL}, solved again from the network"
    if model == TABLE_MODEL:
        field, where = _table(r, network, flow_field)
        params = replace(params, flow_m_per_s=field.inlet_speed_m_per_s)  # as tubes3d did
    result = VerifyResult(r.path, where, str(r.attrs.get("software_version", "?")))
    refuse_thinned(r, params.major_period_s)
    seeds = _seeds(r, params.seed)
    dtype, offset = r.encoding
    encoded = np.empty((r.columns, 3), dtype=dtype)
    names = ("time", "gradient", "positions", "status")
    for span in r.spans():
        seed = seeds.get(span.trial, params.seed + span.trial - 1)
        try:
            trial = TubeTrial(replace(params, seed=seed), network, start=str(r.attrs["start"]),
                              goal=r.goal, field=field)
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
    from swarmcli.core.network.tubes import parse_tubes

    return logged_setup(r, parse_tubes, "3-D network")


def _table(r, network, flow_field: str | Path | None):
    """The CFD table's field of a ``cfd-table-3d`` log and where it came from: the file given
    (its SHA-256 must be the log's), else the recorded source's, found there with the log's
    SHA-256; refused in one line (exit 2) otherwise."""
    from swarmcli.session.table3d import table_field, table_sha256

    try:
        info = json.loads(str(r.attrs.get("flow_info", "") or "{}"))
    except ValueError:
        info = None
    if not isinstance(info, dict) or not str(info.get("sha256", "")):
        raise LogFileError(f"log {r.path}: its flow_info names no table SHA-256, so the "
                           f"table of its {TABLE_MODEL} flow cannot be checked")
    recorded, source = str(info["sha256"]), str(info.get("source", ""))
    if flow_field is not None:
        path = Path(flow_field)
        got = table_sha256(path, "--flow-field")
        if got != recorded:
            raise FlowFieldError(f"--flow-field {path}: its SHA-256 {got[:12]}... is not that "
                                 f"of the table log {r.path} was steered with ({source}, "
                                 f"{recorded[:12]}...); allowed: that table")
        where = f"{TABLE_MODEL}, from {path} (--flow-field; SHA-256 {recorded[:12]}...)"
    else:
        path, other = _recorded_table(source, r.path, recorded)
        if path is None:
            found = (f"{other[0]} holds another file, SHA-256 {other[1][:12]}..." if other
                     else "no such file")
            raise FlowFieldError(f"log {r.path}: its flow table {source} (SHA-256 "
                                 f"{recorded[:12]}...) is not found ({found}); pass the "
                                 "session's table with --flow-field TABLE")
        where = f"{TABLE_MODEL}, from {path} (the log's table; SHA-256 {recorded[:12]}...)"
    units = {k: (None if info.get(k) is None else str(info[k]))
             for k in ("length_unit", "velocity_unit", "solution")}
    try:
        field = table_field(path, network, **units)
    except FlowFieldError as e:
        raise LogFileError(f"log {r.path}: its flow table cannot be made a field again "
                           f"({e})") from None
    if field.info.get("sha256") != recorded:  # the file changed since its digest was taken
        raise FlowFieldError(f"table {path} changed while it was read; allowed: a table that "
                             "stays as it is")
    return field, where


def _recorded_table(source: str, log: Path, recorded: str):
    """The recorded table's file when it is there with the recorded SHA-256 (as recorded,
    from the current folder; a relative name also from the log's folder), and the first file
    found there with another digest (path, digest), for the refusal."""
    from swarmcli.session.table3d import table_sha256

    if not source:
        return None, None
    given = Path(source)
    places = [given] + ([log.parent / given] if not given.is_absolute() else [])
    other = None
    for place in places:
        if not place.is_file():
            continue
        try:
            got = table_sha256(place)
        except FlowFieldError:
            continue
        if got == recorded:
            return place, None
        other = other or (place, got)
    return None, other
