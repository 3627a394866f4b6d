"""MP4 export through a real ffmpeg: the binary of the imageio-ffmpeg wheel (PATH emptied, so
that it is the one used whatever this machine has), decoded back with the same binary; the
one-line refusal when there is no ffmpeg at all; a failure midway leaves the old file alone."""

from __future__ import annotations

import subprocess
import sys
import time
import types

import numpy as np
import pytest
from typer.testing import CliRunner

from swarmcli.cli.app import app
from swarmcli.errors import DiskFullError
from swarmcli.fileio import temporaries
from swarmcli.plots import video

runner = CliRunner()
imageio_ffmpeg = pytest.importorskip("imageio_ffmpeg")  # the test extra has it
WHEEL_FFMPEG = imageio_ffmpeg.get_ffmpeg_exe()


@pytest.fixture
def no_ffmpeg_on_path(tmp_path, monkeypatch):
    empty = tmp_path / "empty-path"
    empty.mkdir()
    monkeypatch.setenv("PATH", str(empty))


@pytest.fixture
def rendered(monkeypatch):
    """Every frame the renderer hands to the encoder, as it handed it."""
    frames: list[np.ndarray] = []
    draw = video._Renderer.draw

    def keep(self, *args):
        frame = draw(self, *args)
        frames.append(frame.copy())
        return frame

    monkeypatch.setattr(video._Renderer, "draw", keep)
    return frames


def decode(path, size: tuple[int, int]) -> np.ndarray:
    """The MP4's frames as RGB arrays, decoded by the wheel's ffmpeg."""
    raw = subprocess.run([WHEEL_FFMPEG, "-v", "error", "-i", str(path), "-f", "rawvideo",
                          "-pix_fmt", "rgb24", "-"], capture_output=True, check=True).stdout
    w, h = size
    assert len(raw) % (w * h * 3) == 0
    return np.frombuffer(raw, np.uint8).reshape(-1, h, w, 3)


def test_mp4_written_by_the_wheels_ffmpeg_decodes_to_the_rendered_frames(
        session, tmp_path, no_ffmpeg_on_path, rendered):
    log, frames = session
    out = tmp_path / "s.mp4"
    result = runner.invoke(app, ["export", str(log), "--video", str(out), "--width", "320",
                                 "--fps", "10"])
    assert result.exit_code == 0, result.output
    assert f"{frames} frames" in result.stdout and "(ffmpeg)" in result.stdout
    assert video.find_ffmpeg() == WHEEL_FFMPEG
    probe = subprocess.run([WHEEL_FFMPEG, "-hide_banner", "-i", str(out)], capture_output=True,
                           text=True).stderr  # exits 1: no output named, but says what it read
    assert "Video: h264" in probe and "yuv420p" in probe and "10 fps" in probe
    drawn = np.array(rendered)
    assert drawn.shape[0] == frames and drawn.shape[2] == 320
    size = (drawn.shape[2], drawn.shape[1])
    assert f"{size[0]}x{size[1]} px" in result.stdout
    got = decode(out, size)
    assert got.shape == drawn.shape  # every frame, at the size drawn
    error = np.abs(got.astype(int) - drawn.astype(int))
    # lossy (H.264, colour at half resolution): small on average, large only at sharp edges
    assert error.mean(axis=(1, 2, 3)).max() < 1.5
    assert np.percentile(error, 99) <= 16
    # and each decoded frame is the one drawn in its place (the text says the time)
    apart = np.array([[np.abs(g.astype(int) - d).mean() for d in drawn] for g in got])
    assert apart.argmin(axis=1).tolist() == list(range(frames))
    assert not list(tmp_path.glob(".*"))


