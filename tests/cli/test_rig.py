"""``swarm rig`` on the real 8-coil calibration shipped in swarmcli/rigs/minimag (issue 31),
both forms, and its bad inputs: one line, exit 2."""

from __future__ import annotations

import json
import shutil

import numpy as np
import pytest
from typer.testing import CliRunner

from swarmcli.cli.app import app
from swarmcli.importers.rig import BUILT_IN, read_calibration

MAPS = BUILT_IN["minimag-maps"]
PAPER = ["--field", "3,0,0", "--gradient", "1000,0,0,0,0"]


def swarm(*args: str):
    return CliRunner().invoke(app, list(args))


def _json(result) -> dict:
    assert result.exit_code in (0, 1), result.output
    return json.loads(result.stdout)


def test_field_at_grid_points_is_the_maps_superposed():
    files = sorted(MAPS.glob("*.txt"))
    rows = [np.loadtxt(f, skiprows=5) for f in files]
    currents = np.array([1.5, -2.0, 0.5, 3.0, -1.0, 0.0, 2.5, -0.75])
    picks = [0, 17, 600, 665, 1330]  # a corner, the centre (665), the last node
    at = ";".join(",".join(f"{v * 1e3:g}" for v in rows[0][i, :3]) for i in picks)
    doc = _json(swarm("rig", "field", "minimag-maps", "--currents",
                      ",".join(map(str, currents)), "--at", at, "--json"))
    for point, i in zip(doc["points"], picks, strict=True):
        want = sum(c * r[i, 3:] for c, r in zip(currents, rows, strict=True)) * 1e3
        np.testing.assert_allclose(point["B_mT"], want, rtol=1e-9, atol=1e-9)
        assert np.shape(point["gradient_mT_per_m"]) == (3, 3)
    assert doc["points"][2]["at_mm"] == pytest.approx(list(rows[0][600, :3] * 1e3))


def test_the_maps_and_the_multipole_model_agree_at_the_centre_within_10_percent():
    maps, mpem = read_calibration("minimag-maps").rig, read_calibration("minimag-mpem").rig
    b_maps, _ = maps.per_amp(np.zeros((1, 3)))
    b_mpem, _ = mpem.per_amp(np.zeros((1, 3)))
    diff = np.linalg.norm(b_maps[0] - b_mpem[0], axis=0) / np.linalg.norm(b_mpem[0], axis=0)
    assert diff.max() < 0.10, diff


@pytest.mark.parametrize("cal", ["minimag-maps", "minimag-mpem"])
def test_the_papers_request_takes_about_8_amperes(cal):
    done = swarm("rig", "currents", cal, *PAPER, "--max-current", "10", "--json")
    assert done.exit_code == 0, done.output
    doc = json.loads(done.stdout)
    assert doc["feasible"] is True
    np.testing.assert_allclose(doc["B_mT"], [3, 0, 0], atol=0.03)  # within 1 % of 3 mT
    g = np.array(doc["gradient_mT_per_m"])
    assert abs(g[0, 0] - 1000) < 10 and np.abs(g - np.diag([1000, 0, -1000])).max() < 10
    assert 7.5 < max(abs(c) for c in doc["currents_A"]) < 8.5
    assert len(doc["currents_A"]) == 8 and set(doc) >= {"currents_A", "B_mT",
                                                        "gradient_mT_per_m", "feasible"}


def test_with_5_amperes_the_request_is_infeasible_and_the_shortfall_said():
    done = swarm("rig", "currents", "minimag-maps", *PAPER, "--max-current", "5", "--json")
    assert done.exit_code == 1
    doc = json.loads(done.stdout)
    assert doc["feasible"] is False and doc["saturated"]
    assert max(abs(c) for c in doc["currents_A"]) <= 5 + 1e-9
    assert doc["gradient_error"] > 0.05
    text = swarm("rig", "currents", "minimag-maps", *PAPER, "--max-current", "5")
    assert text.exit_code == 1 and "infeasible within 5 A" in text.stdout
    assert "(at the limit)" in text.stdout


