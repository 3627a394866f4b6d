"""Point tables as CFD tools write them (tests/data/cfd/): dialects, solutions, planes, NaN."""

from __future__ import annotations

import importlib.util

import numpy as np
import pytest

from swarmcli.core.flow.cfd_field import same_solution
from swarmcli.core.flow.cfd_tables import read_text_table
from swarmcli.core.flow.imported import parse_table
from swarmcli.errors import FlowFieldError
from tests.conftest import DATA

CFD = DATA / "cfd"
U = 0.005  # m/s: the centre-line speed of every table (make_cfd_tables.py)
ENCODING = {"comsol-transient.csv": "cp1252", "comsol-duct-3d.txt": "utf-8-sig"}
SI = {"length_unit": "m", "velocity_unit": "m/s"}


def text_of(name: str) -> str:
    return (CFD / name).read_bytes().decode(ENCODING.get(name, "utf-8"))


def poiseuille(xy: np.ndarray, factor: float = 1.0) -> np.ndarray:
    return np.column_stack([factor * U * (1 - (2 * xy[:, 1] / 1e-3) ** 2), 0 * xy[:, 1]])


def parse(name: str, **options):
    return parse_table(text_of(name), name, **options)


def test_the_committed_tables_are_what_their_script_writes(tmp_path):
    spec = importlib.util.spec_from_file_location("make_cfd_tables", CFD / "make_cfd_tables.py")
    assert spec is not None and spec.loader is not None
    script = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(script)
    script.main(tmp_path)
    for name in script.FILES:
        assert (tmp_path / name).read_bytes() == (CFD / name).read_bytes(), name


@pytest.mark.parametrize("name, options, dialect, points, used, units, factor", [
    ("comsol-chip.txt", {}, "comsol", 390, 286, ("mm", "m/s"), 1.0),
    ("comsol-transient.csv", {"solution": "t=0.5"}, "comsol", 286, 286, ("µm", "m/s"), 0.5),
    ("comsol-duct-3d.txt", {"plane": 0.5}, "comsol", 468, 156, ("mm", "µm/s"), 1.0),
    ("paraview-slice.csv", SI, "paraview", 338, 286, ("m", "m/s"), 1.0),
    ("openfoam-cloud_U.csv", {}, "openfoam", 125, 125, ("m", "m/s"), 1.0),
    ("openfoam-zNormal_U.raw", {}, "openfoam", 125, 125, ("m", "m/s"), 1.0),
    ("fluent-nodes.csv", {}, "fluent", 156, 156, ("m", "m/s"), 1.0),
    ("fluent-nodes.txt", {}, "fluent", 156, 156, ("m", "m/s"), 1.0),
])
def test_each_dialect_reads_the_known_field_with_its_own_names(name, options, dialect, points,
                                                                used, units, factor):
    xy, uv, info = parse(name, **options)
    assert info["dialect"] == dialect and info["points"] == points and len(xy) == used
    assert (info["length_unit"], info["velocity_unit"]) == units
    # every point in metres on the straight vessel, every velocity the Poiseuille flow's
    assert xy[:, 0].min() >= 0 and xy[:, 0].max() <= 0.01 + 1e-12
    assert np.abs(xy[:, 1]).max() <= 0.5e-3 + 1e-12
    np.testing.assert_allclose(uv, poiseuille(xy, factor), rtol=1e-9, atol=1e-12)


