"""Bad input found by a fuzz of the command line (issue 29): each is one line on stderr,
``swarm: error: ...`` naming the value and what is allowed, exit 2, no traceback and no hang.

Where the old failure was a hang, a signal or a warning printed beside the error, the case runs
``swarm`` in a subprocess with a timeout; the rest run ``main`` in this process (faster).
"""

from __future__ import annotations

import os
import subprocess
import sys

import numpy as np
import pytest

from swarmcli.cli.app import main

LONG = "x" * 300  # longer than a file name may be (255 bytes on Linux filesystems)


@pytest.fixture(autouse=True)
def _in_tmp_cwd(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)


def one_error(code: int | None, stderr: str) -> str:
    """The single error line, after checking exit 2, one line and no traceback."""
    assert "Traceback" not in stderr
    lines = stderr.strip().splitlines()
    assert code == 2, stderr
    assert len(lines) == 1, stderr
    assert lines[0].startswith("swarm: error: "), stderr
    return lines[0]


def run_main(capsys, *args: str) -> str:
    with pytest.raises(SystemExit) as e:
        main(list(args))
    return one_error(e.value.code, capsys.readouterr().err)


def run_swarm(*args: str | bytes, timeout: float = 60) -> str:
    """``swarm ARGS`` in a fresh interpreter; a hang fails the test by its timeout."""
    result = subprocess.run([sys.executable, "-m", "swarmcli", *args], capture_output=True,
                            timeout=timeout)
    return one_error(result.returncode, result.stderr.decode("utf-8", "backslashreplace"))


# -- nonsense accepted: the large-swarm log options, refused by steer and sweep alike --

@pytest.mark.parametrize("option, value", [("--log-sample", "-1"), ("--log-sample", "0"),
                                           ("--log-threshold", "-1")])
@pytest.mark.parametrize("command", ["steer", "sweep"])
def test_log_scale_options_refused(capsys, tmp_path, command, option, value):
    where = (["--headless", "--log", str(tmp_path / "s.h5")] if command == "steer"
             else ["--out", str(tmp_path / "sweep")])
    line = run_main(capsys, command, *where, "--duration", "0.2", option, value)
    assert f"{option} {value}" in line or (option == "--log-threshold"
                                           and f"--log-threshold {value}" in line)
    assert not (tmp_path / "s.h5").exists() and not (tmp_path / "sweep").exists()


# -- tracebacks --

def test_log_name_too_long(capsys, tmp_path):
    target = tmp_path / f"{LONG}.h5"
    line = run_main(capsys, "steer", "--headless", "--duration", "0.2", "--log", str(target))
    assert line.endswith("File name too long") and LONG in line


@pytest.mark.parametrize("option", ["--participant", "--trial", "--note"])
def test_log_label_not_utf8_refused(capsys, tmp_path, option):
    """A label with bytes that are not UTF-8 reaches Python as a lone surrogate, which h5py
    cannot store: refused at once, naming the option and the bytes, and no log is started."""
    label = os.fsdecode(b"p\xff1")
    line = run_main(capsys, "steer", "--headless", "--duration", "0.1",
                    "--log", str(tmp_path / "s.h5"), option, label)
    assert line.startswith(f"swarm: error: {option} b'p\\xff1' is not UTF-8 text")
    assert not (tmp_path / "s.h5").exists()


def test_participant_bytes_in_argv(tmp_path):
    """The same through a real argv of raw bytes (how a shell passes $'\\xff')."""
    line = run_swarm("steer", "--headless", "--duration", "0.1", "--log",
                     str(tmp_path / "s.h5"), "--participant", b"\xff")
    assert "--participant b'\\xff'" in line and "UTF-8" in line
    assert not (tmp_path / "s.h5").exists()


def test_network_name_too_long(capsys):
    name = "n" * 5000
    line = run_main(capsys, "steer", "--headless", "--duration", "0.2", "--network", name)
    assert "is neither a shipped network" in line and "(5000 characters)" in line
    assert "File name too long" in line and len(line) < 400


def test_network_fifo_refused(tmp_path):
    """A FIFO given as the network file is not opened (that would wait for a writer)."""
    fifo = tmp_path / "net.json"
    os.mkfifo(fifo)
    line = run_swarm("network", "show", str(fifo))
    assert str(fifo) in line and "not a regular file" in line


