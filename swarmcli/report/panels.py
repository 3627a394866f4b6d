"""The numbers of each report figure, from a table of trials: one Panel per plot, no drawing.

Kinds: ``success`` (mean success +- SD against a parameter, one line per group, optionally
the paper's points), ``outlets`` (mean share of the chains per outlet), ``density`` (where the
chains were, a 2-D histogram over the network), ``input`` (the commanded gradient over time),
``time-to-goal`` (histogram of the goal's exit times), ``learning`` (success over trial number
per participant) and ``overview`` (density, outlets, input and time to goal of sessions).
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from swarmcli.errors import ParameterError
from swarmcli.report import stats
from swarmcli.report.collect import LOG, SWEEP, TrialRow, TrialTable

KINDS = ("success", "outlets", "density", "input", "time-to-goal", "learning", "overview",
         "sensitivity", "currents")
SWEEP_KINDS = ("success", "outlets", "density", "time-to-goal", "sensitivity")
PAPER_X = {"fig7": "flow", "fig8": "gradient-limit"}
NAMES = {"flow": "inlet flow speed", "gradient-limit": "gradient limit",
         "field": "magnetic field B", "duration": "trial time limit", "particles": "chains"}
DENSITY_BIN_MM = 0.1
TIME_BINS = 20


@dataclass
class Panel:
    """One plot: its labels, the table behind it (rows) and what the drawing needs (data)."""

    kind: str
    title: str
    x_label: str
    y_label: str
    rows: list[dict[str, Any]]
    data: dict[str, Any] = field(default_factory=dict)
    extra: dict[str, Any] = field(default_factory=dict)  # more numbers for the JSON table


@dataclass
class Report:
    kind: str
    panels: list[Panel]
    trials: int
    sources: list[str]


def resolve_kind(kind: str | None, source: str, by: str | None) -> str:
    """The figure to draw: the one asked for, else the input's default."""
    if by is not None and by != "participant":
        raise ParameterError(f"--by {by!r} is not known; allowed: participant")
    if kind is not None and kind not in KINDS:
        raise ParameterError(f"--kind {kind!r} is not known; allowed: {', '.join(KINDS)}")
    if by is not None:
        if kind not in (None, "learning"):
            raise ParameterError(f"--by participant draws the learning curve, not --kind "
                                 f"{kind}; allowed: --kind learning or no --kind")
        kind = "learning"
        if source == SWEEP:
            raise ParameterError("--by participant needs session logs recorded with swarm "
                                 "steer --participant, not sweep folders")
    if kind is None:
        kind = "success" if source == SWEEP else "overview"
    if source == SWEEP and kind not in SWEEP_KINDS:
        raise ParameterError(f"--kind {kind} needs session logs, not sweep folders; allowed "
                             f"for sweeps: {', '.join(SWEEP_KINDS)}")
    return kind


def build(table: TrialTable, kind: str, x: str | None = None, group: str | None = None,
          paper: str | None = None) -> Report:
    if paper is not None and kind != "success":
        raise ParameterError(f"--paper overlays the success curve, not --kind {kind}; "
                             "allowed: --kind success")
    if kind == "success":
        panels = [success(table, x, group, paper)]
    elif kind == "outlets":
        panels = [outlets(table, x, group)]
    elif kind == "density":
        panels = [density(table)]
    elif kind == "input":
        panels = [inputs(table, stacked=True)]
    elif kind == "time-to-goal":
        panels = [time_to_goal(table, group)]
    elif kind == "learning":
        panels = [learning(table)]
    elif kind == "currents":
        panels = [currents(table)]
    else:
        panels = [density(table), outlets(table, x, group), inputs(table, stacked=False),
                  time_to_goal(table, group)]
    return Report(kind, panels, len(table.rows), [str(s) for s in table.sources])


# -- parameters -----------------------------------------------------------------------------

def axis_label(name: str) -> str:
    from swarmcli.core.model.params import SPEC_BY_KEY

    spec = SPEC_BY_KEY.get(name)
    unit = f" ({spec.unit})" if spec is not None and spec.unit else ""
    return f"{NAMES.get(name, name)}{unit}"


def fmt(v: Any) -> str:
    return f"{v:g}" if isinstance(v, float) else str(v)


