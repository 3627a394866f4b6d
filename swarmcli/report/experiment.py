"""Reports of experiment logs (``swarm report EXP.h5 ...``): the panels of a tracked video.

One series per log in each panel: ``track`` (the centroid in mm, with the measure's start and
end), ``distance`` (the distance from the start centroid against time, with the line fit over
start to end that the summary gives as ``fit_speed_mm_s``), ``area`` and ``spread`` (the
ellipse's major and minor standard deviations) against time. ``overview`` is all four. Rows
are the numbers drawn (``swarm report --table``); frames without particles have none.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from swarmcli.errors import ParameterError
from swarmcli.replay.experiment import Experiment
from swarmcli.replay.experiment_check import read_checked
from swarmcli.report.panels import Panel, Report

EXPERIMENT_KINDS = ("overview", "track", "distance", "area", "spread")
SESSION_ONLY = ("--x", "--group", "--by", "--paper")


def check_kind(kind: str | None) -> str:
    """The figure to draw for experiment logs (overview by default)."""
    if kind is None:
        return "overview"
    if kind not in EXPERIMENT_KINDS:
        raise ParameterError(f"--kind {kind!r} is not a figure of experiment logs; allowed: "
                             f"{', '.join(EXPERIMENT_KINDS)}")
    return kind


def experiment_report(paths: Sequence[str | Path], kind: str | None = None) -> Report:
    """Read the experiment logs and compute the panels of ``kind``."""
    kind = check_kind(kind)
    logs = [read_checked(p) for p in paths]
    names = _names(logs)
    makers = {"track": track, "distance": distance, "area": area, "spread": spread}
    chosen = list(makers) if kind == "overview" else [kind]
    return Report(kind, [makers[k](logs, names) for k in chosen], len(logs),
                  [str(p) for p in paths])


def _names(logs: list[Experiment]) -> list[str]:
    """A label per log: its video's name, or the log's name where videos share one."""
    videos = [str(e.attrs.get("video_name") or e.path.name) for e in logs]
    return videos if len(set(videos)) == len(videos) else [e.path.name for e in logs]


def _detected(e: Experiment) -> np.ndarray:
    return np.flatnonzero(e.frames["detected"] == 1)


def _series(e: Experiment, name: str) -> dict:
    return {"label": name, "source": str(e.path)}


def track(logs: list[Experiment], names: list[str]) -> Panel:
    rows, series = [], []
    for e, name in zip(logs, names, strict=True):
        k = _detected(e)
        t, c = e.frames["time"][k], e.frames["centroid"][k]
        s = e.summary
        series.append({**_series(e, name), "x": c[:, 0], "y": c[:, 1],
                       "start": s.get("start_xy_mm"), "end": s.get("end_xy_mm"),
                       "start_s": s.get("start_s"), "end_s": s.get("end_s")})
        rows += [{"source": name, "time_s": float(ti), "x_mm": float(x), "y_mm": float(y)}
                 for ti, (x, y) in zip(t, c, strict=True)]
    return Panel("track", "the centroid's track (mm, y up)", "x (mm)", "y (mm)", rows,
                 {"series": series})


def line_fit(e: Experiment) -> dict:
    """The distance from the start centroid against time, and its least-squares line over
    the measure's start to end (the summary's fit, with its intercept)."""
    fr, s = e.frames, e.summary
    k = _detected(e)
    t = fr["time"]
    start = int(np.argmin(np.abs(t - s["start_s"])))
    end = int(np.argmin(np.abs(t - s["end_s"])))
    c0 = fr["centroid"][start]
    d = np.hypot(*(fr["centroid"][k] - c0).T)
    inside = (k >= start) & (k <= end)
    out = {"time_s": t[k], "distance_mm": d, "in_measure": inside, "slope": math.nan,
           "intercept": math.nan, "r2": s.get("fit_r2"), "t0": float(t[start]),
           "t1": float(t[end])}
    if np.count_nonzero(inside) >= 2 and np.ptp(t[k][inside]) > 0:
        slope, intercept = np.polyfit(t[k][inside], d[inside], 1)
        out["slope"], out["intercept"] = float(slope), float(intercept)
    return out


def distance(logs: list[Experiment], names: list[str]) -> Panel:
    rows, series, fits = [], [], {}
    for e, name in zip(logs, names, strict=True):
        f = line_fit(e)
        s = e.summary
        series.append({**_series(e, name), **f})
        fits[name] = {"fit_speed_mm_s": f["slope"], "fit_intercept_mm": f["intercept"],
                      "fit_r2": s.get("fit_r2"), "fit_time_per_mm_s": s.get("fit_time_per_mm_s"),
                      "time_per_mm_s": s.get("time_per_mm_s"), "start_s": f["t0"],
                      "end_s": f["t1"]}
        for t, d, on in zip(f["time_s"], f["distance_mm"], f["in_measure"], strict=True):
            fit = f["slope"] * t + f["intercept"] if on else None
            rows.append({"source": name, "time_s": float(t), "distance_mm": float(d),
                         "fit_mm": None if fit is None else float(fit)})
    return Panel("distance", "distance from the start centroid, with the line fit",
                 "time (s)", "distance (mm)", rows, {"series": series}, {"fits": fits})


def area(logs: list[Experiment], names: list[str]) -> Panel:
    rows, series = [], []
    for e, name in zip(logs, names, strict=True):
        k = _detected(e)
        t, a = e.frames["time"][k], e.frames["area"][k]
        series.append({**_series(e, name), "time_s": t, "area_mm2": a})
        rows += [{"source": name, "time_s": float(ti), "area_mm2": float(ai)}
                 for ti, ai in zip(t, a, strict=True)]
    return Panel("area", "area of the particles' pixels", "time (s)", "area (mm²)", rows,
                 {"series": series})


def spread(logs: list[Experiment], names: list[str]) -> Panel:
    rows, series = [], []
    for e, name in zip(logs, names, strict=True):
        k = _detected(e)
        t, s = e.frames["time"][k], e.frames["spread"][k]
        series.append({**_series(e, name), "time_s": t, "major_mm": s[:, 0],
                       "minor_mm": s[:, 1]})
        rows += [{"source": name, "time_s": float(ti), "spread_major_mm": float(a),
                  "spread_minor_mm": float(b)} for ti, (a, b) in zip(t, s, strict=True)]
    return Panel("spread", "spread (second moments): major and minor axis", "time (s)",
                 "standard deviation (mm)", rows, {"series": series})