@pytest.mark.parametrize("how", ["not installed", "no binary"])
def test_mp4_without_any_ffmpeg_is_one_line_naming_both_ways(session, tmp_path,
                                                            no_ffmpeg_on_path, monkeypatch, how):
    log, _ = session
    if how == "not installed":
        monkeypatch.setitem(sys.modules, "imageio_ffmpeg", None)  # import raises ImportError
    else:
        def missing():
            raise RuntimeError("No ffmpeg exe could be found")

        monkeypatch.setitem(sys.modules, "imageio_ffmpeg",
                            types.SimpleNamespace(get_ffmpeg_exe=missing))
    out = tmp_path / "s.mp4"
    result = runner.invoke(app, ["export", str(log), "--video", str(out)])
    assert result.exit_code == 2, result.output
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1, result.stderr
    assert lines[0] == (
        f"swarm: error: --video {out}: writing MP4 needs ffmpeg, found neither on PATH nor "
        "from imageio-ffmpeg; pip install 'swarmcli[video]' or put ffmpeg on PATH, or write "
        f"a GIF (--video {out.with_suffix('.gif')})")
    assert list(tmp_path.iterdir()) == [tmp_path / "empty-path"]


def test_ffmpeg_on_path_comes_before_the_wheels(tmp_path, monkeypatch):
    own = tmp_path / "bin" / "ffmpeg"
    own.parent.mkdir()
    own.write_text("#!/bin/sh\n")
    own.chmod(0o755)
    monkeypatch.setenv("PATH", str(own.parent))
    assert video.find_ffmpeg() == str(own)


def test_ffmpeg_failing_midway_leaves_the_old_file_and_no_temporary(session, tmp_path,
                                                                   no_ffmpeg_on_path,
                                                                   monkeypatch):
    """The real encoder has the temporary open and has written into it when the frames stop
    (a bug, a full disk, Ctrl-C): the old video stays byte for byte, the temporary goes."""
    log, _ = session
    out = tmp_path / "s.mp4"
    out.write_bytes(b"the old video")
    draw, seen = video._Renderer.draw, []

    def failing(self, *args):
        if len(seen) == 12:
            # wait until ffmpeg has written into the temporary (bounded, not asserted: the
            # check below fails if it never does)
            for _ in range(1200):
                if any(p.stat().st_size for p in temporaries(tmp_path, "*.mp4")):
                    break
                time.sleep(0.05)
            seen.append(sum(p.stat().st_size for p in temporaries(tmp_path, "*.mp4")))
            raise RuntimeError("drawing failed")
        seen.append(0)
        return draw(self, *args)

    monkeypatch.setattr(video._Renderer, "draw", failing)
    with pytest.raises(RuntimeError, match="drawing failed"):
        video.write_video(log, out, width=320, force=True)
    assert seen[-1] > 0  # bytes were written before it failed
    assert out.read_bytes() == b"the old video"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["empty-path", "s.mp4"]


def test_gif_failing_midway_leaves_the_old_file_and_no_temporary(session, tmp_path,
                                                                monkeypatch):
    from PIL import Image

    log, _ = session
    out = tmp_path / "s.gif"
    out.write_bytes(b"the old animation")
    save = Image.Image.save

    def half(self, fp, *args, **kwargs):
        with open(fp, "wb") as fh:
            fh.write(b"GIF89a half")
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(Image.Image, "save", half)
    with pytest.raises(DiskFullError) as e:  # no room: a failure (exit 1), not bad input
        video.write_video(log, out, width=200, every=5, force=True)
    assert str(e.value).startswith(f"cannot write {out}: No space left on device (")
    monkeypatch.setattr(Image.Image, "save", save)
    assert out.read_bytes() == b"the old animation"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["s.gif"]


def test_an_ffmpeg_that_cannot_run_is_named_not_the_video(session, tmp_path, monkeypatch):
    """An ffmpeg found on PATH that the system cannot execute (here: not a program at all):
    one line naming that binary, and no file or temporary left."""
    log, _ = session
    bad = tmp_path / "bin" / "ffmpeg"
    bad.parent.mkdir()
    bad.write_bytes(b"\x00\x01 not a program")
    bad.chmod(0o755)
    monkeypatch.setenv("PATH", str(bad.parent))
    out = tmp_path / "s.mp4"
    result = runner.invoke(app, ["export", str(log), "--video", str(out)])
    assert result.exit_code == 1, result.output  # the machine's fault, not the input's
    assert "Traceback" not in result.output
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith(f"swarm: error: ffmpeg ({bad}) cannot be run")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["bin"]
