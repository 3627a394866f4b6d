"""swarm export LOG --video: GIF through pillow, MP4 through ffmpeg (a stand-in here), and the
refusals (no ffmpeg, existing output, the log itself)."""

from __future__ import annotations

import os
import shutil
import stat
import subprocess
import sys

import numpy as np
import pytest
from PIL import Image
from typer.testing import CliRunner

from swarmcli.cli.app import app
from swarmcli.replay.reader import LogReader

runner = CliRunner()


@pytest.fixture(scope="module")
def session(tmp_path_factory):
    """A 1 s session of 50 chains steered up and right, recorded by the real command."""
    folder = tmp_path_factory.mktemp("video")
    log = folder / "session.h5"
    subprocess.run([sys.executable, "-m", "swarmcli", "steer", "--headless", "--log", str(log),
                    "--flow-model", "poiseuille", "--particles", "50", "--duration", "1",
                    "--input", "constant:300,100"], check=True, capture_output=True,
                   timeout=300)
    with LogReader(log) as reader:
        frames = reader.frames
    assert frames == 21  # the start frame and 20 major steps of 50 ms
    return log, frames


def colour_share(rgb: np.ndarray, r: tuple, g: tuple, b: tuple) -> float:
    """The share of pixels whose channels lie within the given (lo, hi) ranges."""
    m = ((rgb[..., 0] >= r[0]) & (rgb[..., 0] <= r[1]) & (rgb[..., 1] >= g[0])
         & (rgb[..., 1] <= g[1]) & (rgb[..., 2] >= b[0]) & (rgb[..., 2] <= b[1]))
    return float(m.mean())


@pytest.mark.parametrize("every", [1, 4])
def test_gif_has_one_frame_per_kept_log_frame(session, tmp_path, every):
    log, frames = session
    out = tmp_path / "s.gif"
    result = runner.invoke(app, ["export", str(log), "--video", str(out), "--every", str(every),
                                 "--width", "320", "--fps", "10"])
    assert result.exit_code == 0, result.output
    expected = len(range(0, frames, every))
    assert f"{expected} frames" in result.stdout and "(pillow)" in result.stdout
    with Image.open(out) as im:
        assert im.format == "GIF" and im.n_frames == expected
        assert im.size[0] == 320 and im.size[1] % 2 == 0
        assert im.info["duration"] == 100  # 10 fps
        first = np.asarray(im.convert("RGB"))
        im.seek(expected - 1)
        last = np.asarray(im.convert("RGB"))
    assert colour_share(first, (200, 255), (0, 90), (200, 255)) == 0  # no input yet: no arrow
    # the input arrow (magenta), the goal cap (green) and the particles (blue) are drawn
    assert colour_share(last, (200, 255), (0, 90), (200, 255)) > 0
    assert colour_share(last, (0, 100), (110, 190), (0, 100)) > 0
    assert colour_share(last, (0, 80), (90, 160), (160, 230)) > 0
    assert not list(tmp_path.glob(".*"))


def test_mp4_without_ffmpeg_is_refused_with_a_hint(session, tmp_path, monkeypatch):
    log, _ = session
    monkeypatch.setattr(shutil, "which", lambda name, *a, **k: None)
    out = tmp_path / "s.mp4"
    result = runner.invoke(app, ["export", str(log), "--video", str(out)])
    assert result.exit_code == 2
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and "needs ffmpeg" in lines[0] and "s.gif" in lines[0]
    assert not out.exists()


def test_mp4_frames_are_piped_to_ffmpeg(session, tmp_path, monkeypatch):
    """A stand-in ffmpeg that stores its stdin: the raw frames, width x height x 3 each."""
    log, frames = session
    fake = tmp_path / "ffmpeg"
    fake.write_text('#!/bin/sh\nfor last; do :; done\ncat > "$last"\n')
    fake.chmod(fake.stat().st_mode | stat.S_IXUSR)
    seen = []

    def which(name, *a, **k):
        seen.append(name)
        return str(fake)

    monkeypatch.setattr(shutil, "which", which)
    out = tmp_path / "s.mp4"
    result = runner.invoke(app, ["export", str(log), "--video", str(out), "--width", "200",
                                 "--every", "2"])
    assert result.exit_code == 0, result.output
    assert seen == ["ffmpeg"] and "(ffmpeg)" in result.stdout
    w, h = (int(x) for x in result.stdout.split(" px")[0].split()[-1].split("x"))
    assert w == 200 and h % 2 == 0
    kept = len(range(0, frames, 2))
    assert os.path.getsize(out) == kept * w * h * 3
    assert not list(tmp_path.glob(".*"))


def test_failing_ffmpeg_leaves_nothing(session, tmp_path, monkeypatch):
    log, _ = session
    fake = tmp_path / "ffmpeg"
    fake.write_text('#!/bin/sh\necho "Unknown encoder libx264" >&2\nexit 1\n')
    fake.chmod(fake.stat().st_mode | stat.S_IXUSR)
    monkeypatch.setattr(shutil, "which", lambda name, *a, **k: str(fake))
    out = tmp_path / "s.mp4"
    result = runner.invoke(app, ["export", str(log), "--video", str(out)])
    assert result.exit_code == 1
    assert "Unknown encoder libx264" in result.stderr
    assert not out.exists() and not list(tmp_path.glob(".*"))


def test_refusals(session, tmp_path):
    log, _ = session
    taken = tmp_path / "taken.gif"
    taken.write_bytes(b"x")
    cases = [
        (["--video", str(taken)], "exists already"),
        (["--video", str(tmp_path / "s.avi")], "unknown video type '.avi'"),
        (["--video", str(tmp_path / "s.gif"), "--fps", "0"], "--fps 0"),
        (["--video", str(tmp_path / "s.gif"), "--width", "10"], "--width 10"),
        (["--video", str(tmp_path / "s.gif"), "-o", str(tmp_path / "x")], "exclude each other"),
        (["--video", str(tmp_path / "no" / "s.gif")], "does not exist"),
    ]
    for args, expected in cases:
        result = runner.invoke(app, ["export", str(log), *args])
        assert result.exit_code == 2, (args, result.output)
        assert expected in result.stderr, (args, result.stderr)
    hdf5 = tmp_path / "old.gif"
    shutil.copy(log, hdf5)
    result = runner.invoke(app, ["export", str(log), "--video", str(hdf5), "--force"])
    assert result.exit_code == 2 and "HDF5 file" in result.stderr
    assert taken.read_bytes() == b"x"
