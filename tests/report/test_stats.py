"""Aggregation for reports: mean, sample SD and n per group and x; shares; histograms."""

from __future__ import annotations

import math
import statistics

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from swarmcli.report import stats


def test_mean_sd_is_the_sample_standard_deviation():
    values = [10.0, 40.0, 35.0, 90.0]
    mean, sd, n = stats.mean_sd(values)
    assert (mean, n) == (pytest.approx(43.75), 4)
    assert sd == pytest.approx(statistics.stdev(values))
    assert math.isnan(stats.mean_sd([5.0])[1]) and stats.mean_sd([5.0])[0] == 5.0
    assert stats.mean_sd([])[2] == 0 and math.isnan(stats.mean_sd([])[0])


def test_grouped_splits_by_group_and_x_in_order():
    x = [0.02, 0.01, 0.01, 0.02, 0.01, 0.01]
    y = [50.0, 10.0, 20.0, 70.0, 90.0, 100.0]
    g = ["clump", "clump", "clump", "clump", "split", "split"]
    clump, split = stats.grouped(x, y, g)
    assert clump.group == "clump" and split.group == "split"
    np.testing.assert_allclose(clump.x, [0.01, 0.02])
    np.testing.assert_allclose(clump.mean, [15.0, 60.0])
    np.testing.assert_allclose(clump.sd, [statistics.stdev([10, 20]),
                                          statistics.stdev([50, 70])])
    assert clump.n.tolist() == [2, 2]
    assert split.x.tolist() == [0.01] and split.mean.tolist() == [95.0]
    with pytest.raises(ValueError):
        stats.grouped([1.0], [1.0, 2.0], ["a"])


@settings(max_examples=60, deadline=None)
@given(st.lists(st.tuples(st.sampled_from([1.0, 2.0, 3.0]),
                          st.floats(0, 100, allow_nan=False),
                          st.sampled_from("abc")), min_size=1, max_size=40))
def test_grouped_keeps_every_trial_and_means_lie_in_range(data):
    x, y, g = (list(v) for v in zip(*data, strict=True))
    series = stats.grouped(x, y, g)
    assert sum(int(s.n.sum()) for s in series) == len(data)
    for s in series:
        for xv, m, n in zip(s.x, s.mean, s.n, strict=True):
            mine = [b for a, b, c in data if a == xv and c == s.group]
            assert n == len(mine)
            assert min(mine) - 1e-9 <= m <= max(mine) + 1e-9


def test_shares_are_percent_of_each_row():
    got = stats.shares([[1, 3, 0], [0, 0, 0]], [4, 0])
    np.testing.assert_allclose(got, [[25.0, 75.0, 0.0], [0.0, 0.0, 0.0]])


def test_histograms_count_every_value_and_rows_are_y():
    edges = stats.bin_edges([0.5, 1.0, 2.0], bins=4)
    assert edges[0] == 0.0 and edges[-1] >= 2.0 and len(edges) == 5
    assert stats.histogram([0.5, 1.0, 2.0], edges).sum() == 3
    h = stats.density([[0.5, 2.5], [0.5, 2.6], [1.5, 0.5]], [0, 1, 2], [0, 1, 2, 3])
    assert h.shape == (3, 2)  # (y bins, x bins)
    assert h[2, 0] == 2 and h[0, 1] == 1 and h.sum() == 3