def _check_name(table: TrialTable, option: str, name: str, numeric: bool) -> str:
    allowed = [p for p in table.parameters() if not numeric or table.numeric(p)]
    if name not in allowed:
        varied = [p for p in allowed if p in table.varied()]
        what = "a numeric parameter" if numeric else "a parameter"
        hint = f" (varied: {', '.join(varied)})" if varied else ""
        raise ParameterError(f"{option} {name!r} is not {what} of these trials; allowed: "
                             f"{', '.join(allowed)}{hint}")
    return name


def _default_x(table: TrialTable) -> str:
    for p in table.parameters():
        if p in table.varied() and table.numeric(p):
            return p
    numeric = [p for p in table.parameters() if table.numeric(p)]
    raise ParameterError("no numeric parameter varies over these trials; give --x NAME "
                         f"(allowed: {', '.join(numeric)})")


def _groups(table: TrialTable, group: str | None, skip: tuple[str, ...]) -> tuple[str, list[str]]:
    """The legend title and each row's group label; default: the other varied settings."""
    if group == "none":
        return "", ["all"] * len(table.rows)
    if group is not None:
        names = [_check_name(table, "--group", group, numeric=False)]
    else:
        names = [p for p in table.parameters() if p in table.varied() and p not in skip]
    if not names:
        return "", ["all"] * len(table.rows)
    if len(names) == 1:
        return names[0], [fmt(r.settings[names[0]]) for r in table.rows]
    return ", ".join(names), [", ".join(f"{n}={fmt(r.settings[n])}" for n in names)
                              for r in table.rows]


def _num(v: float) -> float | None:
    return None if v is None or not math.isfinite(v) else float(v)


# -- success against a parameter --------------------------------------------------------------

def success(table: TrialTable, x: str | None, group: str | None, paper: str | None) -> Panel:
    if paper is not None:
        if paper not in PAPER_X:
            raise ParameterError(f"--paper {paper!r} is not known; allowed: fig7, fig8")
        if x is not None and x != PAPER_X[paper]:
            raise ParameterError(f"--paper {paper} is success against {PAPER_X[paper]}, not "
                                 f"--x {x}; allowed: --x {PAPER_X[paper]} or no --x")
        x = PAPER_X[paper]
    x = _default_x(table) if x is None else x
    _check_name(table, "--x", x, numeric=True)
    legend, labels = _groups(table, group, skip=(x,))
    xs = [r.settings[x] for r in table.rows]
    series = stats.grouped(xs, [r.success_percent for r in table.rows], labels)
    rows = [{"series": s.group, x: float(s.x[i]), "success_mean_percent": float(s.mean[i]),
             "success_sd_percent": _num(s.sd[i]), "trials": int(s.n[i]), "source": "swarm"}
            for s in series for i in range(len(s.x))]
    points = paper_series(paper) if paper else []
    rows += [{"series": p["label"], x: float(v), "success_mean_percent": float(m),
              "success_sd_percent": _num(sd), "trials": None, "source": f"paper {paper}"}
             for p in points for v, m, sd in zip(p["x"], p["mean"], p["sd"], strict=True)]
    names = [Path(src).name for src in table.sources]
    where = ", ".join(names) if len(names) <= 3 else f"{len(names)} inputs"
    title = f"{where}: success against {NAMES.get(x, x)}"
    return Panel("success", title, axis_label(x), "success rate (%)", rows,
                 {"series": series, "legend": legend, "paper": points, "x": x},
                 {"x": x, "group": legend or None})


def paper_series(figure: str) -> list[dict]:
    """The paper's reported points of a figure, one series per start; SD NaN where none."""
    from swarmcli.report.paper import paper_points

    out: dict[str, dict] = {}
    for p in paper_points(figure):
        s = out.setdefault(p.start, {"label": f"paper ({p.start})", "start": p.start,
                                     "x": [], "mean": [], "sd": []})
        s["x"].append(p.flow_m_per_s if figure == "fig7" else float(p.gradient_limit_mT_per_m))
        s["mean"].append(p.success_percent)
        s["sd"].append(math.nan if p.sd_percent is None else p.sd_percent)
    return [{k: (np.asarray(v, dtype=float) if isinstance(v, list) else v)
             for k, v in s.items()} for s in out.values()]


# -- per-outlet shares ----------------------------------------------------------------------

