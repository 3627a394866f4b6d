"""The analysis of a study's trials: conditions, learning, people (issue 32, item 4).

Works on one table of trials (a ``pandas.DataFrame``, one row per trial, as ``swarm study
export`` writes it) with at least the columns ``participant``, ``condition``, ``trial_index``
(the trial's place in that person's sequence, from 1) and ``success_percent``; ``practice``
(practice trials are left out unless asked) and ``tlx_*`` columns (NASA-TLX subscales) are used
where present.

- **Conditions**: per condition the mean and SD of success over trials, and the 95 % confidence
  interval of the mean over participants (each person's mean in the condition is one
  observation: trials of one person are not independent), by Student's t.
- **Learning curves**: success (adjusted for condition: less its condition's mean, plus the
  mean of all) against trial index, per participant and pooled, fitted by an
  exponential ``y = a - b exp(-r (t - 1))`` and a power law ``y = a - b t^(-c)`` (least squares,
  scipy ``curve_fit``), compared by AIC (``n ln(RSS / n) + 2 k``, k = 3 each): the lower wins.
- **Condition effects**: a linear mixed model (statsmodels ``MixedLM``, maximum likelihood),
  ``success_percent ~ C(condition) + trial_index`` with a random intercept per participant, so
  that a condition's effect is told apart from who did it and from learning (design.md 10).
- **An expert**: the novices' participant means per condition against an expert's mean, by a
  one-sample t-test.

statsmodels and pandas are the optional extra ``swarmcli[study]``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from swarmcli.errors import ParameterError

REQUIRED = ("participant", "condition", "trial_index", "success_percent")
INSTALL_HINT = "pip install 'swarmcli[study]'"


def require_libraries() -> None:
    """Raise one line naming the extra if pandas or statsmodels is missing."""
    import importlib.util

    missing = [m for m in ("pandas", "statsmodels") if importlib.util.find_spec(m) is None]
    if missing:
        raise ParameterError(f"the analysis needs {', '.join(missing)}, not installed; allowed: "
                            f"{INSTALL_HINT}")


def prepared(trials, include_practice: bool = False):
    """The trials to analyse: the required columns checked, practice left out unless asked,
    success and trial index as numbers."""
    import pandas as pd

    missing = [c for c in REQUIRED if c not in trials.columns]
    if missing:
        raise ParameterError(f"the trials lack the columns {', '.join(missing)}; allowed: a "
                            f"table with {', '.join(REQUIRED)} (swarm study export)")
    df = trials.copy()
    if "practice" in df.columns and not include_practice:
        flag = df["practice"].astype(str).str.lower().isin(("1", "true", "yes"))
        df = df[~flag]
    df["success_percent"] = pd.to_numeric(df["success_percent"], errors="coerce")
    df["trial_index"] = pd.to_numeric(df["trial_index"], errors="coerce")
    df = df.dropna(subset=["success_percent", "trial_index"])
    if df.empty:
        raise ParameterError("no trials to analyse (practice trials are left out: "
                            "--include-practice counts them)")
    df["participant"] = df["participant"].astype(str)
    df["condition"] = df["condition"].astype(str)
    return df


def _t_ci(values: np.ndarray, level: float = 0.95) -> tuple[float, float]:
    from scipy import stats

    n = len(values)
    if n < 2:
        return (math.nan, math.nan)
    mean, se = float(np.mean(values)), float(np.std(values, ddof=1) / math.sqrt(n))
    half = float(stats.t.ppf(0.5 + level / 2, n - 1)) * se
    return (mean - half, mean + half)


def conditions(df) -> list[dict[str, Any]]:
    """Per condition: trials, participants, mean and SD of success over trials, and the 95 %
    CI of the mean over participants' means."""
    out = []
    for name, part in df.groupby("condition", sort=True):
        per_person = part.groupby("participant")["success_percent"].mean().to_numpy()
        lo, hi = _t_ci(per_person)
        s = part["success_percent"].to_numpy(dtype=float)
        out.append({"condition": str(name), "trials": int(len(s)),
                    "participants": int(len(per_person)), "mean": float(s.mean()),
                    "sd": float(s.std(ddof=1)) if len(s) > 1 else math.nan,
                    "ci95_low": lo, "ci95_high": hi})
    return out


