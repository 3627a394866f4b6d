"""Which assumption matters: one assumption changed at a time around the paper's model, at
chosen operating points (sites), and Morris screening (SALib) when asked.

A sensitivity study is a sweep (``plan.SweepPlan``: workers, Dask, resume, summary.csv) whose
points are not a grid but a design: at every site, the baseline (the settings as given, the
paper's model by default) and each variant of each assumption (ASSUMPTIONS), or the Morris
samples. Every point of a site runs the same trial seeds (common random numbers), so that the
change in success against the baseline is measured trial by trial, free of the spread between
start positions. ``analyse`` turns the rows into sensitivity.json (schemas/sweep-v1.md), which
``swarm report --kind sensitivity`` draws as a tornado chart.

At a site in a 3-D network (``--network tree5-3d``, or a version-2 network file) the trials are
``engine.tubes.TubeTrial``'s (``worker.run_trial_3d``), and the assumptions with no 3-D meaning
(FLAT_ONLY: the floor's friction, the simulation grid, the flow solve's mesh) are left out at
that site and of Morris screening, saying so (``SensitivityPlan.skipped``); asked for by
name (``--assumption``) they are refused in one line. The paper's split start has no 3-D
counterpart either: the fig7 sites of a split start are left out too.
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

# Assumptions with no meaning in a 3-D network (engine.tubes), and why
FLAT_ONLY = {
    "floor-friction": "a chain rests on the lumen's lower wall, held by --friction",
    "grid-spacing": "the lumen is the vessels' capsules, not a grid",
    "mesh-size": "the flow is the tubes' Poiseuille flow, not a finite element solve",
}

# Morris screening: numeric factors and their ranges (a factor's value in [lo, hi]); brownian
# is on in the upper half of its range. Grid and mesh are left out: each sample would need a
# flow solve of its own.
MORRIS_FACTORS = (("friction", 0.0, 1.0), ("floor-friction", 0.0, 0.3), ("dt", 1.0, 3.0),
                  ("chain-length", 6000.0, 24000.0), ("pulse-amplitude", 0.0, 0.5),
                  ("brownian", 0.0, 1.0))


def morris_factors(three_d: bool = False) -> tuple[tuple[str, float, float], ...]:
    """The Morris factors of a study: all of MORRIS_FACTORS, or in 3-D those with a meaning
    there (not FLAT_ONLY)."""
    return tuple(f for f in MORRIS_FACTORS if not (three_d and f[0] in FLAT_ONLY))


def morris_settings(values: list[float],
                    factors: tuple[tuple[str, float, float], ...] = MORRIS_FACTORS
                    ) -> dict[str, Any]:
    """The settings of one Morris sample (values in ``factors``' order)."""
    out: dict[str, Any] = {}
    for (name, _, _), v in zip(factors, values, strict=True):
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
    preset: str | None = None  # the paper's study it is a point of (fig7, fig8), if any


def sites_of(specs: list[str] | None) -> list[Site]:
    """The operating points: ``fig7`` and ``fig8`` (every point of the paper's studies, the
    default), or ``KEY=VALUE,KEY=VALUE`` (e.g. ``start=clump,flow=0.06``)."""
    out: list[Site] = []
    for spec in specs or ["fig7", "fig8"]:
        name = spec.strip().lower()
        if name in grid.PRESETS:
            preset = grid.PRESETS[name]
            for point in grid.points(preset.axes):
                out.append(Site(f"{name} {point.label}", {**preset.fixed, **point.values},
                                name))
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
    skipped: tuple[str, ...] = ()  # what a 3-D study left out, and why (one line each)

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
    sites, skipped = _flat_sites(sites_of(at), common, base.controller)
    three_d = {site.label for site in sites if _site_is_3d(site, common, base.controller)}
    if three_d:
        skipped += _in_3d(chosen, assumptions is not None, sorted(three_d)[0])
    variants: list[tuple[str, str, dict[str, Any]]] = [(BASELINE, "as given", {})]
    variants += [(a.name, label, extra) for a in chosen for label, extra in a.variants]
    problem = None
    factors = morris_factors(bool(three_d))
    if morris:
        if three_d and len(three_d) < len(sites):
            raise ParameterError(f"--morris with sites in 2-D and 3-D networks ({len(three_d)} "
                                 f"of {len(sites)} in 3-D); allowed: one kind of network per "
                                 "Morris study (their factors differ)")
        left = [f[0] for f in MORRIS_FACTORS if f not in factors]
        if left:
            skipped.append(f"morris: {', '.join(left)} left out of the factors (no meaning in "
                           "a 3-D network)")
        if morris < 2 or levels < 2 or levels % 2:
            raise ParameterError(f"--morris {morris} --levels {levels}; allowed: at least 2 "
                                 "trajectories and an even number of levels >= 2")
        _check_morris_size(morris, len(sites), len(variants), base.trials, len(factors))
        morris_sample = _salib("sample")

        problem = {"num_vars": len(factors), "names": [f for f, _, _ in factors],
                   "bounds": [[lo, hi] for _, lo, hi in factors]}
        x = morris_sample.sample(problem, N=morris, num_levels=levels, seed=base.seed)
        problem = {**problem, "levels": levels, "trajectories": morris,
                   "samples": [[float(v) for v in row] for row in x]}
        variants += [(MORRIS, str(j), morris_settings(list(row), factors))
                     for j, row in enumerate(x)]
    planned, design = [], []
    for site in sites:
        for name, label, extra in variants:
            if name in FLAT_ONLY and site.label in three_d:  # no meaning there (_in_3d)
                continue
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
    return SensitivityPlan(**kept, design=tuple(design), morris=problem,
                           skipped=tuple(skipped))


def _site_is_3d(site: Site, common: dict[str, Any], controller: str) -> bool:
    """Whether a site's trials run in a 3-D network (a bad site is refused here, with it)."""
    from swarmcli.session.settings import is_3d

    try:
        return is_3d(resolve({**common, **site.settings, "input": f"autopilot:{controller}"}))
    except SwarmError as e:
        raise type(e)(f"sensitivity site {site.label}: {e}") from None


def _flat_sites(sites: list[Site], common: dict[str, Any], controller: str
                ) -> tuple[list[Site], list[str]]:
    """The sites without the paper's split starts (fig7) in a 3-D network, which starts
    every trial from the clump; the line that says so, if any. A split start asked for by
    name (--at start=split) is kept, to be refused in one line."""
    kept, left = [], []
    for site in sites:
        if (site.preset is not None and site.settings.get("start", "clump") != "clump"
                and _site_is_3d(site, common, controller)):
            left.append(site.label)
        else:
            kept.append(site)
    if not kept:
        raise ParameterError("every site has a start other than the clump, which a 3-D "
                             "network cannot take; allowed: sites of start=clump (--at fig8, "
                             "--at KEY=VALUE,...)")
    return kept, ([f"{len(left)} site(s) of the paper's split start left out ("
                   f"{left[0]}{', ...' if len(left) > 1 else ''}): a 3-D trial starts "
                   "from the clump"] if left else [])


def _in_3d(chosen: tuple[Assumption, ...], named: bool, site: str) -> list[str]:
    """The lines that say which of the assumptions of a study with a site in a 3-D network
    have no 3-D meaning (FLAT_ONLY) and are left out at its 3-D sites; asked for by name
    (``named``), they are refused."""
    flat = [a.name for a in chosen if a.name in FLAT_ONLY]
    if flat and named:
        name = flat[0]
        allowed = [a.name for a in ASSUMPTIONS if a.name not in FLAT_ONLY]
        raise ParameterError(f"--assumption {name}: site {site} is in a 3-D network, where "
                             f"it has no meaning ({FLAT_ONLY[name]}); allowed: "
                             f"{', '.join(allowed)}")
    return [f"{name} left out at the 3-D sites: no meaning in a 3-D network "
            f"({FLAT_ONLY[name]})" for name in flat]


def _check_morris_size(morris: int, sites: int, variants: int, trials: int,
                       factors: int = len(MORRIS_FACTORS)) -> None:
    """Refuse, before SALib draws a single sample, a Morris design whose study would exceed
    grid.MAX_TRIALS: each trajectory is one point per factor and one more, at every site
    (--morris 100000000 drew samples and resolved points for ever, silently)."""
    per_site = variants + morris * (factors + 1)
    total = sites * per_site * trials
    if total > grid.MAX_TRIALS:
        most = (grid.MAX_TRIALS // (sites * trials) - variants) // (factors + 1)
        raise ParameterError(
            f"--morris {morris}: {morris} trajectories x {factors + 1} points at "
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
            "sites": out_sites, **({"skipped": list(plan.skipped)} if plan.skipped else {})}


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
