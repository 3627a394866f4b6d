"""Flow in tubes (issue 33 item 2, the resistance network): mass conserved at every junction
to round-off, loops allowed, shares by Poiseuille's law, the profile's mean and peak exact."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from typer.testing import CliRunner

from swarmcli.cli.app import app
from swarmcli.core.flow.tube_network import conductance, solve_tubes
from swarmcli.core.network.tubes import load_any, parse_tubes


def y_of_radii(r_up: float, r_down: float, long_down: float = 5.0) -> str:
    return json.dumps({
        "format": "swarm-network", "version": 2,
        "nodes": {"in": [0, 0, 0], "j": [5, 0, 0], "up": [9, 3, 0],
                  "down": [5 + 0.8 * long_down, -0.6 * long_down, 1.0]},
        "vessels": [{"from": "in", "to": "j", "radius": 0.5},
                    {"from": "j", "to": "up", "radius": r_up},
                    {"from": "j", "to": "down", "radius": r_down}],
        "inlet": "in", "outlets": ["up", "down"]})


def test_a_y_of_unequal_radii_shares_its_flow_by_poiseuilles_law():
    net = parse_tubes(y_of_radii(0.4, 0.3))
    f = solve_tubes(net, 0.01)
    up, down = net.tubes[1], net.tubes[2]
    want = conductance(up.radius_m, up.length_m, 1e-3) / (
        conductance(up.radius_m, up.length_m, 1e-3)
        + conductance(down.radius_m, down.length_m, 1e-3))
    assert f.outlet_share_percent["up"] == pytest.approx(100 * want, rel=1e-12)
    assert sum(f.outlet_flow_m3_per_s.values()) == pytest.approx(f.inflow_m3_per_s, rel=1e-12)
    # r^4 / L: at equal lengths the share is (0.4^4) / (0.4^4 + 0.3^4)
    same = solve_tubes(parse_tubes(y_of_radii(0.4, 0.3, long_down=5.0)), 0.01)
    assert same.outlet_share_percent["up"] / same.outlet_share_percent["down"] == \
        pytest.approx((0.4 / 0.3) ** 4 * net.tubes[2].length_m / net.tubes[1].length_m,
                      rel=1e-12)


def test_mass_is_conserved_at_every_junction_of_a_tree_and_of_a_loop():
    f = solve_tubes(load_any("tree5-3d"), 0.005)
    assert f.imbalance_m3_per_s <= 1e-12 * f.inflow_m3_per_s
    assert sum(f.outlet_share_percent.values()) == pytest.approx(100, abs=1e-9)
    ring = parse_tubes(json.dumps({
        "format": "swarm-network", "version": 2,
        "nodes": {"in": [0, 0, 0], "a": [2, 0, 0], "b": [4, 1, 1], "c": [4, -1, -1],
                  "d": [6, 0, 0], "out": [8, 0, 0]},
        "vessels": [{"from": "in", "to": "a", "radius": 0.3},
                    {"from": "a", "to": "b", "radius": 0.2}, {"from": "a", "to": "c",
                                                              "radius": 0.25},
                    {"from": "b", "to": "d", "radius": 0.3}, {"from": "c", "to": "d",
                                                              "radius": 0.25},
                    {"from": "b", "to": "c", "radius": 0.1},
                    {"from": "d", "to": "out", "radius": 0.3}],
        "inlet": "in", "outlets": ["out"]}))
    g = solve_tubes(ring, 0.01)
    assert g.imbalance_m3_per_s <= 1e-12 * g.inflow_m3_per_s
    assert g.outlet_share_percent["out"] == pytest.approx(100, rel=1e-12)
    # b drains through a wider tube than it fills by: its pressure is below c's (the other
    # side is symmetric, at mid pressure), so the cross link carries flow from c to b
    assert g.pressure_Pa["b"] < g.pressure_Pa["c"]
    assert g.flow_m3_per_s[5] < -1e-3 * g.inflow_m3_per_s


def test_the_profile_is_parabolic_with_the_exact_mean_and_peak():
    net = parse_tubes(y_of_radii(0.4, 0.3))
    f = solve_tubes(net, 0.01)
    r = net.tubes[0].radius_m
    assert f.peak_speed_m_per_s[0] == pytest.approx(0.01, rel=1e-12)  # the inlet's axis
    s = np.linspace(0, r, 20_001)
    mean = np.trapezoid(f.profile(0, s) * 2 * math.pi * s, s) / (math.pi * r * r)
    assert mean == pytest.approx(f.mean_speed_m_per_s[0], rel=1e-7)
    assert f.profile(0, np.array([r, 2 * r])).tolist() == [0.0, 0.0]


def test_flow_show_of_a_3d_network():
    done = CliRunner().invoke(app, ["flow", "show", "--network", "tree5-3d", "--json"])
    assert done.exit_code == 0, done.output
    doc = json.loads(done.stdout)
    assert doc["dimensions"] == 3 and set(doc["outlet_share_percent"]) == {"o1", "o2", "o3",
                                                                           "o4", "o5"}
    bad = CliRunner().invoke(app, ["flow", "show", "--network", "tree5-3d", "--flow-model",
                                   "navier-stokes"])
    assert bad.exit_code == 2 and "allowed: poiseuille" in bad.output
