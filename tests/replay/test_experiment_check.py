"""swarm check and swarm recover of an experiment log (schemas/log-v2.md): a tracked video's
log checks clean, its video's SHA-256 is compared where the video is found, damage is named
(exit 1), a file that cannot be read is one line (exit 2); recover says why it does not apply."""

from __future__ import annotations

import json
import shutil

import h5py
import numpy as np
import pytest

from swarmcli.cli.app import main
from swarmcli.replay.experiment_check import check_experiment
from tests.replay.experiment_logs import copy_log, track_log


@pytest.fixture(scope="module")
def logs(tmp_path_factory):
    folder = tmp_path_factory.mktemp("tracked")
    return {"masks": track_log(folder, "--save-masks"),
            "plain": track_log(folder, "--roi", "10,20,150,110", name="roi.h5")}


def _run(args, capsys):
    with pytest.raises(SystemExit) as done:
        main(args)
    out = capsys.readouterr()
    return done.value.code, out.out, out.err


def test_a_tracked_log_checks_clean_and_its_video_matches(logs, capsys):
    for log in logs.values():
        code, out, err = _run(["check", str(log)], capsys)
        assert code == 0, out + err
        assert "valid swarm-log v2 experiment, 30 frames, state 'closed'" in out
        assert "SHA-256 matches" in out
    code, out, _ = _run(["check", str(logs["masks"]), "--json"], capsys)
    d = json.loads(out)
    assert code == 0 and d["valid"] and d["closed"] and d["kind"] == "experiment"
    assert d["frames"] == 30 and d["problems"] == []
    assert d["video"]["sha256_matches"] is True and d["video"]["found"].endswith("frames")


def test_a_log_without_its_video_is_valid_and_says_so(logs, tmp_path, capsys):
    log = copy_log(logs["masks"], tmp_path / "away")
    with h5py.File(log, "a") as f:  # as if the video had been moved on
        f.attrs["video_path"] = str(tmp_path / "gone" / "frames")
    code, out, _ = _run(["check", str(log), "--json"], capsys)
    d = json.loads(out)
    assert code == 0 and d["valid"] and d["video"]["found"] is None
    assert "not found" in d["video"]["text"] and "not checked" in d["video"]["text"]


def test_another_video_next_to_the_log_is_a_problem(logs, tmp_path, capsys):
    log = copy_log(logs["masks"], tmp_path)
    frames = shutil.copytree(logs["masks"].parent / "frames", tmp_path / "frames")
    (frames / "frame0.png").write_bytes((frames / "frame1.png").read_bytes())
    with h5py.File(log, "a") as f:
        f.attrs["video_path"] = str(tmp_path / "gone")
    code, out, _ = _run(["check", str(log)], capsys)
    assert code == 1
    assert "INVALID" in out and "not the video that was tracked" in out


def _damaged(log, tmp_path, change) -> list[str]:
    bad = copy_log(log, tmp_path, "bad.h5")
    with h5py.File(bad, "a") as f:
        change(f)
    return check_experiment(bad).problems


def _set(f, name, rows, value):
    data = f[name][()]
    data[rows] = value
    f[name][...] = data


@pytest.mark.parametrize(("change", "expected"), [
    (lambda f: _set(f, "frames/centroid", 12, np.nan),
     "frames: 1 centroids not finite where particles were found"),
    (lambda f: _set(f, "frames/time", 5, 0.0), "frames: 1 times that do not increase"),
    (lambda f: f.attrs.__delitem__("video_sha256"), "root attribute video_sha256 is missing"),
    (lambda f: f.attrs.__setitem__("tracking", "{}"), "tracking lacks background"),
    (lambda f: f.attrs.__setitem__("state", "recording"), "state 'recording'"),
    (lambda f: (f["frames"].__delitem__("area"),
                f["frames"].create_dataset("area", data=np.ones(29))),
     "frame datasets differ in length"),
    (lambda f: f["frames"].__delitem__("spread"), "/frames/spread is missing"),
    (lambda f: f["masks"].attrs.__setitem__("region", [0, 0, 100, 120]),
     "/masks are 160x120 px, not the 100x120 of their region"),
    (lambda f: _set(f, "masks", 3, 0), "/masks: 1 frames with particles found have an empty"),
    (lambda f: _set(f, "frames/area", 7, 1.0),
     "/masks: 1 frames' mask pixels disagree with their area"),
    (lambda f: f.__delitem__("masks"), "the tracking saved masks (save_masks) but /masks is"),
    (lambda f: f.attrs.__setitem__("summary", json.dumps(
        {**json.loads(f.attrs["summary"]), "distance_mm": 9.0})),
     "summary: distance_mm 9.0 is not the"),
])
def test_damage_is_named(logs, tmp_path, change, expected):
    problems = _damaged(logs["masks"], tmp_path, change)
    assert any(expected in p for p in problems), problems


def test_damage_exits_1_with_the_problems_listed(logs, tmp_path, capsys):
    bad = copy_log(logs["masks"], tmp_path / "d", "bad.h5")
    with h5py.File(bad, "a") as f:
        _set(f, "frames/orientation", 2, 135.0)
    code, out, err = _run(["check", str(bad)], capsys)
    assert code == 1 and not err
    assert "INVALID" in out and "frames: 1 orientations outside (-90, 90]" in out


def test_an_unreadable_or_unknown_version_is_one_line_exit_2(logs, tmp_path, capsys):
    bad = copy_log(logs["plain"], tmp_path, "v3.h5")
    with h5py.File(bad, "a") as f:
        f.attrs["format_version"] = 3
    code, out, err = _run(["check", str(bad)], capsys)
    assert code == 2 and not out
    assert err.count("\n") == 1 and "format version 3" in err and "reads version 2" in err


def test_recover_of_an_experiment_log_says_why_it_does_not_apply(logs, tmp_path, capsys):
    out_file = tmp_path / "fixed.h5"
    code, out, err = _run(["recover", str(logs["plain"]), "-o", str(out_file)], capsys)
    assert code == 2 and not out and err.count("\n") == 1
    assert "is an experiment log" in err and "nothing to recover" in err
    assert not out_file.exists()


@pytest.mark.parametrize("damage", ["no-spread", "no-frames", "no-summary"])
@pytest.mark.parametrize("command", ["replay", "report"])
def test_replay_and_report_of_a_damaged_log_are_one_line(logs, tmp_path, capsys, damage,
                                                         command):
    bad = copy_log(logs["plain"], tmp_path, "bad.h5")
    with h5py.File(bad, "a") as f:
        if damage == "no-spread":
            del f["frames/spread"]
        elif damage == "no-frames":
            del f["frames"]
        else:
            f.attrs["summary"] = "{}"
    fig = tmp_path / "f.png"
    args = ["replay", str(bad)] if command == "replay" else ["report", str(bad), "-o", str(fig)]
    code, out, err = _run(args, capsys)
    assert code == 2 and not out and err.count("\n") == 1, err
    assert f"swarm check {bad}" in err and "Traceback" not in err
    assert not fig.exists()
