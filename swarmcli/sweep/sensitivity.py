"""Which assumption matters: one assumption changed at a time around the paper's model, at
chosen operating points (sites), and Morris screening (SALib) when asked.

A sensitivity study is a sweep (``plan.SweepPlan``: workers, Dask, resume, summary.csv) whose
points are not a grid but a design: at every site, the baseline (the settings as given, the
paper's model by default) and each variant of each assumption (ASSUMPTIONS), or the Morris
samples. Every point of a site runs the same trial seeds (common random numbers), so that the
change in success against the baseline is measured trial by trial, free of the spread between
start positions. ``analyse`` turns the rows into sensitivity.json (schemas/sweep-v1.md), which
``swarm report --kind sensitivity`` draws as a tornado chart.
"""

from __future__ import annotations

import math
import statistics
from dataclasses import dataclass, fields
from pathlib import Path
from typing import Any

from swarmcli.errors import ParameterError, SwarmError
from swarmcli.session.settings import resolve
from swarmcli.sweep import grid
from swarmcli.sweep.plan import PlannedPoint, SweepPlan, make_plan

FORMAT, VERSION, FILE = "swarm-sensitivity", 1, "sensitivity.json"
BASELINE = "baseline"
MORRIS = "morris"


@dataclass(frozen=True)
class Assumption:
    """One assumption of the model and the values it is changed to, one at a time."""

    name: str
    what: str
    variants: tuple[tuple[str, dict[str, Any]], ...]  # (label, the settings it changes)


# The documented ranges (README, Which assumption matters). The paper's values: friction 0.3
# (this project's default, no source in the paper), no floor contact, eqs. 2-6, dt 2 ms, a
# 20 um grid, a 0.1 mm mesh, n = 12 000, eq. 5, no Brownian motion, a steady inflow.
ASSUMPTIONS = (
    Assumption("friction", "wall friction coefficient (0.3)",
               (("0", {"friction": 0.0}), ("1", {"friction": 1.0}))),
    Assumption("floor-friction", "Coulomb friction on the channel floor (none)",
               (("0.1", {"floor-friction": 0.1}), ("0.3", {"floor-friction": 0.3}))),
    Assumption("mobility", "force and drag of a chain (eqs. 2-6)",
               (("paper-volume", {"mobility": "paper-volume"}),
                ("sphere", {"mobility": "sphere"}))),
    Assumption("dt", "minor time step (2 ms)", (("1 ms", {"dt": 1.0}), ("3 ms", {"dt": 3.0}))),
    Assumption("grid-spacing", "simulation grid (20 um)",
               (("10 um", {"grid-spacing": 10.0}), ("40 um", {"grid-spacing": 40.0}))),
    Assumption("mesh-size", "FEM mesh of the flow solve (0.1 mm)",
               (("0.07 mm", {"mesh-size": 0.07}), ("0.15 mm", {"mesh-size": 0.15}))),
    Assumption("chain-length", "particles per chain n (12 000)",
               (("6000", {"chain-length": 6000}), ("24000", {"chain-length": 24000}))),
    Assumption("magnetization-law", "M_m against B (eq. 5)",
               (("frohlich-kennelly", {"magnetization-law": "frohlich-kennelly"}),
                ("langevin", {"magnetization-law": "langevin"}))),
    Assumption("brownian", "Brownian motion at 293.15 K (none)", (("on", {"brownian": "on"}),)),
    Assumption("pulse", "pulsatile inflow at 1.2 Hz (steady)",
               (("A 0.25", {"pulse-amplitude": 0.25}), ("A 0.5", {"pulse-amplitude": 0.5}))),
)
BY_NAME = {a.name: a for a in ASSUMPTIONS}

# Morris screening: numeric factors and their ranges (a factor's value in [lo, hi]); brownian
# is on in the upper half of its range. Grid and mesh are left out: each sample would need a
# flow solve of its own.
MORRIS_FACTORS = (("friction", 0.0, 1.0), ("floor-friction", 0.0, 0.3), ("dt", 1.0, 3.0),
                  ("chain-length", 6000.0, 24000.0), ("pulse-amplitude", 0.0, 0.5),
                  ("brownian", 0.0, 1.0))


