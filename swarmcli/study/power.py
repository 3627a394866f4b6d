"""How many people a question needs: the power of the mixed model to detect a stated effect
(issue 32, item 6), by simulation: from the variance a study (or a dry run) has shown
(``power``), or from simulated studies of the protocol (``simulated_power``).

The analysis's model (``analysis.mixed_model``: success ~ condition + trial index, a random
intercept per participant) is fitted to the trials there are; new cohorts are then drawn from
it with the stated effect in place of the measured one (a parametric bootstrap, as simr does
for lme4): each simulated person has the design of the study's people (their conditions at
their trial indices), an intercept drawn from the participants' variance, the fitted learning
slope, the stated difference between the two conditions, and residual noise of the fitted
variance. Each cohort is analysed by the same mixed model; the power at a cohort size is the
share of cohorts whose effect is significant at ``alpha``, with its Wilson 95 % interval.

From simulated studies (``swarm study simulate --repeats``, ``simulations.py``) no model is
assumed: each repeat's cohorts (its first n participants, for each size n) are analysed by
the same mixed model, on all the protocol's conditions, and the power at n is the share of
the repeats whose contrast B - A is significant at ``alpha``. The simulator's own difference
between the conditions (the mean over repeats of each repeat's estimate with all its
participants) is replaced by the stated one: every cohort's estimate is shifted by the stated
difference less the simulated one, with its standard error as fitted. That is exact for the
model: adding a constant to B's trials moves B's coefficient by that constant and leaves the
residuals, so the variances and every standard error, as they are (the tests check it against
a refit). An effect stated without a size (``"A vs B"``) is the simulated one, unshifted.
"""

from __future__ import annotations

import math
import re
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from swarmcli.errors import ParameterError
from swarmcli.study import analysis

EFFECT = re.compile(r"^\s*(?P<a>.+?)\s+vs\.?\s+(?P<b>.+?)\s*:\s*(?P<pp>[-+]?[0-9.]+(e-?\d+)?)"
                    r"\s*(pp)?\s*$")
CONTRAST = re.compile(r"^\s*(?P<a>[^:]+?)\s+vs\.?\s+(?P<b>[^:]+?)\s*$")  # no size: simulated
MAX_REPEATS = 100_000
MAX_PARTICIPANTS = 10_000


@dataclass(frozen=True)
class Effect:
    """``B`` scores ``points`` percentage points above ``A`` (``"A vs B: 10 pp"``); None:
    as much as the simulated studies show (``"A vs B"``)."""

    a: str
    b: str
    points: float | None


def parse_effect(text: str, conditions: list[str], sized: bool = True) -> Effect:
    """``"A vs B: N pp"``; with ``sized`` False also ``"A vs B"`` (the simulated effect)."""
    m = EFFECT.match(text)
    bare = None if m is not None or sized else CONTRAST.match(text)
    if m is None and bare is None:
        also = " or 'CONDITION vs CONDITION' (as simulated)" if not sized else ""
        raise ParameterError(f"--effect {text!r}: allowed: 'CONDITION vs CONDITION: N pp'"
                             f"{also}, e.g. 'gradient-100 vs gradient-1000: 10 pp'")
    if m is None:
        assert bare is not None
        a, b, pp = bare["a"], bare["b"], 0.0
    else:
        a, b, pp = m["a"], m["b"], float(m["pp"])
    for c in (a, b):
        if c not in conditions:
            raise ParameterError(f"--effect: condition {c!r} is not in the study; allowed: "
                                 f"{', '.join(conditions)}")
    if a == b or not (math.isfinite(pp) and abs(pp) <= 100):
        raise ParameterError(f"--effect {text!r}: two different conditions and a difference "
                             "of at most 100 pp")
    return Effect(a, b, pp if m is not None else None)


def parse_sizes(text: str) -> list[int]:
    try:
        sizes = [int(v) for v in text.split(",") if v.strip()]
    except ValueError:
        sizes = []
    if not sizes or any(not 2 <= n <= MAX_PARTICIPANTS for n in sizes):
        raise ParameterError(f"--participants {text!r}: allowed: cohort sizes from 2 to "
                             f"{MAX_PARTICIPANTS}, separated by commas, e.g. 8,16,32")
    return sorted(set(sizes))


def check_run(repeats: int, alpha: float) -> None:
    if not 1 <= repeats <= MAX_REPEATS:
        raise ParameterError(f"--repeats {repeats}: allowed: 1 to {MAX_REPEATS}")
    if not 0 < alpha < 1:
        raise ParameterError(f"--alpha {alpha:g}: allowed: above 0 and below 1")


@dataclass
class Model:
    """What the cohorts are drawn from: the fitted variance and learning, and the design."""

    intercept: float
    slope: float
    participant_sd: float
    residual_sd: float
    designs: list[Any]  # per participant: (conditions, trial indices) of the two conditions


def fitted(df, effect: Effect) -> Model:
    """The model of the trials of the two conditions: the fitted intercept, learning slope and
    variances (the measured condition difference is not kept: the stated one replaces it)."""
    two = df[df["condition"].isin([effect.a, effect.b])]
    if two["participant"].nunique() < 2:
        raise ParameterError("the power needs trials of two participants or more in the "
                             f"conditions {effect.a} and {effect.b}")
    fit = analysis.mixed_model(two)
    terms = {r["term"]: r["estimate"] for r in fit.rows}
    designs = [(part["condition"].to_numpy(), part["trial_index"].to_numpy(dtype=float))
               for _, part in two.groupby("participant")]
    return Model(terms["Intercept"], terms.get("trial_index", 0.0),
                 math.sqrt(max(fit.group_variance, 0.0)), math.sqrt(fit.residual_variance),
                 designs)


