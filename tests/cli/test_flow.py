"""``swarm flow`` and ``--flow-field``: solve, show, import, export, clear-cache."""

from __future__ import annotations

import json

import numpy as np
import pytest
from typer.testing import CliRunner

from swarmcli.cli.app import app
from tests.conftest import DATA

runner = CliRunner()
SHOW_KEYS = {"inlet_flux_m2_per_s", "outlet_flux_m2_per_s", "outlet_share_percent",
             "max_speed_m_per_s", "reynolds"}


@pytest.fixture(autouse=True)
def own_cache(monkeypatch, tmp_path):
    monkeypatch.setenv("SWARM_CACHE_DIR", str(tmp_path / "cache"))
    monkeypatch.chdir(tmp_path)


def invoke(*args: str):
    return runner.invoke(app, list(args))


def test_solve_shows_progress_then_comes_from_the_cache():
    first = invoke("flow", "solve", "--network", "y", "--flow", "0.06")
    assert first.exit_code == 0, first.stderr
    assert "meshing" in first.stderr and "Newton step" in first.stderr
    assert "y: navier-stokes, inlet centre-line speed 0.06 m/s, Re = 59.9" in first.stdout
    assert "solved in" in first.stdout
    second = invoke("flow", "show", "--network", "y", "--flow", "0.06", "--json")
    assert second.exit_code == 0, second.stderr
    report = json.loads(second.stdout)
    assert SHOW_KEYS <= report.keys() and report["cached"] is True
    assert set(report["outlet_flux_m2_per_s"]) == {"up", "down"}
    for share in report["outlet_share_percent"].values():
        assert share == pytest.approx(50, abs=0.5)
    assert report["reynolds"] == pytest.approx(59.88)
    assert report["max_speed_m_per_s"] == pytest.approx(0.06, rel=0.01)
    assert report["inlet_flux_m2_per_s"] == pytest.approx(2 / 3 * 0.06 * 1e-3, rel=5e-3)
    cleared = invoke("flow", "clear-cache")
    assert cleared.exit_code == 0 and cleared.stdout.startswith("removed 1 cached flow field ")


def test_plot_draws_a_png(tmp_path):
    result = invoke("flow", "show", "--network", "y", "--flow-model", "stokes", "--plot",
                    str(tmp_path / "y.png"))
    assert result.exit_code == 0, result.stderr
    data = (tmp_path / "y.png").read_bytes()
    assert data[:8] == b"\x89PNG\r\n\x1a\n" and len(data) > 20_000


def test_export_import_and_steer_with_the_field(tmp_path):
    exported = invoke("flow", "export", "--network", "straight", "--flow", "0.01", "-o",
                      "s.csv", "--stride", "2")
    assert exported.exit_code == 0, exported.stderr
    assert "wrote s.csv" in exported.stderr
    imported = invoke("flow", "import", "s.csv", "--network", "straight", "-o", "s.npz",
                      "--json")
    assert imported.exit_code == 0, imported.stderr
    report = json.loads(imported.stdout)
    assert report["model"] == "imported" and report["source"] == "s.csv"
    assert report["inlet_speed_m_per_s"] == pytest.approx(0.01, rel=5e-3)
    shown = invoke("flow", "show", "--flow-field", "s.npz", "--json")
    assert json.loads(shown.stdout)["outlet_flux_m2_per_s"] == report["outlet_flux_m2_per_s"]
    trial = invoke("steer", "--headless", "--json", "--flow-field", "s.npz", "--particles",
                   "50", "--input", "constant:300,0", "--duration", "3")
    assert trial.exit_code == 0, trial.stderr
    out = json.loads(trial.stdout)
    assert out["network"] == "straight" and out["flow_model"] == "imported"
    assert out["flow_m_per_s"] == pytest.approx(report["inlet_speed_m_per_s"])
    assert out["outlets"]["out"] > 0


