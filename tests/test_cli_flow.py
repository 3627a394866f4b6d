"""``swarm flow`` and ``--flow-field``: solve, show, import, export, clear-cache."""

from __future__ import annotations

import json

import pytest
from typer.testing import CliRunner

from swarmcli.cli import app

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


@pytest.mark.parametrize("args, expected", [
    (("steer", "--headless", "--flow-field", "f.npz", "--flow", "0.03"),
     "flow = 0.03 m/s, but flow field f.npz has an inlet speed of 0.01 m/s"),
    (("steer", "--headless", "--flow-field", "f.npz", "--flow-model", "stokes"),
     "flow-model and flow-field exclude each other"),
    (("steer", "--headless", "--flow-field", "f.npz", "--network", "y"),
     "flow field f.npz was made for network 'straight'"),
    (("steer", "--headless", "--flow-field", "missing.npz"), "flow field missing.npz does not "
     "exist"),
    (("flow", "import", "bad.csv", "-o", "x.npz", "--network", "straight"),
     "bad.csv: no column 'v' in the header"),
    (("flow", "export", "-o", "x.txt", "--network", "straight"), "format 'txt' of x.txt; "
     "allowed: csv, npz"),
    (("flow", "solve", "--network", "straight", "--mesh-size", "0"), "mesh-size = 0 mm is out "
     "of range"),
])
def test_bad_input_gets_one_line_and_exit_code_2(args, expected):
    made = invoke("flow", "solve", "--network", "straight", "--flow", "0.01", "--flow-model",
                  "stokes", "-q", "-o", "f.npz")
    assert made.exit_code == 0, made.stderr
    with open("bad.csv", "w") as f:
        f.write("x (m),y (m),u (m/s)\n0.001,0,0.01\n")
    result = invoke(*args)
    assert result.exit_code == 2, result.output
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and expected in lines[0], lines
