"""``swarm info``: what a session log holds, as a dict (``--json``) or as text for people.

Reads the root attributes and the summary (stored at a clean close, else computed from the
frames), never every frame of a closed file, so it is quick for long sessions too. A closed
file whose stored summary cannot be read is told apart from one whose writer never closed it.
"""

from __future__ import annotations

import json
import math
import os
import textwrap
from pathlib import Path

import numpy as np

from swarmcli.replay.reader import LogReader


def describe(path: str | Path) -> dict:
    """Everything ``swarm info --json`` prints."""
    with LogReader(path) as log:
        a = log.attrs
        stored = log.usable_summary
        s = stored if stored is not None else log.computed_summary()
        size = os.path.getsize(log.path)
        frames, n = log.frames, log.particles
        d = {
            "path": str(path),
            "format": a["format"], "format_version": a["format_version"],
            "software_version": a["software_version"], "created_utc": a["created_utc"],
            "mode": a["mode"], "state": log.state, "closed_cleanly": log.closed_cleanly,
            "close_reason": s.get("close_reason", ""),
            "summary_source": "stored" if stored is not None else "computed",
            "summary_unreadable": stored is None and log.state != "recording",
            "frames": frames, "duration_s": log.duration_s,
            "rate_hz": log.rate_hz if frames > 1 else None,
            "nominal_rate_hz": 1.0 / a["major_period_s"],
            "wall_s": s["wall_s"], "particles": n,
            "network": a["network_name"], "network_source": a["network_source"],
            "network_sha256": a["network_sha256"],
            "goal": log.goal, "start": a["start"], "seed": a["seed"],
            "input": a["input"], "input_kind": a["input_kind"],
            "flow_model": a["flow_model"],
            "flow_inlet_speed_m_per_s": a["flow_inlet_speed_m_per_s"],
            "flow_key": a["flow_key"],
            "participant": a["participant"], "trial": a["trial"], "note": a["note"],
            "parameters": log.parameters,
            "success_percent": s["success_percent"], "outlets": s["outlets"],
            "inlet": s["inlet"], "in_network": s["in_network"],
            "exit_time_s": s["exit_time_s"], "clipped_frames": s["clipped_frames"],
            "events": s["events"],
            "trials": s["trials"] if isinstance(s.get("trials"), list) else log.trials,
            "file_bytes": size,
            "bytes_per_particle_frame": size / (frames * n) if frames and n else None,
            "subsample": _subsample(log),
            "rig": _rig(log),
        }
        if log.dims == 3:  # a session in a 3-D network (log-v4.md)
            d["dimensions"] = 3
        units = json.loads(a["parameter_units"])  # a JSON object: the reader checked
    d["parameter_units"] = units
    return d


