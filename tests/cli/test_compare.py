"""swarm compare EXP.h5 SESSION.h5: a rendered, tracked video beside a session seeded from it;
the session's centroid and spread from its logged positions; refusals one line, exit 2."""

from __future__ import annotations

import json
import shutil

import numpy as np
import pytest
from typer.testing import CliRunner

from swarmcli.cli.app import app
from swarmcli.replay.experiment import read_experiment
from tests.experiment.render import render, write_mp4
from tests.experiment.test_start_from import MM_PER_PX, REGISTER, SCENE  # the same filmed trial

runner = CliRunner()
# 400 mT/m at 3 mT: a magnetic drift of 0.7288 mm/s (design.md), 1.372 s per mm; the flow is
# too slow to count (0.01 mm/s at the centre line)
DRIFT_MM_S = 0.7288


@pytest.fixture(scope="module")
def pair(tmp_path_factory):
    folder = tmp_path_factory.mktemp("compare")
    frames, _ = render(SCENE)
    video = write_mp4(frames, SCENE.fps, folder / "trial.mp4")
    out = {"folder": folder}
    for name, args in (("exp", ["--register", REGISTER, "--save-masks"]),
                       ("plain", ["--mm-per-px", str(MM_PER_PX)])):
        out[name] = folder / f"{name}.h5"
        r = runner.invoke(app, ["track", str(video), "-o", str(out[name]), "--start", "auto",
                                *args])
        assert r.exit_code == 0, r.output
    out["session"] = folder / "session.h5"
    r = runner.invoke(app, ["steer", "--headless", "--network", "straight", "--flow-model",
                            "poiseuille", "--flow", "0.00001", "--input", "constant:400,0",
                            "--particles", "300", "--duration", "1", "--start-from",
                            str(out["exp"]), "--log", str(out["session"])])
    assert r.exit_code == 0, r.output
    return out


def _json(*args):
    r = runner.invoke(app, ["compare", *map(str, args), "--json"])
    assert r.exit_code == 0, r.output
    return json.loads(r.stdout)


def test_the_measures_side_by_side_from_the_common_start(pair):
    d = _json(pair["exp"], pair["session"])
    summary = read_experiment(pair["exp"]).summary
    e, s = d["experiment"], d["session"]
    # the experiment's side over its own start to end is the tracker's (the paper's) measure
    assert d["start_video_s"] == pytest.approx(summary["start_s"])
    assert d["window_s"] == pytest.approx(summary["end_s"] - summary["start_s"])
    assert e["distance_mm"] == pytest.approx(summary["distance_mm"], rel=1e-9)
    assert e["time_per_mm_s"] == pytest.approx(summary["time_per_mm_s"], rel=1e-9)
    # the session's, from its logged positions: the drift the model gives
    assert s["fit_speed_mm_s"] == pytest.approx(DRIFT_MM_S, rel=0.03)
    assert s["time_per_mm_s"] == pytest.approx(1 / DRIFT_MM_S, rel=0.05)
    # it was seeded from the frame where the motion began: same centre, same spread
    assert d["gap_mm"]["start"] < 0.03
    assert s["spread_start_mm"] == pytest.approx(e["spread_start_mm"], rel=0.15)
    assert len(d["series"]["gap_mm"]) == e["frames"]
    # the other order gives the same comparison
    assert _json(pair["session"], pair["exp"])["session"] == s


def test_the_text_and_the_figure(pair, tmp_path):
    fig = tmp_path / "cmp.png"
    r = runner.invoke(app, ["compare", str(pair["exp"]), str(pair["session"]), "-o", str(fig)])
    assert r.exit_code == 0, r.output
    assert "time per mm, start to end (s)" in r.stdout and "centroids apart (mm)" in r.stdout
    assert fig.stat().st_size > 10_000 and fig.read_bytes()[:4] == b"\x89PNG"
    again = runner.invoke(app, ["compare", str(pair["exp"]), str(pair["session"]), "-o",
                                str(fig), "--force"])
    assert again.exit_code == 0, again.output


def _refused(args, match):
    r = runner.invoke(app, ["compare", *map(str, args)])
    assert r.exit_code == 2, r.output
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("swarm: error:") and match in lines[0], \
        r.stderr


def test_bad_input_is_one_line_exit_2(pair, tmp_path):
    other = tmp_path / "other.h5"
    shutil.copy(pair["session"], other)
    _refused([pair["exp"], pair["plain"]], "both experiment logs")
    _refused([pair["session"], other], "both session logs")
    _refused([pair["exp"], tmp_path / "none.h5"], "no such file")
    _refused([pair["exp"], pair["folder"] / "trial.mp4"], "not an HDF5 log")
    # an unregistered log's mm are the video frame's, not the network's
    _refused([pair["plain"], pair["session"]], "not registered")
    taken = tmp_path / "taken.png"
    taken.write_bytes(b"x")
    _refused([pair["exp"], pair["session"], "-o", taken], "exists")
    assert taken.read_bytes() == b"x"
    _refused([pair["exp"], pair["session"], "-o", pair["session"], "--force"],
             "is an input of this command")
    _refused([pair["exp"], pair["session"], "--trial", "2"], "--trial 2")
    assert not list(tmp_path.glob("*.png.*"))


def test_the_gap_is_measured_only_where_both_are_seen(pair):
    """The series stop at the earlier end; every gap is finite within the window."""
    d = _json(pair["exp"], pair["session"])
    gap = np.array([np.nan if v is None else v for v in d["series"]["gap_mm"]])
    assert np.isfinite(gap).all()
    assert max(d["series"]["session"]["time_s"]) <= d["window_s"] + 1e-9


def test_a_3d_session_is_compared_in_its_top_projection(pair, tmp_path):
    """A 3-D session (a tube along x, its chains sinking at 0.42 mm/s while the gradient
    pulls them along it) is seen as the camera above sees it: x and y only. With z its
    centroid would move sqrt(0.7288^2 + 0.42^2) = 0.84 mm/s, 15% more."""
    net = tmp_path / "tube.json"
    net.write_text(json.dumps({
        "format": "swarm-network", "version": 2, "units": "mm", "name": "tube",
        "nodes": {"in": [0, 0, 0], "out": [8, 0, 0]},
        "vessels": [{"from": "in", "to": "out", "radius": 3.0}],
        "inlet": "in", "outlets": ["out"]}))
    session = tmp_path / "tube.h5"
    r = runner.invoke(app, ["steer", "--headless", "--network", str(net), "--flow",
                            "0.00001", "--input", "constant:400,0,0", "--particles", "200",
                            "--duration", "1", "--log", str(session)])
    assert r.exit_code == 0, r.output
    d = _json(pair["exp"], session)
    assert d["session"]["fit_speed_mm_s"] == pytest.approx(DRIFT_MM_S, rel=0.03)
    assert len(d["series"]["gap_mm"]) == d["experiment"]["frames"]
