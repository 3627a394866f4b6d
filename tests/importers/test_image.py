"""from-image's pipeline on drawn pictures: geometry, widths, tapers, spurs, specks, errors."""

from __future__ import annotations

import math

import numpy as np
import pytest
from PIL import Image

from swarmcli.core.network.vessels import parse_network
from swarmcli.errors import ParameterError
from swarmcli.importers.graph import to_document
from swarmcli.importers.image import lines_from_image
from tests.importers.drawing import arc, paint, to_image

S = 0.02  # mm per pixel (20 um)
PX = S


def _save(tmp_path, mask, name="v.png", **kw):
    path = tmp_path / name
    Image.fromarray(to_image(mask, **kw)).save(path)
    return path


def _import(path, inlet="auto", outlets="auto", **kw):
    lines, mask, mm = lines_from_image(path, scale_um=kw.pop("scale_um", 20),
                                       width_mm=kw.pop("width_mm", None), **kw)
    imported = to_document(lines, name="t", description="test", inlet=inlet, outlets=outlets,
                           tolerance=0.75 * mm)
    import json

    parse_network(json.dumps(imported.document))
    return imported.document, imported.summary


def _y_mask():
    return paint((300, 500), [([(0, 3), (4, 3)], 0.6), ([(4, 3), (10, 5.5)], 0.5),
                              ([(4, 3), (10, 0.5)], 0.5)], S)


def _t_mask():
    """A T: inlet 0.8 mm, a branch up that tapers 0.8 -> 0.3 mm, a curved branch down, a dead
    end down from x = 2."""
    return paint((300, 600), [([(0, 3), (5, 3)], 0.8), ([(5, 3), (5, 6)], (0.8, 0.3)),
                              (arc((5, -1), 4, 90, 10), 0.5), ([(2, 3), (2, 1.5)], 0.4)], S)


def test_y_free_ends_and_widths(tmp_path):
    doc, summary = _import(_save(tmp_path, _y_mask()))
    nodes = doc["nodes"]
    assert math.dist(nodes["in"], (0, 3)) <= PX
    assert math.dist(nodes["o1"], (10, 5.5)) <= PX
    assert math.dist(nodes["o2"], (10, 0.5)) <= PX
    assert doc["outlets"] == ["o1", "o2"]
    inlet_vessel = next(v for v in doc["vessels"] if "in" in (v["from"], v["to"]))
    assert inlet_vessel["width"] == pytest.approx(0.6, rel=0.1)
    assert all(v["width"] == pytest.approx(0.5, rel=0.1) for v in doc["vessels"]
               if "in" not in (v["from"], v["to"]))
    assert summary["loops"] == 0
    # centre line straight: a handful of vessels, not one per pixel
    assert len(doc["vessels"]) <= 8


def test_dark_t_taper_curve_dead_end_speck(tmp_path):
    mask = _t_mask()
    mask[20:24, 500:504] = True  # a speck apart from the vessels
    doc, summary = _import(_save(tmp_path, mask, dark=True, noise=8.0), dark=True)
    roles = {e["node"]: e["role"] for e in summary["free_ends"]}
    assert sorted(roles.values()) == ["dead end", "inlet", "outlet", "outlet"]
    nodes = doc["nodes"]
    dead = next(n for n, r in roles.items() if r == "dead end")
    assert math.dist(nodes[dead], (2, 1.5 - 0.2)) <= 2 * PX  # the round tip of the dead end
    top = doc["outlets"][0]
    assert math.dist(nodes[top], (5, 6)) <= PX
    assert any("speck" in n for n in summary["notes"])
    # the taper: several segments, narrowing towards the outlet, within 10% of the drawing,
    # each as wide at a node as the next one there (width_to: no step in the wall)
    chain, ends, node = [top], [], top
    while True:
        v = next((v for v in doc["vessels"] if node in (v["from"], v["to"])
                  and ({v["from"], v["to"]} - {node}).pop() not in chain), None)
        if v is None:
            break
        other = ({v["from"], v["to"]} - {node}).pop()
        w_from, w_to = v["width"], v.get("width_to", v["width"])
        ends.append((w_from, w_to) if v["from"] == node else (w_to, w_from))  # outlet side 1st
        if other.startswith("j"):
            break
        chain.append(other)
        node = other
    assert len(ends) >= 3
    widths = [w for pair in ends for w in pair]
    assert widths == sorted(widths)  # narrowing all the way to the outlet
    assert all(a[1] == b[0] for a, b in zip(ends[:-1], ends[1:], strict=True))  # no step
    assert widths[0] < 0.5 < widths[-1]
    assert any(a != b for a, b in ends)  # it tapers
    # the curved branch: its nodes lie on the arc, within a pixel and a half
    curve = [n for n in nodes if n.startswith("n") and nodes[n][0] > 5.3]
    assert len(curve) >= 4
    for n in curve:
        assert abs(math.dist(nodes[n], (5, -1)) - 4) <= 1.5 * PX