def _exponential(t, a, b, r):
    return a - b * np.exp(-r * (t - 1.0))


def _power(t, a, b, c):
    return a - b * np.power(t, -c)


MODELS = {"exponential": (_exponential, "a - b exp(-r (t - 1))", ("a", "b", "r")),
          "power": (_power, "a - b t^(-c)", ("a", "b", "c"))}


@dataclass
class CurveFit:
    model: str
    params: dict[str, float]
    se: dict[str, float]
    rss: float
    aic: float
    n: int

    span: float = 100.0  # the data's scale: the largest |success| and its range, summed

    @property
    def identified(self) -> bool:
        """Whether the data pin the curve down: every parameter's SE finite and within 100
        times its size, the asymptote a within ten times the data's scale, and a bend (r or
        c) above 1e-3 per trial. Flat or falling data leave the bend free: the fit then runs
        off to a near-straight line with an asymptote far out of the data."""
        bend = self.params["r" if self.model == "exponential" else "c"]
        return (all(math.isfinite(se) and se <= 100 * max(abs(self.params[k]), 1.0)
                    for k, se in self.se.items())
                and abs(self.params["a"]) <= 10 * self.span and bend > 1e-3)

    @property
    def formula(self) -> str:
        return MODELS[self.model][1]

    def __call__(self, t: np.ndarray) -> np.ndarray:
        """The fitted curve at trial indices ``t``."""
        return MODELS[self.model][0](np.asarray(t, dtype=float), *self.params.values())


@dataclass
class LearningCurve:
    """The fits of one person's (or the pooled) success against trial index."""

    who: str
    t: np.ndarray
    y: np.ndarray
    fits: dict[str, CurveFit] = field(default_factory=dict)

    @property
    def best(self) -> str | None:
        done = {k: f for k, f in self.fits.items() if math.isfinite(f.aic) and f.identified}
        return min(done, key=lambda k: done[k].aic) if done else None


def fit_curve(t: np.ndarray, y: np.ndarray, model: str) -> CurveFit | None:
    """One model fitted by least squares, or None where it does not converge (or there are
    fewer than 4 points: 3 parameters and a residual)."""
    from scipy.optimize import curve_fit

    f, _, names = MODELS[model]
    if len(t) < 4:
        return None
    span = float(np.ptp(y)) or 1.0
    start = (float(np.max(y)), span, 0.3 if model == "exponential" else 0.5)
    try:
        popt, pcov = curve_fit(f, t, y, p0=start, maxfev=20_000,
                               bounds=([-np.inf, -np.inf, 0.0], [np.inf, np.inf, 20.0]))
    except (RuntimeError, ValueError):
        return None
    resid = y - f(t, *popt)
    rss = float(resid @ resid)
    n = len(t)
    aic = n * math.log(max(rss, 1e-300) / n) + 2 * len(popt)
    se = np.sqrt(np.clip(np.diag(pcov), 0, None)) if np.isfinite(pcov).all() else \
        np.full(len(popt), math.nan)
    return CurveFit(model, dict(zip(names, map(float, popt), strict=True)),
                    dict(zip(names, map(float, se), strict=True)), rss, aic, n,
                    float(np.max(np.abs(y)) + np.ptp(y)) or 1.0)


def learning_curves(df) -> tuple[LearningCurve, list[LearningCurve]]:
    """The pooled curve (every trial of everyone) and one per participant, of success
    adjusted for condition: each trial's success less its condition's mean, plus the mean of
    all trials, so that an order of conditions does not pass for learning."""
    offset = df.groupby("condition")["success_percent"].transform("mean") \
        - df["success_percent"].mean()
    df = df.assign(adjusted=df["success_percent"] - offset)

    def curve(who: str, part) -> LearningCurve:
        t = part["trial_index"].to_numpy(dtype=float)
        y = part["adjusted"].to_numpy(dtype=float)
        c = LearningCurve(who, t, y)
        for m in MODELS:
            fit = fit_curve(t, y, m)
            if fit is not None:
                c.fits[m] = fit
        return c

    pooled = curve("pooled", df)
    people = [curve(str(p), part) for p, part in df.groupby("participant", sort=True)]
    return pooled, people


