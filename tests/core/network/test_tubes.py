"""3-D networks (format version 2, issue 33 item 1): the shipped tree5-3d, the exact
projections of tubes, the one-line refusal where only 2-D runs yet, and the centre-line
imports (SWC and node/edge tables) of the same small tree giving the same network."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from typer.testing import CliRunner

from swarmcli.cli.app import app
from swarmcli.core.network.tubes import TubeNetwork, load_any, parse_tubes, summary
from swarmcli.core.network.vessels import load_network
from swarmcli.errors import NetworkError
from swarmcli.importers.centrelines import read_swc, swc_network, table_network

runner = CliRunner()


def doc(**over) -> dict:
    base = {"format": "swarm-network", "version": 2,
            "nodes": {"in": [0, 0, 0], "a": [3, 0, 4], "o": [3, 6, 4]},
            "vessels": [{"from": "in", "to": "a", "radius": 0.25},
                        {"from": "a", "to": "o", "radius": 0.5, "points": [[3, 3, 5]]}],
            "inlet": "in", "outlets": ["o"]}
    base.update(over)
    return base


def test_tree5_3d_is_tree5_bent_out_of_plane():
    net = load_any("tree5-3d")
    flat = load_network("tree5")
    assert isinstance(net, TubeNetwork) and net.outlets == flat.outlets and net.goal == "o4"
    assert len(net.tubes) == len(flat.vessels) == 9
    for t in net.tubes:
        d = t.line[-1] - t.line[0]
        assert t.length_m == pytest.approx(5e-3, rel=2e-3) and t.radius_m == pytest.approx(5e-4)
        elevation = math.degrees(math.asin(d[2] / np.linalg.norm(d)))
        assert elevation == pytest.approx(0.0 if t.start == "in" else math.copysign(30, d[2]),
                                          abs=1e-3)
    # at each bifurcation one daughter rises and the other falls
    for node in ("b1", "b2", "b3", "b4"):
        dz = [t.line[-1][2] - t.line[0][2] for t in net.tubes if t.start == node]
        assert len(dz) == 2 and dz[0] * dz[1] < 0


def test_a_tubes_projection_is_its_exact_stadium():
    net = parse_tubes(json.dumps(doc(vessels=[{"from": "in", "to": "a", "radius": 0.25}],
                                     nodes={"in": [0, 0, 0], "a": [3, 0, 4]},
                                     outlets=["a"])))
    r, along = 0.25e-3, 3e-3  # seen from above, the 5 mm tube is 3 mm long
    assert net.projection("xy").area == pytest.approx(2 * r * along + math.pi * r * r,
                                                      rel=2e-3)
    assert net.projection("xz").area == pytest.approx(2 * r * 5e-3 + math.pi * r * r, rel=2e-3)
    info = summary(net)
    np.testing.assert_allclose(info["bounding_box_mm"], [[-0.25, 3.25], [-0.25, 0.25],
                                                         [-0.25, 4.25]])


def test_points_make_a_vessel_tortuous():
    info = summary(parse_tubes(json.dumps(doc())))
    v = info["vessels"][1]
    assert v["points"] == 1 and v["length_mm"] == pytest.approx(2 * math.hypot(3, 1))
    assert v["tortuosity"] == pytest.approx(2 * math.hypot(3, 1) / 6)
    assert info["narrowest_lumen"]["diameter_mm"] == 0.5


@pytest.mark.parametrize("change,needle", [
    ({"vessels": [{"from": "in", "to": "a", "radius": 0}]}, "radius = 0"),
    ({"nodes": {"in": [0, 0], "a": [1, 1, 1], "o": [2, 2, 2]}}, "must be [x, y, z]"),
    ({"nodes": {"in": [0, 0, 0], "a": [3, 0, 4], "o": [3, 6, 4], "x": [9, 9, 9], "y": [9, 9, 8]},
      "vessels": [{"from": "in", "to": "a", "radius": 0.25},
                  {"from": "a", "to": "o", "radius": 0.5},
                  {"from": "x", "to": "y", "radius": 0.5}]}, "disconnected parts"),
    ({"outlets": ["a"]}, "must end exactly one vessel"),
    ({"version": 3}, "version 3"),
])
def test_a_broken_3d_network_is_one_line(change, needle):
    with pytest.raises(NetworkError, match=None) as e:
        parse_tubes(json.dumps(doc(**change)), "n.json")
    assert needle in str(e.value) and "\n" not in str(e.value)


def test_a_2d_only_reader_refuses_a_3d_network_in_one_line(tmp_path):
    """The 2-D loader (and the commands not yet 3-D) refuse a 3-D network in one line;
    swarm steer runs it (tests/session/test_steer_3d.py)."""
    path = tmp_path / "n.json"
    path.write_text(json.dumps(doc()))
    for spec in ("tree5-3d", str(path)):
        with pytest.raises(NetworkError, match="a 3-D network .* still to come"):
            load_network(spec)
    warm = runner.invoke(app, ["flow", "solve", "--network", str(path)])
    assert warm.exit_code == 2 and "3-D network" in warm.output and "2-D only" in warm.output
    assert len(warm.output.strip().splitlines()) == 1
    shown = runner.invoke(app, ["network", "show", str(path), "--json"])
    assert shown.exit_code == 0 and json.loads(shown.stdout)["dimensions"] == 3
    checked = runner.invoke(app, ["network", "check", str(path)])
    assert checked.exit_code == 0 and "valid: 3-D network" in checked.output
    path.write_text(json.dumps(doc(outlets=["a"])))
    broken = runner.invoke(app, ["network", "check", str(path)])
    assert broken.exit_code == 1 and "must end exactly one vessel" in broken.output


SWC = """# a small tree: root 1, a bend point 2, a junction 3, two ends
1 1 0 0 0 250 -1
2 3 3000 0 1000 250 1
3 3 6000 0 0 250 2
4 3 8000 2000 0 150 3
5 3 8000 -2000 -1500 100 3
"""
NODES = "id,pos_x,pos_y,pos_z\n1,0,0,0\n2,3000,0,1000\n3,6000,0,0\n4,8000,2000,0\n" \
        "5,8000,-2000,-1500\n"
EDGES = "node1,node2,avgRadiusAvg,length\n1,2,250,3162\n2,3,250,3162\n3,4,150,2828\n" \
        "3,5,100,3201\n"


def _geometry(d: dict) -> list:
    """A network's vessels by the coordinates of their ends, points and radius."""
    nodes = d["nodes"]
    return sorted((tuple(nodes[v["from"]]), tuple(nodes[v["to"]]), v["radius"],
                   tuple(map(tuple, v.get("points", [])))) for v in d["vessels"])


