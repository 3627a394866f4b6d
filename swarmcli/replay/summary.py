"""The summary of a session log, computed from its frames, exits and events (pure numpy).

The writer stores this summary at a clean close; ``swarm info``, ``check`` and ``recover``
compute it again from the datasets, so that a log whose writer died still has one. The
per-trial part comes from ``trials.py``.
"""

from __future__ import annotations

import math

import numpy as np

from swarmcli.replay.trials import outcome


def summarize(*, frames: int, t_first: float, t_last: float, wall_first: float,
              wall_last: float, clipped_frames: int, last_status: np.ndarray | None,
              exits: np.ndarray, events: np.ndarray, outlets, goal: str,
              particles: int, trials: list[dict] | None = None) -> dict:
    """The summary of a log (schemas/log-v1.md, "Summary").

    t_first, t_last, wall_first and wall_last are the simulated and wall times of the first
    and last frames; last_status is every particle's status in the last frame (None without
    frames); exits are the exits table's rows of the last trial (EXIT_DTYPE), events the events
    table (EVENT_DTYPE); trials the per-trial objects (``trials.entries``). The outcome keys
    (outlets, inlet, in_network, success_percent, exit_time_s) describe the last trial.
    """
    result = outcome(last_status, outlets, goal, particles)
    exit_times: dict[str, dict[str, float] | None] = {}
    for j, name in enumerate(outlets):
        t = exits["time"][exits["outlet"] == j]
        exit_times[name] = (None if t.size == 0 else
                            {"first": float(t.min()), "mean": float(t.mean()),
                             "last": float(t.max())})
    kinds = [_text(k) for k in events["kind"]]
    reasons = [_text(e["text"]) for e, k in zip(events, kinds, strict=True) if k == "close"]
    duration = float(t_last - t_first) if frames else 0.0
    wall = float(wall_last - wall_first) if frames else 0.0
    return {
        "frames": int(frames),
        "duration_s": duration,
        "start_time_s": float(t_first) if frames else 0.0,
        "wall_s": wall if math.isfinite(wall) else 0.0,
        "particles": int(particles),
        "goal": goal,
        "success_percent": result["success_percent"],
        "outlets": result["outlets"],
        "inlet": result["inlet"],
        "in_network": result["in_network"],
        "exit_time_s": exit_times,
        "clipped_frames": int(clipped_frames),
        "events": {k: kinds.count(k) for k in dict.fromkeys(kinds)},
        "close_reason": reasons[-1] if reasons else "",
        "trials": list(trials or []),
    }


_NUMBERS = ("duration_s", "start_time_s", "wall_s", "success_percent")
_COUNTS = ("frames", "particles", "inlet", "in_network", "clipped_frames")
_TRIAL_NUMBERS = ("trial", "first_frame", "frames", "start_time_s", "duration_s", "inlet",
                  "in_network", "success_percent")


def well_formed(s) -> bool:
    """Whether a stored summary has every key, of the right type, that readers use (a damaged
    or hand-edited one may not; then it is computed again from the datasets)."""
    if not isinstance(s, dict):
        return False
    try:
        ok = all(_number(s[k]) for k in _NUMBERS) and all(_count(s[k]) for k in _COUNTS)
        ok &= isinstance(s["goal"], str) and isinstance(s["close_reason"], str)
        ok &= all(isinstance(s[k], dict) and all(_count(v) for v in s[k].values())
                  for k in ("outlets", "events"))
        ok &= isinstance(s["exit_time_s"], dict) and all(
            t is None or isinstance(t, dict) and all(_number(t[k]) for k in
                                                     ("first", "mean", "last"))
            for t in s["exit_time_s"].values())
        ok &= isinstance(s["trials"], list) and all(
            isinstance(t, dict) and all(_number(t[k]) for k in _TRIAL_NUMBERS)
            and isinstance(t["outlets"], dict) and isinstance(t["stop_reason"], str | None)
            for t in s["trials"])
    except (KeyError, TypeError):
        return False
    return bool(ok)


def _number(v) -> bool:
    return isinstance(v, int | float) and not isinstance(v, bool)


def _count(v) -> bool:
    return isinstance(v, int) and not isinstance(v, bool)


def differences(stored: dict, computed: dict) -> list[str]:
    """Where a stored summary disagrees with one computed from the datasets."""
    out = []
    for key, value in computed.items():
        if key not in stored:
            out.append(f"summary lacks {key!r}")
        elif key == "trials" and isinstance(stored[key], list) and len(stored[key]) == len(
                value) and not _same(stored[key], value):
            for a, b in zip(stored[key], value, strict=True):
                bad = [k for k in b if not isinstance(a, dict) or k not in a
                       or not _same(a[k], b[k])]
                if bad:
                    k = bad[0]
                    got = a.get(k) if isinstance(a, dict) else a
                    out.append(f"summary trials: trial {b['trial']} {k} = {_short(got)}, but "
                               f"the datasets give {_short(b[k])}")
                    break
        elif not _same(stored[key], value):
            out.append(f"summary {key} = {_short(stored[key])}, but the datasets give "
                       f"{_short(value)}")
    return out


def _same(a, b) -> bool:
    if isinstance(a, dict) and isinstance(b, dict):
        return a.keys() == b.keys() and all(_same(a[k], b[k]) for k in a)
    if isinstance(a, list) and isinstance(b, list):
        return len(a) == len(b) and all(_same(x, y) for x, y in zip(a, b, strict=True))
    if isinstance(a, bool | str) or isinstance(b, bool | str) or a is None or b is None:
        return a == b
    if isinstance(a, int | float) and isinstance(b, int | float):
        return math.isclose(a, b, rel_tol=1e-9, abs_tol=1e-9)
    return a == b


def _short(value) -> str:
    text = repr(value)
    return text if len(text) <= 80 else text[:77] + "..."


def _text(raw) -> str:
    return raw.decode("utf-8", errors="replace") if isinstance(raw, bytes) else str(raw)