def test_spur_pruned_and_min_branch(tmp_path):
    # a 0.25 mm stub on a 0.5 mm vessel is below 1.5 widths: pruned by default
    mask = paint((200, 500), [([(0, 2), (10, 2)], 0.5), ([(5, 2), (5, 2.5)], 0.3)], S)
    doc, summary = _import(_save(tmp_path, mask))
    assert len(summary["free_ends"]) == 2
    doc, summary = _import(_save(tmp_path, mask, "w.png"), min_branch_mm=0.05,
                           outlets="all")
    assert len(summary["free_ends"]) == 3


def test_inlet_and_outlet_choices(tmp_path):
    path = _save(tmp_path, _y_mask())
    doc, _ = _import(path, inlet="10,0.5", outlets="10,5.5")
    assert math.dist(doc["nodes"]["in"], (10, 0.5)) <= PX
    assert doc["outlets"] == ["o1"] and math.dist(doc["nodes"]["o1"], (10, 5.5)) <= PX
    roles = [v for v in doc["nodes"] if v.startswith("d")]
    assert len(roles) == 1  # the left end became a closed dead end
    with pytest.raises(ParameterError, match="chosen already"):
        _import(path, outlets="10,5.5;10,5.4")


def test_loop_is_kept(tmp_path):
    mask = paint((300, 500), [([(0, 3), (3, 3)], 0.5), ([(3, 3), (5, 4.5), (7, 3)], 0.4),
                              ([(3, 3), (5, 1.5), (7, 3)], 0.4), ([(7, 3), (10, 3)], 0.5)], S)
    doc, summary = _import(_save(tmp_path, mask))
    assert summary["loops"] == 1
    assert doc["outlets"] == ["o1"]


def test_width_mm_gives_the_scale(tmp_path):
    path = _save(tmp_path, _y_mask())
    doc, _ = _import(path, scale_um=None, width_mm=10.0)
    assert math.dist(doc["nodes"]["o1"], (10, 5.5)) <= PX


@pytest.mark.parametrize("kw, message", [
    (dict(scale_um=None), "--scale UM_PER_PIXEL or --width-mm"),
    (dict(scale_um=20, width_mm=10), "one of the two"),
    (dict(scale_um=0.0), "--scale 0"),
    (dict(scale_um=20, threshold=300.0), "--threshold 300"),
])
def test_bad_options(tmp_path, kw, message):
    path = _save(tmp_path, _y_mask())
    kw.setdefault("width_mm", None)
    with pytest.raises(ParameterError, match=message):
        lines_from_image(path, **kw)


def test_empty_and_full_images(tmp_path):
    empty = _save(tmp_path, np.zeros((50, 50), dtype=bool))
    with pytest.raises(ParameterError, match="flat grey"):
        lines_from_image(empty, scale_um=20, width_mm=None)
    with pytest.raises(ParameterError, match="no vessel pixels"):
        lines_from_image(empty, scale_um=20, width_mm=None, threshold=0.5)


def test_no_free_end_on_the_border(tmp_path):
    mask = paint((200, 400), [([(1, 2), (7, 2)], 0.5)], S)
    with pytest.raises(ParameterError, match="lies on the border"):
        _import(_save(tmp_path, mask))
    doc, _ = _import(_save(tmp_path, mask, "b.png"), outlets="all")
    assert math.dist(doc["nodes"]["in"], (1 - 0.25, 2)) <= 2 * PX


def test_a_curved_vessel_of_one_width_gets_one_width_with_no_ledges(tmp_path):
    """A vessel of one drawn width, curved (so it is split into several straight pieces) and
    noisy, gets one width for all its pieces: a width step between pieces would be a ledge on
    the wall that holds chains pressed against it."""
    curve = arc((4, 0), 4, 180, 90, n=60)  # from (0, 0) up and round to (4, 4)
    mask = paint((260, 420), [([(0, 0.0), *curve[1:], (8, 4)], 0.8)], S)
    mask = np.roll(mask, -40, axis=0)  # the curve clear of the bottom edge: (0, 0.8) ...
    doc, _ = _import(_save(tmp_path, mask, noise=25.0, seed=3))
    widths = {v["width"] for v in doc["vessels"]}
    assert len(doc["vessels"]) >= 4  # the curve is several pieces
    assert len(widths) == 1 and abs(widths.pop() - 0.8) <= 0.08


def test_a_curved_vessel_ends_where_it_meets_the_border(tmp_path):
    """A vessel that curves up to the top edge (a quarter circle, vertical where it meets it):
    along its last straight stretch the tip would stop half a width beside the vessel's
    middle and short of the edge; it is the middle of the vessel's cut by the edge instead,
    so `--outlets auto` finds it."""
    curve = arc((2, 6), 4, 270, 360, n=40)  # from (2, 2) round and up to (6, 6)
    mask = paint((300, 400), [([(0, 2), *curve[1:]], 0.8), ([(2, 2), (8, 2)], 0.6)], S)
    doc, summary = _import(_save(tmp_path, mask))
    ends = {n: doc["nodes"][n] for n in doc["outlets"]}
    assert sorted(ends) == ["o1", "o2"]  # both on the border: the top and the right edge
    top = max(ends.values(), key=lambda p: p[1])
    assert top[1] == pytest.approx(6.0, abs=1e-9) and abs(top[0] - 6.0) <= PX
    assert math.dist(min(ends.values(), key=lambda p: p[1]), (8, 2)) <= PX
    assert math.dist(doc["nodes"]["in"], (0, 2)) <= PX
