"""Figure 6 from a lab's own tracked videos, end to end: a rendered batch (two gradients, two
repeats each, the swarm moving at the model's speed for a chain length of 6000), tracked with
``swarm track tests.csv -o DIR``, then ``swarm validate --experiments DIR --fit chain-length``:
the means and SDs over the repeats, the deviations and the fitted chain length against the
rendered truth; bad input."""

from __future__ import annotations

import csv
import json
import math
import statistics

import pytest

from swarmcli.cli.app import main
from swarmcli.core.model.params import Params
from swarmcli.device.camera import find_ffmpeg
from swarmcli.report.fig6 import formula_time, point_params
from tests.experiment.render import Scene, render, write_mp4
from tests.experiment.test_track import _run

pytestmark = pytest.mark.skipif(find_ffmpeg() is None, reason="no ffmpeg (the video extra)")
CHAIN_TRUE = 6000
FIELD = 3.0
FPS, SPEED_PX = 30.0, 2.5
# (gradient mT/m, the repeat's speed against the model's)
TESTS = ((400.0, 0.95), (400.0, 1.05), (800.0, 0.95), (800.0, 1.05))


def _model_speed_mm_s(gradient: float, chain: int = CHAIN_TRUE) -> float:
    p = point_params(Params.from_user({"chain-length": chain}), FIELD, gradient)
    return 1.0 / formula_time(p, gradient)  # mm/s (1 mm over the time)


@pytest.fixture(scope="module")
def batch(tmp_path_factory):
    """The four videos and their table; each video's scale makes its swarm move SPEED_PX
    pixels a frame at its true speed, so the truth is 1 / speed seconds per mm."""
    folder = tmp_path_factory.mktemp("lab")
    lines = ["video,field_mT,gradient_mT_per_m,repeat,mm_per_px"]
    truth: dict[float, list[float]] = {}
    for k, (g, factor) in enumerate(TESTS):
        speed = _model_speed_mm_s(g) * factor
        scene = Scene(width=200, height=160, frames=36, still=6, speed_px=SPEED_PX,
                      start=(50.0, 100.0), particles=120, spread_px=7.0, seed=20 + k)
        name = f"test{k + 1}.mp4"
        write_mp4(render(scene)[0], FPS, folder / name)
        lines.append(f"{name},{FIELD:g},{g:g},{k % 2 + 1},{speed / (FPS * SPEED_PX):.9g}")
        truth.setdefault(g, []).append(1.0 / speed)
    (folder / "tests.csv").write_text("\n".join(lines) + "\n")
    return {"folder": folder, "truth": truth}


def test_figure_6_from_tracked_videos_with_a_fit_matches_the_rendered_truth(batch, capsys):
    folder = batch["folder"]
    out = folder / "tracked"
    code, err = _run(["track", str(folder / "tests.csv"), "-o", str(out), "--start", "auto",
                      "--workers", "1"], capsys)
    assert code == 0, err
    plot, table = folder / "fig6.png", folder / "fig6-table.csv"
    with pytest.raises(SystemExit) as done:
        main(["validate", "--experiments", str(out), "--fit", "chain-length", "--fields", "3",
              "--gradients", "400,800", "--particles", "100", "--plot", str(plot),
              "--table", str(table), "--json"])
    captured = capsys.readouterr()
    assert done.value.code == 0, captured.err
    r = json.loads(captured.out)
    ex = r["experiments"]
    assert ex["table"] == str(out / "tracks.csv") and ex["videos"] == 4 and ex["failed"] == 0
    assert ex["measure"] == "time_per_mm_s"
    for s in ex["settings"]:  # the mean and SD over the repeats, against the truth
        true = batch["truth"][s["gradient_mT_per_m"]]
        assert s["videos"] == s["moved"] == 2
        mean, sd = statistics.fmean(true), statistics.stdev(true)
        assert abs(s["mean_s"] - mean) / mean < 0.03, (s, true)
        assert abs(s["sd_s"] - sd) < 0.3 * sd, (s, true)
    points = {p["gradient_mT_per_m"]: p for p in r["points"]}
    for g, true in batch["truth"].items():
        p = points[g]
        assert p["repeats"] == 2 and p["sd_s"] > 0
        # the default chain length (12000) is twice as fast as the rendered swarm: the
        # deviation is about 50 % at every point
        assert abs(p["deviation_percent"] - 100 * abs(p["simulated_s"] - statistics.fmean(true))
                   / statistics.fmean(true)) < 3.5
        assert 40 < p["deviation_percent"] < 60
    assert set(r["mean_deviation_percent"]) == {"3 mT", "all"}
    f = r["fit"]
    assert f["parameter"] == "chain-length"
    assert abs(f["value"] - CHAIN_TRUE) / CHAIN_TRUE < 0.04, f
    assert f["mean_deviation_after_percent"]["3 mT"] < 3.0, f
    assert f["mean_deviation_before_percent"]["3 mT"] > 40.0, f
    assert plot.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    rows = list(csv.DictReader(table.open()))
    assert [r["repeats"] for r in rows] == ["2", "2"] and rows[0]["fitted_s"]
    # the text: the folder's tracks.csv named, n per point, the paper's mean deviation per field
    with pytest.raises(SystemExit) as done:
        main(["validate", "--experiments", str(out / "tracks.csv"), "--fields", "3",
              "--gradients", "400,800", "--particles", "100", "--measure", "fit"])
    text = capsys.readouterr().out
    assert done.value.code == 0
    assert "measured: 4 tracked videos of" in text
    assert "SD of fit_time_per_mm_s over the n videos" in text
    assert "mean deviation |engine - measured| / measured: 3 mT " in text
    assert "(paper 5.9%)" in text
    row = next(line for line in text.splitlines() if line.split()[:2] == ["3", "400"])
    assert row.split()[-1] == "2"


