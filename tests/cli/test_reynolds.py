"""The Reynolds number: one definition (core.flow.fem.reynolds_number), whoever reports it."""

from __future__ import annotations

import json

import pytest
from typer.testing import CliRunner

from swarmcli.cli.app import app
from swarmcli.core.flow.fem import LENGTH_SCALE_M, inlet_width_m, reynolds_number
from swarmcli.core.network.vessels import load_network

runner = CliRunner()

# A straight channel 2 mm wide: its inlet width (the reported Re's length scale) is not the
# solver's 1 mm unit, so a formula with the wrong length shows as a factor of two.
WIDE = {"format": "swarm-network", "version": 1, "name": "wide", "units": "mm",
        "nodes": {"in": [0, 0], "out": [8, 0]},
        "vessels": [{"from": "in", "to": "out", "width": 2.0}],
        "inlet": "in", "outlets": ["out"], "goal": "out",
        "start_regions": {"clump": {"center": [1.5, 0], "size": 0.8}}}


@pytest.fixture(autouse=True)
def own_cache(monkeypatch, tmp_path):
    monkeypatch.setenv("SWARM_CACHE_DIR", str(tmp_path / "cache"))
    monkeypatch.chdir(tmp_path)


def test_re_is_rho_v_l_over_mu_with_the_inlet_width(tmp_path):
    # by hand: 1050 kg/m^3 * 0.03 m/s * 2e-3 m / 2e-3 Pa*s = 31.5
    assert reynolds_number(0.03, 2e-3, 1050.0, 2e-3) == pytest.approx(31.5, rel=1e-12)
    (tmp_path / "wide.json").write_text(json.dumps(WIDE))
    network = load_network(str(tmp_path / "wide.json"))
    assert inlet_width_m(network) == pytest.approx(2e-3)
    assert LENGTH_SCALE_M == 1e-3  # the solver's unit: its Re is half the reported one here
    assert reynolds_number(0.03, 2e-3, 1050.0, LENGTH_SCALE_M) == pytest.approx(15.75)


def test_flow_show_of_an_analytic_field_reports_the_fem_solves_re(tmp_path):
    (tmp_path / "wide.json").write_text(json.dumps(WIDE))
    common = ["--network", "wide.json", "--flow", "0.03", "--viscosity", "2e-3",
              "--fluid-density", "1050", "--json"]
    solved = runner.invoke(app, ["flow", "solve", "--flow-model", "stokes", *common])
    assert solved.exit_code == 0, solved.stderr
    shown = runner.invoke(app, ["flow", "show", "--flow-model", "poiseuille", *common])
    assert shown.exit_code == 0, shown.stderr
    fem, analytic = json.loads(solved.stdout), json.loads(shown.stdout)
    assert fem["model"] == "stokes" and analytic["model"] == "poiseuille"
    assert fem["reynolds"] == pytest.approx(31.5, rel=1e-12)
    assert analytic["reynolds"] == fem["reynolds"]


def test_the_solvers_re_is_the_same_definition_with_one_millimetre():
    """Continuation (the solve, the cache's nearest field, a sweep's order of solves) measures
    distances in the Re of the problem without dimensions: rho v (1 mm) / mu, by hand."""
    from swarmcli.core.flow.fem import solver_reynolds_number

    assert LENGTH_SCALE_M == 1e-3
    assert solver_reynolds_number(0.02, 1e-3, 998.0) == pytest.approx(998.0 * 0.02 * 1e-3 / 1e-3)
    assert solver_reynolds_number(0.02, 1e-3, 998.0) == reynolds_number(0.02, 1e-3, 998.0,
                                                                        LENGTH_SCALE_M)