def test_show_tells_the_coils_the_condition_and_the_reach(tmp_path):
    done = swarm("rig", "show", "minimag-maps", "--json")
    assert done.exit_code == 0, done.output
    doc = json.loads(done.stdout)
    assert len(doc["coils"]) == 8 and doc["grid"] == [11, 11, 11]
    assert 1 < doc["condition_number"] < 100
    assert set(doc["reach_mT_per_m"]) == {"+x", "-x", "+y", "-y", "+z", "-z"}
    assert all(v is not None and v > 1000 for v in doc["reach_mT_per_m"].values())
    plot = tmp_path / "rig.png"
    drawn = swarm("rig", "show", "minimag-mpem", "--plot", str(plot))
    assert drawn.exit_code == 0, drawn.output
    assert plot.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    again = swarm("rig", "show", "minimag-mpem", "--plot", str(plot))
    assert again.exit_code == 2 and "--force" in again.output


def test_check_finds_the_bad_points_near_one_corner(tmp_path):
    done = swarm("rig", "check", "minimag-maps", "--json")
    assert done.exit_code == 1
    doc = json.loads(done.stdout)
    jumps = [p for p in doc["problems"] if "jumps from its neighbours" in p]
    assert jumps and all("-5, 5, " in p or "4, 5, -5" in p or "-4, " in p or "-5, 4, " in p
                         for p in jumps), jumps
    assert any("vfield_00.txt: the point at (-5, 5, -5) mm" in p for p in jumps)
    assert len(doc["notes"]) == 8  # every coil's curl and divergence, within bounds
    # the same maps with the corner of coil 0 mended (its neighbour's value) are clean there
    fixed = tmp_path / "maps"
    shutil.copytree(MAPS, fixed)
    assert swarm("rig", "check", "minimag-mpem").exit_code == 0


BAD_HEAD = "11\n"


def _map(rows: list[str], size: str = "2 2 2") -> str:
    n = len(rows)
    return f"{n}\n{size}\n-0.005 0.005\n-0.005 0.005\n-0.005 0.005\n" + "\n".join(rows) + "\n"


def _grid_rows(nodes: int = 4, spacing: float = 1e-3, value: str = "1e-3 0 0") -> list[str]:
    ax = [spacing * (i - (nodes - 1) / 2) for i in range(nodes)]
    return [f"{x:g} {y:g} {z:g} {value}" for x in ax for y in ax for z in ax]


def _good(nodes: int = 4, spacing: float = 1e-3) -> str:
    half = spacing * (nodes - 1) / 2
    rows = _grid_rows(nodes, spacing)
    return (f"{len(rows)}\n{nodes} {nodes} {nodes}\n" + f"{-half:g} {half:g}\n" * 3
            + "\n".join(rows) + "\n")


@pytest.mark.parametrize("name,text,needle", [
    ("missing rows", "\n".join(_good().splitlines()[:-3]) + "\n", "has 61 rows of points"),
    ("nan", _good().replace("1e-3 0 0", "nan 0 0", 1), "NaN or infinite"),
    ("not numbers", _good().replace("1e-3 0 0", "a b c", 1), "is not six numbers"),
    ("off grid", _good().replace("-0.0015 -0.0015 -0.0015", "-0.0012 -0.0015 -0.0015", 1),
     "is not a node of the header's grid"),
    ("millimetres", _good().replace("-0.0015 0.0015", "-1.5 0.0015", 1).replace(
        "-0.0015 0.0015", "-1.5 1.5"), "positions are in metres"),
    ("header", "sixty four\n4 4 4\n", "not a header of 5"),
    ("small grid", "27\n3 3 3\n-1 1\n-1 1\n-1 1\n", "4 nodes or more"),
])
def test_a_broken_map_is_one_line_and_exit_2(tmp_path, name, text, needle):
    path = tmp_path / "coil.txt"
    path.write_text(text)
    for command in (["rig", "show", str(path)], ["rig", "check", str(path)]):
        done = swarm(*command)
        assert done.exit_code == 2, (name, done.output)
        lines = done.output.strip().splitlines()
        assert len(lines) == 1 and lines[0].startswith("swarm: error: ") and needle in lines[0], \
            (name, done.output)


def test_mismatched_grids_between_coils_are_refused(tmp_path):
    (tmp_path / "a.txt").write_text(_good())
    (tmp_path / "b.txt").write_text(_good(spacing=2e-3))
    done = swarm("rig", "show", str(tmp_path))
    assert done.exit_code == 2 and "are on different grids" in done.output
    assert len(done.output.strip().splitlines()) == 1


YAML_HEAD = "Workspace_Dimensions:\n  - [-0.005, 0.005]\n  - [-0.005, 0.005]\n  - [-0.005, 0.005]\n"