def write_vtp(path, lines: list[list[tuple[float, float, float, float]]]) -> None:
    """VMTK centre lines as vtk writes them: polylines of (x, y, z, radius) in mm, the radius
    as the point array MaximumInscribedSphereRadius, binary appended and compressed."""
    from vtkmodules.util.numpy_support import numpy_to_vtk
    from vtkmodules.vtkCommonCore import vtkPoints
    from vtkmodules.vtkCommonDataModel import vtkCellArray, vtkPolyData, vtkPolyLine
    from vtkmodules.vtkIOXML import vtkXMLPolyDataWriter

    pts, cells, radius = vtkPoints(), vtkCellArray(), []
    for line in lines:
        poly = vtkPolyLine()
        poly.GetPointIds().SetNumberOfIds(len(line))
        for k, (x, y, z, r) in enumerate(line):
            poly.GetPointIds().SetId(k, pts.InsertNextPoint(x, y, z))
            radius.append(r)
        cells.InsertNextCell(poly)
    data = vtkPolyData()
    data.SetPoints(pts)
    data.SetLines(cells)
    array = numpy_to_vtk(np.array(radius), deep=True)
    array.SetName("MaximumInscribedSphereRadius")
    data.GetPointData().AddArray(array)
    writer = vtkXMLPolyDataWriter()
    writer.SetFileName(str(path))
    writer.SetInputData(data)
    writer.SetDataModeToAppended()
    assert writer.Write() == 1


# SWC's tree as one polyline per vessel, in mm: in - bend - junction, then the two branches
VTP_LINES = [[(0, 0, 0, 0.25), (3, 0, 1, 0.25), (6, 0, 0, 0.25)],
             [(6, 0, 0, 0.25), (8, 2, 0, 0.15)], [(6, 0, 0, 0.25), (8, -2, -1.5, 0.1)]]


