"""swarm track on videos the tests render: H.264 MP4, PNG frames, a TIFF stack; the scale and
registration; bad input as one line with exit 2 and nothing written."""

from __future__ import annotations

import json
import subprocess

import numpy as np
import pytest

from swarmcli.cli.app import main
from swarmcli.device.camera import find_ffmpeg, open_frames
from swarmcli.errors import TrackError
from swarmcli.experiment import scale as scales
from swarmcli.experiment.track import TrackOptions, summary, track
from tests.experiment.render import Scene, render, write_mp4, write_pngs

MM_PER_PX = 0.01
pytestmark = pytest.mark.skipif(find_ffmpeg() is None, reason="no ffmpeg (the video extra)")


@pytest.fixture(scope="module")
def filmed(tmp_path_factory):
    """A rendered trial as H.264 MP4 and as PNG frames, with its truth."""
    scene = Scene()
    frames, truth = render(scene)
    folder = tmp_path_factory.mktemp("filmed")
    return {"scene": scene, "frames": frames, "truth": truth,
            "mp4": write_mp4(frames, scene.fps, folder / "trial.mp4"),
            "png": write_pngs(frames, folder / "frames")}


def _truth_time_per_mm(scene: Scene) -> float:
    return 1.0 / (scene.speed_px * MM_PER_PX * scene.fps)


def _truth_mm(scene: Scene, truth_px: np.ndarray) -> np.ndarray:
    return np.column_stack([truth_px[:, 0] * MM_PER_PX,
                            (scene.height - truth_px[:, 1]) * MM_PER_PX])


@pytest.mark.parametrize("form", ["mp4", "png"])
def test_the_tracked_time_per_mm_centroid_and_start_match_the_rendered_truth(filmed, form):
    scene = filmed["scene"]
    frames = open_frames(filmed[form], fps=None if form == "mp4" else scene.fps)
    assert (frames.width, frames.height, frames.fps) == (scene.width, scene.height, scene.fps)
    tr = track(frames, scales.plain(MM_PER_PX, frames.height), TrackOptions(start_s="auto"))
    assert len(tr.time_s) == scene.frames and tr.detected.all()
    err = np.hypot(*(tr.centroid_mm - _truth_mm(scene, filmed["truth"])).T)
    assert err.max() < 0.05, err.max()  # mm
    assert abs(tr.start_frame - scene.still) <= 2
    s = summary(tr)
    truth = _truth_time_per_mm(scene)
    assert abs(s["time_per_mm_s"] - truth) / truth < 0.03, s
    assert abs(s["fit_time_per_mm_s"] - truth) / truth < 0.03, s
    assert s["fit_r2"] > 0.99
    # the cloud spreads as it moves: the spread's major axis grows
    assert tr.spread_mm[-1, 0] > tr.spread_mm[scene.still, 0] * 1.2


def test_a_tiff_stack_tracks_as_the_frames_do(filmed, tmp_path):
    import tifffile

    scene = filmed["scene"]
    path = tmp_path / "stack.tif"
    tifffile.imwrite(path, filmed["frames"], photometric="minisblack")
    frames = open_frames(path, fps=scene.fps)
    assert frames.count == 60
    tr = track(frames, scales.plain(MM_PER_PX, frames.height), TrackOptions())
    err = np.hypot(*(tr.centroid_mm - _truth_mm(scene, filmed["truth"])).T)
    assert err.max() < 0.05