@pytest.fixture(scope="module")
def inputs(tmp_path_factory):
    """Good and bad input files for the cases below, made once."""
    folder = tmp_path_factory.mktemp("flow-inputs")
    made = runner.invoke(app, ["flow", "solve", "--network", "straight", "--flow", "0.01",
                               "--flow-model", "stokes", "-q", "-o", str(folder / "f.npz")])
    assert made.exit_code == 0, made.stderr
    made = runner.invoke(app, ["flow", "export", "--flow-field", str(folder / "f.npz"), "-o",
                               str(folder / "good.csv"), "--stride", "2"])
    assert made.exit_code == 0, made.stderr
    good = (folder / "good.csv").read_text()
    (folder / "bad.csv").write_text("x (m),y (m),u (m/s)\n0.001,0,0.01\n")
    (folder / "slow.csv").write_text(good.replace("u (m/s),v (m/s)", "u (mm/s),v (mm/s)"))
    lines = good.splitlines()
    rows = [",".join(f"{float(v) * (1e3 if i < 2 else 1):.9g}" for i, v in
                     enumerate(r.split(","))) for r in lines[3:]]
    (folder / "metres.csv").write_text("x (mm),y (mm),u (m/s),v (m/s)\n" + "\n".join(
        f"{float(r.split(',')[0]) / 1e3:.9g},{float(r.split(',')[1]) / 1e3:.9g},"
        f"{r.split(',')[2]},{r.split(',')[3]}" for r in rows) + "\n")
    (folder / "empty.csv").write_text("")
    (folder / "binary.csv").write_bytes(bytes(range(256)))
    (folder / "table.npz").write_text(good)  # a CSV table under an .npz name
    (folder / "adir").mkdir()
    with np.load(folder / "f.npz") as z:
        arrays = dict(z)
    for name, change in [("version.npz", {"version": np.array("one")}),
                         ("grid.npz", {"grid": arrays["grid"][:3]}),
                         ("nan.npz", {"velocity": np.where(arrays["velocity"] > 0.009, np.nan,
                                                           arrays["velocity"])})]:
        np.savez(folder / name, **{**arrays, **change})
    return folder


