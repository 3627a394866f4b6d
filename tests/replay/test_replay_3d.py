"""``swarm replay`` of a 3-D session's log (version 4): the three-plane view in a real pty at
80x24 and 160x48, the plain events and summary, and ``--verify`` re-running the TubeTrial."""

from __future__ import annotations

import io
import json
import re
import shutil

import h5py
import numpy as np
import pytest
from typer.testing import CliRunner

from swarmcli.cli.app import app
from swarmcli.errors import LogFileError
from swarmcli.replay.reader import LogReader
from tests.session.test_steering import run_in_pty

runner = CliRunner()
BRAILLE = re.compile("[\u2801-\u28ff]")
# 953 mT/m asked for, over the 500 mT/m limit: the engine (and the view) scale it down
STEER = ["steer", "--network", "tree5-3d", "--headless", "--particles", "60", "--duration",
         "1.5", "--input", "constant:900,100,300"]


@pytest.fixture(scope="module")
def log(tmp_path_factory):
    path = tmp_path_factory.mktemp("replay3d") / "a.h5"
    result = runner.invoke(app, [*STEER, "--log", str(path)])
    assert result.exit_code == 0, result.output
    with LogReader(path) as r:
        assert r.dims == 3 and r.frames == 31
    return path


def test_piped_stdout_prints_the_events_and_summary(log):
    result = runner.invoke(app, ["replay", str(log)])
    assert result.exit_code == 0, result.output
    out = result.stdout
    assert "\x1b" not in out and "tree5-3d, 60 chains, goal o4" in out
    assert "trial 1: " in out and "(time limit reached)" in out
    d = json.loads(runner.invoke(app, ["replay", str(log), "--json", "--start-at", "0.5"]).stdout)
    assert d["frames"] == 31 and [e["kind"] for e in d["events"]] == ["trial-stop", "close"]


@pytest.mark.parametrize(("cols", "rows"), [(80, 24), (160, 48)])
def test_plays_in_three_planes_in_a_pty(log, cols, rows):
    """Paused on frame 0, '.' steps one frame, space plays, q quits: exit 0, the planes drawn
    within the terminal's width, the side view from 120 columns."""
    code, out = run_in_pty(["replay", str(log), "--start-paused", "--loop"], cols=cols,
                           rows=rows, timeout=90,
                           keys=[("frame 0 ", b"."), ("frame 1 ", b" "), ("playing", b"q")])
    # run_in_pty marks each key with a NUL, maybe inside an escape or a character
    text = out.replace(b"\0", b"").decode("utf-8", "replace")
    assert code == 0, text[-3000:]
    assert "top (x-y)" in text and "front (x-z)" in text and "depth" in text
    assert ("side (y-z)" in text) == (cols >= 120)
    assert BRAILLE.search(text) and "mm" in text  # outlines, chains, the gauge's ends
    assert "replay x1, paused" in text and "replay x1, playing" in text
    assert re.search(r"replay of .* quit at frame [1-9]", text)
    assert text.count("\x1b[?1049h") == 1 and "\x1b[?1049l" in text  # the screen given back
    screens = [re.sub(r"\x1b\[[0-9;?]*[A-Za-z]", "", s) for s in text.split("\x1b[H")[1:]]
    assert all(len(line) <= cols for s in screens[:-1] for line in s.split("\r\n"))


def test_the_view_shows_the_gradient_the_engine_applied(log):
    from swarmcli.cli.replay_tubes import TubesScreen
    from swarmcli.replay.player import PlayerState

    out = io.StringIO()
    with LogReader(log) as r:
        screen = TubesScreen(r, out, size=(100, 30))
        ps = PlayerState(5, float(r.times[5]), 2.0, True, False, False)
        screen.show(ps)
    lines = re.sub(r"\x1b\[[0-9;?]*[A-Za-z]", "", out.getvalue()).split("\n")
    head = lines[:2]  # the header, as drawn above the planes
    g = np.array([900.0, 100.0, 300.0]) * 500 / np.linalg.norm([900.0, 100.0, 300.0])
    assert head[1].startswith(f"g ({g[0]:+.0f}, {g[1]:+.0f}, {g[2]:+.0f}) mT/m")
    assert head[0].startswith("replay x2, paused  tree5-3d trial 1")
    assert "frame 5" in head[1] and "trial-start" in head[1]
    assert "front (x-z)" in out.getvalue() and BRAILLE.search(out.getvalue())


def test_the_window_and_follow_of_a_closed_log(log):
    """--start-at/--until bound what is played; --follow ends at a closed log's end."""
    from swarmcli.cli.replay_tubes import play_tubes

    with LogReader(log) as r:
        shown = io.StringIO()
        res = play_tubes(r, out=shown, size=(80, 24), speed=64, start_at=0.5, until=1.0)
        assert not res.quit and res.last_index == r.index_at(1.0) == 20
        frames = {int(m) for m in re.findall(r"frame (\d+) ", shown.getvalue())}
        assert min(frames) == 10 and max(frames) == 20
        res = play_tubes(r, out=io.StringIO(), size=(80, 24), speed=64, follow=True)
        assert not res.quit and res.last_index == 30


