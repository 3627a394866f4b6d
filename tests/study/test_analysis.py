"""The study analysis on simulated participants with a known learning rate and a known
condition effect (issue 32, item 4): the fits find them within their confidence intervals,
and a null effect is found significant about as often as the nominal 5 %."""

from __future__ import annotations

import math

import numpy as np
import pandas as pd
import pytest

from swarmcli.errors import ParameterError
from swarmcli.study import analysis

RATE = 0.25  # the learning rate of y = 80 - 40 exp(-r (t - 1))
EFFECT = 10.0  # condition "high" over "low", in success points


def cohort(seed: int, effect: float = EFFECT, people: int = 12, trials: int = 20,
           noise: float = 4.0, spread: float = 6.0, linear: bool = False) -> pd.DataFrame:
    """Each person alternates the two conditions (which first, by turns), with an intercept of
    their own and noise; two practice trials first, at 0 % (to be left out). Learning is
    exponential at RATE, or (``linear``) 2 points a trial, as the mixed model assumes."""
    rng = np.random.default_rng(seed)
    rows = []
    for p in range(people):
        own = rng.normal(0, spread)
        for t in range(1, trials + 1):
            cond = ("low", "high")[(t + p) % 2]
            learnt = 40 + 2 * t if linear else 80 - 40 * math.exp(-RATE * (t - 1))
            y = learnt + own + (effect if cond == "high" else 0)
            rows.append({"participant": f"P{p:02d}", "condition": cond, "trial_index": t,
                         "practice": False, "success_percent": y + rng.normal(0, noise),
                         "tlx_mental": 50 + (10 if cond == "high" else 0),
                         "tlx_effort": 40.0})
        rows += [{"participant": f"P{p:02d}", "condition": "low", "trial_index": 0,
                  "practice": True, "success_percent": 0.0}] * 2
    return pd.DataFrame(rows)


def test_the_known_effect_and_learning_rate_lie_in_their_intervals():
    df = analysis.prepared(cohort(1))
    assert (df["trial_index"] >= 1).all()  # the practice trials left out
    fit = analysis.mixed_model(df)
    assert fit.converged and fit.groups == 12 and fit.observations == 240
    term = next(r for r in fit.rows if r["term"] == "C(condition)[T.low]")
    # "high" is the reference (alphabetical): low lies EFFECT below it
    assert term["ci95_low"] < -EFFECT < term["ci95_high"]
    assert term["p"] < 1e-6
    assert math.sqrt(fit.group_variance) == pytest.approx(6.0, rel=0.5)
    pooled, people = analysis.learning_curves(df)
    exp = pooled.fits["exponential"]
    r, se = exp.params["r"], exp.se["r"]
    assert r - 1.96 * se < RATE < r + 1.96 * se and se < 0.1
    assert pooled.best == "exponential"  # the data are exponential; AIC says so
    assert len(people) == 12 and all("exponential" in c.fits for c in people)


def test_condition_summaries_take_people_not_trials_as_the_unit():
    df = analysis.prepared(cohort(2))
    rows = {r["condition"]: r for r in analysis.conditions(df)}
    assert rows["high"]["trials"] == 120 and rows["high"]["participants"] == 12
    assert rows["high"]["mean"] - rows["low"]["mean"] == pytest.approx(EFFECT, abs=3)
    for r in rows.values():
        assert r["ci95_low"] < r["mean"] < r["ci95_high"]
        # a CI over 12 people's means, wider than one over 120 trials would be
        assert r["ci95_high"] - r["ci95_low"] > 2 * 1.96 * r["sd"] / math.sqrt(120)
    tlx = {r["condition"]: r for r in analysis.tlx(df)}
    assert tlx["high"]["tlx_mental"] == 60 and tlx["low"]["tlx_effort"] == 40


def test_a_null_effect_is_significant_about_five_percent_of_the_time():
    """Where the model's assumptions hold (linear learning): its size is nominal. With curved
    learning the linear trial term leaves the misfit in the residual, and the test is
    conservative (fewer false positives than 5 %), which the README says."""
    def hits(linear: bool) -> int:
        return sum(analysis.effect_p_value(
            analysis.prepared(cohort(100 + k, effect=0.0, people=8, trials=10, linear=linear)),
            "high", "low") < 0.05 for k in range(120))

    nominal = hits(linear=True)
    assert 1 <= nominal <= 14, nominal  # binomial(120, 0.05): 6 expected, SD 2.4
    assert hits(linear=False) <= nominal + 2


def test_novices_against_an_expert():
    df = analysis.prepared(cohort(3))
    expert = analysis.prepared(pd.DataFrame({
        "participant": "E", "condition": ["low", "high"] * 3, "trial_index": range(1, 7),
        "success_percent": [90.0, 95.0] * 3}))
    rows = {r["condition"]: r for r in analysis.against_expert(df, expert)}
    assert rows["low"]["expert_mean"] == 90 and rows["high"]["expert_trials"] == 3
    assert rows["low"]["difference"] < 0 and rows["low"]["p"] < 0.01


def test_a_table_without_the_needed_columns_is_one_line():
    with pytest.raises(ParameterError, match="lack the columns trial_index"):
        analysis.prepared(pd.DataFrame({"participant": ["a"], "condition": ["x"],
                                        "success_percent": [1.0]}))
    only_practice = cohort(4)
    only_practice["practice"] = True
    with pytest.raises(ParameterError, match="no trials to analyse"):
        analysis.prepared(only_practice)