def test_comsol_header_block_and_aligned_columns_as_comsol_writes_them():
    table = read_text_table(text_of("comsol-chip.txt"), "chip")
    assert table.meta["model"] == "chip.mph" and table.meta["dimension"] == "2"
    assert table.meta["length unit"] == "mm" and table.meta["version"] == "COMSOL 5.4.0.225"
    assert table.header_line == 9
    assert [(c.name, c.unit, c.solution, c.role) for c in table.columns] == [
        ("x", None, None, "x"), ("y", None, None, "y"), ("meshelement", None, "q=4", None),
        ("u", "m/s", "q=4", "u"), ("v", "m/s", "q=4", "v"), ("spf.U", "m/s", "q=4", None),
        ("p", "Pa", "q=4", None)]
    # the issue's header, columns two spaces apart: five columns, not nine
    issue = ("% x  y  meshelement @ q=4  u (m/s) @ q=4  v (m/s) @ q=4\n"
             "0.001  0  17  0.004  0\n0.002  0.0001  18  NaN  NaN\n")
    table = read_text_table(issue, "issue")
    assert [c.name for c in table.columns] == ["x", "y", "meshelement", "u", "v"]
    xy, uv, info = parse_table(issue, "issue", length_unit="m")
    assert info["points_outside_fluid"] == 1 and info["solution"] == "q=4"
    np.testing.assert_array_equal(uv, [[0.004, 0]])
    # single spaces: a unit or a descriptor belongs to the name before it
    table = read_text_table("% x y u [mm/s] @ U_in=0.01 v [mm/s] @ U_in=0.01\n1 2 3 4\n", "s")
    assert [(c.name, c.unit, c.solution) for c in table.columns] == [
        ("x", None, None), ("y", None, None), ("u", "mm/s", "U_in=0.01"),
        ("v", "mm/s", "U_in=0.01")]


def test_nan_rows_are_points_outside_the_fluid_dropped_and_counted():
    xy, _, info = parse("comsol-chip.txt")
    assert info["points_outside_fluid"] == 104 == 390 - len(xy)  # |y| = 0.6, 0.7 mm
    xy, _, info = parse("paraview-slice.csv", **SI)
    assert info["points_outside_fluid"] == 52  # vtkValidPointMask 0 in the margin
    assert np.abs(xy[:, 1]).max() <= 0.5e-3 + 1e-12


def test_several_solutions_are_refused_unless_one_is_chosen():
    with pytest.raises(FlowFieldError) as e:
        parse("comsol-transient.csv")
    assert str(e.value) == ("comsol-transient.csv line 9: 3 solutions in one table (t=0.25, "
                            "t=0.5, t=1); allowed: one, chosen with --solution (e.g. "
                            "--solution 't=1')")
    for solution, factor in (("t=0.25", 0.25), ("t = 0.50", 0.5), ("t=1.0", 1.0)):
        xy, uv, info = parse("comsol-transient.csv", solution=solution)
        np.testing.assert_allclose(uv, poiseuille(xy, factor), rtol=1e-9, atol=1e-12)
    assert info["solution"] == "t=1"
    with pytest.raises(FlowFieldError, match=r"line 9: no solution 't=2'; the table holds 3 "
                                             r"solutions: t=0.25, t=0.5, t=1$"):
        parse("comsol-transient.csv", solution="t=2")
    with pytest.raises(FlowFieldError, match="holds one solution, without an @ descriptor"):
        parse("fluent-nodes.csv", solution="t=2")


def test_solution_descriptors_compare_by_name_and_number():
    assert same_solution("t=0.5", "t = 0.50") and same_solution("t=5E-1", "t=0.5")
    assert same_solution("U_in=0.01, p0=2", "U_in=1e-2,p0=2.0")
    assert same_solution("1.8 1", "1.8 1.0")
    assert not same_solution("t=0.5", "T=0.5") and not same_solution("t=0.5", "t=0.25")
    assert not same_solution("U_in=0.01, p0=2", "U_in=0.01")