@pytest.fixture(scope="module")
def bomb(tmp_path_factory):
    """A decompression bomb: 400 million 1-bit pixels in a PNG of some 50 kB."""
    from PIL import Image

    path = tmp_path_factory.mktemp("bomb") / "bomb.png"
    Image.new("1", (20000, 20000)).save(path)
    assert path.stat().st_size < 1_000_000
    return path


def test_from_image_decompression_bomb(capsys, bomb, tmp_path):
    line = run_main(capsys, "network", "from-image", str(bomb), "-o", str(tmp_path / "n.json"),
                    "--scale", "10")
    assert "20000 x 20000 pixels" in line and "at most 40,000,000 pixels" in line
    assert not (tmp_path / "n.json").exists()


def test_from_image_tiff_of_nans(capsys, tmp_path):
    from PIL import Image

    path = tmp_path / "nan.tif"
    Image.fromarray(np.full((40, 40), np.nan, dtype=np.float32), mode="F").save(path)
    line = run_main(capsys, "network", "from-image", str(path), "-o", str(tmp_path / "n.json"),
                    "--scale", "10")
    assert "nan.tif" in line and "1600 of its 1600 values are NaN or infinite" in line


def test_from_svg_html_page(capsys, tmp_path):
    page = tmp_path / "page.svg"
    page.write_text("<!DOCTYPE html>\n<html><head><title>t</title></head><body><p>hi</p>"
                    "</body></html>\n")
    line = run_main(capsys, "network", "from-svg", str(page), "-o", str(tmp_path / "n.json"))
    assert "page.svg" in line and "root element is <html>" in line and "<svg>" in line


# -- hangs (and a leaked warning) --

@pytest.fixture()
def strip_png(tmp_path):
    """A picture of one straight vessel: 60 x 40 pixels."""
    from PIL import Image

    a = np.zeros((40, 60), np.uint8)
    a[15:25, :] = 255
    path = tmp_path / "strip.png"
    Image.fromarray(a).save(path)
    return path


@pytest.mark.parametrize("option, value", [("--scale", "1e-300"), ("--scale", "1e308"),
                                           ("--width-mm", "1e-9"), ("--width-mm", "1e9")])
def test_from_image_scale_out_of_range(strip_png, tmp_path, option, value):
    """--scale 1e-300 ran for ever; 1e308 printed numpy's RuntimeWarning beside the error."""
    line = run_swarm("network", "from-image", str(strip_png), "-o", str(tmp_path / "n.json"),
                     option, value)
    assert line.startswith(f"swarm: error: {option} {float(value):g} makes the picture's 60 "
                           "pixels")
    assert "allowed: " in line and "0.01 to 10000 mm across" in line
    assert not (tmp_path / "n.json").exists()


def test_from_image_scale_at_its_bounds_still_imports(strip_png, tmp_path, capsys):
    """The bounds are those a network may have: a picture 0.01 mm across still imports."""
    with pytest.raises(SystemExit) as e:
        main(["network", "from-image", str(strip_png), "-o", str(tmp_path / "n.json"),
              "--width-mm", "0.0101"])
    assert e.value.code == 0, capsys.readouterr().err
    assert (tmp_path / "n.json").exists()


@pytest.mark.parametrize("command", ["info", "check", "export", "replay"])
def test_log_commands_on_fifo(tmp_path, command):
    """A FIFO is never opened as a log (opening one waits for a writer for ever)."""
    fifo = tmp_path / "run.h5"
    os.mkfifo(fifo)
    args = [command, str(fifo)]
    if command == "export":
        args += ["-o", str(tmp_path / "out.csv")]
    line = run_swarm(*args)
    assert f"log {fifo} is not a regular file" in line


def test_morris_too_many_trajectories(tmp_path):
    """--morris 100000000 was silent for ever: refused at once, with the trial count."""
    out = tmp_path / "study"
    line = run_swarm("sensitivity", "--morris", "100000000", "--out", str(out), timeout=60)
    assert line.startswith("swarm: error: --morris 100000000: 100000000 trajectories")
    assert "allowed: at most 1,000,000 trials" in line
    assert not out.exists()
