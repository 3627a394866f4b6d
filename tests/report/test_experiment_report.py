"""swarm report of experiment logs: the track in mm, the distance from the start centroid with
its line fit, area and spread over time, --table of the numbers drawn; session-only options,
unknown kinds and mixed inputs refused in one line."""

from __future__ import annotations

import json

import numpy as np
import pytest

from swarmcli.cli.app import main
from swarmcli.plots.experiment import draw
from swarmcli.replay.experiment import read_experiment
from swarmcli.report.experiment import experiment_report
from tests.replay.experiment_logs import track_log


@pytest.fixture(scope="module")
def log(tmp_path_factory):
    return track_log(tmp_path_factory.mktemp("tracked"))


def _run(args, capsys):
    with pytest.raises(SystemExit) as done:
        main([str(a) for a in args])
    out = capsys.readouterr()
    return done.value.code, out.out, out.err


def test_the_figure_and_its_table_hold_the_track_the_fit_area_and_spread(log, tmp_path,
                                                                         capsys):
    fig, table = tmp_path / "exp.png", tmp_path / "exp.json"
    code, out, err = _run(["report", log, "-o", fig, "--table", "json"], capsys)
    assert code == 0, err
    assert "experiment overview (track, distance, area, spread) of 1 experiment log" in out
    assert fig.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and fig.stat().st_size > 20_000
    d = json.loads(table.read_text())
    panels = {p["kind"]: p for p in d["panels"]}
    assert list(panels) == ["track", "distance", "area", "spread"]
    exp = read_experiment(log, images=False)
    fr, s = exp.frames, exp.summary
    on = fr["detected"] == 1
    track = panels["track"]["rows"]
    assert len(track) == int(on.sum())
    np.testing.assert_allclose([[r["x_mm"], r["y_mm"]] for r in track], fr["centroid"][on])
    fit = panels["distance"]["fits"]["frames"]
    # the line drawn is the summary's fit (the same least squares, with its intercept)
    assert fit["fit_speed_mm_s"] == pytest.approx(s["fit_speed_mm_s"], rel=1e-9)
    assert fit["start_s"] == s["start_s"] and fit["end_s"] == s["end_s"]
    rows = panels["distance"]["rows"]
    start = [r for r in rows if r["time_s"] == s["start_s"]][0]
    assert start["distance_mm"] == 0.0
    end = [r for r in rows if r["time_s"] == s["end_s"]][0]
    assert end["distance_mm"] == pytest.approx(s["distance_mm"], rel=1e-12)
    assert all(r["fit_mm"] is None for r in rows if r["time_s"] < s["start_s"])
    np.testing.assert_allclose([r["area_mm2"] for r in panels["area"]["rows"]], fr["area"][on])
    np.testing.assert_allclose([r["spread_major_mm"] for r in panels["spread"]["rows"]],
                               fr["spread"][on, 0])


def test_the_drawn_lines_are_the_logs_numbers(log):
    report = experiment_report([log])
    fig = draw(report)
    lines = {line.get_gid(): line for ax in fig.axes for line in ax.get_lines()
             if line.get_gid()}
    fr = read_experiment(log, images=False).frames
    on = fr["detected"] == 1
    np.testing.assert_allclose(lines["track:frames"].get_xdata(), fr["centroid"][on, 0])
    np.testing.assert_allclose(lines["track:frames"].get_ydata(), fr["centroid"][on, 1])
    fit = report.panels[1].data["series"][0]
    t = lines["fit:frames"].get_xdata()
    np.testing.assert_allclose(lines["fit:frames"].get_ydata(),
                               fit["slope"] * t + fit["intercept"])
    np.testing.assert_allclose(lines["minor:frames"].get_ydata(), fr["spread"][on, 1])
    assert {"area:frames", "major:frames", "distance:frames"} <= set(lines)


def test_one_panel_and_a_csv_table(log, tmp_path, capsys):
    fig = tmp_path / "d.svg"
    code, out, _ = _run(["report", log, "-o", fig, "--kind", "distance", "--table", "csv"],
                        capsys)
    assert code == 0 and "experiment distance (distance)" in out
    head, *rows = (tmp_path / "d.csv").read_text().splitlines()
    assert head == "panel,source,time_s,distance_mm,fit_mm" and len(rows) == 30
    assert fig.read_text().lstrip().startswith("<?xml")


@pytest.mark.parametrize(("extra", "match"), [
    (["--x", "flow"], "--x: for sweeps and session logs"),
    (["--paper", "fig7"], "--paper: for sweeps and session logs"),
    (["--kind", "density"], "--kind 'density' is not a figure of experiment logs"),
])
def test_what_only_sessions_have_is_refused_in_one_line(log, tmp_path, capsys, extra, match):
    fig = tmp_path / "f.png"
    code, out, err = _run(["report", log, "-o", fig, *extra], capsys)
    assert code == 2 and err.count("\n") == 1 and match in err, err
    assert not fig.exists() and not list(tmp_path.iterdir())


def test_experiment_logs_and_sweeps_do_not_mix(log, hand_sweep, tmp_path, capsys):
    code, _, err = _run(["report", hand_sweep, log, "-o", tmp_path / "f.png"], capsys)
    assert code == 2 and "cannot mix sweep folders" in err and "and experiment logs" in err