def test_a_3d_table_is_refused_unless_a_plane_is_chosen():
    with pytest.raises(FlowFieldError) as e:
        parse("comsol-duct-3d.txt")
    assert str(e.value) == (
        "comsol-duct-3d.txt: a 3-D table (COMSOL Dimension 3; z from 0.25 to 0.75 at 3 levels: "
        "0.25, 0.5, 0.75); swarm's flow field is 2-D and a 3-D table is never flattened: choose "
        "a plane with --plane z=VALUE, in the table's length unit (e.g. --plane z=0.5)")
    centre, uv, info = parse("comsol-duct-3d.txt", plane=0.5)
    assert info["plane"] == "z=0.5" and info["points_off_plane"] == 312
    assert info["w_share"] == 0.0  # w is 0 in the centre plane
    quarter, uv_quarter, _ = parse("comsol-duct-3d.txt", plane=0.25)
    np.testing.assert_array_equal(quarter, centre)
    np.testing.assert_allclose(uv_quarter, 0.75 * uv, rtol=1e-12, atol=1e-15)
    # the default tolerance is 0.1% of the table's extent in x and y (10 mm): 0.01 mm
    with pytest.raises(FlowFieldError, match=r"no points within 0.01 of the plane z=0.3 \(the "
                                             r"table's length unit\); its z runs from 0.25"):
        parse("comsol-duct-3d.txt", plane=0.3)
    _, near, info = parse("comsol-duct-3d.txt", plane=0.3, plane_tolerance=0.06)
    np.testing.assert_allclose(near, uv_quarter, rtol=1e-12)  # the level z=0.25
    # a slab over every level: of the points that share x and y, the nearest the plane
    _, slab, info = parse("comsol-duct-3d.txt", plane=0.45, plane_tolerance=0.4)
    np.testing.assert_allclose(slab, uv, rtol=1e-12)
    assert info["points_off_plane"] == 312


def test_a_table_in_one_plane_is_2d_and_a_plane_of_a_2d_table_is_refused():
    _, _, info = parse("openfoam-zNormal_U.raw")  # a cutting plane of a 3-D case
    assert info["plane"] == "z=0.0005"
    _, _, info = parse("openfoam-cloud_U.csv", plane=5e-5)
    assert info["points_off_plane"] == 0
    with pytest.raises(FlowFieldError, match=r"--plane z=0.5 takes a plane of a 3-D table; "
                                             r"this one is 2-D \(no z column in line 1"):
        parse("fluent-nodes.csv", plane=0.5)
    text = "% Dimension: 3\n% x y u (m/s) v (m/s)\n0 0 0.01 0\n"
    with pytest.raises(FlowFieldError, match="line 2: COMSOL Dimension 3 but no column z"):
        parse_table(text, "t", length_unit="m")


def test_w_that_crosses_the_plane_is_warned_of():
    rows = ["% Dimension: 3", "% Length unit: mm", "% x y z u (m/s) v (m/s) w (m/s)"]
    for z in (0.25, 0.5):
        for x in range(3):
            for y in range(3):
                rows.append(f"{x} {y} {z} 0.01 0 {0.002 if z == 0.25 else 0}")
    said: list[str] = []
    parse_table("\n".join(rows), "w.txt", plane=0.25, warn=said.append)
    assert said == ["w.txt: w reaches 20% of the largest in-plane speed in the plane z=0.25; "
                    "the 2-D field leaves w out (w is 0 in a plane of symmetry, such as the "
                    "centre plane of a channel)"]
    said.clear()
    parse_table("\n".join(rows), "w.txt", plane=0.5, warn=said.append)
    assert said == []


@pytest.mark.parametrize("name, options, expected", [
    ("paraview-line.csv", SI, "paraview-line.csv: its 21 points lie on one line (a 1-D "
     "profile: a line sample); swarm needs a 2-D field"),
    ("openfoam-lineY_U.csv", {}, "openfoam-lineY_U.csv line 1: a 1-D profile (one coordinate "
     "column, 'distance': a line sample); swarm needs a 2-D field"),
])
def test_a_1d_profile_is_refused(name, options, expected):
    with pytest.raises(FlowFieldError) as e:
        parse(name, **options)
    assert str(e.value).startswith(expected)


