"""Vessels on video: a rendered filmed trial in a registered tree5, its outlet and vessel shares
against the rendered truth; the shares in the log, in swarm info and in the export; bad input."""

from __future__ import annotations

import csv
import json

import numpy as np
import pytest

from swarmcli.cli.app import main
from swarmcli.core.network.vessels import load_network
from swarmcli.device.camera import find_ffmpeg
from swarmcli.experiment import regions
from swarmcli.experiment import scale as scales
from tests.experiment.render import NetworkScene, render_network, write_mp4
from tests.experiment.test_track import _bad, _run

pytestmark = pytest.mark.skipif(find_ffmpeg() is None, reason="no ffmpeg (the video extra)")
PP = 5.0  # percentage points: the tolerance


@pytest.fixture(scope="module")
def filmed(tmp_path_factory):
    """60 % of the particles (by count) to o4, 25 % out through o2, 15 % stuck in b1-b2."""
    scene = NetworkScene()
    frames, truth = render_network(scene)
    folder = tmp_path_factory.mktemp("tree5")
    return {"scene": scene, "truth": truth,
            "mp4": write_mp4(frames, scene.fps, folder / "tree5-trial.mp4")}


def _track(filmed, out, *extra):
    scene = filmed["scene"]
    with pytest.raises(SystemExit) as done:
        main(["track", str(filmed["mp4"]), "-o", str(out), "--register", scene.register(),
              "--network", "tree5", "--json", *extra])
    return done.value.code


def test_the_tracked_outlet_shares_match_the_rendered_truth(filmed, tmp_path, capsys):
    from swarmcli.replay.experiment import read_experiment

    truth = dict(zip(filmed["truth"]["stop"], 100 * filmed["truth"]["routes"], strict=True))
    assert truth["o4"] > 45 and truth["o2"] > 25 and truth["b1-b2"] > 10  # a real split
    out = tmp_path / "exp.h5"
    assert _track(filmed, out) == 0
    info = json.loads(capsys.readouterr().out)
    s = info["shares"]
    assert s["network"] == "tree5" and s["goal"] == "o4" and s["at_s"] == info["end_s"]
    assert abs(info["success_percent"] - truth["o4"]) < PP, (info["success_percent"], truth)
    assert abs(s["outlets_percent"]["o2"] - truth["o2"]) < PP, (s, truth)
    for other in ("o1", "o3", "o5"):
        assert s["outlets_percent"][other] < 1.0, s
    assert abs(s["vessels_percent"]["b1-b2"] - truth["b1-b2"]) < PP, (s, truth)
    # the log keeps a share per frame; before the motion all is in the inlet vessel
    exp = read_experiment(out)
    assert exp.frames["outlet_share"].shape == (50, 5)
    assert exp.frames["vessel_share"].shape == (50, 9)
    shares = exp.shares()
    assert shares is not None and list(shares["outlets"]) == ["o1", "o2", "o3", "o4", "o5"]
    assert shares["vessels"]["in-b1"][0] > 0.95 and shares["outlets"]["o4"][0] == 0.0
    assert shares["outlets"]["o4"][-1] == pytest.approx(info["success_percent"] / 100, abs=1e-5)
    assert exp.network["goal"] == "o4" and exp.network["vessels"][2] == "b1-b3"
    assert load_network("tree5").text == exp.network["text"]
    # swarm info (text and --json) and the export show them
    with pytest.raises(SystemExit):
        main(["info", str(out), "--json"])
    d = json.loads(capsys.readouterr().out)
    assert d["network"]["success_percent"] == info["success_percent"]
    assert d["network"]["outlets_percent"] == s["outlets_percent"]
    with pytest.raises(SystemExit):
        main(["info", str(out)])
    text = capsys.readouterr().out
    assert "network: tree5, goal o4: " in text and "o2 " in text and "b1-b2 " in text
    with pytest.raises(SystemExit) as done:
        main(["export", str(out), "--format", "csv", "-o", str(tmp_path / "csv")])
    assert done.value.code == 0
    rows = list(csv.DictReader((tmp_path / "csv" / "frames.csv").open()))
    assert float(rows[-1]["outlet_share_o4"]) == pytest.approx(
        info["success_percent"] / 100, abs=1e-6)
    assert "vessel_share_b1-b2" in rows[0] and "time_s" in rows[0]


def test_another_goal_gives_its_own_success(filmed, tmp_path, capsys):
    assert _track(filmed, tmp_path / "o2.h5", "--goal", "o2") == 0
    info = json.loads(capsys.readouterr().out)
    assert info["shares"]["goal"] == "o2"
    assert info["success_percent"] == info["shares"]["outlets_percent"]["o2"]