def morris_settings(values: list[float]) -> dict[str, Any]:
    """The settings of one Morris sample (values in MORRIS_FACTORS' order)."""
    out: dict[str, Any] = {}
    for (name, _, _), v in zip(MORRIS_FACTORS, values, strict=True):
        if name == "brownian":
            out["brownian"] = "on" if v >= 0.5 else "off"
        elif name == "chain-length":
            out[name] = int(round(v))
        elif name == "pulse-amplitude":
            out[name] = float(f"{v:.12g}")  # at the default 1.2 Hz
        else:
            out[name] = float(f"{v:.12g}")
    return out


@dataclass(frozen=True)
class Site:
    label: str
    settings: dict[str, Any]


def sites_of(specs: list[str] | None) -> list[Site]:
    """The operating points: ``fig7`` and ``fig8`` (every point of the paper's studies, the
    default), or ``KEY=VALUE,KEY=VALUE`` (e.g. ``start=clump,flow=0.06``)."""
    out: list[Site] = []
    for spec in specs or ["fig7", "fig8"]:
        name = spec.strip().lower()
        if name in grid.PRESETS:
            preset = grid.PRESETS[name]
            for point in grid.points(preset.axes):
                out.append(Site(f"{name} {point.label}", {**preset.fixed, **point.values}))
            continue
        values: dict[str, Any] = {}
        for part in (p for p in spec.split(",") if p.strip()):
            key, eq, raw = part.partition("=")
            if not eq or not raw.strip():
                raise ParameterError(f"--at {spec!r}: {part!r} is not KEY=VALUE; allowed: "
                                     "fig7, fig8, or KEY=VALUE,... (start=clump,flow=0.06)")
            key = grid.normalise(key)
            axis = grid.parse_vary(f"{key}={raw.strip()}")
            if len(axis.values) != 1:
                raise ParameterError(f"--at {spec!r}: {key} has {len(axis.values)} values; "
                                     "allowed: one value per key at a site")
            values[key] = axis.values[0]
        if not values:
            raise ParameterError(f"--at {spec!r}; allowed: fig7, fig8, or KEY=VALUE,...")
        out.append(Site(" ".join(grid.Axis(k, (v,)).spec() for k, v in values.items()),
                        values))
    labels = [s.label for s in out]
    if len(set(labels)) != len(labels):
        raise ParameterError(f"--at names a site twice ({labels}); allowed: each once")
    return out


def assumptions_of(names: list[str] | None) -> tuple[Assumption, ...]:
    if not names:
        return ASSUMPTIONS
    chosen = []
    for raw in (n for spec in names for n in spec.split(",")):
        name = raw.strip().lower()
        if name not in BY_NAME:
            raise ParameterError(f"--assumption {raw!r} is unknown; allowed: "
                                 f"{', '.join(BY_NAME)}")
        if BY_NAME[name] not in chosen:
            chosen.append(BY_NAME[name])
    return tuple(chosen)


@dataclass(frozen=True)
class SensitivityPlan(SweepPlan):
    """A sweep plan whose points are a sensitivity design (site, assumption, value); every
    point of a site runs the same seeds."""

    design: tuple[dict[str, Any], ...] = ()  # per point: site, assumption, value, settings
    morris: dict[str, Any] | None = None  # the Morris problem and samples, if any

    def seeds(self, p: PlannedPoint) -> list[tuple[int, int]]:
        site = {"site": p.point.values["site"]}
        return [(i, grid.trial_seed(self.seed, site, i)) for i in range(self.trials)]

    def settings(self) -> dict[str, Any]:
        return {**super().settings(), "design": [dict(d) for d in self.design],
                "morris": self.morris}