def test_other_1d_tables_and_other_comsol_formats_are_refused():
    with pytest.raises(FlowFieldError, match=r"line 2: a 1-D profile \(COMSOL Dimension 1\)"):
        parse_table("% Dimension: 1\n% x u (m/s) v (m/s)\n0 1 2\n", "d1")
    with pytest.raises(FlowFieldError, match="one coordinate column, 'x'"):
        parse_table("x,U_0,U_1,U_2\n0,1,0,0\n", "axis-x")
    # the points of one plane of a 3-D table may lie on one line: a vertical slice
    slice_3d = "x,y,z,U_0,U_1,U_2\n" + "".join(
        f"{x},0,{z},0.01,0,0\n" for x in (0.001, 0.002, 0.003) for z in (0.0, 0.001))
    with pytest.raises(FlowFieldError, match=r"its 3 points in the plane z=0 lie on one line"):
        parse_table(slice_3d, "vertical", plane=0.0)
    with pytest.raises(FlowFieldError, match=r"s.txt line 2: a COMSOL sectionwise or grid "
                                             r"export \('% Coordinates'\); allowed: the "
                                             r"spreadsheet format"):
        parse_table("% Model: a.mph\n% Coordinates\n0 0\n1 0\n", "s.txt")


def test_variants_of_each_tool_read_alike():
    # ParaView 5.10 and later name components Points_0 and U_0
    slice_text = text_of("paraview-slice.csv")
    newer = slice_text.replace('"Points:', '"Points_').replace('"U:', '"U_')
    a, b = parse_table(slice_text, "a", **SI), parse_table(newer, "b", **SI)
    np.testing.assert_array_equal(a[0], b[0])
    np.testing.assert_array_equal(a[1], b[1])
    assert b[2]["dialect"] == "paraview"
    # Fluent's fixed width: fields may touch when a minus sign fills the column
    fixed = text_of("fluent-nodes.txt").replace(" -", "-")
    assert "E-03-" in fixed
    c, d = parse("fluent-nodes.txt"), parse_table(fixed, "fixed")
    np.testing.assert_array_equal(c[0], d[0])
    np.testing.assert_array_equal(c[1], d[1])
    # CRLF or LF
    e = parse_table(text_of("comsol-chip.txt").replace("\n", "\r\n"), "crlf")
    np.testing.assert_array_equal(e[1], parse("comsol-chip.txt")[1])


def test_units_of_the_tools():
    # OpenFOAM and Fluent write SI; the options say otherwise where a case was meshed in mm
    xy, _, info = parse("openfoam-cloud_U.csv", length_unit="mm")
    assert info["length_unit"] == "mm" and xy[:, 0].max() == pytest.approx(0.0098e-3)
    with pytest.raises(FlowFieldError, match=r"the length unit is not given \(ParaView's CSV "
                                             r"names no units\); give it with --length-unit"):
        parse("paraview-slice.csv")
    # micro as the Greek letter (U+03BC) is the micro sign (U+00B5)
    _, uv, info = parse_table("x (\u03bcm),y (\u03bcm),u (mm/s),v (mm/s)\n1,2,3,4\n", "mu")
    assert info["length_unit"] == "µm"
    np.testing.assert_allclose(uv, [[3e-3, 4e-3]])


def test_infinite_values_and_text_are_refused_with_their_line():
    lines = text_of("comsol-chip.txt").splitlines()
    n = next(i for i, line in enumerate(lines) if line[:1].isdigit() and "NaN" not in line)
    cells = lines[n].split()
    lines[n] = "  ".join(cells[:3] + ["Infinity"] + cells[4:])  # u, as Java writes it
    with pytest.raises(FlowFieldError, match=rf"1 rows hold infinite values, the first at line "
                                             rf"{n + 1} \(u\); allowed: numbers, or NaN"):
        parse_table("\n".join(lines), "inf")
    bad = text_of("fluent-nodes.csv").replace(" 4.800000000E-03,", "     fast,", 1)
    with pytest.raises(FlowFieldError, match="bad line 2: x-coordinate = 'fast' is not a "
                                             "number"):
        parse_table(bad, "bad")
    short = "x (m),y (m),u (m/s),v (m/s)\n0.001,0,0.01,0\n0.002,0,0.01\n"
    with pytest.raises(FlowFieldError, match=r"short line 3: 3 values; the header \(line 1\) "
                                             "names 4 columns: x, y, u, v"):
        parse_table(short, "short")
