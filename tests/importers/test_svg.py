"""from-svg on drawings as Inkscape writes them: centre lines with stroke widths, an outline."""

from __future__ import annotations

import json
import math
from pathlib import Path

from typer.testing import CliRunner

from swarmcli.cli.app import app
from swarmcli.core.network.vessels import load_network
from swarmcli.importers.graph import to_document
from swarmcli.importers.svg import lines_from_svg

DATA = Path(__file__).parent.parent / "data" / "networks"


def test_centre_lines_units_transform_and_curve():
    lines, raster = lines_from_svg(DATA / "y-inkscape.svg", tolerance_mm=0.05)
    assert raster is None
    doc = to_document(lines, name="y", description="t", tolerance=0.05).document
    nodes = doc["nodes"]
    # 30 x 20 mm page, the group moved down 2 mm, y flipped: inlet (0, 10), junction (12, 10)
    assert math.dist(nodes["in"], (0, 10)) < 1e-3
    assert math.dist(nodes["j1"], (12, 10)) < 1e-3
    assert math.dist(nodes["o1"], (30, 20)) < 1e-3 and math.dist(nodes["o2"], (30, 0)) < 1e-3
    widths = {round(v["width"], 3) for v in doc["vessels"]}
    assert widths == {1.0, 0.8, 0.6}
    # the Bezier is flattened: several vessels of 0.6 mm, their nodes on the curve
    curve = [v for v in doc["vessels"] if round(v["width"], 3) == 0.6]
    assert len(curve) >= 4


def test_filled_outline_goes_the_picture_way():
    lines, (mask, extent) = lines_from_svg(DATA / "channel-outline-inkscape.svg",
                                           pixel_um=20)
    doc = to_document(lines, name="c", description="t", tolerance=0.015).document
    nodes = doc["nodes"]
    assert math.dist(nodes["in"], (2, 10)) <= 0.02
    assert math.dist(nodes["o1"], (22, 15)) <= 0.05
    assert math.dist(nodes["o2"], (22, 5)) <= 0.05
    branch = [v["width"] for v in doc["vessels"] if "in" not in (v["from"], v["to"])]
    # the branches are 1 mm tall, so 1 * cos(atan(0.5)) = 0.894 mm across
    assert all(abs(w - 0.894) <= 0.09 for w in branch)


def test_cli_from_svg_and_a_trial(tmp_path):
    out = tmp_path / "y.json"
    r = CliRunner().invoke(app, ["network", "from-svg", str(DATA / "y-inkscape.svg"), "-o",
                                 str(out), "--outlets", "30,0"])
    assert r.exit_code == 0, r.output
    net = load_network(out)
    assert net.outlets == ("o1",) and "dead end" in r.output
    assert "from-svg from y-inkscape.svg" in json.loads(out.read_text())["description"]
    r = CliRunner().invoke(app, ["steer", "--headless", "--network", str(out), "--flow-model",
                                 "poiseuille", "--duration", "0.5", "--dt", "1", "--no-log"])
    assert r.exit_code == 0, r.output


def test_cli_bad_units_is_one_line(tmp_path):
    r = CliRunner().invoke(app, ["network", "from-svg", str(DATA / "y-inkscape.svg"), "-o",
                                 str(tmp_path / "y.json"), "--units", "furlong"])
    assert r.exit_code == 2
    assert r.output.strip().splitlines() == [
        "swarm: error: --units 'furlong'; allowed: mm, um, cm, in, px"]