def json_safe(value):
    """describe() for ``json.dumps(allow_nan=False)``: NaN and infinities (a damaged file's) as
    null."""
    if isinstance(value, float) and not math.isfinite(value):
        return None
    if isinstance(value, dict):
        return {k: json_safe(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [json_safe(v) for v in value]
    return value


def text(d: dict) -> str:
    """The human-readable form of describe()."""
    unreadable = ", but its summary is unreadable (recomputed from the frames)"
    if d["closed_cleanly"]:
        state = f"closed cleanly ({d['close_reason']})"
    elif d["state"] == "recovered":
        state = "recovered copy (swarm recover)" + (unreadable if d["summary_unreadable"] else "")
    elif d["state"] == "closed":
        state = "closed" + unreadable
    else:
        state = ("NOT closed: still being written, or the writer died; summary computed "
                 "from the frames (swarm recover writes a clean copy)")
    rate = f"{d['rate_hz']:.1f} Hz" if d["rate_hz"] else "-"
    labels = [f"{k} {d[k]}" for k in ("participant", "trial") if d[k]]
    if d["note"]:
        labels.append(f"note {d['note']!r}")
    lines = [
        f"{d['path']}: {d['format']} v{d['format_version']}, {d['file_bytes'] / 1e3:.0f} kB, "
        f"written by swarm {d['software_version']} at {d['created_utc']} ({d['mode']})",
        f"  state      {state}",
        f"  network    {d['network']} ({d['network_source']}"
        f"{', 3-D' if d.get('dimensions') == 3 else ''}), goal {d['goal']}, start "
        f"{d['start']}, seed {d['seed']}",
        f"  input      {d['input']}; flow {d['flow_model']} "
        f"{d['flow_inlet_speed_m_per_s']:g} m/s",
    ]
    if labels:
        lines.append(f"  labels     {', '.join(labels)}")
    trials = d["trials"]
    lines.append(
        f"  frames     {d['frames']} over {d['duration_s']:.2f} s ({rate}; nominal "
        f"{d['nominal_rate_hz']:g} Hz), {d['particles']} particles, wall {d['wall_s']:.2f} s"
        + (f", {len(trials)} trials" if len(trials) > 1 else ""))
    for t in trials if len(trials) > 1 else ():
        stop = "not stopped" if t["stop_reason"] is None else t["stop_reason"] or "stopped"
        lines.append(f"  trial {t['trial']:<4} {t['duration_s']:.2f} s, "
                     f"{t['success_percent']:.1f}% through {d['goal']}, {stop}")
    last = f"(trial {trials[-1]['trial']}) " if len(trials) > 1 else ""
    lines.append(f"  outcome    {last}{d['success_percent']:.1f}% through {d['goal']}; "
                 + ", ".join(f"{k} {v}" for k, v in d["outlets"].items())
                 + f"; inlet {d['inlet']}, inside {d['in_network']}")
    for name, t in d["exit_time_s"].items():
        if t is not None:
            lines.append(f"  {'':10} {name}: first {t['first']:.2f} s, mean {t['mean']:.2f} s, "
                         f"last {t['last']:.2f} s")
    sub = d.get("subsample")
    if sub is not None:
        lines.append(f"  subsampled positions of {sub['sample']} of {d['particles']} chains "
                     f"(seed {sub['seed']}); every chain's exits and counts; density grid "
                     f"{sub['bins'][1]} x {sub['bins'][0]} bins of {sub['bin_um']} um")
    rig = d.get("rig")
    if rig is not None:
        peak = rig.get("peak_current_A") or []
        use = (f"; peak {max(peak):.2f} A, {rig['saturated_frames']} frames saturated"
               if peak and all(math.isfinite(v) for v in peak) else "")
        lines.append(f"  rig        {rig.get('source')} ({rig.get('form')}, "
                     f"{len(rig.get('coils') or [])} coils, limit {rig.get('max_current_A')} A, "
                     f"tau {rig.get('coil_tau_s')} s, target {rig.get('target')}){use}")
    units = d["parameter_units"]
    params = ", ".join(f"{k} {_value(v)}{' ' + units.get(k, '') if units.get(k) else ''}"
                       for k, v in d["parameters"].items() if v is not None)
    lines += textwrap.wrap(params, 100, initial_indent="  parameters ",
                           subsequent_indent=" " * 13, break_on_hyphens=False)
    events = ", ".join(f"{k} {v}" for k, v in d["events"].items()) or "none"
    lines.append(f"  events     {events}; {d['clipped_frames']} frames with the gradient "
                 "clipped to the limit")
    return "\n".join(lines)


def _rig(log: LogReader) -> dict | None:
    """A version-3 log's rig (its attribute) and its coils' use: the largest |current| of
    each coil (A) and the frames whose request drove a coil to the limit; None for others."""
    rig = log.rig
    if rig is None:
        return None
    use = log.coil_currents()
    out = dict(rig)
    if use is not None and len(use.time_s):
        peak = np.nanmax(np.abs(use.currents_A), axis=0) if np.isfinite(
            use.currents_A).any() else np.full(use.currents_A.shape[1], np.nan)
        out.update(peak_current_A=[float(v) for v in peak],
                   saturated_frames=int((use.saturated == 1).sum()))
    return out


def _subsample(log: LogReader) -> dict | None:
    """A subsampled log's sample and grid (schemas/log-v1.md, Large swarms), else None."""
    grid = log.grid if log.subsampled else None
    if grid is None:
        return None
    seed = log.h5["sample"].attrs.get("seed", 0)
    return {"sample": int(len(log.sample)), "seed": int(seed), "bin_um": grid.bin_um,
            "bins": list(grid.shape), "origin_um": list(grid.origin_um)}


def _value(v) -> str:
    return f"{v:g}" if isinstance(v, float) else str(v)