def test_the_command_writes_an_experiment_log_and_a_preview(filmed, tmp_path, capsys):
    from swarmcli.replay.experiment import read_experiment

    out, png = tmp_path / "exp.h5", tmp_path / "prev.png"
    with pytest.raises(SystemExit) as done:
        main(["track", str(filmed["mp4"]), "-o", str(out), "--mm-per-px", str(MM_PER_PX),
              "--start", "auto", "--plot", str(png), "--save-masks", "--json"])
    assert done.value.code == 0
    info = json.loads(capsys.readouterr().out)
    exp = read_experiment(out, masks=True)
    assert exp.attrs["kind"] == "experiment" and exp.attrs["format_version"] == 2
    assert exp.attrs["video_name"] == "trial.mp4" and exp.attrs["video_frames"] == 60
    assert len(exp.attrs["video_sha256"]) == 64
    assert exp.attrs["tracking"]["start_s"] == "auto"
    assert exp.attrs["scale"] == {"kind": "scale", "mm_per_px": MM_PER_PX}
    assert exp.summary == info
    assert exp.frames["centroid"].shape == (60, 2) and exp.frames["masks"].shape == (60, 240, 320)
    assert png.stat().st_size > 10_000 and png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    # swarm info, export and check read it
    with pytest.raises(SystemExit) as done:
        main(["info", str(out), "--json"])
    assert done.value.code == 0
    d = json.loads(capsys.readouterr().out)
    assert d["kind"] == "experiment" and d["frames"] == 60 and d["summary"] == info
    csv = tmp_path / "csv"
    with pytest.raises(SystemExit) as done:
        main(["export", str(out), "--format", "csv", "-o", str(csv)])
    assert done.value.code == 0
    rows = (csv / "frames.csv").read_text().splitlines()
    assert rows[0].startswith("time_s,centroid_x_mm,centroid_y_mm,area_mm2,") and len(rows) == 61
    first = dict(zip(rows[0].split(","), rows[1].split(","), strict=True))
    assert float(first["centroid_x_mm"]) == pytest.approx(exp.frames["centroid"][0, 0])
    with pytest.raises(SystemExit) as done:  # swarm check reads experiment logs too
        main(["check", str(out)])
    assert done.value.code == 0, capsys.readouterr().err


def test_a_registration_maps_pixels_to_the_network():
    # an affine map: 0.02 mm per pixel, rotated 90 degrees, offset (5, 7) mm
    def net(c, r):
        return 5 + 0.02 * r, 7 + 0.02 * c

    pts = [(10, 20), (300, 40), (150, 200)]
    text = ";".join(f"{c},{r}:{net(c + 0.5, r + 0.5)[0]},{net(c + 0.5, r + 0.5)[1]}"
                    for c, r in pts)
    affine = scales.register(text, 240)
    assert affine.kind == "affine" and affine.residual_mm < 1e-9
    x, y = affine.to_mm(np.array([77.0]), np.array([33.0]))
    assert np.allclose([x[0], y[0]], net(77.0, 33.0))
    assert affine.area_mm2(50, 50) == pytest.approx(0.02 ** 2)
    four = text + f";200,100:{net(200.5, 100.5)[0]},{net(200.5, 100.5)[1]}"
    assert scales.register(four, 240).kind == "homography"
    with pytest.raises(TrackError, match="on one line"):
        scales.register("0,0:0,0;10,10:1,1;20,20:2,2", 240)
    bar = scales.scale_bar("100,50,600,50:5", 240)
    assert bar.mm_per_px == pytest.approx(0.01)


def _run(args, capsys):
    with pytest.raises(SystemExit) as done:
        main(args)
    err = capsys.readouterr().err
    return done.value.code, err


def _bad(capsys, tmp_path, args, match):
    out = tmp_path / "bad.h5"
    code, err = _run(["track", *args, "-o", str(out)], capsys)
    assert code == 2, err
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("swarm: error:") and match in lines[0], err
    assert "Traceback" not in err
    assert not out.exists() and not list(tmp_path.glob("*.tmp*"))


def test_bad_input_is_one_line_exit_2_and_nothing_written(filmed, tmp_path, capsys):
    mp4 = str(filmed["mp4"])
    text = tmp_path / "notes.mp4"
    text.write_text("not a video\n")
    _bad(capsys, tmp_path, [str(text), "--mm-per-px", "0.01"], "not a video")
    audio = tmp_path / "audio.mp4"
    subprocess.run([find_ffmpeg(), "-hide_banner", "-loglevel", "error", "-f", "lavfi", "-i",
                    "anullsrc=r=8000:cl=mono", "-t", "0.2", str(audio)], check=True)
    _bad(capsys, tmp_path, [str(audio), "--mm-per-px", "0.01"], "no video stream")
    empty = tmp_path / "empty"
    empty.mkdir()
    _bad(capsys, tmp_path, [str(empty), "--fps", "30", "--mm-per-px", "0.01"],
         "without PNG or TIFF frames")
    blank = np.full((20, 120, 160), 128, np.uint8) + np.random.default_rng(1).integers(
        0, 3, (20, 120, 160), dtype=np.uint8)
    blank_mp4 = write_mp4(blank, 30.0, tmp_path / "blank.mp4")
    _bad(capsys, tmp_path, [str(blank_mp4), "--mm-per-px", "0.01"], "no particles found")
    _bad(capsys, tmp_path, [mp4, "--mm-per-px", "0.01", "--threshold", "0.5"],
         "selects most of the frame")
    _bad(capsys, tmp_path, [mp4, "--mm-per-px", "0"], "--mm-per-px 0")
    _bad(capsys, tmp_path, [mp4, "--register", "0,0:0,0;10,10:1,1;20,20:2,2"], "on one line")
    _bad(capsys, tmp_path, [mp4, "--mm-per-px", "0.01", "--start", "2", "--end", "1"],
         "is not before --end")
    _bad(capsys, tmp_path, [mp4], "no scale")
    _bad(capsys, tmp_path, [mp4, "--mm-per-px", "0.01", "--roi", "0,0,9999,10"], "--roi")