def outlets(table: TrialTable, x: str | None, group: str | None) -> Panel:
    """Mean share of the chains per outcome: per grid value (sweeps) or per trial (logs)."""
    rows_in = table.rows
    if table.kind == LOG and x is None and group is None:
        many = {r.source for r in rows_in if r.trial > 1}
        cats = [_trial_name(r, r.source in many) for r in rows_in]
        by = "trial"
    else:
        names = [] if x is None else [_check_name(table, "--x", x, numeric=False)]
        if group is not None and group != "none":
            names.append(_check_name(table, "--group", group, numeric=False))
        if not names:
            names = [p for p in table.parameters() if p in table.varied()] or ["goal"]
        cats = [", ".join(fmt(r.settings[n]) for n in names) for r in rows_in]
        by = ", ".join(names)
    outs = table.outlets()
    columns = [*outs, "inlet", "in network"]
    counts = np.array([[r.outlets.get(o, 0) for o in outs] + [r.inlet, r.in_network]
                       for r in rows_in], dtype=float)
    pct = stats.shares(counts, [r.chains for r in rows_in])
    order = list(dict.fromkeys(cats))
    if table.kind == SWEEP:
        order.sort(key=lambda c: _sort_key(rows_in[cats.index(c)], by))
    labels = np.array(cats, dtype=object)
    mean = np.array([pct[labels == c].mean(axis=0) for c in order]).reshape(len(order), -1)
    n = [int(np.count_nonzero(labels == c)) for c in order]
    rows = [{"category": c, "outcome": name, "share_mean_percent": float(mean[i, k]),
             "trials": n[i]}
            for i, c in enumerate(order) for k, name in enumerate(columns)]
    goals = sorted({r.goal for r in rows_in})
    return Panel("outlets", "where the chains went", by, "share of chains (%)", rows,
                 {"categories": order, "outcomes": columns, "shares": mean, "goals": goals},
                 {"category": by, "goals": goals})


def _sort_key(row: TrialRow, by: str) -> tuple:
    return tuple((0, v, "") if isinstance(v, float) else (1, 0.0, str(v))
                 for v in (row.settings.get(n) for n in by.split(", ")))


def _trial_name(r: TrialRow, numbered: bool) -> str:
    """A session's trial as a bar label: participant (or file name), trial label, #number."""
    name = " ".join(v for v in (r.participant or Path(r.source).stem, r.label) if v)
    return f"{name} #{r.trial}" if numbered else name


# -- where the chains were ------------------------------------------------------------------

def _logs(table: TrialTable, what: str) -> list[Path]:
    logs = list(dict.fromkeys(r.log for r in table.rows if r.log is not None))
    have = {r.log for r in table.rows}
    if not logs or None in have:
        src = next(r.source for r in table.rows if r.log is None) if None in have else ""
        raise ParameterError(f"--kind {what} needs the trials' session logs; "
                             f"{src or 'the sweep'} has none (swept with --no-logs); allowed: "
                             "session logs, or sweep folders with logs/")
    return [Path(p) for p in logs]