def cohort(model: Model, effect: Effect, people: int, rng: np.random.Generator):
    """One simulated cohort: ``people`` persons, each with a design drawn from the study's."""
    import pandas as pd

    assert effect.points is not None  # power() refuses an effect without a size
    rows = []
    for i in range(people):
        conditions, t = model.designs[rng.integers(len(model.designs))]
        own = rng.normal(0.0, model.participant_sd)
        y = (model.intercept + own + model.slope * t
             + np.where(conditions == effect.b, effect.points, 0.0)
             + rng.normal(0.0, model.residual_sd, len(t)))
        rows.append(pd.DataFrame({"participant": f"S{i:05d}", "condition": conditions,
                                  "trial_index": t, "success_percent": y}))
    return pd.concat(rows, ignore_index=True)


def wilson(hits: int, n: int, z: float = 1.959963984540054) -> tuple[float, float]:
    """The Wilson score interval of a proportion."""
    if n == 0:
        return (math.nan, math.nan)
    p = hits / n
    centre = (p + z * z / (2 * n)) / (1 + z * z / n)
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / (1 + z * z / n)
    return (max(0.0, min(centre - half, p)), min(1.0, max(centre + half, p)))


def power(df, effect: Effect, sizes: list[int], repeats: int, alpha: float = 0.05,
          seed: int = 1, progress: Callable[[int, int], None] | None = None,
          model: Model | None = None) -> list[dict[str, Any]]:
    """Per cohort size: the share of ``repeats`` simulated cohorts in which the mixed model
    finds ``effect.b`` different from ``effect.a`` at ``alpha``, with its Wilson interval;
    ``model``: ``fitted(df, effect)`` where the caller has it already."""
    check_run(repeats, alpha)
    if effect.points is None:
        raise ParameterError("--effect: a study's bootstrap needs the effect's size, "
                             "'A vs B: N pp'")
    model = fitted(df, effect) if model is None else model
    rng = np.random.default_rng(seed)
    out, done, total = [], 0, repeats * len(sizes)
    for n in sizes:
        hits = 0
        for _ in range(repeats):
            data = cohort(model, effect, n, rng)
            hits += analysis.effect_p_value(data, effect.b, effect.a) < alpha
            done += 1
            if progress is not None:
                progress(done, total)
        lo, hi = wilson(hits, repeats)
        out.append({"participants": n, "repeats": repeats, "significant": hits,
                    "power": hits / repeats, "ci95_low": lo, "ci95_high": hi})
    return out


def model_doc(m: Model, effect: Effect) -> dict[str, Any]:
    """The fitted parts the cohorts are drawn from (``fitted``), for the report."""
    return {"intercept": m.intercept, "trial_slope": m.slope,
            "participant_sd": m.participant_sd, "residual_sd": m.residual_sd,
            "designs": len(m.designs), "effect": {"a": effect.a, "b": effect.b,
                                                  "points": effect.points}}


def simulated_difference(fits: list[dict[str, Any]]) -> dict[str, Any]:
    """The simulator's own difference B - A: the mean over repeats of each repeat's estimate
    with all its participants (its largest fitted cohort), with the t interval over repeats."""
    from scipy import stats

    best = []
    for f in fits:
        ok = [r for r in f["fits"] if "estimate" in r and math.isfinite(r["estimate"])]
        if ok:
            best.append(max(ok, key=lambda r: r["participants"])["estimate"])
    values = np.asarray(best, dtype=float)
    if not len(values):
        raise ParameterError("no simulated study could be fitted by the mixed model (their "
                             "success does not vary); longer or harder trials tell the "
                             "conditions apart")
    mean = float(values.mean())
    if len(values) > 1:
        half = float(stats.t.ppf(0.975, len(values) - 1) * values.std(ddof=1)
                     / math.sqrt(len(values)))
    else:
        half = math.nan
    return {"estimate": mean, "ci95_low": mean - half, "ci95_high": mean + half,
            "studies": int(len(values))}


def simulated_power(fits: list[dict[str, Any]], effect: Effect, sizes: list[int],
                    alpha: float = 0.05) -> dict[str, Any]:
    """Per cohort size, the share of simulated studies (``simulations.fit_repeat``'s fits)
    whose mixed model finds B different from A at ``alpha`` (two-sided Wald test, as the
    model reports it), the difference shifted to the stated one (module docstring); a cohort
    the model cannot fit (no variance) or with no finite SE finds nothing."""
    from scipy import stats

    if not 0 < alpha < 1:
        raise ParameterError(f"--alpha {alpha:g}: allowed: above 0 and below 1")
    simulated = simulated_difference(fits)
    shift = 0.0 if effect.points is None else effect.points - simulated["estimate"]
    rows = []
    for n in sizes:
        cohorts = [r for f in fits for r in f["fits"] if r["participants"] == n]
        hits, unfitted, estimates, ses = 0, 0, [], []
        for r in cohorts:
            se = r.get("se", math.nan)
            if "estimate" not in r or not (math.isfinite(se) and se > 0):
                unfitted += 1
                continue
            est = r["estimate"] + shift
            hits += 2 * stats.norm.sf(abs(est) / se) < alpha
            estimates.append(est)
            ses.append(se)
        k = len(cohorts)
        lo, hi = wilson(hits, k)
        rows.append({"participants": n, "repeats": k, "significant": int(hits),
                     "power": hits / k if k else math.nan, "ci95_low": lo, "ci95_high": hi,
                     "unfitted": unfitted,
                     "mean_estimate": float(np.mean(estimates)) if estimates else math.nan,
                     "mean_se": float(np.mean(ses)) if ses else math.nan})
    return {"simulated_difference": simulated, "shift": shift, "sizes": rows}