def test_an_existing_output_or_the_video_itself_is_refused(filmed, tmp_path, capsys):
    taken = tmp_path / "taken.h5"
    taken.write_bytes(b"keep me")
    code, err = _run(["track", str(filmed["mp4"]), "-o", str(taken), "--mm-per-px", "0.01"],
                     capsys)
    assert code == 2 and "--force" in err and taken.read_bytes() == b"keep me"
    before = filmed["mp4"].read_bytes()
    code, err = _run(["track", str(filmed["mp4"]), "-o", str(filmed["mp4"]), "--force",
                      "--mm-per-px", "0.01"], capsys)
    assert code == 2 and "is an input of this command" in err
    assert filmed["mp4"].read_bytes() == before
    code, err = _run(["track", str(filmed["mp4"]), "-o", str(tmp_path / "new.h5"), "--plot",
                      str(tmp_path / "new.h5"), "--mm-per-px", "0.01"], capsys)
    assert code == 2 and "--plot" in err and not (tmp_path / "new.h5").exists()


def test_a_table_of_videos_becomes_one_tidy_table(tmp_path, capsys):
    """Three rendered tests at three speeds, one with its own scale, and a missing video: the
    three tracked in parallel into tracks.csv with their labels, the missing one an error
    row, exit 1."""
    import csv

    speeds = {"a.mp4": 2.0, "b.mp4": 3.0, "c.mp4": 4.0}
    for name, speed in speeds.items():
        scene = Scene(frames=50, still=5, speed_px=speed, particles=150, seed=int(speed))
        write_mp4(render(scene)[0], scene.fps, tmp_path / name)
    (tmp_path / "tests.csv").write_text(
        "video,field_mT,gradient_mT_per_m,operator,mm_per_px\n"
        "a.mp4,3,200,ann,\nb.mp4,3,400,ann,\nc.mp4,3,800,bob,0.02\nmissing.mp4,3,100,bob,\n")
    out = tmp_path / "tracked"
    code, err = _run(["track", str(tmp_path / "tests.csv"), "-o", str(out), "--mm-per-px",
                      "0.01", "--start", "auto", "--workers", "2"], capsys)
    assert code == 1, err
    assert err.count("swarm track: ") == 4 and "missing.mp4" in err
    rows = list(csv.DictReader((out / "tracks.csv").open()))
    assert [r["video"] for r in rows] == ["a.mp4", "b.mp4", "c.mp4", "missing.mp4"]
    assert [r["operator"] for r in rows] == ["ann", "ann", "bob", "bob"]
    for r in rows[:3]:
        scale = 0.02 if r["video"] == "c.mp4" else 0.01
        truth = 1.0 / (speeds[r["video"]] * scale * 30.0)
        assert abs(float(r["time_per_mm_s"]) - truth) / truth < 0.03, r
        assert (out / r["log"]).is_file() and r["error"] == ""
    assert rows[3]["error"] and rows[3]["time_per_mm_s"] == "" and rows[3]["log"] == ""
    fig6 = list(csv.DictReader((out / "fig6.csv").open()))
    assert [(r["gradient_mT_per_m"], r["n"]) for r in fig6] == [("200", "1"), ("400", "1"),
                                                                ("800", "1")]
    assert float(fig6[1]["seconds"]) == pytest.approx(float(rows[1]["time_per_mm_s"]))
    # the second command of the two: Figure 6 of these tests beside the simulation
    code, err = _run(["validate", "--experiment", str(out / "fig6.csv"), "--fields", "3",
                      "--gradients", "200,400,800"], capsys)
    assert code == 0, err