def test_a_log_without_a_network_reads_as_before(filmed, tmp_path, capsys):
    from swarmcli.replay.experiment import describe, read_experiment

    out = tmp_path / "plain.h5"
    code, err = _run(["track", str(filmed["mp4"]), "-o", str(out), "--register",
                      filmed["scene"].register()], capsys)
    assert code == 0, err
    exp = read_experiment(out)
    assert exp.network is None and exp.shares() is None
    assert "vessel_share" not in exp.frames and "success_percent" not in exp.summary
    assert "network" not in describe(out)


def test_every_pixel_knows_its_vessel_and_outlet_end():
    """A plain 0.05 mm per pixel view of tree5 from (-1, -8) mm: a pixel in the middle of
    b1-b3, one in the last half mm of b4-o4, one past o4's cap, one beside the vessels."""
    net = load_network("tree5")
    mm, x0, y0, w, h = 0.05, -1.0, -8.0, 420, 420
    px = scales.PixelScale("affine", mm, h, ((mm, 0.0, x0), (0.0, -mm, y0 + h * mm),
                                             (0.0, 0.0, 1.0)))
    vmap = regions.vessel_map(net, px, (0, 0, w, h))

    def at(x, y):
        col, row = int((x - x0) / mm), int((y0 + h * mm - y) / mm)
        return int(vmap.vessel[row * w + col]), int(vmap.outlet[row * w + col])

    names = regions.vessel_names(net)
    assert at(7.165, 1.25) == (names.index("b1-b3"), -1)
    u = np.subtract((16.16, 9.33), (11.83, 6.83)) / 5.0
    assert at(*(np.array((16.16, 9.33)) - 0.4 * u)) == (names.index("b4-o4"), 3)
    assert at(*(np.array((16.16, 9.33)) + 2.0 * u)) == (-1, 3)
    assert at(*(np.array((16.16, 9.33)) - 2.0 * u)) == (names.index("b4-o4"), -1)
    assert at(2.5, 3.0) == (-1, -1)
    v, o = vmap.shares(np.array([0, 1]), np.zeros(2))
    assert np.isnan(v).all() and np.isnan(o).all()


def test_bad_network_input_is_one_line_exit_2_and_nothing_written(filmed, tmp_path, capsys):
    mp4, reg = str(filmed["mp4"]), filmed["scene"].register()
    _bad(capsys, tmp_path, [mp4, "--mm-per-px", "0.07", "--network", "tree5"],
         "--network tree5 needs --register")
    _bad(capsys, tmp_path, [mp4, "--register", reg, "--goal", "o4"], "--goal o4 needs --network")
    _bad(capsys, tmp_path, [mp4, "--register", reg, "--network", "tree5", "--goal", "o9"],
         "goal 'o9' is not an outlet")
    _bad(capsys, tmp_path, [mp4, "--register", reg, "--network", "nosuch"],
         "network 'nosuch' is neither")
    far = "0,0:100,100;299,0:121,100;0,321:100,78;299,321:121,78"  # tree5 is out of view
    _bad(capsys, tmp_path, [mp4, "--register", far, "--network", "tree5"],
         "none of its vessels is in the tracked region")


def test_a_table_row_with_its_own_scale_cannot_place_the_network(filmed, tmp_path, capsys):
    (tmp_path / "tests.csv").write_text(f"video,field_mT,gradient_mT_per_m,mm_per_px\n"
                                        f"{filmed['mp4']},3,400,0.07\n")
    out = tmp_path / "tracked"
    code, err = _run(["track", str(tmp_path / "tests.csv"), "-o", str(out), "--register",
                      filmed["scene"].register(), "--network", "tree5", "--workers", "1"],
                     capsys)
    assert code == 1 and "replaces --register, which --network needs" in err
    row = next(csv.DictReader((out / "tracks.csv").open()))
    assert row["error"] and row["success_percent"] == "" and not list(out.glob("*.h5"))
    # the table's options are checked before any row: one line, exit 2, no folder
    for args, match in ((["--mm-per-px", "0.07", "--network", "tree5"], "needs --register"),
                        (["--register", filmed["scene"].register(), "--goal", "o2"],
                         "--goal o2 needs --network")):
        fresh = tmp_path / "fresh"
        code, err = _run(["track", str(tmp_path / "tests.csv"), "-o", str(fresh), *args],
                         capsys)
        assert code == 2 and match in err and len(err.strip().splitlines()) == 1, err
        assert not fresh.exists()
