"""swarm replay of an experiment log: the frame drawn in the terminal view (the video's edge,
the mask, the spread ellipse, the centroid, the track), played by the session player; not on
a terminal, the marks and the summary (--json one object); session-only options refused."""

from __future__ import annotations

import dataclasses
import io
import json
import math

import numpy as np
import pytest
from rich.console import Console

from swarmcli.cli.app import main
from swarmcli.cli.replay_experiment import ExperimentScreen, play
from swarmcli.replay.experiment import read_experiment
from swarmcli.replay.experiment_file import ExperimentFile
from swarmcli.replay.player import PlayerState
from swarmcli.view import canvas as cv
from swarmcli.view import experiment as view
from tests.replay.experiment_logs import track_log

FRAME = 20


@pytest.fixture(scope="module")
def logs(tmp_path_factory):
    folder = tmp_path_factory.mktemp("tracked")
    return {"masks": track_log(folder, "--save-masks"),
            "plain": track_log(folder, name="plain.h5")}


def _state(log, index=FRAME):
    exp = read_experiment(log, images=False)
    with ExperimentFile(log) as f:
        screen = ExperimentScreen(exp, f if exp.has_masks else None)
        st = screen.view_state(PlayerState(index, 0.0, 1.0, True, False, False))
        mask = f.mask(index) if exp.has_masks else None
    return exp, st, mask


def _cell_centre_mm(vp, rows, cols):
    x = vp.left + (cols + 0.5) * cv.DOTS_X / vp.scale
    y = vp.top - (rows + 0.5) * cv.DOTS_Y / vp.scale
    return x, y


def test_the_canvas_holds_the_mask_the_ellipse_and_the_centroid(logs):
    exp, st, mask = _state(logs["masks"])
    pic = view.draw(st, 80, 30)
    vp = pic.viewport
    # every mask pixel of the frame lands on the canvas, counted in its cell
    assert pic.counts.sum() == np.count_nonzero(mask) > 0
    assert np.count_nonzero(pic.layers == cv.MASK) > 10
    # the centroid's cross sits in the cell of the recorded centroid
    c = exp.frames["centroid"][FRAME]
    assert pic.layers[vp.cell_of(*c)] == cv.CENTROID
    # the ellipse's cells lie 2 standard deviations from the centroid, between the axes
    rows, cols = np.nonzero(pic.layers == cv.ELLIPSE)
    assert len(rows) > 8
    x, y = _cell_centre_mm(vp, rows, cols)
    r = np.hypot(x - c[0], y - c[1])
    major, minor = exp.frames["spread"][FRAME]
    cell = math.hypot(cv.DOTS_X, cv.DOTS_Y) / vp.scale
    assert r.min() >= view.ELLIPSE_SDS * minor - cell
    assert r.max() <= view.ELLIPSE_SDS * major + cell
    # the video frame's edge is the outline, the track and the start are drawn
    assert np.count_nonzero(pic.layers == cv.OUTLINE) > 2 * (80 + 30) - 20
    assert np.count_nonzero(pic.layers == cv.START) >= 1
    assert len(st.track_mm) == FRAME + 1


def test_without_masks_or_particles_less_is_drawn(logs):
    _, st, _ = _state(logs["plain"])
    assert st.mask_mm is None
    pic = view.draw(st, 80, 30)
    assert not np.any(pic.layers == cv.MASK) and np.any(pic.layers == cv.ELLIPSE)
    lines = [t for section in view.panel(st) for line in section for t, _ in line]
    assert " (no masks saved)" in lines
    none = dataclasses.replace(st, centroid_mm=None, spread_mm=None, orientation_deg=None)
    pic = view.draw(none, 80, 30)
    assert not np.any(pic.layers == cv.ELLIPSE) and not np.any(pic.layers == cv.CENTROID)
    assert "no particles found in this frame" in lines_of(none)


def lines_of(st) -> str:
    console = Console(file=io.StringIO(), force_terminal=True, width=110, height=32,
                      color_system=None)
    console.print(view.render(st, 110, 32))
    return console.file.getvalue()


def test_the_screen_shows_the_canvas_and_the_frames_numbers(logs):
    exp, st, _ = _state(logs["masks"])
    text = lines_of(st)
    rows = text.splitlines()
    assert len(rows) == 32
    x, y = exp.frames["centroid"][FRAME]
    assert f"frame {FRAME + 1} of 30" in text and f"centroid {x:.3f}, {y:.3f} mm" in text
    assert f"{exp.summary['time_per_mm_s']:.3f} s per mm" in text
    assert "replay x1, paused" in text and "q quit" in rows[-1]
    assert sum(any(0x2800 < ord(ch) <= 0x28FF for ch in row) for row in rows) > 20


def test_it_plays_to_the_end_in_the_terminal_view(logs):
    exp = read_experiment(logs["masks"], images=False)
    console = Console(file=io.StringIO(), force_terminal=True, width=100, height=30)
    with ExperimentFile(logs["masks"]) as f:
        result = play(exp, f, console, speed=64.0, start_at=0.5)
    assert not result.quit and result.last_index == 29 and result.shown >= 1
    assert "frame 30 of 30" in console.file.getvalue()


def _run(args, capsys):
    with pytest.raises(SystemExit) as done:
        main([str(a) for a in args])
    out = capsys.readouterr()
    return done.value.code, out.out, out.err


def test_not_on_a_terminal_it_prints_the_marks_and_the_summary(logs, capsys):
    log = logs["masks"]
    exp = read_experiment(log, images=False)
    code, out, _ = _run(["replay", log], capsys)
    assert code == 0
    assert "experiment of frames (160x120 px at 30 fps); 30 frames" in out and "masks kept" in out
    assert "start" in out and f"{exp.summary['time_per_mm_s']:.3f} s per mm" in out
    assert "\x1b" not in out
    code, out, _ = _run(["replay", log, "--json", "--start-at", "0.5"], capsys)
    d = json.loads(out)
    assert code == 0 and d["kind"] == "experiment" and d["frames"] == 30
    assert [e["kind"] for e in d["events"]] == ["end"] and d["summary"] == exp.summary


@pytest.mark.parametrize("extra", [["--verify"], ["--follow"], ["--no-cache"],
                                   ["--flow-field", "f.npz"], ["--speed", "0"],
                                   ["--start-at", "5"]])
def test_options_that_do_not_apply_are_one_line_exit_2(logs, capsys, extra):
    code, out, err = _run(["replay", logs["plain"], *extra], capsys)
    assert code == 2 and not out and err.count("\n") == 1 and "Traceback" not in err
    if extra[0] in ("--verify", "--follow", "--no-cache", "--flow-field"):
        assert f"{extra[0]}: for session logs" in err and "is an experiment log" in err


REGISTER = "10,10:0,0;150,10:2.8,0.1;10,110:0.05,-2;150,110:2.9,-1.95"


@pytest.mark.parametrize("registered", [False, True])
def test_the_mask_is_drawn_where_the_centroid_is(logs, tmp_path, registered, capsys):
    """The mask's pixels map to mm as the centroid does (y up, or through a registration):
    their centre lies on the darkness-weighted centroid, within a pixel or so."""
    log = (track_log(logs["masks"].parent, "--save-masks", "--register", REGISTER,
                     name="registered.h5") if registered else logs["masks"])
    capsys.readouterr()
    exp, st, mask = _state(log)
    assert len(st.mask_mm) == np.count_nonzero(mask)
    np.testing.assert_allclose(st.mask_mm.mean(axis=0), st.centroid_mm, atol=0.03)
    code, out, _ = _run(["check", log], capsys)
    assert code == 0, out