def density(table: TrialTable) -> Panel:
    """Share of the chain-frames (active chains, every frame) in each 0.1 mm bin; the bins
    that overlap the vessels are shown (and listed, where they hold any). A subsampled log
    gives every chain through its stored density grid (its bins' centres, weighted)."""
    import shapely

    from swarmcli.core.network.vessels import parse_network
    from swarmcli.replay import format as fmt_
    from swarmcli.replay.reader import LogReader

    logs = _logs(table, "density")
    from swarmcli.report.projections import is_3d_log, one_network, projections

    if is_3d_log(logs[0]):  # a 3-D session: three projections (report/projections.py)
        title, rows, data, extra = projections(logs, DENSITY_BIN_MM)
        return Panel("projections", title, "", "", rows, data, extra)
    seen: dict = {}
    points, weights, frames = [], [], 0
    for path in logs:
        with LogReader(path) as r:
            network = one_network(r, path, logs[0], parse_network, seen)
            if r.subsampled:
                gx, gy = r.grid.centres_m()
                total = np.zeros(r.grid.shape, dtype=np.float64)
                for _, b in r.blocks(names=("density",)):
                    total += b["density"].sum(axis=0, dtype=np.float64)
                    frames += len(b["density"])
                iy, ix = np.nonzero(total)
                points.append(np.column_stack([gx[ix], gy[iy]]))
                weights.append(total[iy, ix])
                continue
            for _, b in r.blocks(names=("positions", "status")):
                xy = fmt_.decode_positions(b["positions"], r.offset_um)
                points.append(xy[b["status"] == 0])
                weights.append(np.ones(len(points[-1])))
                frames += len(b["status"])
    xy = np.concatenate(points) * 1e3 if points else np.zeros((0, 2))
    w = np.concatenate(weights) if weights else np.zeros(0)
    x0, y0, x1, y1 = (v * 1e3 for v in network.polygon.bounds)
    ex = np.arange(math.floor(x0 / DENSITY_BIN_MM) - 1, math.ceil(x1 / DENSITY_BIN_MM) + 2)
    ey = np.arange(math.floor(y0 / DENSITY_BIN_MM) - 1, math.ceil(y1 / DENSITY_BIN_MM) + 2)
    ex, ey = ex * DENSITY_BIN_MM, ey * DENSITY_BIN_MM
    counts = stats.density(xy, ex, ey, w)
    cx, cy = np.meshgrid((ex[:-1] + ex[1:]) / 2e3, (ey[:-1] + ey[1:]) / 2e3)
    # a bin is shown if it overlaps the vessels (chains crowd the walls: centres would miss)
    h = DENSITY_BIN_MM / 2e3
    inside = shapely.intersects(network.polygon, shapely.box(cx - h, cy - h, cx + h, cy + h))
    total = counts.sum()
    share = counts * 100.0 / total if total > 0 else counts
    iy, ix = np.nonzero(inside & (counts > 0))
    rows = [{"x_mm": round(float(cx[j, i]) * 1e3, 6), "y_mm": round(float(cy[j, i]) * 1e3, 6),
             "count": int(counts[j, i]), "share_percent": float(share[j, i])}
            for j, i in zip(iy, ix, strict=True)]
    return Panel("density", f"where the chains were ({network.name})", "x (mm)", "y (mm)",
                 rows, {"network": network, "edges_x_mm": ex, "edges_y_mm": ey,
                        "share": share, "inside": inside},
                 {"bin_mm": DENSITY_BIN_MM, "chain_frames": int(total), "frames": frames,
                  "logs": [str(p) for p in logs]})


# -- sensitivity (swarm sensitivity) ----------------------------------------------------------

def sensitivity(paths: list[str | Path]) -> Report:
    """The tornado chart of a sensitivity study (its sensitivity.json): per assumption, the
    change in success against the baseline of each of its values. With several sites, each
    bar spans the changes over all of them (the table has every site's)."""
    import json

    from swarmcli.sweep.sensitivity import FILE, FORMAT

    if len(paths) != 1:
        raise ParameterError(f"--kind sensitivity draws one study; got {len(paths)} inputs; "
                             "allowed: one folder of swarm sensitivity")
    path = Path(paths[0]) / FILE
    try:
        doc = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError):
        raise ParameterError(f"--kind sensitivity needs {path}, written by swarm sensitivity "
                             "--out FOLDER; allowed: such a folder") from None
    if doc.get("format") != FORMAT:
        raise ParameterError(f"{path} is not a swarm sensitivity study")
    rows: list[dict[str, Any]] = []
    bars: dict[str, dict[str, list[float]]] = {}
    what: dict[str, str] = {}
    for site in doc["sites"]:
        for a in site["assumptions"]:
            what[a["name"]] = a["what"]
            for v in a["variants"]:
                c = v["change"]
                rows.append({"site": site["site"], "assumption": a["name"], "value": v["value"],
                             "baseline_percent": (site["baseline"] or {}).get("mean"),
                             "success_percent": v["success"]["mean"],
                             "change_points": c["mean"], "change_sd": c["sd"],
                             "change_se": c["se"], "trials": c["n"]})
                if c["mean"] is not None:
                    bars.setdefault(a["name"], {}).setdefault(v["value"], []).append(c["mean"])
    order = sorted(bars, key=lambda n: -max(abs(x) for vs in bars[n].values() for x in vs))
    sites = [s["site"] for s in doc["sites"]]
    one = len(sites) == 1
    title = (f"which assumption matters: {sites[0]}" if one else
             f"which assumption matters: {len(sites)} sites")
    data = {"order": order, "bars": {n: {v: (min(xs), max(xs)) for v, xs in bars[n].items()}
                                     for n in order},
            "what": what, "one_site": one,
            "baseline": [(s["site"], (s["baseline"] or {}).get("mean")) for s in doc["sites"]],
            "se": {(r["assumption"], r["value"]): r["change_se"] for r in rows} if one else {}}
    panel = Panel("sensitivity", title, "change in success against the baseline (points of %)",
                  "", rows, data, {"controller": doc["controller"], "trials": doc["trials"]})
    trials = sum(r["trials"] or 0 for r in rows) + sum((s["baseline"] or {}).get("n", 0)
                                                       for s in doc["sites"])
    return Report("sensitivity", [panel], trials, [str(paths[0])])


