"""tree5 drawn three ways (a picture at 10 um per pixel, an SVG and a DXF of its centre lines)
and imported back: centre lines, widths and Navier-Stokes outlet shares as tree5's (issue 17).

Tolerances (issue 17, "Tests"): every imported vessel's centre line within 1.5 pixels (15 um)
of tree5's, every width within 5% of the tree5 vessel it lies along, every outlet's share of
the inlet flux within 1 percentage point of tree5's own solve. The centre-line check has no
exclusion zone: it holds on every point of every imported vessel, up to the junctions and the
free ends (the picture's junction nodes are placed where the legs' straight centre lines
cross, not where the skeleton's branches meet, and its free ends at the vessels' tips). The
junction and free-end nodes are also checked directly, within 1.5 pixels of tree5's.

Each flow solve is Navier-Stokes at 5 mm/s on a 0.2 mm mesh (about 1 s each); tree5's own
solve is shared by the three routes.
"""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from PIL import Image
from shapely.geometry import LineString, MultiLineString, Point
from typer.testing import CliRunner

from swarmcli.cli.app import app
from swarmcli.core.network.vessels import Network, load_network, parse_network

PX_MM = 0.01  # 10 um per pixel
CENTRE_PX = 1.5  # centre lines and nodes within 1.5 pixels
WIDTH_REL = 0.05  # widths within 5%
SHARE_PP = 1.0  # outlet shares within 1 percentage point
MESH_M = 0.2e-3


def _mm(p) -> tuple[float, float]:
    return (p[0] * 1000.0, p[1] * 1000.0)


@pytest.fixture(scope="module")
def tree5() -> Network:
    return load_network("tree5")


@pytest.fixture(scope="module")
def tree5_shares(tree5) -> dict[str, float]:
    return _shares(tree5)


def _shares(net: Network) -> dict[str, float]:
    from swarmcli.core.flow.field import FlowSpec, build_flow, flux_summary
    from swarmcli.core.grid.raster import rasterise

    raster = rasterise(net)
    flow = build_flow(raster, FlowSpec("navier-stokes", 0.005, mesh_size_m=MESH_M))
    return dict(flux_summary(flow, raster)["outlet_share_percent"])


def _degrees(vessels) -> dict[str, int]:
    degree: dict[str, int] = {}
    for a, b, *_ in vessels:
        degree[a] = degree.get(a, 0) + 1
        degree[b] = degree.get(b, 0) + 1
    return degree


def _frame(net: Network) -> tuple[float, float, int, int]:
    """The picture's bottom-left corner (mm, on the 10 um grid) and its size in pixels: the
    region polygon's bounding box, so that the inlet and the outlets o1, o4, o5 touch it."""
    x, y = (np.asarray(net.polygon.exterior.coords) * 1000.0).T
    x0 = math.floor(x.min() / PX_MM + 1e-9) * PX_MM
    y0 = math.floor(y.min() / PX_MM + 1e-9) * PX_MM
    return (x0, y0, math.ceil((x.max() - x0) / PX_MM - 1e-9),
            math.ceil((y.max() - y0) / PX_MM - 1e-9))


def _picture(net: Network, path) -> tuple[float, float]:
    """tree5's region polygon (its exact mitred shape) rasterised at 10 um per pixel: the
    pixels whose centres lie inside, bright on dark. Returns the picture's origin (mm)."""
    from skimage.draw import polygon

    x0, y0, w, h = _frame(net)
    mask = np.zeros((h, w), dtype=bool)
    for ring in (net.polygon.exterior, *net.polygon.interiors):
        x, y = (np.asarray(ring.coords) * 1000.0).T
        rr, cc = polygon(h - (y - y0) / PX_MM - 0.5, (x - x0) / PX_MM - 0.5, shape=mask.shape)
        mask[rr, cc] ^= True
    Image.fromarray(np.where(mask, 200, 30).astype(np.uint8)).save(path)
    return x0, y0


def _chains(net: Network) -> list[list[str]]:
    """tree5's vessels as chains from the inlet, each on to a free end (one SVG path each)."""
    below: dict[str, list[str]] = {}
    for a, b, _ in net.vessels:
        below.setdefault(a, []).append(b)
    chains, todo = [], [[net.inlet]]
    while todo:
        chain = todo.pop()
        while chain[-1] in below:
            first, *rest = below[chain[-1]]
            todo += [[chain[-1], r] for r in rest]
            chain = [*chain, first]
        chains.append(chain)
    return chains


def _svg(net: Network, path) -> tuple[float, float]:
    """The centre lines as Inkscape writes them: mm with a viewBox, one stroked <path> per
    chain, stroke-width = the vessel width. Returns the drawing's bottom-left corner (mm)."""
    x0, y0, w, h = _frame(net)
    width, height = w * PX_MM, h * PX_MM
    widths = {frozenset((a, b)): v * 1000.0 for a, b, v in net.vessels}
    paths = []
    for chain in _chains(net):
        (stroke,) = {widths[frozenset(p)] for p in zip(chain[:-1], chain[1:], strict=True)}
        pts = [_mm(net.nodes[n]) for n in chain]
        d = "M " + " L ".join(f"{x - x0:.4f},{height - (y - y0):.4f}" for x, y in pts)
        paths.append(f'    <path d="{d}" style="fill:none;stroke:#000000;'
                     f'stroke-width:{stroke:g};stroke-linecap:butt;stroke-linejoin:miter"/>')
    path.write_text(
        '<?xml version="1.0" encoding="UTF-8" standalone="no"?>\n'
        f'<svg xmlns="http://www.w3.org/2000/svg" width="{width:.2f}mm" '
        f'height="{height:.2f}mm" viewBox="0 0 {width:.2f} {height:.2f}" version="1.1">\n'
        '  <g id="layer1">\n' + "\n".join(paths) + "\n  </g>\n</svg>\n")
    return x0, y0


