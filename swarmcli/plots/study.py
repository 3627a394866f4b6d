"""The figures of a study's analysis (``swarm study analyse --plots DIR``): learning curves with
their fits, success per condition with 95 % CIs, and NASA-TLX per condition."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from swarmcli.plots import pyplot, save_figure


def plot_learning(path: Path, pooled, people, title: str = "") -> None:
    """Each participant's success (adjusted for condition) against trial index (thin), the
    pooled means per trial index (points) and the pooled fits of both models (the better by
    AIC drawn solid; a fit the data do not pin down is left out)."""
    plt = pyplot()
    fig, ax = plt.subplots(figsize=(7.2, 4.4), constrained_layout=True)
    for c in people:
        order = np.argsort(c.t)
        ax.plot(c.t[order], c.y[order], color="0.75", lw=0.8, zorder=1)
    ts = np.unique(pooled.t)
    means = [pooled.y[pooled.t == t].mean() for t in ts]
    ax.plot(ts, means, "o", color="k", ms=4, label="mean over participants", zorder=3)
    grid = np.linspace(ts.min(), ts.max(), 200)
    for name, fit in pooled.fits.items():  # each fit is the curve it found (analysis.CurveFit)
        if not fit.identified:
            continue
        best = name == pooled.best
        ax.plot(grid, fit(grid), lw=2 if best else 1.2, ls="-" if best else "--", zorder=2,
                label=f"{name}: {fit.formula} (AIC {fit.aic:.1f}{', better' if best else ''})")
    ax.set_xlabel("trial (in each participant's sequence)")
    ax.set_ylabel("success, adjusted for condition (%)")
    ax.set_title(title or f"learning curves of {len(people)} participants")
    ax.legend(fontsize=8, loc="lower right")
    save_figure(fig, path)


def plot_conditions(path: Path, rows: list[dict]) -> None:
    """Mean success per condition with the 95 % CI over participants."""
    plt = pyplot()
    fig, ax = plt.subplots(figsize=(max(4.0, 1.2 * len(rows) + 2), 4.0),
                           constrained_layout=True)
    x = np.arange(len(rows))
    means = np.array([r["mean"] for r in rows])
    lo = means - np.array([r["ci95_low"] for r in rows])
    hi = np.array([r["ci95_high"] for r in rows]) - means
    ax.bar(x, means, color="0.8", edgecolor="k")
    ax.errorbar(x, means, yerr=np.nan_to_num(np.vstack([lo, hi])), fmt="none", ecolor="k",
                capsize=4)
    ax.set_xticks(x, [r["condition"] for r in rows], rotation=20, ha="right")
    ax.set_ylabel("success (%): mean, 95 % CI over participants")
    save_figure(fig, path)


def plot_tlx(path: Path, rows: list[dict]) -> None:
    """NASA-TLX subscales per condition, grouped bars."""
    plt = pyplot()
    columns = [c for c in rows[0] if c.startswith("tlx_")]
    fig, ax = plt.subplots(figsize=(7.2, 4.0), constrained_layout=True)
    width = 0.8 / max(len(rows), 1)
    x = np.arange(len(columns))
    for i, r in enumerate(rows):
        ax.bar(x + i * width, [r[c] for c in columns], width, label=r["condition"])
    ax.set_xticks(x + width * (len(rows) - 1) / 2, [c[4:] for c in columns], rotation=20)
    ax.set_ylabel("NASA-TLX (0-100)")
    ax.legend(fontsize=8)
    save_figure(fig, path)