def test_swc_vmtk_and_node_edge_tables_of_one_tree_give_the_same_network(tmp_path):
    from swarmcli.importers.centrelines import read_vtp

    from_swc = swc_network(read_swc(SWC, "t.swc"), "t")
    from_csv = table_network(NODES, EDGES, "n.csv", "e.csv", "1", "t")
    vtp = tmp_path / "t.vtp"
    write_vtp(vtp, VTP_LINES)
    from_vtp = read_vtp(vtp)
    assert _geometry(from_swc) == _geometry(from_csv) == _geometry(from_vtp)
    assert len(from_swc["vessels"]) == 3 and from_swc["vessels"][0]["points"] == [[3, 0, 1]]
    assert len(from_swc["outlets"]) == len(from_csv["outlets"]) == 2
    net = parse_tubes(json.dumps(from_swc))
    assert net.tubes[0].radius_m == pytest.approx(0.25e-3)


@pytest.mark.parametrize("text,needle", [
    (SWC.replace("1 1 0 0 0 250 -1", "1 1 0 0 0 250 5"), "form a cycle"),
    (SWC.replace("4 3 8000 2000 0 150 3", "4 3 8000 2000 0 0 3"), "radius 0"),
    (SWC + "6 3 9 9 9 100 -1\n", "2 roots"),
    (SWC.replace("5 3 8000 -2000 -1500 100 3", "5 3 8000 -2000 -1500 100 9"),
     "parent 9 is not a point"),
    ("1 1 0 0\n", "is not 'id type x y z radius parent'"),
])
def test_bad_swc_files_are_one_line(text, needle):
    with pytest.raises(NetworkError) as e:
        read_swc(text, "t.swc")
    assert needle in str(e.value)


def test_the_import_commands_write_a_network_and_refuse_their_input(tmp_path):
    swc = tmp_path / "t.swc"
    swc.write_text(SWC)
    out = tmp_path / "t.json"
    done = runner.invoke(app, ["network", "from-swc", str(swc), "-o", str(out)])
    assert done.exit_code == 0, done.output
    assert "3-D, 4 nodes, 3 vessels" in done.output  # the bend point is a vessel's point
    assert json.loads(out.read_text())["version"] == 2
    again = runner.invoke(app, ["network", "from-swc", str(swc), "-o", str(out)])
    assert again.exit_code == 2 and "--force" in again.output
    onto = runner.invoke(app, ["network", "from-swc", str(swc), "-o", str(swc), "--force"])
    assert onto.exit_code == 2
    (tmp_path / "n.csv").write_text(NODES)
    (tmp_path / "e.csv").write_text(EDGES)
    table = tmp_path / "c.json"
    done = runner.invoke(app, ["network", "from-csv", str(tmp_path / "n.csv"), "--edges",
                               str(tmp_path / "e.csv"), "--inlet", "1", "-o", str(table)])
    assert done.exit_code == 0, done.output
    bad = runner.invoke(app, ["network", "from-csv", str(tmp_path / "n.csv"), "--edges",
                              str(tmp_path / "e.csv"), "--inlet", "3", "-o",
                              str(tmp_path / "d.json")])
    assert bad.exit_code == 2 and "ends 3 edges" in bad.output
    assert not (tmp_path / "d.json").exists()
    plot = tmp_path / "p.png"
    shown = runner.invoke(app, ["network", "show", str(table), "--plot", str(plot)])
    assert shown.exit_code == 0 and plot.read_bytes()[:4] == b"\x89PNG"


def test_overlapping_vmtk_lines_are_refused(tmp_path):
    from swarmcli.importers.centrelines import read_vtp

    vtp = tmp_path / "o.vtp"  # one line per outlet from the inlet, before branch splitting
    write_vtp(vtp, [[(0, 0, 0, 0.2), (3, 0, 0, 0.2), (5, 2, 0, 0.2)],
                    [(0, 0, 0, 0.2), (3, 0, 0, 0.2), (5, -2, 0, 0.2)]])
    with pytest.raises(NetworkError, match="start together and run along each other"):
        read_vtp(vtp)
    done = runner.invoke(app, ["network", "from-vtp", str(vtp), "-o", str(tmp_path / "o.json")])
    assert done.exit_code == 2 and len(done.output.strip().splitlines()) == 1
    text = tmp_path / "x.vtp"
    text.write_text("not xml at all")
    done = runner.invoke(app, ["network", "from-vtp", str(text), "-o", str(tmp_path / "x.json")])
    assert done.exit_code == 2 and "not a VTK XML PolyData" in done.output