def make_sensitivity_plan(options: dict[str, Any], config: str | Path | None = None, *,
                          at: list[str] | None = None, assumptions: list[str] | None = None,
                          morris: int = 0, levels: int = 4, trials: int | None = None,
                          controller: str | None = None, seed: int | None = None
                          ) -> SensitivityPlan:
    """The plan of ``swarm sensitivity``: for every site, the baseline, each variant of each
    chosen assumption (every one by default) and ``morris`` Morris trajectories of ``levels``
    levels (0: none)."""
    base = make_plan(options, config, trials=trials, controller=controller, seed=seed,
                     logs=False)
    common = base.points[0].options
    chosen = assumptions_of(assumptions)
    variants: list[tuple[str, str, dict[str, Any]]] = [(BASELINE, "as given", {})]
    variants += [(a.name, label, extra) for a in chosen for label, extra in a.variants]
    problem = None
    sites = sites_of(at)
    if morris:
        if morris < 2 or levels < 2 or levels % 2:
            raise ParameterError(f"--morris {morris} --levels {levels}; allowed: at least 2 "
                                 "trajectories and an even number of levels >= 2")
        _check_morris_size(morris, len(sites), len(variants), base.trials)
        morris_sample = _salib("sample")

        problem = {"num_vars": len(MORRIS_FACTORS), "names": [f for f, _, _ in MORRIS_FACTORS],
                   "bounds": [[lo, hi] for _, lo, hi in MORRIS_FACTORS]}
        x = morris_sample.sample(problem, N=morris, num_levels=levels, seed=base.seed)
        problem = {**problem, "levels": levels, "trajectories": morris,
                   "samples": [[float(v) for v in row] for row in x]}
        variants += [(MORRIS, str(j), morris_settings(list(row))) for j, row in enumerate(x)]
    planned, design = [], []
    for site in sites:
        for name, label, extra in variants:
            opts = {**common, **site.settings, **extra}
            where = f"site {site.label}, {name} {label}"
            try:
                settings = resolve({**opts, "input": f"autopilot:{base.controller}"})
            except SwarmError as e:
                raise type(e)(f"sensitivity {where}: {e}") from None
            point = grid.Point(len(planned), (("site", site.label), ("assumption", name),
                                              ("value", label)))
            planned.append(PlannedPoint(point, base.controller, opts, settings))
            design.append({"site": site.label, "assumption": name, "value": label,
                           "at": dict(site.settings), "changes": dict(extra)})
    if len(planned) * base.trials > grid.MAX_TRIALS:
        raise ParameterError(f"the study has {len(planned)} points x {base.trials} trials; "
                             f"allowed: at most {grid.MAX_TRIALS} trials")
    axes = tuple(grid.Axis(k, tuple(dict.fromkeys(p.point.values[k] for p in planned)))
                 for k in ("site", "assumption", "value"))
    kept = {f.name: getattr(base, f.name) for f in fields(SweepPlan)}
    kept.update(axes=axes, points=tuple(planned), preset=None)
    return SensitivityPlan(**kept, design=tuple(design), morris=problem)