@pytest.mark.parametrize("args, expected", [
    (("steer", "--headless", "--flow-field", "f.npz", "--flow", "0.03"),
     "flow = 0.03 m/s, but flow field f.npz has an inlet speed of 0.01 m/s"),
    (("steer", "--headless", "--flow-field", "f.npz", "--flow-model", "stokes"),
     "flow-model and flow-field exclude each other"),
    (("steer", "--headless", "--flow-field", "f.npz", "--mesh-size", "0.05"),
     "mesh-size and flow-field exclude each other"),
    (("steer", "--headless", "--flow-field", "f.npz", "--network", "y"),
     "flow field f.npz was made for network 'straight'"),
    (("steer", "--headless", "--flow-field", "missing.npz"), "flow field missing.npz does not "
     "exist"),
    (("steer", "--headless", "--flow-field", "good.csv"), "good.csv is not a swarm flow-field "
     "file (an NPZ archive); point tables (CSV) go through swarm flow import"),
    (("steer", "--headless", "--flow-field", "adir"), "flow field adir is a folder"),
    (("steer", "--headless", "--flow-field", "version.npz"), "version.npz: version "),
    (("steer", "--headless", "--flow-field", "grid.npz"), "grid.npz: grid must be 5 finite "
     "numbers"),
    (("steer", "--headless", "--flow-field", "nan.npz"), "nan.npz: velocity holds NaN"),
    (("flow", "import", "bad.csv", "-o", "x.npz", "--network", "straight"),
     "bad.csv: no column 'v' in the header"),
    (("flow", "import", "slow.csv", "-o", "x.npz", "--network", "straight"),
     "speeds at most 1e-05 m/s; allowed: a largest speed of at least 0.0001 m/s (are the "
     "velocities in m/s, written as mm/s?"),
    (("flow", "import", "metres.csv", "-o", "x.npz", "--network", "straight"),
     "(wrong length unit?)"),
    (("flow", "import", "empty.csv", "-o", "x.npz", "--network", "straight"),
     "empty.csv: no header line naming the columns x, y, u, v"),
    (("flow", "import", "binary.csv", "-o", "x.npz", "--network", "straight"),
     "binary.csv is a binary file"),
    (("flow", "import", "adir", "-o", "x.npz", "--network", "straight"), "adir is a folder"),
    (("flow", "import", "table.npz", "-o", "table.npz", "--network", "straight"),
     "output table.npz is an input of this command"),
    (("flow", "import", "good.csv", "-o", "f.npz", "--network", "straight"),
     "output f.npz exists already; use --force to replace it"),
    (("flow", "import", "good.csv", "-o", "good.csv"), "output good.csv: allowed: a file name "
     "ending in .npz"),
    (("flow", "solve", "--network", "straight", "-o", "field.csv"), "output field.csv: allowed: "
     "a file name ending in .npz"),
    (("flow", "export", "-o", "x.txt", "--network", "straight"), "output x.txt: allowed: a "
     "file name ending in .csv or .npz (or --format)"),
    (("flow", "export", "-o", "x.npz", "--stride", "3", "--network", "straight"),
     "--stride 3 applies to CSV tables"),
    (("flow", "export", "-o", "nodir/x.csv", "--network", "straight"), "folder nodir does not "
     "exist"),
    (("flow", "show", "--network", "straight", "--plot", "x.txt"), "--plot x.txt: unknown "
     "figure type '.txt'; allowed: .png, .svg, .pdf"),
    (("flow", "solve", "--network", "straight", "--mesh-size", "0"), "mesh-size = 0 mm is out "
     "of range"),
    (("flow", "solve", "--network", "straight", "--mesh-size", "50"), "mesh-size = 50 mm leaves "
     "0.02 elements across the 1 mm vessel in-out of network 'straight'; allowed: at most 0.25 "
     "mm"),
])
def test_bad_input_gets_one_line_and_exit_code_2(args, expected, inputs, monkeypatch):
    monkeypatch.chdir(inputs)
    result = invoke(*args)
    assert result.exit_code == 2, result.output
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and expected in lines[0], lines


def test_a_field_within_one_percent_of_the_flow_is_used(inputs, monkeypatch):
    monkeypatch.chdir(inputs)
    result = invoke("steer", "--headless", "--json", "--no-log", "--flow-field", "f.npz",
                    "--flow", "0.01005", "--particles", "20", "--duration", "0.5")
    assert result.exit_code == 0, result.stderr
    assert json.loads(result.stdout)["flow_m_per_s"] == 0.01


def test_no_cache_solves_every_time_and_keeps_nothing(tmp_path):
    for _ in range(2):
        result = invoke("flow", "solve", "--network", "straight", "--no-cache", "-q")
        assert result.exit_code == 0 and "solved in" in result.stdout
    assert not list((tmp_path / "cache").rglob("*.npz"))
    assert "solved in" in invoke("flow", "solve", "--network", "straight", "-q").stdout
    assert len(list((tmp_path / "cache").rglob("*.npz"))) == 1
    assert "from the cache" in invoke("flow", "solve", "--network", "straight", "-q").stdout
    assert "solved in" in invoke("flow", "solve", "--network", "straight", "-q",
                                 "--no-cache").stdout


# -- CFD exports (tests/data/cfd/) -----------------------------------------------------------

CFD = DATA / "cfd"


