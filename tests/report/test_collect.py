"""Reading sweep folders and session logs into one table of trials."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from swarmcli.errors import ParameterError
from swarmcli.report.collect import LOG, SWEEP, collect, input_kind
from tests.report.conftest import (
    HAND_CHAINS,
    HAND_FLOWS,
    HAND_STARTS,
    HAND_TRIALS,
    h5_arrays,
    h5_summary,
    read_csv,
)

GOLDEN = Path(__file__).parents[1] / "data" / "golden-v1.h5"


def test_a_real_sweep_gives_one_row_per_csv_line(real_sweep):
    lines = read_csv(real_sweep / "summary.csv")
    table = collect([real_sweep])
    assert table.kind == SWEEP and len(table.rows) == len(lines) == 12
    assert table.axes == ["flow", "gradient-limit"]
    assert table.parameters()[:2] == ["flow", "gradient-limit"]
    assert table.varied() == {"flow", "gradient-limit"}
    for row, line in zip(table.rows, lines, strict=True):
        assert row.point == int(line["point"]) and row.trial == int(line["trial"])
        assert row.seed == int(line["seed"])
        assert row.settings["flow"] == float(line["flow"])
        assert row.settings["gradient-limit"] == float(line["gradient-limit"])
        assert row.settings["network"] == "y" and row.settings["controller"] == "greedy"
        assert row.success_percent == float(line["success_percent"])
        assert row.outlets == {"up": int(line["outlet_up"]), "down": int(line["outlet_down"])}
        assert row.chains == 16 and row.goal == line["goal"] == "up"
        assert row.log == real_sweep / line["log"] and row.goal_exit_s is None


def test_exit_times_of_sweep_trials_come_from_their_logs(real_sweep):
    table = collect([real_sweep], exit_times=True)
    for row in table.rows:
        a = h5_arrays(row.log)
        j = a["outlets"].index(a["goal"])
        want = np.sort(a["exits"]["time"][a["exits"]["outlet"] == j]) - a["time"][0]
        np.testing.assert_allclose(row.goal_exit_s, want)
        assert len(row.goal_exit_s) == row.outlets["up"]
        if want.size:
            assert row.time_to_goal_s == pytest.approx(want.mean())


def test_a_hand_written_sweep_keeps_text_and_number_axes(hand_sweep):
    table = collect([hand_sweep])
    assert len(table.rows) == len(HAND_STARTS) * len(HAND_FLOWS) * HAND_TRIALS
    assert {r.settings["start"] for r in table.rows} == set(HAND_STARTS)
    assert {r.settings["flow"] for r in table.rows} == set(HAND_FLOWS)
    assert table.numeric("flow") and not table.numeric("start")
    assert table.parameters()[:2] == ["start", "flow"]
    assert all(r.chains == HAND_CHAINS and r.log is None for r in table.rows)
    assert table.outlets() == ["o1", "o4"]


def test_session_logs_give_one_row_per_trial_with_labels(cohort):
    table = collect(cohort)
    assert table.kind == LOG and len(table.rows) == len(cohort)
    for row, path in zip(table.rows, cohort, strict=True):
        s = h5_summary(path)
        assert row.success_percent == s["success_percent"] and row.outlets == s["outlets"]
        assert row.participant == path.stem.split("-")[0]
        assert row.label == path.stem.split("-")[1]
        assert row.settings["flow"] == 0.006 and row.settings["network"] == "y"
        assert "seed" not in row.settings
        a = h5_arrays(path)
        want = np.sort(a["exits"]["time"][a["exits"]["outlet"] == 0])
        np.testing.assert_allclose(row.goal_exit_s, want)


def test_a_log_of_two_trials_gives_two_rows():
    rows = collect([GOLDEN]).rows
    s = h5_summary(GOLDEN)
    assert [r.trial for r in rows] == [1, 2]
    assert [r.inlet for r in rows] == [t["inlet"] for t in s["trials"]] == [16, 3]
    assert rows[1].in_network == 13 and rows[0].participant == "P01"
    assert rows[0].label == "golden" and rows[0].goal_exit_s == ()
    assert math.isnan(rows[0].time_to_goal_s)


def test_bad_inputs_are_refused_with_one_line(tmp_path, hand_sweep, cohort):
    with pytest.raises(ParameterError, match="cannot mix sweep folders"):
        input_kind([hand_sweep, cohort[0]])
    (tmp_path / "empty").mkdir()
    with pytest.raises(ParameterError, match="folder without sweep.json"):
        collect([tmp_path / "empty"])
    text = tmp_path / "notes.txt"
    text.write_text("hello")
    with pytest.raises(ParameterError, match="neither a sweep folder nor a session log"):
        collect([text])
    with pytest.raises(ParameterError, match="does not exist"):
        collect([tmp_path / "missing.h5"])
    with pytest.raises(ParameterError, match="no inputs"):
        collect([])


def test_a_sweep_without_rows_is_empty_data_and_a_torn_line_is_dropped(tmp_path, hand_sweep):
    folder = tmp_path / "s"
    folder.mkdir()
    (folder / "sweep.json").write_text((hand_sweep / "sweep.json").read_text())
    lines = (hand_sweep / "summary.csv").read_text().splitlines(keepends=True)
    (folder / "summary.csv").write_text(lines[0])
    with pytest.raises(ParameterError, match="no trials in"):
        collect([folder])
    (folder / "summary.csv").write_text("".join(lines[:3]) + lines[3][:10])
    assert len(collect([folder]).rows) == 2
    (folder / "summary.csv").write_text(lines[0] + "0,clump,0.005\n")
    with pytest.raises(ParameterError, match="line 2: 3 fields"):
        collect([folder])