def _dxf(net: Network, path) -> tuple[float, float]:
    """The centre lines in a DXF (R2010, $INSUNITS 4 = mm): one LWPOLYLINE per vessel with
    its width as the constant width, in tree5's own coordinates."""
    import ezdxf

    doc = ezdxf.new("R2010")
    doc.header["$INSUNITS"] = 4
    msp = doc.modelspace()
    for a, b, w in net.vessels:
        msp.add_lwpolyline([_mm(net.nodes[a]), _mm(net.nodes[b])],
                           dxfattribs={"const_width": w * 1000.0, "layer": "vessels"})
    doc.saveas(path)
    return 0.0, 0.0


def _ends_option(net: Network, origin) -> list[str]:
    """--inlet and --outlets at tree5's inlet and outlets, in the imported file's frame (o2
    and o3 end inside the picture's frame, so auto would leave them as dead ends)."""
    def at(node):
        x, y = _mm(net.nodes[node])
        return f"{x - origin[0]:.4f},{y - origin[1]:.4f}"

    return ["--inlet", at(net.inlet), "--outlets", ";".join(at(o) for o in net.outlets)]


def _import(kind: str, source, net: Network, origin, tmp_path, *extra) -> dict:
    out = tmp_path / f"{kind}.json"
    args = ["network", f"from-{kind}", str(source), "-o", str(out), *extra,
            *_ends_option(net, origin)]
    result = CliRunner().invoke(app, args)
    assert result.exit_code == 0, result.output
    doc = json.loads(out.read_text())
    doc["nodes"] = {k: [x + origin[0], y + origin[1]] for k, (x, y) in doc["nodes"].items()}
    return doc  # in tree5's frame


def _agreement(doc: dict, net: Network, tree5_shares: dict[str, float]) -> dict[str, float]:
    """The worst centre-line distance (px), width error (relative) and outlet-share
    difference (percentage points) of the imported ``doc`` against tree5, and the worst
    distance of an imported junction or free end from tree5's."""
    nodes = {k: _mm(p) for k, p in net.nodes.items()}
    segments = [LineString([nodes[a], nodes[b]]) for a, b, _ in net.vessels]
    union = MultiLineString(segments)
    widths = [w * 1000.0 for _, _, w in net.vessels]
    worst_centre = worst_width = 0.0
    for v in doc["vessels"]:
        a, b = np.asarray(doc["nodes"][v["from"]]), np.asarray(doc["nodes"][v["to"]])
        n = max(2, math.ceil(math.dist(a, b) / (PX_MM / 2)) + 1)  # every half pixel
        for t in np.linspace(0.0, 1.0, n):
            worst_centre = max(worst_centre, Point(a + t * (b - a)).distance(union) / PX_MM)
        mid = Point((a + b) / 2)
        along = int(np.argmin([s.distance(mid) for s in segments]))
        worst_width = max(worst_width, abs(v["width"] - widths[along]) / widths[along])
    # junctions and free ends: as many as tree5's, each next to one of tree5's
    mine, theirs = _degrees((v["from"], v["to"]) for v in doc["vessels"]), _degrees(net.vessels)
    worst_node = 0.0
    for kind in (lambda d: d == 1, lambda d: d > 2):
        got = [doc["nodes"][k] for k, d in mine.items() if kind(d)]
        want = [nodes[k] for k, d in theirs.items() if kind(d)]
        assert len(got) == len(want)
        worst_node = max([worst_node, *(min(math.dist(p, q) for q in want) / PX_MM
                                        for p in got)])
    # outlets matched by position; the imported network's outlets in tree5's frame
    shares = _shares(parse_network(json.dumps(doc)))
    worst_share = 0.0
    for o, share in shares.items():
        p = doc["nodes"][o]
        match = min(net.outlets, key=lambda k: math.dist(p, nodes[k]))
        assert math.dist(p, nodes[match]) <= CENTRE_PX * PX_MM
        worst_share = max(worst_share, abs(share - tree5_shares[match]))
    assert len(shares) == len(tree5_shares)
    return {"centre_px": worst_centre, "width": worst_width, "share_pp": worst_share,
            "node_px": worst_node}


def _check(found: dict[str, float]) -> None:
    print(found)  # the measured agreement, shown with pytest -s
    assert found["centre_px"] <= CENTRE_PX, found
    assert found["node_px"] <= CENTRE_PX, found
    assert found["width"] <= WIDTH_REL, found
    assert found["share_pp"] <= SHARE_PP, found


def test_tree5_from_a_picture_at_10_um_per_pixel(tmp_path, tree5, tree5_shares):
    picture = tmp_path / "tree5.png"
    origin = _picture(tree5, picture)
    doc = _import("image", picture, tree5, origin, tmp_path, "--scale", "10")
    _check(_agreement(doc, tree5, tree5_shares))


def test_tree5_from_an_svg_drawing(tmp_path, tree5, tree5_shares):
    drawing = tmp_path / "tree5.svg"
    origin = _svg(tree5, drawing)
    doc = _import("svg", drawing, tree5, origin, tmp_path)
    _check(_agreement(doc, tree5, tree5_shares))


def test_tree5_from_a_dxf_drawing(tmp_path, tree5, tree5_shares):
    drawing = tmp_path / "tree5.dxf"
    origin = _dxf(tree5, drawing)
    doc = _import("dxf", drawing, tree5, origin, tmp_path)
    _check(_agreement(doc, tree5, tree5_shares))