def test_a_video_with_many_key_frames_takes_its_background_from_them(filmed, tmp_path):
    """A key frame every 4 frames (15 of them): the median background comes from the key
    frames alone, decoded without the others, and the track is as good."""
    from swarmcli.experiment import track as tracking

    scene = filmed["scene"]
    path = write_mp4(filmed["frames"], scene.fps, tmp_path / "keys.mp4", gop=4)
    frames = open_frames(path)
    keys, every = list(frames.key_frames()), list(frames.frames())
    assert len(keys) >= tracking.MIN_KEY_FRAMES
    # each key frame once (ffmpeg's constant-rate output would repeat each until the next),
    # as the full decode gives it, in order, at most 4 frames apart (where the encoder put
    # them)
    assert len(keys) < len(every) / 2
    at = [next(j for j, f in enumerate(every) if np.array_equal(f, key)) for key in keys]
    assert at == sorted(set(at)) and at[0] == 0 and max(np.diff(at)) <= 4, at
    tr = track(frames, scales.plain(MM_PER_PX, frames.height), TrackOptions(start_s="auto"))
    err = np.hypot(*(tr.centroid_mm - _truth_mm(scene, filmed["truth"])).T)
    assert err.max() < 0.05
    s = summary(tr)
    truth = _truth_time_per_mm(scene)
    assert abs(s["time_per_mm_s"] - truth) / truth < 0.03


def test_a_missing_reader_library_is_one_line(filmed, tmp_path, monkeypatch, capsys):
    """Without the track extra's tifffile, a TIFF stack is refused with the install line."""
    import sys

    import tifffile

    path = tmp_path / "stack.tif"
    tifffile.imwrite(path, filmed["frames"][:3], photometric="minisblack")
    monkeypatch.setitem(sys.modules, "tifffile", None)  # import tifffile raises ImportError
    code, err = _run(["track", str(path), "-o", str(tmp_path / "x.h5"), "--fps", "30",
                      "--mm-per-px", "0.01"], capsys)
    assert code == 2 and "pip install 'swarmcli[track]'" in err and len(err.splitlines()) == 1


def test_a_start_or_end_beyond_any_video_is_one_line(filmed, tmp_path, capsys):
    for opt in ("--start", "--end"):
        _bad(capsys, tmp_path, [str(filmed["mp4"]), "--mm-per-px", "0.01", opt, "1e308"],
             f"{opt} 1e+308")



def test_a_full_hd_frame_takes_otsus_histogram_from_a_quarter_and_tracks_the_same(
        tmp_path, monkeypatch):
    """Frames above OTSU_FULL_PIXELS (1080p) take Otsu's histogram from every other row and
    column, for speed (bench/track.py): the centroids are those of the full histogram, to a
    fraction of a pixel (a frame's threshold may move by a grey level)."""
    from swarmcli.experiment import track as tracking

    k = 6.0  # the default scene, scaled to 1920 x 1080
    scene = Scene(width=1920, height=1080, frames=14, still=2, speed_px=2.0 * k,
                  start=(80.0 * k, 150.0 * k), spread_px=9.0 * k, radius_px=1.6 * k,
                  particles=300)
    assert scene.width * scene.height > tracking.OTSU_FULL_PIXELS
    frames, _ = render(scene)
    video = write_mp4(frames, scene.fps, tmp_path / "hd.mp4")
    quarter = track(open_frames(video), scales.plain(MM_PER_PX / k, 1080), TrackOptions())
    monkeypatch.setattr(tracking, "OTSU_FULL_PIXELS", 10 ** 9)
    full = track(open_frames(video), scales.plain(MM_PER_PX / k, 1080), TrackOptions())
    assert (quarter.detected == full.detected).all() and quarter.detected.sum() >= 10
    seen = quarter.detected
    shift = np.hypot(*(quarter.centroid_mm[seen] - full.centroid_mm[seen]).T) / (MM_PER_PX / k)
    assert shift.max() < 0.5 and np.median(shift) < 0.01, shift  # pixels