def _check_morris_size(morris: int, sites: int, variants: int, trials: int) -> None:
    """Refuse, before SALib draws a single sample, a Morris design whose study would exceed
    grid.MAX_TRIALS: each trajectory is one point per factor and one more, at every site
    (--morris 100000000 drew samples and resolved points for ever, silently)."""
    per_site = variants + morris * (len(MORRIS_FACTORS) + 1)
    total = sites * per_site * trials
    if total > grid.MAX_TRIALS:
        most = (grid.MAX_TRIALS // (sites * trials) - variants) // (len(MORRIS_FACTORS) + 1)
        raise ParameterError(
            f"--morris {morris}: {morris} trajectories x {len(MORRIS_FACTORS) + 1} points at "
            f"{sites} site(s) x {trials} trials = {total:,} trials; allowed: at most "
            f"{grid.MAX_TRIALS:,} trials (here --morris {max(most, 0)} or fewer, or fewer "
            "--at sites or --trials)")


def analyse(plan: SensitivityPlan, rows: dict[tuple[int, int], dict]) -> dict:
    """sensitivity.json: per site the baseline's success (mean, SD) and, per assumption and
    value, the mean change in success against the baseline over the same seeds (with its SD
    and standard error); Morris mu*, mu and sigma per factor where it ran."""
    by_point: dict[int, dict[int, float]] = {}
    for (point, trial), row in rows.items():
        by_point.setdefault(point, {})[trial] = float(row["success_percent"])
    sites: dict[str, dict[str, Any]] = {}
    morris_y: dict[str, list[float | None]] = {}
    for p, d in zip(plan.points, plan.design, strict=True):
        site = sites.setdefault(d["site"], {"site": d["site"], "at": d["at"],
                                            "baseline": None, "assumptions": {}, "_base": {}})
        mine = by_point.get(p.point.index, {})
        if d["assumption"] == BASELINE:
            site["_base"] = mine
            site["baseline"] = _stats(list(mine.values()))
            continue
        if d["assumption"] == MORRIS:
            morris_y.setdefault(d["site"], []).append(
                statistics.fmean(mine.values()) if len(mine) == plan.trials else None)
            continue
        base = site["_base"]
        deltas = [mine[t] - base[t] for t in mine if t in base]
        entry = {"value": d["value"], "changes": d["changes"],
                 "success": _stats(list(mine.values())), "change": _stats(deltas)}
        a = BY_NAME[d["assumption"]]
        site["assumptions"].setdefault(a.name, {"name": a.name, "what": a.what,
                                                "variants": []})["variants"].append(entry)
    out_sites = []
    for site in sites.values():
        site.pop("_base")
        listed = []
        for a in site["assumptions"].values():
            changes = [v["change"]["mean"] for v in a["variants"] if v["change"]["n"]]
            a["low"] = min([0.0, *changes])
            a["high"] = max([0.0, *changes])
            a["span"] = a["high"] - a["low"]
            listed.append(a)
        listed.sort(key=lambda a: -a["span"])
        site["assumptions"] = listed
        if plan.morris is not None and site["site"] in morris_y:
            site["morris"] = _morris(plan.morris, morris_y[site["site"]])
        out_sites.append(site)
    done = sum(len(v) for v in by_point.values())
    return {"format": FORMAT, "version": VERSION, "controller": plan.controller,
            "trials": plan.trials, "seed": plan.seed,
            "complete": done == plan.total_trials, "fixed": plan.fixed,
            "assumptions": [{"name": a.name, "what": a.what,
                             "values": [label for label, _ in a.variants]}
                            for a in ASSUMPTIONS if any(d["assumption"] == a.name
                                                        for d in plan.design)],
            "sites": out_sites}


def _stats(xs: list[float]) -> dict[str, Any]:
    n = len(xs)
    mean = statistics.fmean(xs) if n else None
    sd = statistics.stdev(xs) if n > 1 else None
    return {"n": n, "mean": mean, "sd": sd,
            "se": None if sd is None else sd / math.sqrt(n)}


def _morris(problem: dict[str, Any], y: list[float | None]) -> dict[str, Any] | None:
    """SALib's Morris analysis of one site's mean success per sample (None until every
    sample has all its trials)."""
    if any(v is None for v in y):
        return None
    import numpy as np

    morris_analyze = _salib("analyze")

    names = problem["names"]
    res = morris_analyze.analyze(
        {k: problem[k] for k in ("num_vars", "names", "bounds")},
        np.array(problem["samples"]), np.array(y, dtype=float),
        num_levels=problem["levels"], print_to_console=False, seed=0)
    return {name: {"mu_star": float(res["mu_star"][i]), "mu": float(res["mu"][i]),
                   "sigma": float(res["sigma"][i]),
                   "mu_star_conf": float(res["mu_star_conf"][i])}
            for i, name in enumerate(names)}


def _salib(part: str):
    """SALib's Morris module (sample or analyze), or a one-line error saying how to get it."""
    import importlib

    try:
        return importlib.import_module(f"SALib.{part}.morris")
    except ImportError:
        raise ParameterError("--morris needs SALib; install it with pip install "
                             "'swarmcli[sensitivity]'") from None


def table(result: dict) -> str:
    """The study as text: per site, each assumption's change in success (points of %)."""
    lines = []
    for site in result["sites"]:
        b = site["baseline"] or {}
        base = "-" if b.get("mean") is None else f"{b['mean']:.1f}%"
        lines.append(f"{site['site']}: baseline {base} (SD "
                     f"{'-' if b.get('sd') is None else format(b['sd'], '.1f')})")
        for a in site["assumptions"]:
            parts = []
            for v in a["variants"]:
                c = v["change"]
                parts.append(f"{v['value']}: " + ("-" if c["mean"] is None else
                                                  f"{c['mean']:+.1f}"
                                                  + ("" if c["se"] is None
                                                     else f" +- {c['se']:.1f}")))
            lines.append(f"  {a['name']:>18}  " + ";  ".join(parts))
        for name, m in (site.get("morris") or {}).items():
            lines.append(f"  morris {name:>11}  mu* {m['mu_star']:.1f}  sigma {m['sigma']:.1f}")
    return "\n".join(lines)
