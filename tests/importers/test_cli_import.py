"""swarm network from-image / from-svg / from-dxf through the CLI: output, errors, a trial."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from PIL import Image
from typer.testing import CliRunner

from swarmcli.cli.app import app
from swarmcli.core.network.vessels import load_network
from tests.importers.drawing import arc, paint, to_image

DATA = Path(__file__).parent.parent / "data" / "networks"


def _run(*args):
    return CliRunner().invoke(app, [str(a) for a in args])


@pytest.fixture
def t_image(tmp_path):
    mask = paint((300, 600), [([(0, 3), (5, 3)], 0.8), ([(5, 3), (5, 6)], (0.8, 0.3)),
                              (arc((5, -1), 4, 90, 10), 0.5)], 0.02)
    path = tmp_path / "t.png"
    Image.fromarray(to_image(mask, dark=True)).save(path)
    return path


def test_from_image_writes_a_network_and_a_preview(tmp_path, t_image):
    out, plot = tmp_path / "t.json", tmp_path / "t-preview.png"
    r = _run("network", "from-image", t_image, "--dark", "--scale", 20, "-o", out,
             "--plot", plot)
    assert r.exit_code == 0, r.output
    assert "3 free ends:" in r.output and "inlet" in r.output
    assert "600 x 300 pixels, 20 um per pixel" in r.output
    net = load_network(out)
    assert len(net.outlets) == 2
    doc = json.loads(out.read_text())
    assert doc["version"] == 1 and "from-image from t.png" in doc["description"]
    assert plot.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    again = _run("network", "from-image", t_image, "--dark", "--scale", 20, "-o", out)
    assert again.exit_code == 2 and "exists already" in again.output
    assert _run("network", "from-image", t_image, "--dark", "--scale", 20, "-o", out,
                "--force").exit_code == 0


def test_a_headless_trial_runs_on_the_imported_network(tmp_path, t_image):
    out = tmp_path / "t.json"
    assert _run("network", "from-image", t_image, "--dark", "--scale", 20, "-o", out
                ).exit_code == 0
    # its narrowing branch tapers (width_to), which poiseuille refuses: a Stokes solve
    r = _run("steer", "--headless", "--network", out, "--flow-model", "stokes",
             "--mesh-size", 0.2, "--duration", 0.5, "--no-log")
    assert r.exit_code == 0, r.output
    assert "o1:" in r.output and "o2:" in r.output


@pytest.mark.parametrize("args, message", [
    ([], "--scale UM_PER_PIXEL or --width-mm"),
    (["--scale", "0"], "--scale 0; allowed: a number above 0"),
    (["--scale", "20", "--outlets", "1,x"], "--outlets '1,x'; allowed"),
    (["--scale", "20", "--width-tolerance", "-1"], "--width-tolerance -1"),
])
def test_from_image_bad_input_is_one_line(tmp_path, t_image, args, message):
    r = _run("network", "from-image", t_image, "--dark", "-o", tmp_path / "n.json", *args)
    assert r.exit_code == 2
    lines = r.output.strip().splitlines()
    assert len(lines) == 1 and message in lines[0], r.output
    assert not (tmp_path / "n.json").exists()


def test_from_image_empty_picture(tmp_path):
    path = tmp_path / "black.png"
    Image.new("L", (40, 30)).save(path)
    r = _run("network", "from-image", path, "--scale", 20, "-o", tmp_path / "n.json")
    assert r.exit_code == 2 and len(r.output.strip().splitlines()) == 1
    assert "no vessel pixels" in r.output or "flat grey" in r.output


def test_a_missing_importer_library_is_one_line_naming_the_extra(monkeypatch, tmp_path):
    """The importers' libraries are the optional extra swarmcli[import]: without one, the
    command stops with one line that names it and the install command (exit 2)."""
    import importlib.util

    from typer.testing import CliRunner

    from swarmcli.cli.app import app

    real = importlib.util.find_spec
    monkeypatch.setattr(importlib.util, "find_spec",
                        lambda name, *a: None if name == "skimage" else real(name, *a))
    picture = tmp_path / "v.png"
    picture.write_bytes(b"")
    result = CliRunner().invoke(app, ["network", "from-image", str(picture), "--scale", "10",
                                      "-o", str(tmp_path / "n.json")])
    assert result.exit_code == 2
    lines = [line for line in result.output.splitlines() if line.strip()]
    assert len(lines) == 1
    assert "scikit-image" in lines[0] and "pip install 'swarmcli[import]'" in lines[0]


@pytest.mark.parametrize("command, drawing", [("from-svg", "y-inkscape.svg"),
                                              ("from-dxf", "y-lines.dxf")])
@pytest.mark.parametrize("args, message", [
    (["--width-tolerance", "0"], "--width-tolerance 0; allowed: a number above 0"),
    (["--tolerance", "-1"], "--tolerance -1; allowed: a number above 0"),
    (["--plot", "p.jpg"], "unknown figure type '.jpg'; allowed: .png, .svg, .pdf"),
])
def test_drawing_bad_input_is_one_line_and_writes_nothing(tmp_path, command, drawing, args,
                                                          message):
    """from-svg and from-dxf check the same options the same way, before reading the file."""
    width = ["--width", 0.8] if command == "from-dxf" else []  # its lines have none
    r = _run("network", command, DATA / drawing, *width, "-o", tmp_path / "n.json", *args)
    assert r.exit_code == 2
    lines = r.output.strip().splitlines()
    assert len(lines) == 1 and message in lines[0], r.output
    assert not (tmp_path / "n.json").exists()


def test_a_live_session_and_its_report_on_the_imported_network(tmp_path, t_image):
    """Steering on the result end to end: the live view (in a pseudo-terminal) with the
    autopilot, its log, and the report plots of that log."""
    import re

    from swarmcli.replay.reader import LogReader
    from tests.session.test_steering import run_in_pty

    out, log, plot = tmp_path / "t.json", tmp_path / "live.h5", tmp_path / "density.png"
    assert _run("network", "from-image", t_image, "--dark", "--scale", 20, "-o", out
                ).exit_code == 0
    code, raw = run_in_pty(["steer", "--network", str(out), "--input", "autopilot",
                            "--flow-model", "stokes", "--mesh-size", "0.2", "--duration", "2",
                            "--log", str(log)])
    text = raw.decode("utf-8", "replace")
    assert code == 0, text[-2000:]
    assert re.search("[\u2801-\u28ff]", text) and "o1" in text and "mT/m" in text
    with LogReader(log) as r:
        assert r.closed_cleanly and r.attrs["mode"] == "live" and r.frames >= 35
    for kind in ("density", "input"):
        rep = _run("report", log, "--kind", kind, "-o", plot)
        assert rep.exit_code == 0, rep.output
        assert plot.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
        plot.unlink()