@dataclass
class MixedModel:
    formula: str
    rows: list[dict[str, Any]]
    groups: int
    observations: int
    group_variance: float
    residual_variance: float
    converged: bool


def mixed_model(df) -> MixedModel:
    """success_percent ~ C(condition) + trial_index, a random intercept per participant
    (statsmodels MixedLM, maximum likelihood)."""
    import warnings

    import statsmodels.formula.api as smf

    if df["participant"].nunique() < 2:
        raise ParameterError("the mixed model needs two participants or more")
    spread = float(df["success_percent"].std())
    if not spread > 1e-9:
        raise ParameterError(f"the success does not vary (every trial "
                             f"{float(df['success_percent'].iloc[0]):g} %): no model to fit; "
                             "longer or harder trials tell conditions apart")
    formula = ("success_percent ~ C(condition) + trial_index"
               if df["condition"].nunique() > 1 else "success_percent ~ trial_index")
    model = smf.mixedlm(formula, df, groups=df["participant"])
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # a singular fit's chatter: NaN standard errors,
        fit = model.fit(reml=False)      # and `converged`, are what the table reports
        ci = fit.conf_int()
        rows = [{"term": str(name), "estimate": float(fit.fe_params[name]),
                 "se": float(fit.bse_fe[name]), "z": float(fit.tvalues[name]),
                 "p": float(fit.pvalues[name]), "ci95_low": float(ci.loc[name, 0]),
                 "ci95_high": float(ci.loc[name, 1])} for name in fit.fe_params.index]
        return MixedModel(formula, rows, int(df["participant"].nunique()), int(len(df)),
                          float(fit.cov_re.iloc[0, 0]), float(fit.scale),
                          bool(fit.converged))


def against_expert(df, expert) -> list[dict[str, Any]]:
    """Per condition the expert's mean success against the novices' participant means
    (a one-sample t-test of the novices' means against the expert's)."""
    from scipy import stats

    out = []
    for name, part in df.groupby("condition", sort=True):
        mine = expert[expert["condition"] == name]["success_percent"]
        if mine.empty:
            continue
        target = float(mine.mean())
        means = part.groupby("participant")["success_percent"].mean().to_numpy(dtype=float)
        test = stats.ttest_1samp(means, target) if len(means) > 1 else None
        out.append({"condition": str(name), "expert_mean": target,
                    "expert_trials": int(len(mine)), "novice_mean": float(means.mean()),
                    "novices": int(len(means)), "difference": float(means.mean()) - target,
                    "t": float(test.statistic) if test is not None else math.nan,
                    "p": float(test.pvalue) if test is not None else math.nan})
    return out


def tlx(df) -> list[dict[str, Any]]:
    """Per condition the mean of each NASA-TLX column present (``tlx_*``)."""
    import pandas as pd

    columns = [c for c in df.columns if str(c).startswith("tlx_")]
    if not columns:
        return []
    out = []
    for name, part in df.groupby("condition", sort=True):
        row: dict[str, Any] = {"condition": str(name)}
        for c in columns:
            values = pd.to_numeric(part[c], errors="coerce").dropna()
            row[c] = float(values.mean()) if len(values) else math.nan
        out.append(row)
    return out


def effect_p_value(df, condition: str, baseline: str) -> float:
    """The mixed model's p-value of ``condition`` against ``baseline`` (the model's reference
    level is set to ``baseline``)."""
    import pandas as pd

    levels = [baseline, *sorted(set(df["condition"]) - {baseline})]
    if condition not in levels:
        raise ParameterError(f"condition {condition!r} is not in the trials; allowed: "
                             f"{', '.join(levels)}")
    ordered = df.assign(condition=pd.Categorical(df["condition"], categories=levels))
    fit = mixed_model(ordered)
    term = next((r for r in fit.rows if r["term"].endswith(f"[T.{condition}]")), None)
    if term is None:
        raise ParameterError(f"the model has no term for {condition!r}")
    return float(term["p"]) if math.isfinite(term["p"]) else 1.0  # a singular fit finds nothing
