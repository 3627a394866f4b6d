"""The simulated operator calibrated to a study's people (issue 32, item 5).

The operator (``device.operator``, ``autopilot:operator``) plays each of the protocol's
conditions headless for every combination of candidate values of its free parameters (a grid:
reaction time and direction error by default), with a few seeds each. A participant's fit is
the grid point whose simulated mean success per condition lies nearest their own (least
squares over the conditions); the population is the spread of the people's fits (the mean and
SD of each parameter). How well the population predicts a new person is told by leaving each
person out in turn: the population of the others predicts, at its mean parameters, the
held-out person's mean success per condition (mean absolute error and its SD).

The grid is simulated once for all people (each point: every condition, ``seeds`` trials), so
the cost is that of the grid, not of the cohort. ``fitted.json`` in the study folder keeps the
result; ``operator_input`` gives the ``--input autopilot:operator:...`` of its population mean
for ``swarm steer`` and ``swarm sweep``.
"""

from __future__ import annotations

import itertools
import json
import math
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from swarmcli.errors import ParameterError

DEFAULT_GRID = {"reaction": (0.08, 0.15, 0.25), "direction-sd": (5.0, 15.0, 30.0)}
FITTED = "operator-fit.json"
MAX_POINTS = 400


def parse_grid(items: list[str] | None) -> dict[str, tuple[float, ...]]:
    """``--grid NAME=V1,V2,...`` items (operator parameters, as autopilot:operator takes
    them) into the grid; the default where none is given."""
    from swarmcli.device.operator import operator_params

    if not items:
        return dict(DEFAULT_GRID)
    grid: dict[str, tuple[float, ...]] = {}
    for item in items:
        name, _, values = item.partition("=")
        try:
            vals = tuple(float(v) for v in values.split(",") if v.strip())
        except ValueError:
            vals = ()
        if not name or not vals or not all(math.isfinite(v) for v in vals):
            raise ParameterError(f"--grid {item!r}: allowed: NAME=V1,V2,... with an operator "
                                 "parameter (e.g. reaction=0.1,0.2)")
        operator_params({name: vals[0]})  # an unknown parameter or a bad value: one line
        grid[name] = vals
    if math.prod(len(v) for v in grid.values()) > MAX_POINTS:
        raise ParameterError(f"--grid: {math.prod(len(v) for v in grid.values())} points; "
                             f"allowed: at most {MAX_POINTS}")
    return grid


def _spec(point: dict[str, float]) -> str:
    return "autopilot:operator:" + ",".join(f"{k}={v:g}" for k, v in point.items())


def simulate_grid(protocol, grid: dict[str, tuple[float, ...]], seeds: int,
                  progress: Callable[[int, int], None] | None = None
                  ) -> list[dict[str, Any]]:
    """Per grid point, the operator's mean success in each condition over ``seeds`` trials."""
    from swarmcli.device.scripted import parse_input
    from swarmcli.session.headless import run_headless
    from swarmcli.session.settings import resolve

    names = list(grid)
    points = [dict(zip(names, combo, strict=True)) for combo in itertools.product(*grid.values())]
    total, done, out = len(points) * len(protocol.conditions) * seeds, 0, []
    for point in points:
        means = {}
        for cond in protocol.conditions:
            successes = []
            for seed in range(1, seeds + 1):
                settings = resolve({**cond.options, "seed": seed, "input": _spec(point)})
                source = parse_input(settings.input,
                                     limit_T_per_m=settings.params.gradient_limit_T_per_m)
                outcome = run_headless(settings, source).outcome
                successes.append(outcome.success_percent)
                done += 1
                if progress is not None:
                    progress(done, total)
            means[cond.name] = float(np.mean(successes))
        out.append({"point": point, "success": means})
    return out


def _nearest(simulated: list[dict[str, Any]], means: dict[str, float]) -> dict[str, Any]:
    keys = sorted(means)
    err = [sum((s["success"][k] - means[k]) ** 2 for k in keys) for s in simulated]
    return simulated[int(np.argmin(err))]


def _population(fits: list[dict[str, float]]) -> dict[str, dict[str, float]]:
    return {k: {"mean": float(np.mean([f[k] for f in fits])),
                "sd": float(np.std([f[k] for f in fits], ddof=1)) if len(fits) > 1 else 0.0}
            for k in fits[0]}


def fit(df, simulated: list[dict[str, Any]]) -> dict[str, Any]:
    """People's fits, the population, and the leave-one-out prediction of held-out people."""
    conditions = sorted(simulated[0]["success"])
    people = {}
    for who, part in df.groupby("participant", sort=True):
        means = part.groupby("condition")["success_percent"].mean().to_dict()
        missing = [c for c in conditions if c not in means]
        if missing:
            raise ParameterError(f"participant {who} has no trials in {', '.join(missing)}; "
                                 "the fit needs every condition of each person")
        best = _nearest(simulated, {c: means[c] for c in conditions})
        edges = [k for k, v in best["point"].items()
                 if len({s["point"][k] for s in simulated}) > 1
                 and v in (min(s["point"][k] for s in simulated),
                           max(s["point"][k] for s in simulated))]
        people[str(who)] = {"fit": best["point"], "observed": means,
                            "simulated": best["success"], "at_grid_edge": edges}
    if len(people) < 2:
        raise ParameterError("the fit needs two participants or more (one is held out)")
    errors = []
    for who, p in people.items():
        others = _population([q["fit"] for k, q in people.items() if k != who])
        centre = {k: v["mean"] for k, v in others.items()}
        # the population's prediction: the grid point nearest its mean parameters
        scale = {k: max(np.ptp([s["point"][k] for s in simulated]), 1e-12) for k in centre}
        near = min(simulated, key=lambda s: sum(((s["point"][k] - centre[k]) / scale[k]) ** 2
                                                for k in centre))
        errors.append([abs(near["success"][c] - p["observed"][c]) for c in conditions])
    err = np.array(errors)
    population = _population([p["fit"] for p in people.values()])
    return {"conditions": conditions, "grid_points": len(simulated),
            "participants": people, "population": population,
            "held_out": {"mean_abs_error_pp": {c: float(err[:, i].mean())
                                               for i, c in enumerate(conditions)},
                         "sd_abs_error_pp": {c: float(err[:, i].std(ddof=1)) if len(err) > 1
                                             else 0.0 for i, c in enumerate(conditions)}},
            "input": _spec({k: v["mean"] for k, v in population.items()})}


def save(folder: Path, doc: dict[str, Any]) -> Path:
    from swarmcli.fileio import write_atomic

    path = folder / FITTED
    write_atomic(path, json.dumps(doc, indent=2, allow_nan=False) + "\n")
    return path