# -- input over time ------------------------------------------------------------------------

def inputs(table: TrialTable, stacked: bool) -> Panel:
    """The commanded gradient (mT/m) of every frame of each session, on session time, and
    the inlet speed (m/s) of sessions with a pulsatile inflow (their logs hold it)."""
    from swarmcli.replay.format import INLET_SPEED
    from swarmcli.replay.reader import LogReader

    traces, rows = [], []
    for path in _logs(table, "input"):
        with LogReader(path) as r:
            pulsed = INLET_SPEED.name in r.frame_names
            names = ("time", "gradient", "trial", *((INLET_SPEED.name,) if pulsed else ()))
            cols: dict[str, list] = {k: [] for k in names}
            for _, b in r.blocks(names=names):
                for key in names:
                    cols[key].append(b[key])
            t = np.concatenate(cols["time"]) if cols["time"] else np.zeros(0)
            dims = r.dims  # 3: a 3-D session's (GX, GY, GZ), log-v4.md
            g = (np.concatenate(cols["gradient"]).reshape(-1, dims) if cols["gradient"]
                 else np.zeros((0, dims)))
            k = np.concatenate(cols["trial"]) if cols["trial"] else np.zeros(0, dtype=int)
            v = (np.concatenate(cols[INLET_SPEED.name]) if pulsed and len(t) else None)
            who = str(r.attrs.get("participant", "")) or path.stem
            label = f"{who} {r.attrs.get('trial', '')}".strip()
        mag = np.linalg.norm(g, axis=1)
        gz = g[:, 2] if dims == 3 else None
        traces.append({"label": label, "t": t, "gx": g[:, 0], "gy": g[:, 1], "gz": gz,
                       "g": mag, "inlet": v})
        rows += [{"session": label, "time_s": float(t[i]), "trial": int(k[i]),
                  "gx_mT_per_m": float(g[i, 0]), "gy_mT_per_m": float(g[i, 1]),
                  **({} if gz is None else {"gz_mT_per_m": float(gz[i])}),
                  "magnitude_mT_per_m": float(mag[i]),
                  **({} if v is None else {"inlet_speed_m_per_s": float(v[i])})}
                 for i in range(len(t))]
    return Panel("input", "input: commanded gradient", "session time (s)", "gradient (mT/m)",
                 rows, {"traces": traces, "stacked": stacked,
                        "pulsed": any(t["inlet"] is not None for t in traces)})


# -- coil currents (sessions steered through a rig) -------------------------------------------

def currents(table: TrialTable) -> Panel:
    """The coil currents (A) of every frame of each session steered through a rig's coils
    (log-v3.md), on session time, with the amplifier limit and the frames whose request drove
    a coil to it."""
    from swarmcli.replay.reader import LogReader

    traces, rows = [], []
    for path in _logs(table, "currents"):
        with LogReader(path) as r:
            use, rig = r.coil_currents(), r.rig
            if use is None or rig is None:
                raise ParameterError(f"--kind currents needs session logs steered through a "
                                     f"rig's coils (swarm steer --rig, log version 3); {path} "
                                     "has none")
            who = str(r.attrs.get("participant", "")) or path.stem
            label = f"{who} {r.attrs.get('trial', '')}".strip()
        coils = [str(c) for c in rig.get("coils") or []]
        traces.append({"label": label, "t": use.time_s, "currents": use.currents_A,
                       "coils": coils, "saturated": use.saturated == 1,
                       "limit": float(rig.get("max_current_A") or math.nan),
                       "rig": str(rig.get("source", ""))})
        for i in range(len(use.time_s)):
            rows.append({"session": label, "time_s": float(use.time_s[i]),
                         "trial": int(use.trial[i]), "saturated": int(use.saturated[i]),
                         **{f"{c}_A": float(use.currents_A[i, j])
                            for j, c in enumerate(coils)},
                         **{f"b{a}_mT": float(use.field_mT[i, k])
                            for k, a in enumerate("xyz")}})
    title = "coil currents" + (f" ({traces[0]['rig']})" if len({t["rig"] for t in traces}) == 1
                               else "")
    return Panel("currents", title, "session time (s)", "current (A)", rows,
                 {"traces": traces})