def _bad(capsys, args, match):
    code, err = _run(["validate", "--fields", "3", "--gradients", "400", *args], capsys)
    assert code == 2, err
    lines = err.strip().splitlines()
    assert len(lines) == 1 and match in lines[0] and "Traceback" not in err, err


def test_bad_experiments_input_is_one_line_exit_2(tmp_path, capsys):
    _bad(capsys, ["--experiments", str(tmp_path / "none")], "does not exist")
    _bad(capsys, ["--experiments", str(tmp_path)], "a folder without tracks.csv")
    good = tmp_path / "tracks.csv"
    good.write_text("row,video,field_mT,gradient_mT_per_m,log,time_per_mm_s,"
                    "fit_time_per_mm_s,error\n1,a.mp4,3,400,a.h5,1.5,1.4,\n")
    _bad(capsys, ["--experiments", str(good), "--experiment", str(good)],
         "given together")
    _bad(capsys, ["--measure", "fit"], "--measure fit is for --experiments")
    _bad(capsys, ["--experiments", str(good), "--measure", "best"], "--measure 'best'")
    failed = tmp_path / "failed.csv"
    failed.write_text("row,video,field_mT,gradient_mT_per_m,log,time_per_mm_s,error\n"
                      "1,a.mp4,3,400,,,no particles found\n")
    _bad(capsys, ["--experiments", str(failed)], "none of its 1 videos was tracked")
    other = tmp_path / "other.csv"
    other.write_text("field_mT,gradient_mT_per_m,seconds\n3,400,1.5\n")
    _bad(capsys, ["--experiments", str(other)], "no column error, time_per_mm_s")
    broken = tmp_path / "broken.csv"
    broken.write_text("row,video,field_mT,gradient_mT_per_m,log,time_per_mm_s,error\n"
                      "1,a.mp4,3,400,a.h5,soon,\n")
    _bad(capsys, ["--experiments", str(broken)], "line 2: time_per_mm_s = 'soon'")
    _bad(capsys, ["--experiments", str(good), "--table", str(good), "--force"],
         "is an input")
    assert good.read_text().startswith("row,video")


def test_a_tracked_table_gives_its_means_as_measured_points(tmp_path):
    from swarmcli.report.tracked import read_tracked

    t = tmp_path / "tracks.csv"
    t.write_text("row,video,field_mT,gradient_mT_per_m,log,time_per_mm_s,error\n"
                 "1,a.mp4,3,400,a.h5,1.0,\n2,b.mp4,3,400,b.h5,2.0,\n"
                 "3,c.mp4,2,100,c.h5,,\n4,d.mp4,3,400,,,lost\n5,e.mp4,3,800,e.h5,0.5,\n")
    tr = read_tracked(tmp_path)
    assert (tr.videos, tr.failed) == (5, 1)
    by = {(m.field_mT, m.gradient_mT_per_m): m for m in tr.points}
    assert by[(3.0, 400.0)].seconds == 1.5 and by[(3.0, 400.0)].repeats == 2
    assert by[(3.0, 400.0)].sd == pytest.approx(math.sqrt(0.5))
    assert math.isnan(by[(2.0, 100.0)].seconds)  # stationary: no video's swarm moved
    assert by[(3.0, 800.0)].sd is None and by[(3.0, 800.0)].repeats == 1