def test_verify_reproduces_a_3d_session_exactly(log):
    result = runner.invoke(app, ["replay", str(log), "--verify"])
    assert result.exit_code == 0, result.output
    assert "largest position difference 0 m" in result.stdout
    assert "OK: the re-run reproduces the recording exactly" in result.stdout
    d = json.loads(runner.invoke(app, ["replay", str(log), "--verify", "--json"]).stdout)
    assert d["ok"] and d["max_diff_m"] == 0.0 and d["flow"].startswith("poiseuille-tubes")
    assert [t["frames"] for t in d["trials"]] == [31]


def test_verify_fails_where_one_position_was_altered(log, tmp_path):
    bad = tmp_path / "altered.h5"
    shutil.copy(log, bad)
    with h5py.File(bad, "r+") as f:
        f["frames/positions"][17, 4, 2] += 3  # chain 4's z at frame 17, 3 um off
    result = runner.invoke(app, ["replay", str(bad), "--verify"])
    assert result.exit_code == 1, result.output
    fails = [s for s in result.stdout.splitlines() if s.startswith("FAILED")]
    assert fails == ["FAILED: largest position difference 3e-06 m in trial 1, frame 17 "
                     "(t = 0.850 s), chain 4"]


def test_verify_refuses_another_flow_model_and_a_flow_field(log, tmp_path):
    other = tmp_path / "table.h5"
    shutil.copy(log, other)
    with h5py.File(other, "r+") as f:
        f.attrs["flow_model"] = "cfd-table"
    result = runner.invoke(app, ["replay", str(other), "--verify"])
    assert result.exit_code == 2
    assert "flow model 'cfd-table'" in result.output and "poiseuille-tubes" in result.output
    assert result.output.count("\n") == 1
    result = runner.invoke(app, ["replay", str(log), "--verify", "--flow-field", str(log)])
    assert result.exit_code == 2 and "--flow-field" in result.output
    assert "3-D session" in result.output and result.output.count("\n") == 1


def test_verify_each_trial_of_a_live_session_on_its_seed(tmp_path):
    """Two live trials back to back (seeds 2 and 3, tubes3d.tube_trial), clock injected."""
    from swarmcli.core.model.params import Params
    from swarmcli.core.network.tubes import load_any
    from swarmcli.replay.meta import LogRequest
    from swarmcli.session.live3d import run_live_3d
    from swarmcli.session.settings import TrialSettings
    from swarmcli.session.tubes3d import parse_input_3d
    from swarmcli.session.verify import verify_log

    spec = "constant:200,300,-100"
    settings = TrialSettings("tree5-3d", None, "clump", spec, "navier-stokes",
                             Params(particles=40, duration_s=0.5, seed=2, brownian="on"))
    t = [0.0]
    path = tmp_path / "live.h5"
    run_live_3d(settings, load_any("tree5-3d"), 2, LogRequest(path), out=io.StringIO(),
                clock=lambda: t[0], sleep=lambda s: t.__setitem__(0, t[0] + s),
                source=parse_input_3d(spec, 0.5))
    v = verify_log(path)
    assert v.ok and [(c.trial, c.seed, c.frames) for c in v.trials] == [(1, 2, 11), (2, 3, 11)]
    with h5py.File(path, "r+") as f:
        f["frames/status"][15, 0] = 3  # trial 2's chain 0 said to have left by o2
    v = verify_log(path)
    assert not v.ok and v.trials[0].ok and v.trials[1].status_mismatches == 1


def test_follow_plays_a_3d_session_while_it_is_recorded(tmp_path):
    """swarm steer records a live 3-D session (2 s at 20 Hz) in another process; the player
    follows its log (SWMR) and ends on its last frame when the writer closes it."""
    import subprocess
    import sys
    import time

    from swarmcli.cli.replay_tubes import play_tubes

    path = tmp_path / "live.h5"
    proc = subprocess.Popen([sys.executable, "-m", "swarmcli", "steer", "--network",
                             "tree5-3d", "--input", "constant:0,0,400", "--particles", "30",
                             "--duration", "2", "--log", str(path)],
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        deadline = time.monotonic() + 60
        reader = None
        while reader is None or reader.frames == 0:
            assert time.monotonic() < deadline and proc.poll() is None
            time.sleep(0.1)
            try:
                reader = reader or LogReader(path)
                reader.refresh()
            except (LogFileError, OSError):  # not there yet, or its header not yet flushed
                reader = None
        first = reader.frames
        shown = io.StringIO()
        res = play_tubes(reader, out=shown, size=(80, 24), follow=True)
        assert proc.wait(timeout=30) == 0
        assert not res.quit and reader.state == "closed" and res.last_index == 40 > first
        frames = {int(m) for m in re.findall(r"frame (\d+) ", shown.getvalue())}
        assert 40 in frames and len(frames - set(range(first))) >= (41 - first) // 2
        assert "waiting for frames" in shown.getvalue()
        reader.close()
    finally:
        proc.kill()
