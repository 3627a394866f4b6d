"""Report figures: the plotted numbers, read back from the matplotlib artists, equal values
computed independently with numpy from the CSV or the HDF5 datasets; labels and units."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
import shapely

from swarmcli.core.network.vessels import parse_network
from swarmcli.plots.report import draw
from swarmcli.report import make_report
from swarmcli.report.paper import paper_points
from tests.report.conftest import HAND_FLOWS, HAND_STARTS, h5_arrays, h5_summary, read_csv


@pytest.fixture(autouse=True)
def _close_figures():
    yield
    import matplotlib.pyplot as plt

    plt.close("all")


def errorbars(ax) -> dict:
    """label -> (x, y, lower, upper) of every errorbar container of the axes."""
    out = {}
    for c in ax.containers:
        if type(c).__name__ != "ErrorbarContainer":
            continue
        data, _, bars = c.lines
        x, y = np.asarray(data.get_xdata(), float), np.asarray(data.get_ydata(), float)
        # one segment (x, lo), (x, hi) per point; empty where the error is NaN (no bar)
        segs = [np.asarray(s) for s in bars[0].get_segments()]
        lo = np.array([s[0, 1] if len(s) else np.nan for s in segs])
        hi = np.array([s[1, 1] if len(s) else np.nan for s in segs])
        out[c.get_label()] = (x, y, lo, hi)
    return out


def expected_success(csv_rows, x="flow", group="start") -> dict:
    """group -> (xs, mean, sample SD) computed from summary.csv with numpy alone."""
    out = {}
    for g in dict.fromkeys(r[group] for r in csv_rows):
        xs = sorted({float(r[x]) for r in csv_rows if r[group] == g})
        ys = [np.array([float(r["success_percent"]) for r in csv_rows
                        if r[group] == g and float(r[x]) == v]) for v in xs]
        out[g] = (np.array(xs), np.array([y.mean() for y in ys]),
                  np.array([y.std(ddof=1) for y in ys]))
    return out


def test_success_curve_means_and_error_bars_are_the_trials(hand_sweep):
    fig = draw(make_report([hand_sweep]))
    ax = fig.axes[0]
    assert ax.get_xlabel() == "inlet flow speed (m/s)"
    assert ax.get_ylabel() == "success rate (%)"
    assert [t.get_text() for t in ax.get_legend().get_texts()] == list(HAND_STARTS)
    assert ax.get_legend().get_title().get_text() == "start"
    got = errorbars(ax)
    want = expected_success(read_csv(hand_sweep / "summary.csv"))
    assert set(got) == set(want) == set(HAND_STARTS)
    for g, (xs, mean, sd) in want.items():
        x, y, lo, hi = got[g]
        np.testing.assert_allclose(x, HAND_FLOWS)
        np.testing.assert_allclose(x, xs)
        np.testing.assert_allclose(y, mean)
        np.testing.assert_allclose(lo, mean - sd)
        np.testing.assert_allclose(hi, mean + sd)


def test_success_of_a_real_sweep_with_x_and_group_swapped(real_sweep):
    fig = draw(make_report([real_sweep], x="gradient-limit", group="flow"))
    ax = fig.axes[0]
    assert ax.get_xlabel() == "gradient limit (mT/m)"
    want = expected_success(read_csv(real_sweep / "summary.csv"), "gradient-limit", "flow")
    got = errorbars(ax)
    assert set(got) == {"0.004", "0.008"} == {f"{float(k):g}" for k in want}
    for g, (xs, mean, sd) in want.items():
        x, y, lo, hi = got[f"{float(g):g}"]
        np.testing.assert_allclose(x, xs)
        np.testing.assert_allclose(y, mean)
        np.testing.assert_allclose(hi - lo, 2 * sd)


def test_the_paper_overlay_has_the_papers_points(hand_sweep):
    fig = draw(make_report([hand_sweep], paper="fig7"))
    got = errorbars(fig.axes[0])
    for start in ("clump", "split"):
        points = [p for p in paper_points("fig7") if p.start == start]
        x, y, lo, hi = got[f"paper ({start})"]
        np.testing.assert_allclose(x, [p.flow_m_per_s for p in points])
        np.testing.assert_allclose(y, [p.success_percent for p in points])
        sd = np.array([np.nan if p.sd_percent is None else p.sd_percent for p in points])
        np.testing.assert_allclose(hi - y, sd)
        np.testing.assert_allclose(y - lo, sd)
    assert len(got["paper (clump)"][0]) == 4 and len(got["paper (split)"][0]) == 1


def test_the_fig8_overlay_needs_the_gradient_limit(real_sweep):
    fig = draw(make_report([real_sweep], paper="fig8"))
    ax = fig.axes[0]
    assert ax.get_xlabel() == "gradient limit (mT/m)"
    x, y, lo, hi = errorbars(ax)["paper (clump)"]
    assert x.tolist() == [1000, 900, 800, 700, 600, 100]
    assert y.tolist() == [100.0, 100.0, 100.0, 99.2, 97.7, 30.8]
    assert hi[-1] - y[-1] == pytest.approx(0.7)


def test_outlet_shares_are_stacked_means_per_point(hand_sweep):
    fig = draw(make_report([hand_sweep], kind="outlets"))
    ax = fig.axes[0]
    rows = read_csv(hand_sweep / "summary.csv")
    names = {"o1": "outlet_o1", "o4": "outlet_o4", "inlet": "inlet",
             "in network": "in_network"}
    cats = [f"{s}, {f:g}" for s in HAND_STARTS for f in HAND_FLOWS]
    assert [t.get_text() for t in ax.get_xticklabels()] == cats
    assert ax.get_ylabel() == "share of chains (%)"
    total = np.zeros(len(cats))
    for container, name in zip(ax.containers, names, strict=True):
        heights = np.array([p.get_height() for p in container.patches])
        bottoms = np.array([p.get_y() for p in container.patches])
        want = [np.mean([100 * int(r[names[name]]) / 50 for r in rows
                         if r["start"] == s and float(r["flow"]) == f])
                for s in HAND_STARTS for f in HAND_FLOWS]
        np.testing.assert_allclose(heights, want)
        np.testing.assert_allclose(bottoms, total)
        total += heights
    np.testing.assert_allclose(total, 100.0)


def test_density_is_the_histogram_of_active_chains_over_the_outline(cohort):
    report = make_report(cohort[:2], kind="density")
    fig = draw(report)
    ax = fig.axes[0]
    assert (ax.get_xlabel(), ax.get_ylabel()) == ("x (mm)", "y (mm)")
    mesh = ax.collections[0]
    shown = np.ma.getdata(mesh.get_array()).reshape(mesh.get_array().shape)
    mask = np.ma.getmaskarray(mesh.get_array())
    panel = report.panels[0]
    ex, ey = panel.data["edges_x_mm"], panel.data["edges_y_mm"]
    assert np.allclose(np.diff(ex), 0.1) and np.allclose(np.diff(ey), 0.1)
    pts = []
    for path in cohort[:2]:
        a = h5_arrays(path)
        pts.append(a["positions"][a["status"] == 0] * 1e3)
    pts = np.concatenate(pts)
    counts, _, _ = np.histogram2d(pts[:, 1], pts[:, 0], bins=(ey, ex))
    net = parse_network(h5_arrays(cohort[0])["network"])
    cx, cy = np.meshgrid((ex[:-1] + ex[1:]) / 2e3, (ey[:-1] + ey[1:]) / 2e3)
    h = 0.05e-3
    inside = shapely.intersects(net.polygon, shapely.box(cx - h, cy - h, cx + h, cy + h))
    assert (mask == ~inside).all()
    np.testing.assert_allclose(shown[inside], (counts * 100 / counts.sum())[inside])
    assert shown[inside].sum() == pytest.approx(100)  # every chain is in a bin shown
    # the outline: a closed ring through the polygon's vertices, in mm
    ring = np.asarray(net.polygon.exterior.coords) * 1e3
    np.testing.assert_allclose(ax.lines[0].get_xydata(), ring)


def test_input_over_time_is_the_recorded_gradient(cohort):
    fig = draw(make_report(cohort[:1], kind="input"))
    a = h5_arrays(cohort[0])
    assert [ax.get_ylabel() for ax in fig.axes] == ["gx (mT/m)", "gy (mT/m)", "|g| (mT/m)"]
    assert fig.axes[-1].get_xlabel() == "session time (s)"
    want = [a["gradient"][:, 0], a["gradient"][:, 1], np.hypot(*a["gradient"].T)]
    for ax, w in zip(fig.axes, want, strict=True):
        line = ax.lines[0]
        np.testing.assert_allclose(line.get_xdata(), a["time"])
        np.testing.assert_allclose(line.get_ydata(), w)


def test_time_to_goal_is_the_histogram_of_goal_exit_times(cohort):
    report = make_report(cohort, kind="time-to-goal")
    ax = draw(report).axes[0]
    times = []
    for path in cohort:
        a = h5_arrays(path)
        times += list(a["exits"]["time"][a["exits"]["outlet"] == 0] - a["time"][0])
    assert times, "the sessions should put some chains through the goal"
    stairs = ax.patches[0]
    values, edges = stairs.get_data().values, stairs.get_data().edges
    want, _ = np.histogram(times, bins=edges)
    np.testing.assert_array_equal(values, want)
    assert values.sum() == len(times) and edges[0] == 0 and edges[-1] >= max(times)
    assert ax.get_xlabel() == "exit time in trial (s)"
    stats = report.panels[0].extra["stats"]["all"]
    assert stats["n"] == len(times) and stats["mean_s"] == pytest.approx(np.mean(times))


def test_learning_curve_orders_each_participants_trials_by_label(cohort):
    report = make_report(cohort, by="participant")
    ax = draw(report).axes[0]
    assert (ax.get_xlabel(), ax.get_ylabel()) == ("trial number", "success rate (%)")
    curves = {}
    for who in ("P1", "P2"):
        mine = sorted((p for p in cohort if p.stem.startswith(who)),
                      key=lambda p: int(p.stem.split("-")[1]))
        curves[who] = [h5_summary(p)["success_percent"] for p in mine]
        line = next(ln for ln in ax.lines if ln.get_gid() == f"participant:{who}")
        assert line.get_xdata().tolist() == [1, 2, 3]
        np.testing.assert_allclose(line.get_ydata(), curves[who])
    x, y, lo, hi = errorbars(ax)["mean +- SD"]
    both = np.array([curves["P1"], curves["P2"]])
    np.testing.assert_allclose(y, both.mean(axis=0))
    np.testing.assert_allclose(hi - y, both.std(axis=0, ddof=1))
    assert x.tolist() == [1, 2, 3]


def test_the_overview_of_a_session_has_four_panels(cohort):
    report = make_report(cohort[:1])
    assert report.kind == "overview"
    assert [p.kind for p in report.panels] == ["density", "outlets", "input", "time-to-goal"]
    fig = draw(report)
    titles = [ax.get_title() for ax in fig.axes if ax.get_title()]
    assert titles[0] == "where the chains were (y)" and "time to goal (up)" in titles
    bars = [c for ax in fig.axes for c in ax.containers]
    s = h5_summary(cohort[0])
    heights = [c.patches[0].get_height() for c in bars]
    np.testing.assert_allclose(heights, [100 * s["outlets"]["up"] / 16,
                                         100 * s["outlets"]["down"] / 16,
                                         100 * s["inlet"] / 16, 100 * s["in_network"] / 16])
    json.dumps(report.panels[1].rows)  # the rows are plain data
    assert not math.isnan(sum(heights))
