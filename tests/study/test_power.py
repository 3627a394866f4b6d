"""The power of the mixed model by simulation (issue 32, item 6): a null effect is found as
often as alpha says, a real one as often as the within-person contrast's normal approximation
says, and more often with more people."""

from __future__ import annotations

import math

import pytest
from scipy import stats

from swarmcli.errors import ParameterError
from swarmcli.study import analysis, power
from tests.study.test_analysis import cohort


def pilot():
    """Six people, ten trials each, conditions alternating: a pilot with linear learning."""
    return analysis.prepared(cohort(5, effect=4.0, people=6, trials=10, linear=True))


def test_a_null_effect_is_significant_about_alpha_of_the_time():
    rows = power.power(pilot(), power.Effect("low", "high", 0.0), [8], repeats=160, seed=3)
    lo, hi = rows[0]["ci95_low"], rows[0]["ci95_high"]
    assert rows[0]["repeats"] == 160 and lo <= 0.05 <= hi + 0.02, rows  # nominal, within noise
    assert rows[0]["power"] < 0.12


def test_a_real_effect_is_found_as_the_normal_approximation_says_and_more_with_more_people():
    df = pilot()
    effect = power.Effect("low", "high", 2.0)
    rows = power.power(df, effect, [4, 12], repeats=120, seed=4)
    model = power.fitted(df, effect)
    # within-person contrast of 5 trials per condition per person: SE = sd sqrt(2 / (5 N))
    for r in rows:
        se = model.residual_sd * math.sqrt(2 / (5 * r["participants"]))
        expected = stats.norm.sf(1.96 - 2.0 / se) + stats.norm.cdf(-1.96 - 2.0 / se)
        assert r["ci95_low"] - 0.06 <= expected <= r["ci95_high"] + 0.06, (r, expected)
    assert rows[1]["power"] > rows[0]["power"]


@pytest.mark.parametrize("text,needle", [
    ("low versus high: 10", "allowed: 'CONDITION vs CONDITION: N pp'"),
    ("low vs medium: 10 pp", "condition 'medium' is not in the study"),
    ("low vs low: 10 pp", "two different conditions"),
    ("low vs high: 1000 pp", "at most 100 pp"),
])
def test_a_bad_effect_is_one_line(text, needle):
    with pytest.raises(ParameterError, match=None) as e:
        power.parse_effect(text, ["high", "low"])
    assert needle in str(e.value)


def test_cohort_sizes_and_repeats_are_checked():
    assert power.parse_sizes("16,8,8") == [8, 16]
    for bad in ("1", "x", "", "8,100000"):
        with pytest.raises(ParameterError, match="--participants"):
            power.parse_sizes(bad)
    with pytest.raises(ParameterError, match="--repeats 0"):
        power.power(pilot(), power.Effect("low", "high", 1.0), [4], repeats=0)
    assert power.wilson(0, 10)[0] == 0 and power.wilson(10, 10)[1] == pytest.approx(1)