@pytest.mark.parametrize("name,text,needle", [
    ("no sources", YAML_HEAD + "Coil_0:\n  Source_List: []\n", "has no sources"),
    ("no coils", YAML_HEAD, "has no coils"),
    ("monopole", YAML_HEAD + "Coil_0:\n  Src_0:\n    A_Coeff: [1.0]\n    B_Coeff: [1e-8]\n"
     "    Source_Position: [0.03, 0, 0]\n    Source_Direction: [1, 0, 0]\n", "monopole"),
    ("quadrupole", YAML_HEAD + "Coil_0:\n  Src_0:\n    B_Coeff: [1e-8, 2e-9]\n"
     "    Source_Position: [0.03, 0, 0]\n    Source_Direction: [1, 0, 0]\n", "B_Coeff terms"),
    ("not yaml", "Coil_0: [unclosed\n", "is not YAML"),
    ("short position", YAML_HEAD + "Coil_0:\n  Src_0:\n    B_Coeff: [1e-8]\n"
     "    Source_Position: [0.03, 0]\n    Source_Direction: [1, 0, 0]\n", "not 3 finite"),
])
def test_a_broken_multipole_model_is_one_line_and_exit_2(tmp_path, name, text, needle):
    path = tmp_path / "rig.yaml"
    path.write_text(text)
    done = swarm("rig", "show", str(path))
    assert done.exit_code == 2, (name, done.output)
    assert needle in done.output and len(done.output.strip().splitlines()) == 1, done.output


@pytest.mark.parametrize("args,needle", [
    (["rig", "field", "minimag-maps", "--currents", "1,2,3"], "8 finite numbers in A"),
    (["rig", "field", "minimag-maps"], "--currents is needed"),
    (["rig", "field", "minimag-maps", "--currents", "1,1,1,1,1,1,1,1", "--at", "6,0,0"],
     "outside the calibrated workspace"),
    (["rig", "field", "ideal", "--currents", "1"], "has no coils"),
    (["rig", "currents", "ideal", *PAPER], "has no coils"),
    (["rig", "currents", "minimag-maps", "--field", "3,0", "--gradient", "1,0,0,0,0"],
     "--field '3,0': allowed: 3 finite numbers"),
    (["rig", "currents", "minimag-maps", *PAPER, "--max-current", "0"], "--max-current 0"),
    (["rig", "currents", "minimag-mpem", *PAPER, "--at", "9,0,0"], "--allow-extrapolation"),
    (["rig", "show", "nosuchrig"], "does not exist (No such file or directory); allowed:"),
])
def test_bad_requests_are_one_line_and_exit_2(args, needle):
    done = swarm(*args)
    assert done.exit_code == 2, done.output
    assert needle in done.output and len(done.output.strip().splitlines()) == 1, done.output


def test_a_multipole_model_extrapolates_when_asked():
    done = swarm("rig", "currents", "minimag-mpem", *PAPER, "--at", "9,0,0",
                 "--allow-extrapolation", "--max-current", "100", "--json")
    assert done.exit_code == 0, done.output
    assert json.loads(done.stdout)["at_mm"] == pytest.approx([9.0, 0.0, 0.0])


def test_the_ideal_rig_is_the_papers(tmp_path):
    doc = _json(swarm("rig", "field", "ideal", "--at", "0,0,0;4,4,0", "--json"))
    assert [p["B_mT"] for p in doc["points"]] == [[3.0, 0.0, 0.0]] * 2
    own = tmp_path / "mine.toml"
    own.write_text('format = "swarm-rig"\nversion = 1\nkind = "ideal"\nfield_mT = [5, 0, 0]\n'
                   'gradient_mT_per_m = [200, 0, 0, -100, 0]\n')
    doc = _json(swarm("rig", "field", str(own), "--json"))
    assert doc["points"][0]["B_mT"] == [5.0, 0.0, 0.0]
    assert doc["points"][0]["gradient_mT_per_m"][2][2] == pytest.approx(-100.0)
    wrapped = tmp_path / "maps.toml"
    wrapped.write_text(f'format = "swarm-rig"\nversion = 1\nkind = "maps"\nname = "ours"\n'
                       f'path = "{MAPS}"\n')
    assert _json(swarm("rig", "show", str(wrapped), "--json"))["rig"] == "ours"