def test_import_takes_the_plane_of_a_3d_comsol_table():
    result = invoke("flow", "import", str(CFD / "comsol-duct-3d.txt"), "--network", "straight",
                    "--plane", "z=0.5", "-o", "duct.npz", "--json")
    assert result.exit_code == 0, result.stderr
    report = json.loads(result.stdout)
    assert report["dialect"] == "comsol" and report["plane"] == "z=0.5"
    assert (report["points"], report["points_used"], report["points_off_plane"]) == (468, 156,
                                                                                     312)
    assert report["inlet_speed_m_per_s"] == pytest.approx(0.0048)  # the rows at y = +-0.1 mm
    (outlet,) = report["outlet_flux_m2_per_s"].values()
    assert outlet == pytest.approx(report["inlet_flux_m2_per_s"], rel=1e-4)
    shown = invoke("flow", "show", "--flow-field", "duct.npz", "--json")
    assert json.loads(shown.stdout)["inlet_flux_m2_per_s"] == report["inlet_flux_m2_per_s"]


def test_import_counts_the_points_outside_the_fluid_and_names_the_solution():
    result = invoke("flow", "import", str(CFD / "comsol-chip.txt"), "--network", "straight",
                    "-o", "chip.npz")
    assert result.exit_code == 0, result.stderr
    assert (f"swarm: warning: 104 of 390 points of {CFD / 'comsol-chip.txt'} lie outside the "
            "fluid (NaN, or vtkValidPointMask 0) and are ignored") in result.stderr.splitlines()
    assert ("max speed 0.005 m/s; comsol table (solution q=4): 286 of 390 points used, 0 "
            "outside the network ignored, 104 outside the fluid") in result.stdout.splitlines()
    picked = invoke("flow", "import", str(CFD / "comsol-transient.csv"), "--network",
                    "straight", "--solution", "t=0.5", "-o", "t.npz", "--json")
    assert picked.exit_code == 0, picked.stderr
    report = json.loads(picked.stdout)
    assert report["solution"] == "t=0.5" and report["inlet_speed_m_per_s"] == 0.0025


@pytest.mark.parametrize("args, expected", [
    (("comsol-duct-3d.txt",), "comsol-duct-3d.txt: a 3-D table (COMSOL Dimension 3; z from "
     "0.25 to 0.75 at 3 levels: 0.25, 0.5, 0.75); swarm's flow field is 2-D"),
    (("comsol-duct-3d.txt", "--plane", "z=0.3"), "no points within 0.01 of the plane z=0.3"),
    (("comsol-transient.csv",), "comsol-transient.csv line 9: 3 solutions in one table (t=0.25,"
     " t=0.5, t=1); allowed: one, chosen with --solution (e.g. --solution 't=1')"),
    (("comsol-transient.csv", "--solution", "t=2"), "comsol-transient.csv line 9: no solution "
     "'t=2'; the table holds 3 solutions: t=0.25, t=0.5, t=1"),
    (("paraview-line.csv", "--length-unit", "m", "--velocity-unit", "m/s"), "paraview-line.csv:"
     " its 21 points lie on one line (a 1-D profile: a line sample); swarm needs a 2-D field"),
    (("openfoam-lineY_U.csv",), "openfoam-lineY_U.csv line 1: a 1-D profile (one coordinate "
     "column, 'distance': a line sample)"),
    (("paraview-slice.csv",), "the length unit is not given (ParaView's CSV names no units); "
     "give it with --length-unit"),
    (("fluent-nodes.csv", "--plane", "z=0"), "fluent-nodes.csv: --plane z=0 takes a plane of a "
     "3-D table; this one is 2-D"),
    (("fluent-nodes.csv", "--plane", "x=1"), "--plane 'x=1': allowed: z=VALUE, a number in the "
     "table's length unit (e.g. --plane z=0.5)"),
    (("fluent-nodes.csv", "--plane-tolerance", "0.1"), "--plane-tolerance applies with --plane "
     "z=VALUE"),
    (("comsol-duct-3d.txt", "--plane", "z=0.5", "--plane-tolerance", "-1"), "--plane-tolerance "
     "-1: allowed: a positive distance (the table's length unit)"),
])
def test_refused_cfd_tables_get_one_line_and_exit_code_2(args, expected):
    result = invoke("flow", "import", str(CFD / args[0]), *args[1:], "--network", "straight",
                    "-o", "x.npz")
    assert result.exit_code == 2, result.output
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and expected in lines[0], lines
