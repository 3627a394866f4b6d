"""``swarm validate --dims 3`` (issue 33 item 6): Figure 6's free-drift check in the 3-D
engine, a tube as wide as the paper's channel, the travel seen from above. Free drift along
the gradient is the 2-D drift (gravity acts across it), until the sinking swarm meets the
wall, where friction slows it: the engine, not the formula, says so."""

from __future__ import annotations

import json
from dataclasses import replace

import pytest
from typer.testing import CliRunner

from swarmcli.cli.app import app
from swarmcli.core.engine.tubes import drift_3d
from swarmcli.core.model.params import Params
from swarmcli.report import fig6

runner = CliRunner()


def test_free_tube_drift_is_the_formula_and_the_2d_engine():
    base = Params(particles=60, duration_s=10)
    three = fig6.simulate(base, (2.0, 3.0), (200.0, 700.0), fig6.free_space_of(3))
    two = fig6.simulate(base, (2.0, 3.0), (200.0, 700.0), fig6.free_space_of(2))
    for a, b in zip(three, two, strict=True):
        assert (a.field_mT, a.gradient_mT_per_m) == (b.field_mT, b.gradient_mT_per_m)
        assert a.simulated_s == pytest.approx(a.formula_s, rel=1e-6)
        assert a.simulated_s == pytest.approx(b.simulated_s, rel=1e-6)


def test_a_sinking_swarm_meets_the_wall_and_friction_slows_it():
    # at 100 mT/m the swarm sinks faster (0.42 mm/s) than it drifts (0.17 mm/s): its lowest
    # chains reach the tube's floor after about 6.2 s, its whole in about 8 s, long before
    # it has travelled 2.5 mm (14.6 s in free drift); there friction, 0.3 of a weight 2.45
    # times the magnetic force, takes most of the drift away
    base = Params(particles=40, duration_s=60)
    d = drift_3d(base, (0.1, 0.0, 0.0))
    assert 2.6e-3 / -d[2] < 2.5e-3 / d[0] / 2
    space = fig6.free_space_of(3)
    (held,) = fig6.simulate(base, (2.0,), (100.0,), space, distance_m=2.5e-3)
    (free,) = fig6.simulate(replace(base, friction=0.0), (2.0,), (100.0,), space,
                            distance_m=2.5e-3)
    assert held.simulated_s > 1.5 * held.formula_s  # friction at the wall: slower
    # without friction, sliding along the round floor keeps the drift along the gradient
    assert free.simulated_s == pytest.approx(free.formula_s, rel=1e-3)
    # and in 2-D (no gravity) the same distance is free drift
    (two,) = fig6.simulate(base, (2.0,), (100.0,), fig6.free_space_of(2), distance_m=2.5e-3)
    assert two.simulated_s == pytest.approx(two.formula_s, rel=1e-6)


def test_cli_dims_3_json_and_text():
    r = runner.invoke(app, ["validate", "--dims", "3", "--fields", "3", "--gradients",
                            "500", "--particles", "50", "--json"])
    assert r.exit_code == 0, r.output
    d = json.loads(r.stdout)
    fs = d["free_space"]
    assert fs["dims"] == 3 and fs["measured_in"] == "top (x-y) projection"
    assert fs["sink_speed_mm_per_s"] == pytest.approx(
        -drift_3d(Params(particles=50), (0, 0, 0))[2] * 1e3)
    (p,) = d["points"]
    assert p["simulated_s"] == pytest.approx(p["formula_s"], rel=1e-6)
    r = runner.invoke(app, ["validate", "--fields", "3", "--gradients", "500", "--particles",
                            "50", "--json"])
    assert json.loads(r.stdout)["free_space"]["dims"] == 2
    r = runner.invoke(app, ["validate", "--dims", "3", "--fields", "3", "--gradients", "500",
                            "--particles", "50"])
    assert r.exit_code == 0 and "3-D: a tube 6 mm across" in r.stdout
    # --friction reaches the tube's wall: the sinking swarm of the slow point is held less
    times = {}
    for f in ("0.3", "0"):
        r = runner.invoke(app, ["validate", "--dims", "3", "--fields", "2", "--gradients",
                                "100", "--distance", "2.5", "--particles", "30", "--friction",
                                f, "--json"])
        assert r.exit_code == 0, r.output
        times[f] = json.loads(r.stdout)["points"][0]
    assert times["0.3"]["simulated_s"] > 1.5 * times["0"]["simulated_s"]
    assert times["0"]["simulated_s"] == pytest.approx(times["0"]["formula_s"], rel=1e-3)


@pytest.mark.parametrize("args, words", [
    (["--dims", "4"], "--dims 4; allowed: 2"),
    (["--dims", "3", "--floor-friction", "0.2"], "floor-friction = 0.2 in a 3-D network"),
])
def test_bad_dims_are_one_line_exit_2(args, words):
    r = runner.invoke(app, ["validate", "--fields", "3", "--gradients", "500", *args])
    assert r.exit_code == 2, r.output
    assert words in r.output and len(r.output.strip().splitlines()) == 1
