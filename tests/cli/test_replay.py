"""swarm replay on the command line: piped output, bad options, a terminal end to end."""

from __future__ import annotations

import json
import re

import pytest
from typer.testing import CliRunner

from swarmcli.cli.app import app
from swarmcli.replay.reader import LogReader
from tests.session.test_steering import run_in_pty

runner = CliRunner()


@pytest.fixture(scope="module")
def log(tmp_path_factory):
    path = tmp_path_factory.mktemp("replay") / "s.h5"
    result = runner.invoke(app, ["steer", "--headless", "--network", "straight", "--particles",
                                 "16", "--duration", "1", "--flow-model", "poiseuille",
                                 "--flow", "0.002", "--input", "constant:-900,0", "--log",
                                 str(path)])
    assert result.exit_code == 0, result.output
    return path


def test_piped_stdout_prints_events_and_summary_as_plain_text(log):
    result = runner.invoke(app, ["replay", str(log)])
    assert result.exit_code == 0, result.output
    out = result.stdout
    assert "\x1b" not in out
    with LogReader(log) as r:
        events, trials = r.events(), r.trials
    assert f"events ({len(events)}):" in out
    for e in events:
        assert re.search(rf"{e.time_s:8.2f} s  {e.kind}\s+", out)
    t = trials[0]
    assert (f"trial 1: {t['success_percent']:.1f}% through out in {t['duration_s']:.2f} s "
            f"({t['stop_reason']})") in out
    assert f"inlet {t['inlet']}, inside {t['in_network']}" in out


def test_piped_json_and_window(log):
    result = runner.invoke(app, ["replay", str(log), "--json", "--start-at", "0.5"])
    d = json.loads(result.stdout)
    assert [e["kind"] for e in d["events"]] == ["trial-stop", "close"]  # not the start at 0
    assert d["summary"]["frames"] == d["frames"] == 21


@pytest.mark.parametrize("args, words", [
    (["--speed", "-1"], "--speed -1; allowed: a number > 0"),
    (["--speed", "0"], "--speed 0; allowed"),
    (["--start-at", "0.8", "--until", "0.2"], "--until 0.2 s is before --start-at 0.8 s"),
    (["--start-at", "-1"], "--start-at -1; allowed"),
])
def test_bad_options_are_one_line_exit_2(log, args, words):
    result = runner.invoke(app, ["replay", str(log), *args])
    assert result.exit_code == 2
    assert words in result.output and result.output.count("\n") == 1


def test_a_file_that_is_not_a_log_is_refused(tmp_path):
    bad = tmp_path / "notes.h5"
    bad.write_text("not a log")
    result = runner.invoke(app, ["replay", str(bad)])
    assert result.exit_code == 2 and "not an HDF5 file" in result.output
    assert result.output.count("\n") == 1


def test_plays_in_a_terminal_and_quits_with_q(log):
    """The steer view on a pty: paused on frame 0, '.' steps one frame, space plays, q quits."""
    code, out = run_in_pty(["replay", str(log), "--start-paused", "--loop"], timeout=60,
                           keys=[("frame 0", b"."), ("frame 1 ", b" "), ("playing", b"q")])
    text = out.decode("utf-8", "replace")
    assert code == 0, text[-2000:]
    assert "\x1b[" in text and re.search("[\u2801-\u28ff]", text)  # the view, braille cells
    assert "x1, paused" in text and "x1, playing" in text  # the replay gauge
    assert "mT/m" in text and "straight" in text
    assert re.search(r"replay of .* quit at frame [1-9]", text)  # it moved on from frame 0
