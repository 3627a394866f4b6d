"""Grouping and aggregation for reports, in numpy: mean, sample SD and count per group and x."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class Series:
    """One line of a figure: at each x, the mean, sample SD (NaN for n < 2) and n."""

    group: str
    x: np.ndarray
    mean: np.ndarray
    sd: np.ndarray
    n: np.ndarray


def mean_sd(values) -> tuple[float, float, int]:
    """Mean, sample standard deviation (ddof 1; NaN for fewer than 2 values) and count."""
    v = np.asarray(values, dtype=np.float64)
    n = int(v.size)
    if n == 0:
        return math.nan, math.nan, 0
    return float(v.mean()), float(v.std(ddof=1)) if n > 1 else math.nan, n


def grouped(x, y, groups) -> list[Series]:
    """Mean, SD and n of y at each distinct x, one Series per group (groups in order of
    first appearance, x ascending)."""
    x = np.asarray(x, dtype=np.float64)
    y = np.asarray(y, dtype=np.float64)
    labels = np.asarray([str(g) for g in groups], dtype=object)
    if not x.shape == y.shape == labels.shape:
        raise ValueError("x, y and groups must have one value per trial")
    order = list(dict.fromkeys(labels.tolist()))
    out = []
    for g in order:
        mine = labels == g
        xs = np.unique(x[mine])
        stats = [mean_sd(y[mine & (x == v)]) for v in xs]
        out.append(Series(g, xs, np.array([s[0] for s in stats]),
                          np.array([s[1] for s in stats]),
                          np.array([s[2] for s in stats], dtype=np.int64)))
    return out


def shares(counts, totals) -> np.ndarray:
    """Per row, each count as a percentage of its row's total (rows of trials, columns of
    outcomes); a total of 0 gives 0."""
    c = np.asarray(counts, dtype=np.float64)
    t = np.asarray(totals, dtype=np.float64).reshape(-1, 1)
    return np.divide(c * 100.0, t, out=np.zeros_like(c), where=t > 0)


def histogram(values, edges) -> np.ndarray:
    """Counts of values in the bins [edges[i], edges[i+1]) (the last bin closed)."""
    return np.histogram(np.asarray(values, dtype=np.float64), bins=np.asarray(edges))[0]


def bin_edges(values, bins: int = 20) -> np.ndarray:
    """bins equal bins from 0 to just above the largest value (1 s if there is none)."""
    v = np.asarray(values, dtype=np.float64)
    top = float(v.max()) if v.size else 1.0
    return np.linspace(0.0, top * (1 + 1e-9) if top > 0 else 1.0, bins + 1)


def density(xy, edges_x, edges_y, weights=None) -> np.ndarray:
    """2-D histogram (ny, nx) of points xy (P, 2), each counting its weight (default 1): rows
    are y bins, columns x bins."""
    xy = np.asarray(xy, dtype=np.float64).reshape(-1, 2)
    h, _, _ = np.histogram2d(xy[:, 1], xy[:, 0], bins=(edges_y, edges_x), weights=weights)
    return h
