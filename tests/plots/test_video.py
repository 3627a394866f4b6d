"""swarm export LOG --video: GIF through pillow, MP4 through a stand-in ffmpeg on PATH (the
real binary: test_video_mp4.py), and the refusals (existing output, bad options, HDF5 files)."""

from __future__ import annotations

import os
import shutil
import stat

import h5py
import numpy as np
import pytest
from PIL import Image
from typer.testing import CliRunner

from swarmcli.cli.app import app

runner = CliRunner()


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


def _hdf5_with_user_block(path, userblock: int):
    """A real HDF5 file; with ``userblock`` bytes before its superblock (h5py's
    userblock_size), the first of them ours, as a user block is meant for."""
    with h5py.File(path, "w", userblock_size=userblock) as f:
        f["x"] = np.arange(5)
    if userblock:
        with open(path, "r+b") as fh:
            fh.write(b"not HDF5 at byte 0\n")
    return path


@pytest.mark.parametrize("name", ["old.mp4", "old.gif", "other.h5"])
@pytest.mark.parametrize("userblock", [0, 512, 2048])
def test_a_video_never_replaces_an_hdf5_file_even_with_a_user_block(session, tmp_path, name,
                                                                    userblock):
    log, _ = session
    target = _hdf5_with_user_block(tmp_path / name, userblock)
    assert (target.read_bytes()[:4] == b"\x89HDF") == (userblock == 0)
    before = target.read_bytes()
    result = runner.invoke(app, ["export", str(log), "--video", str(target), "--force"])
    assert result.exit_code == 2, result.output
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and f"{target} is an HDF5 file" in lines[0], result.stderr
    assert "never replaces one, --force or not" in lines[0]
    assert target.read_bytes() == before
    with h5py.File(target, "r") as f:  # still the file it was
        assert f["x"][()].tolist() == [0, 1, 2, 3, 4]
    assert sorted(p.name for p in tmp_path.iterdir()) == [name]


def test_a_video_never_writes_over_its_log(session, tmp_path):
    log, _ = session
    before = log.read_bytes()
    link = tmp_path / "link.mp4"
    link.symlink_to(log)
    for target in (log, link):
        result = runner.invoke(app, ["export", str(log), "--video", str(target), "--force"])
        assert result.exit_code == 2, result.output
        lines = result.stderr.strip().splitlines()
        assert len(lines) == 1 and "is the log being exported" in lines[0], result.stderr
    assert log.read_bytes() == before
