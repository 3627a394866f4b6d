"""from-dxf on drawings as ezdxf writes them (tests/data/networks/make_dxf.py): LINEs, an
LWPOLYLINE with a constant width and a bulge, an ARC, layers, $INSUNITS, outlines."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
from typer.testing import CliRunner

from swarmcli.cli.app import app
from swarmcli.core.network.vessels import load_network
from swarmcli.importers.dxf import lines_from_dxf, read_dxf
from swarmcli.importers.graph import to_document
from tests.data.networks.make_dxf import T_OUTLINE, new_drawing, outline, y_lines

DATA = Path(__file__).parent.parent / "data" / "networks"
Y = DATA / "y-lines.dxf"
TOL = 0.05


def _run(*args):
    return CliRunner().invoke(app, [str(a) for a in args])


def _y_document(path=Y, **kw):
    lines, raster = lines_from_dxf(path, tolerance_mm=TOL, width_mm=0.8, layer="channels", **kw)
    assert raster is None
    return to_document(lines, name="y", description="t", tolerance=TOL).document


def test_y_geometry_widths_and_the_flattened_arc():
    doc = _y_document()
    nodes = doc["nodes"]
    assert math.dist(nodes["in"], (0, 10)) <= TOL
    ends = sorted((nodes[o] for o in doc["outlets"]), key=lambda p: -p[1])
    assert math.dist(ends[0], (25, 16)) <= TOL and math.dist(ends[1], (20, 0)) <= TOL
    assert doc["inlet"] == "in" and len(doc["outlets"]) == 2
    widths = sorted({v["width"] for v in doc["vessels"]})
    assert len(widths) == 2
    assert abs(widths[0] - 0.6) <= 0.06 and abs(widths[1] - 0.8) <= 0.08
    # the ARC about (10, 0), radius 10: its vessels' nodes lie on the circle and every chord
    # stays within the tolerance of it
    arc = [v for v in doc["vessels"]
           if all(nodes[n][0] >= 10 - 1e-6 and nodes[n][1] <= 10 + 1e-6
                  for n in (v["from"], v["to"]))]
    assert len(arc) >= 4
    for v in arc:
        a, b = np.array(nodes[v["from"]]), np.array(nodes[v["to"]])
        for p in (a, b):
            assert abs(math.dist(p, (10, 0)) - 10) <= 1e-3
        assert 10 - math.dist((a + b) / 2, (10, 0)) <= TOL + 1e-3
    # the bulged segment of the polyline is flattened too: nodes between (14, 14) and (20, 16)
    bulge = [p for p in nodes.values() if 14 < p[0] < 20 and p[1] > 12]
    assert len(bulge) >= 2


def test_layer_filter_and_the_unknown_layer(tmp_path):
    everything, _, notes = read_dxf(Y, TOL, width_mm=0.8)
    channels, _, _ = read_dxf(Y, TOL, width_mm=0.8, layer="channels")
    assert len(everything) == len(channels) + 1  # the title LINE on "notes"
    assert all(xy[:, 1].max() < 20 for xy, _ in channels)
    assert any("TEXT" in n for n in notes)
    r = _run("network", "from-dxf", Y, "-o", tmp_path / "y.json", "--width", 0.8, "--layer",
             "vessels")
    assert r.exit_code == 2
    out = r.output.strip().splitlines()
    assert len(out) == 1 and "'vessels'" in out[0]
    assert all(name in out[0] for name in ("channels", "notes", "0"))
    assert not (tmp_path / "y.json").exists()


def test_a_line_without_a_width_needs_width(tmp_path):
    r = _run("network", "from-dxf", Y, "-o", tmp_path / "y.json", "--layer", "channels")
    assert r.exit_code == 2 and len(r.output.strip().splitlines()) == 1
    assert "--width" in r.output


def test_insunits_cm_and_units_override(tmp_path):
    doc = new_drawing(insunits=5)  # cm: the same numbers are ten times as large in mm
    y_lines(doc)
    path = tmp_path / "y-cm.dxf"
    doc.saveas(path)
    nodes = _y_document(path)["nodes"]
    assert math.dist(nodes["in"], (0, 100)) <= TOL
    assert any(math.dist(p, (250, 160)) <= TOL for p in nodes.values())
    # the widths of the polyline are drawing units too (0.6 cm); --width is mm
    lines, _, _ = read_dxf(path, TOL, width_mm=0.8, layer="channels")
    assert sorted({round(w, 6) for _, w in lines}) == [0.8, 6.0]
    nodes = _y_document(path, units="mm")["nodes"]
    assert math.dist(nodes["in"], (0, 10)) <= TOL


def test_unitless_reads_mm_with_a_note(tmp_path):
    doc = new_drawing(insunits=0)
    y_lines(doc)
    path = tmp_path / "y-0.dxf"
    doc.saveas(path)
    lines, raster = lines_from_dxf(path, TOL, width_mm=0.8, layer="channels")
    assert any("unitless" in n for n in lines.notes)
    assert any(math.dist(p, (25, 16)) <= TOL for p in lines.nodes)


def test_outline_goes_the_picture_way():
    lines, (mask, extent) = lines_from_dxf(DATA / "outline.dxf", pixel_um=20)
    doc = to_document(lines, name="t", description="t", tolerance=0.015).document
    nodes = doc["nodes"]
    ends = [nodes[doc["inlet"]], *(nodes[o] for o in doc["outlets"])]
    for want in ((0, 10), (20, 10), (10, 0)):
        assert min(math.dist(p, want) for p in ends) <= 0.05
    assert all(abs(v["width"] - 1.0) <= 0.1 for v in doc["vessels"])
    assert mask.any() and extent[1] - extent[0] >= 20 - 0.02


def test_a_hatch_is_an_outline_and_not_a_hole_in_its_own_border(tmp_path):
    doc = new_drawing()
    outline(doc)  # the closed polyline ...
    hatch = doc.modelspace().add_hatch()
    hatch.paths.add_polyline_path(T_OUTLINE, is_closed=True)  # ... filled by a HATCH
    path = tmp_path / "t-hatch.dxf"
    doc.saveas(path)
    _, outlines, _ = read_dxf(path, TOL)
    assert len(outlines) == 1
    doc = new_drawing()
    hatch = doc.modelspace().add_hatch()
    hatch.paths.add_polyline_path(T_OUTLINE, is_closed=True)
    doc.saveas(path)
    lines, _ = lines_from_dxf(path, pixel_um=20)
    assert len(lines.paths) == 3


def test_cli_from_dxf_and_a_trial(tmp_path):
    out, plot = tmp_path / "y.json", tmp_path / "y.png"
    r = _run("network", "from-dxf", Y, "-o", out, "--width", 0.8, "--layer", "channels",
             "--plot", plot)
    assert r.exit_code == 0, r.output
    assert "3 free ends:" in r.output and plot.stat().st_size > 0
    net = load_network(out)
    assert len(net.outlets) == 2
    assert "from-dxf from y-lines.dxf" in json.loads(out.read_text())["description"]
    r = _run("steer", "--headless", "--network", out, "--flow-model", "poiseuille",
             "--duration", 0.5, "--no-log")
    assert r.exit_code == 0, r.output
