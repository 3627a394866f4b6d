"""The physics options (README, Physics options): mobility models, saturating magnetization
laws and floor friction, against their closed forms; the defaults stay the paper's."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from typer.testing import CliRunner

from swarmcli.cli.app import app
from swarmcli.core.engine.simulation import Simulation
from swarmcli.core.model.params import Params, initial_susceptibility
from swarmcli.errors import ParameterError

ETA, D, N, RHO, RHO_F = 1e-3, 75e-9, 12000, 4800.0, 998.0
M3 = 1 + 19 * 30**0.16  # eq. 5 at 3 mT, emu/g
G = 1.0  # T/m: 1000 mT/m


def speed(**kw) -> float:
    """The drift speed (m/s) at 3 mT along a gradient of 1000 mT/m in +x."""
    p = Params(gradient_limit_T_per_m=1.0, **kw)
    vx, vy = p.derived.drift(G, 0.0)
    assert vy == pytest.approx(0.0, abs=1e-20)
    return vx


def test_each_mobility_model_gives_its_closed_form_drift():
    cylinder = math.pi / 4 * D**3 * N  # the chain's true volume
    force = cylinder * M3 * RHO * G
    assert speed() == pytest.approx(1.822e-3, rel=1e-3)  # the paper, Table 1
    assert speed(mobility="paper-volume") == pytest.approx(force / (3 * math.pi * ETA * D))
    assert speed(mobility="paper-volume") == pytest.approx(speed() / 2)  # eq. 3 takes 2x V
    sphere = D * (1.5 * N) ** (1 / 3)
    assert speed(mobility="sphere") == pytest.approx(force / (3 * math.pi * ETA * sphere))
    sigma = math.log(2 * N)  # Broersma's long rod, along its axis
    gamma = 0.807 + 0.15 / sigma + 13.5 / sigma**2 - 37 / sigma**3 + 22 / sigma**4
    rod = force / (2 * math.pi * ETA * N * D / (sigma - gamma))
    assert speed(mobility="rod") == pytest.approx(rod) and rod == pytest.approx(1.04e-6, rel=0.01)
    dia, phi = 20e-6, 0.5
    assert speed(mobility="aggregate", aggregate_diameter_m=dia, aggregate_fraction=phi) == \
        pytest.approx(phi * dia**2 * M3 * RHO * G / (18 * ETA))


def test_a_rod_of_fixed_axis_moves_slower_across_it():
    p = Params(mobility="rod", field_angle_deg=30.0, gradient_limit_T_per_m=1.0)
    axis = np.array([math.cos(math.radians(30)), math.sin(math.radians(30))])
    normal = np.array([-axis[1], axis[0]])
    along = np.dot(p.derived.drift(*axis), axis)
    across = np.dot(p.derived.drift(*normal), normal)
    sigma = math.log(2 * N)
    g_along = 0.807 + 0.15 / sigma + 13.5 / sigma**2 - 37 / sigma**3 + 22 / sigma**4
    g_across = -0.193 + 0.15 / sigma + 8.1 / sigma**2 - 18 / sigma**3 + 9 / sigma**4
    assert along / across == pytest.approx(2 * (sigma - g_along) / (sigma - g_across))
    assert along == pytest.approx(speed(mobility="rod"))
    vx, vy = p.derived.drift(1.0, 0.0)  # a gradient along x drives it toward its axis too
    assert vy > 0 and vx > 0


def test_floor_friction_holds_chains_below_its_threshold_gradient():
    """Threshold: mu (rho - rho_f) g / (rho M_m), whatever the chain's volume; above it the
    force is reduced by mu times the submerged weight."""
    mu = 0.3
    for field_mT, mT_per_m in ((3, 69.06), (2, 73.55)):
        m = 1 + 19 * (10 * field_mT) ** 0.16
        expected = mu * (RHO - RHO_F) * 9.80665 / (RHO * m)
        for mobility in ("paper", "rod", "sphere"):
            p = Params(floor_friction=mu, field_T=field_mT * 1e-3, mobility=mobility)
            assert p.derived.threshold_gradient_T_per_m() == pytest.approx(expected)
        assert expected * 1e3 == pytest.approx(mT_per_m, abs=0.01)
    p = Params(floor_friction=mu, gradient_limit_T_per_m=1.0)
    g = p.derived.threshold_gradient_T_per_m()
    assert p.derived.drift(0.99 * g, 0.0) == (0.0, 0.0)
    plain = Params(gradient_limit_T_per_m=1.0).derived.drift_per_gradient_m_per_s_per_T_per_m
    assert p.derived.drift(3 * g, 0.0)[0] == pytest.approx(plain * 2 * g)  # (F - mu W) / drag


def test_floor_friction_in_a_trial_small_gradients_move_nothing(rasters, flows):
    raster, flow = rasters("straight"), flows("straight", "zero", 0.0)
    params = Params(particles=50, floor_friction=0.3, duration_s=0.5, seed=2)
    g = params.derived.threshold_gradient_T_per_m()
    held = Simulation(params, raster, flow)
    start = held.positions.copy()
    held.run(lambda t: (0.9 * g, 0.0))
    assert np.array_equal(held.positions, start)
    moving = Simulation(params, raster, flow)
    moving.run(lambda t: (2 * g, 0.0))
    shift = moving.positions[:, 0] - start[:, 0]
    free = params.derived.drift_per_gradient_m_per_s_per_T_per_m * g * 0.5  # (2g - g) x 0.5 s
    assert shift == pytest.approx(np.full(50, free), rel=1e-9)


@pytest.mark.parametrize("law", ["frohlich-kennelly", "langevin"])
def test_saturating_laws_meet_eq5_at_3_mT_and_saturate(law):
    at = {b: Params(magnetization_law=law, field_T=b * 1e-3).derived.magnetization_A_m2_per_kg
          for b in (0.5, 1, 2, 3, 10, 20, 100)}
    assert at[3] == pytest.approx(M3, rel=1e-12)
    values = list(at.values())
    assert all(a < b for a, b in zip(values, values[1:], strict=False))  # rising
    assert 0.9 * 92 < at[100] < 92  # toward the saturation, never above it
    if law == "frohlich-kennelly":  # M = Ms x / (1 + x), x proportional to B
        x3 = M3 / (92 - M3)
        assert at[10] == pytest.approx(92 * (x3 * 10 / 3) / (1 + x3 * 10 / 3))
    chi0 = initial_susceptibility(law, 92.0, RHO)
    low = Params(magnetization_law=law, field_T=1e-6).derived.magnetization_A_m2_per_kg
    assert chi0 == pytest.approx(low * RHO / (1e-6 / (4e-7 * math.pi)), rel=1e-3)


def test_the_defaults_are_the_paper():
    p = Params()
    assert (p.mobility, p.magnetization_law, p.floor_friction) == ("paper", "eq5", 0.0)
    assert p.derived.plain
    assert p.derived.drift_per_gradient_m_per_s_per_T_per_m == \
        p.derived.equivalent_volume_m3 * M3 * RHO / (3 * math.pi * ETA * D)
    assert p.derived.drift(0.3, -0.2) == pytest.approx(
        tuple(p.derived.drift_per_gradient_m_per_s_per_T_per_m * g for g in (0.3, -0.2)))


@pytest.mark.parametrize(("kw", "message"), [
    ({"mobility": "stokes"}, "mobility = 'stokes' is not allowed; allowed: paper, paper-volume"),
    ({"magnetization_law": "x"}, "magnetization-law = 'x' is not allowed"),
    ({"magnetization_law": "langevin", "saturation_A_m2_per_kg": 30.0},
     "saturation = 30 emu/g; allowed: above 33.74"),
    ({"mobility": "rod", "chain_length": 3}, "chain-length = 3 for --mobility rod"),
    ({"mobility": "sphere", "drag_diameter": "equivalent"}, "applies to --mobility paper"),
    ({"aggregate_fraction": 1.5}, "aggregate-fraction = 1.5 is out of range"),
])
def test_bad_physics_options_are_refused(kw, message):
    with pytest.raises(ParameterError, match=message.replace("(", r"\(")):
        Params(**kw)


def test_physics_options_through_the_cli(tmp_path):
    runner = CliRunner()
    log = tmp_path / "t.h5"
    r = runner.invoke(app, ["steer", "--headless", "--network", "straight", "--flow-model",
                            "zero", "--mobility", "paper-volume", "--floor-friction", "0.3",
                            "--input", "constant:500,0", "--duration", "1", "--log", str(log)])
    assert r.exit_code == 0, r.output
    import h5py

    with h5py.File(log) as f:
        logged = json.loads(f.attrs["parameters"])
    assert logged["mobility"] == "paper-volume" and logged["floor-friction"] == 0.3
    again = runner.invoke(app, ["replay", str(log), "--verify"])
    assert again.exit_code == 0, again.output
    bad = runner.invoke(app, ["steer", "--headless", "--mobility", "cylinder", "--no-log"])
    assert bad.exit_code == 2 and "mobility = 'cylinder' is not allowed" in bad.output
    v = runner.invoke(app, ["validate", "--fields", "3", "--gradients", "500,1000",
                            "--mobility", "aggregate", "--aggregate-diameter", "20", "--json",
                            "--particles", "50"])
    assert v.exit_code == 0, v.output
    points = json.loads(v.output)["points"]
    expected = 1e-3 / (0.3 * (20e-6) ** 2 * M3 * RHO * 0.5 / (18 * ETA))  # 1 mm at 500 mT/m
    assert points[0]["formula_s"] == pytest.approx(expected, rel=1e-9)
    assert points[0]["simulated_s"] == pytest.approx(expected, rel=0.02)


def test_chain_table_gives_n_against_b_and_is_logged(tmp_path):
    table = tmp_path / "chains.csv"
    table.write_text("B_mT,n\n# from a chaining model\n1,4000\n3,12000\n10,30000\n")
    from swarmcli.session.settings import read_chain_table, resolve

    rows = read_chain_table(table)
    p = Params.from_user({"chain-table": rows, "field": 2})
    assert p.chain_length_at_field == pytest.approx(8000)  # linear between 1 and 3 mT
    assert Params.from_user({"chain-table": rows, "field": 50}).chain_length_at_field == 30000
    assert Params.from_user({"chain-table": rows, "field": 0.5}).chain_length_at_field == 4000
    at3 = Params.from_user({"chain-table": rows})
    assert at3.derived.drift_per_gradient_m_per_s_per_T_per_m == pytest.approx(
        Params().derived.drift_per_gradient_m_per_s_per_T_per_m)  # n = 12000 at 3 mT
    assert p.to_user()["chain-table"] == [[1.0, 4000.0], [3.0, 12000.0], [10.0, 30000.0]]
    config = tmp_path / "c.toml"
    config.write_text('chain-table = "chains.csv"\nfield = 2\n')  # relative to the config
    assert resolve({}, config).params.chain_length_at_field == pytest.approx(8000)
    for text, message in (("1,4000\n", "at least 2"), ("3,1\n1,2\n", "row 2: B = 1 mT"),
                          ("1,4000\n2,x\n", "line 2: '2,x'"), ("1,0\n2,5\n", "n = 0")):
        table.write_text(text)
        with pytest.raises(ParameterError, match=message):
            read_chain_table(table)


def test_validate_shows_the_law_and_n_against_b_and_floor_friction_holds_points():
    runner = CliRunner()
    r = runner.invoke(app, ["validate", "--fields", "2,3", "--gradients", "100,500",
                            "--particles", "50", "--floor-friction", "0.42", "--duration",
                            "300", "--magnetization-law", "langevin", "--json"])
    assert r.exit_code == 0, r.output
    doc = json.loads(r.output)
    held = {(p["field_mT"], p["gradient_mT_per_m"]): p["held"] for p in doc["points"]}
    # Langevin meets eq. 5 at 3 mT only: lower M_m at 2 mT, so a higher threshold there
    assert held == {(2.0, 100.0): True, (2.0, 500.0): False, (3.0, 100.0): False,
                    (3.0, 500.0): False}
    rows = {a["field_mT"]: a for a in doc["against_field"]}
    assert sorted(rows) == [0, 1, 2, 3, 5, 10, 15, 20]
    assert rows[3]["magnetization_emu_per_g"] == pytest.approx(M3, rel=1e-6)
    assert rows[20]["magnetization_emu_per_g"] < 92 and rows[0]["magnetization_emu_per_g"] == 0
    assert all(a["chain_length"] == 12000 for a in doc["against_field"])
    text = runner.invoke(app, ["validate", "--fields", "2", "--gradients", "100",
                               "--particles", "50", "--floor-friction", "0.42"])
    assert text.exit_code == 0 and "(held on the floor)" in text.output
    assert "M_m (eq5) and n (chain-length) against B:" in text.output