# -- time to goal ---------------------------------------------------------------------------

def time_to_goal(table: TrialTable, group: str | None) -> Panel:
    """Histogram of the goal outlet's exit times (each trial's own clock), per group."""
    unknown = [r for r in table.rows if r.goal_exit_s is None]
    if unknown:
        raise ParameterError(f"--kind time-to-goal needs the trials' session logs; "
                             f"{unknown[0].source} has none (swept with --no-logs); allowed: "
                             "session logs, or sweep folders with logs/")
    legend, labels = _groups(table, group if group is not None else "none", skip=())
    order = list(dict.fromkeys(labels))
    times = {g: np.array([t for r, lab in zip(table.rows, labels, strict=True) if lab == g
                          for t in r.goal_exit_s]) for g in order}
    edges = stats.bin_edges(np.concatenate(list(times.values())), TIME_BINS)
    hist = {g: stats.histogram(v, edges) for g, v in times.items()}
    rows = [{"series": g, "bin_lo_s": float(edges[i]), "bin_hi_s": float(edges[i + 1]),
             "count": int(hist[g][i])} for g in order for i in range(len(edges) - 1)]
    summary = {g: {"n": int(v.size), "mean_s": _num(float(v.mean())) if v.size else None,
                   "median_s": _num(float(np.median(v))) if v.size else None}
               for g, v in times.items()}
    goals = sorted({r.goal for r in table.rows})
    return Panel("time-to-goal", f"time to goal ({', '.join(goals)})", "exit time in trial (s)",
                 "chains", rows, {"edges": edges, "counts": hist, "legend": legend},
                 {"stats": summary})


# -- learning curves ------------------------------------------------------------------------

def learning(table: TrialTable) -> Panel:
    """Success over trial number, per participant; with 2+ participants, their mean +- SD.

    A participant's trials are numbered 1, 2, ... in the order of their sessions' trial
    labels (the number the label ends with), then creation times, then trials in a log."""
    if table.kind != LOG:
        raise ParameterError("--by participant needs session logs recorded with swarm steer "
                             "--participant, not sweep folders")
    bare = [r for r in table.rows if not r.participant]
    if bare:
        raise ParameterError(f"--by participant needs logs with participant labels; "
                             f"{bare[0].source} has none (swarm steer --participant NAME)")
    people = sorted({r.participant for r in table.rows})
    curves, rows = [], []
    for who in people:
        mine = sorted((r for r in table.rows if r.participant == who), key=_session_order)
        y = np.array([r.success_percent for r in mine])
        number = np.arange(1, len(mine) + 1)
        curves.append({"participant": who, "trial": number, "success": y})
        rows += [{"participant": who, "trial_number": int(i), "success_percent": float(v),
                  "label": r.label, "log": r.source, "log_trial": r.trial}
                 for i, v, r in zip(number, y, mine, strict=True)]
    cohort = None
    if len(people) > 1:
        cohort = stats.grouped(np.concatenate([c["trial"] for c in curves]),
                               np.concatenate([c["success"] for c in curves]),
                               ["all participants"] * sum(len(c["trial"]) for c in curves))[0]
        rows += [{"participant": "(mean)", "trial_number": int(cohort.x[i]),
                  "success_percent": float(cohort.mean[i]), "sd_percent": _num(cohort.sd[i]),
                  "participants": int(cohort.n[i])} for i in range(len(cohort.x))]
    return Panel("learning", "learning curve per participant", "trial number",
                 "success rate (%)", rows, {"curves": curves, "cohort": cohort})


def _session_order(r: TrialRow) -> tuple:
    m = re.search(r"(\d+)\s*$", r.label)
    return (int(m.group(1)) if m else math.inf, r.label, r.created_utc, r.source, r.trial)
