"""Chains in tubes (issue 33 item 3): the 3-D engine against the 2-D one and against the
analytic cases: free drift and Poiseuille transit in a straight tube tilted in space (the
2-D straight channel's times), a chain that sinks at its Stokes speed and then slides on the
wall with friction, the physics options, pulsatile flow, outcomes and bad input."""

from __future__ import annotations

import json
import math
from dataclasses import replace

import numpy as np
import pytest

from swarmcli.core.engine.simulation import Simulation
from swarmcli.core.engine.tubes import (
    TubeTrial,
    brownian_kicks_3d,
    drift_3d,
    run_tube_trial,
    submerged_weight_N,
)
from swarmcli.core.grid.tubes import contains
from swarmcli.core.kernels.region import ACTIVE, FIRST_OUTLET, INLET
from swarmcli.core.model.params import Params
from swarmcli.core.network.tubes import load_any, parse_tubes, tilted_tree
from swarmcli.core.network.vessels import load_network
from swarmcli.errors import ParameterError

AXIS = np.array([0.6, 0.48, 0.64])
BUOYANT = 4800.0  # kg/m^3: a fluid as dense as the chains (no weight), to compare with 2-D


def tube(end_mm, radius_mm=0.5, name="tube") -> str:
    return json.dumps({"format": "swarm-network", "version": 2, "name": name,
                       "nodes": {"in": [0, 0, 0], "out": list(end_mm)},
                       "vessels": [{"from": "in", "to": "out", "radius": radius_mm}],
                       "inlet": "in", "outlets": ["out"]})


def across(axis):
    e1 = np.cross(axis, [0.0, 0.0, 1.0])
    e1 /= np.linalg.norm(e1)
    return e1, np.cross(axis, e1)


# chains at these distances along the axis (m) and offsets across it, relative to the radius
ALONG = np.array([1.0, 2.5, 4.0, 0.5, 6.0, 3.3]) * 1e-3
OFFSET = np.array([0.0, 0.2, -0.4, 0.6, -0.8, 0.74])


def test_free_drift_along_a_tilted_tube_takes_the_2d_channels_time(rasters, flows):
    """Without flow or weight a chain drifts at mobility x |grad B| along the gradient,
    whatever the tube's direction: the tilted tube's exit times are the 2-D straight
    channel's (10 mm long both) and the analytic (L - s0) / v."""
    net = parse_tubes(tube((AXIS * 10).round(12)))
    e1, e2 = across(AXIS)
    start = ALONG[:, None] * AXIS + (OFFSET * 0.5e-3)[:, None] * (0.8 * e1 + 0.6 * e2)
    g = 0.5  # T/m
    p3 = Params(particles=len(start), flow_m_per_s=0.0, fluid_density_kg_m3=BUOYANT,
                duration_s=30)
    trial = TubeTrial(p3, net, positions=start)
    trial.run(lambda t: tuple(g * AXIS))
    v = p3.derived.drift_per_gradient_m_per_s_per_T_per_m * g
    assert (trial.status == FIRST_OUTLET).all()
    np.testing.assert_allclose(trial.exit_time, (10e-3 - ALONG) / v, rtol=1e-9)
    p2 = Params(particles=len(start), duration_s=30)
    sim = Simulation(p2, rasters("straight"), flows("straight", "zero", 0.0),
                     positions=np.column_stack([ALONG, OFFSET * 0.5e-3]))
    sim.run(lambda t: (g, 0.0))
    np.testing.assert_allclose(trial.exit_time, sim.exit_time, rtol=1e-9)


def test_poiseuille_transit_in_a_tilted_tube_matches_the_2d_channel_at_the_same_offset(
        rasters, flows):
    """At the same centre-line speed the tube's profile along any diameter is the slab's
    across its width, v (1 - (s / r)^2): chains at the same relative offset take the same
    time (the 2-D field is interpolated on its grid: 0.2%)."""
    net = parse_tubes(tube((AXIS * 10).round(12)))
    e1, _ = across(AXIS)
    start = ALONG[:, None] * AXIS + (OFFSET * 0.5e-3)[:, None] * e1
    speed = 0.005
    p3 = Params(particles=len(start), flow_m_per_s=speed, fluid_density_kg_m3=BUOYANT,
                duration_s=30)
    trial = TubeTrial(p3, net, positions=start)
    trial.run(lambda t: (0.0, 0.0, 0.0))
    want = (10e-3 - ALONG) / (speed * (1 - OFFSET ** 2))
    np.testing.assert_allclose(trial.exit_time, want, rtol=1e-9)
    # laminar: no drift across the streamlines
    rel = trial.positions - trial.positions @ AXIS[:, None] * AXIS
    np.testing.assert_allclose(np.linalg.norm(rel, axis=1), np.abs(OFFSET) * 0.5e-3,
                               atol=1e-15)
    sim = Simulation(Params(particles=len(start), flow_m_per_s=speed, duration_s=30),
                     rasters("straight"), flows("straight", "poiseuille", speed),
                     positions=np.column_stack([ALONG, OFFSET * 0.5e-3]))
    sim.run(lambda t: (0.0, 0.0))
    np.testing.assert_allclose(trial.exit_time, sim.exit_time, rtol=2e-3)


def sinking(friction: float):
    net = parse_tubes(tube((10.0, 0.0, 0.0)))
    y0, z0 = 0.3e-3, 0.2e-3
    p = Params(particles=1, flow_m_per_s=0.0, friction=friction, duration_s=20)
    trial = TubeTrial(p, net, positions=[[5e-3, y0, z0]])
    path = []
    trial.run(lambda t: (0.0, 0.0, 0.0), lambda s: path.append(s.positions[0].copy()))
    return p, np.array(path), y0, z0


def test_a_chain_off_axis_sinks_at_its_stokes_speed_then_slides_on_the_wall_to_rest():
    p, path, y0, z0 = sinking(0.3)
    v_s = submerged_weight_N(p) / p.derived.drag_coefficient_N_s_per_m
    assert v_s == pytest.approx((4800 - 998) * 9.80665 * 7.952e-18 / (3 * math.pi * 1e-3 * 75e-9),
                                rel=1e-3)  # design.md 3's V_eq and drag: 0.42 mm/s
    t = np.arange(1, len(path) + 1) * p.major_period_s
    r = 0.5e-3
    contact = (z0 + math.sqrt(r * r - y0 * y0)) / v_s
    free = t < contact - 1e-9
    np.testing.assert_allclose(path[free, 2], z0 - v_s * t[free], rtol=0, atol=1e-15)
    np.testing.assert_allclose(path[free, 0:2], [[5e-3, y0]] * free.sum(), rtol=0, atol=0)
    # then on the wall: it slides down it (no friction from the flow: there is none), and
    # stops where the wall is as steep as the friction angle (tan theta = mu) from the bottom
    on = path[~free]
    dist = np.hypot(on[:, 1], on[:, 2])
    assert (dist <= r).all() and (dist >= r - v_s * p.dt_s * 1.01).all()
    theta = np.degrees(np.arctan2(on[:, 1], -on[:, 2]))
    # it meets the wall at atan(y0 / sqrt(r^2 - y0^2)) = 36.9 degrees from the bottom
    assert 36 < theta[0] <= 36.87 and np.all(np.diff(theta) <= 1e-9)  # down, never back up
    assert theta[-1] == pytest.approx(math.degrees(math.atan(0.3)), abs=1.0)
    # at rest, but for a creep of the discrete bounce on a curved wall (under 1e-3 of v_s)
    creep = np.radians(np.ptp(theta[-20:])) * r / (19 * p.major_period_s)
    assert creep < 1e-3 * v_s
    assert (on[:, 0] == 5e-3).all()
    _, slick, _, _ = sinking(0.0)
    bottom = np.degrees(np.arctan2(slick[-1, 1], -slick[-1, 2]))
    assert abs(bottom) < 1.0  # without friction it slides to the bottom


@pytest.mark.parametrize("options", [
    {}, {"mobility": "sphere"}, {"mobility": "paper-volume"},
    {"mobility": "aggregate", "aggregate-diameter": 5},
    {"mobility": "rod", "field-angle": 30}, {"mobility": "rod"},
    {"magnetization-law": "langevin"}, {"magnetization-law": "frohlich-kennelly", "field": 8},
])
def test_the_drift_in_the_plane_is_the_2d_models_for_every_physics_option(options):
    p = Params.from_user({**options, "fluid-density": 4800})
    for g in [(0.3, 0.0), (0.1, -0.4), (-0.2, 0.25)]:
        d3 = drift_3d(p, (g[0], g[1], 0.0))
        assert d3[0:2] == pytest.approx(p.derived.drift(*g), rel=1e-12)
        assert d3[2] == pytest.approx(0.0, abs=1e-18)
    # gravity: a chain of the paper's sinks at (rho_p - rho_f) g V / drag
    q = Params.from_user(options)
    sink = drift_3d(q, (0.0, 0.0, 0.0))
    if q.derived.drag_coefficient_N_s_per_m == q.derived.drag_across_N_s_per_m:
        assert sink == pytest.approx([0, 0, -submerged_weight_N(q)
                                      / q.derived.drag_coefficient_N_s_per_m], rel=1e-12)
    assert sink[2] < 0


def test_brownian_motion_in_3d_spreads_by_2_d_t_per_axis():
    net = parse_tubes(tube((40.0, 0.0, 0.0), radius_mm=10.0))
    n = 4000
    p = Params(particles=n, flow_m_per_s=0.0, fluid_density_kg_m3=BUOYANT, brownian="on",
               particle_diameter_m=5e-9, chain_length=1, duration_s=1.0, seed=2)
    start = np.tile([20e-3, 0.0, 0.0], (n, 1))
    trial = TubeTrial(p, net, positions=start)
    trial.run(lambda t: (0.0, 0.0, 0.0))
    var = ((trial.positions - start) ** 2).mean(axis=0)
    want = 2 * p.derived.diffusivity_m2_per_s * trial.time_s
    assert var == pytest.approx([want] * 3, rel=0.1)
    # the same kicks in every run (the trial's seed and the step's number)
    a = brownian_kicks_3d(p, 7, 10, np.zeros(3))
    assert np.array_equal(a, brownian_kicks_3d(p, 7, 10, np.zeros(3)))
    rod = Params(mobility="rod", brownian="on", field_angle_deg=0.0)
    k = brownian_kicks_3d(rod, 0, 20_000, np.zeros(3))
    sd = k.reshape(-1, 3).std(axis=0)
    dt = rod.dt_s
    assert sd == pytest.approx(np.sqrt(2 / dt * np.array(
        [rod.derived.diffusivity_m2_per_s, *[rod.derived.diffusivity_across_m2_per_s] * 2])),
        rel=0.02)


def test_a_pulsatile_inflow_moves_a_chain_on_the_axis_by_the_pulsed_speeds_integral():
    net = parse_tubes(tube((AXIS * 10).round(12)))
    v, a, f = 0.004, 0.5, 1.2
    p = Params(particles=1, flow_m_per_s=v, pulse_amplitude=a, pulse_frequency_Hz=f,
               fluid_density_kg_m3=BUOYANT, duration_s=1.0)
    trial = TubeTrial(p, net, positions=[AXIS * 1e-3])
    trial.run(lambda t: (0.0, 0.0, 0.0))
    w = 2 * math.pi * f
    t = trial.time_s
    travelled = v * (t + a * (1 - math.cos(w * t)) / w)
    assert trial.positions[0] @ AXIS - 1e-3 == pytest.approx(travelled, rel=1e-9)


def test_a_trial_in_tree5_3d_accounts_for_every_chain():
    net = load_any("tree5-3d")
    done = run_tube_trial(Params(particles=300, duration_s=20, seed=1, gradient_limit_T_per_m=1.0,
                                 flow_m_per_s=0.01),
                          net, (0.3, 0.3, 0.4))
    o = done.outcome
    assert sum(o.outlets.values()) + o.inlet + o.in_network == 300
    assert sum(o.outlets.values()) > 0
    names = [None, "inlet", *net.outlets]
    assert done.exit_outlet == [names[s] for s in done.status]
    active = done.status == ACTIVE
    assert contains(done.positions[active], TubeTrial(Params(particles=1), net)
                    .tables.capsules).all()
    left = ~active & (done.status != INLET)
    assert np.isfinite(done.exit_time[left]).all() and np.isnan(done.exit_time[active]).all()


def outlet_order(outlets: dict[str, int], n: int) -> list[str]:
    """The outlets by share, largest first, those under 1% of the chains left out."""
    return [k for k, c in sorted(outlets.items(), key=lambda kv: -kv[1]) if c >= 0.01 * n]


@pytest.mark.parametrize("gradient", [(0.0, 0.0), (0.05, 0.1)])
def test_planar_tree5_in_tubes_orders_its_outlets_as_the_2d_model(gradient, rasters, flows):
    """tree5 with z = 0 and radii half its widths (tilted_tree at 0 degrees), the chains
    weightless in the plane as in 2-D: the same outlets get chains, in the same order of
    shares, under the same constant gradient. The shares differ: the tube's profile is not
    the slab's, and the 2-D poiseuille model splits the flow equally at each junction where
    the resistance network splits it by conductance."""
    doc = tilted_tree(load_network("tree5"), 0.0)
    net = parse_tubes(json.dumps({**doc, "name": "tree5-planar"}))
    n = 1000
    done = run_tube_trial(Params(particles=n, duration_s=60, seed=3,
                                 fluid_density_kg_m3=BUOYANT),
                          net, (gradient[0], gradient[1], 0.0))
    sim = Simulation(Params(particles=n, duration_s=60, seed=3), rasters("tree5"),
                     flows("tree5", "poiseuille", 0.005))
    two = sim.run(lambda t: gradient)
    assert outlet_order(done.outcome.outlets, n) == outlet_order(two.outlets, n)
    gap = max(abs(done.outcome.outlets[k] - two.outlets[k]) for k in two.outlets) / n
    assert gap < 0.15  # the shares differ by under 15 points (README: 3-D)


def test_bad_input_is_refused_in_one_line():
    net = load_any("tree5-3d")
    with pytest.raises(ParameterError, match="floor-friction = 0.2 in a 3-D network"):
        TubeTrial(Params(floor_friction=0.2), net)
    with pytest.raises(ParameterError, match="allowed: three finite components"):
        TubeTrial(Params(particles=2), net).major_step((0.1, math.nan, 0.0))
    with pytest.raises(ParameterError, match="allowed: at most 0.25 mm"):
        TubeTrial(Params(dt_s=0.05, flow_m_per_s=0.01, minor_steps=1), net)
    with pytest.raises(ParameterError, match="all in the lumen"):
        TubeTrial(Params(particles=1), net, positions=[[0.0, 0.0, 0.6e-3]])
    with pytest.raises(ParameterError, match="all in the lumen"):  # in the inlet's round end
        TubeTrial(Params(particles=1), net, positions=[[-0.2e-3, 0.0, 0.0]])
    with pytest.raises(ParameterError, match="allowed: clump"):
        TubeTrial(Params(particles=1), net, start="split")
    with pytest.raises(ParameterError, match="is not an outlet"):
        TubeTrial(Params(particles=1), net, goal="b1")
    trial = TubeTrial(Params(particles=5, gradient_limit_T_per_m=0.1), net)
    trial.major_step((1.0, 0.0, 0.0))
    assert trial.clipped_steps == 1


def test_a_large_trial_sorted_by_cell_steps_each_chain_as_a_small_one():
    net = load_any("tree5-3d")
    n = 20_000  # above SORT_MIN_PARTICLES: the trial reorders its slots by cell
    p = Params(particles=n, duration_s=100, seed=4, gradient_limit_T_per_m=1.0)
    big = TubeTrial(p, net)
    start = big.positions.copy()
    halves = [TubeTrial(replace(p, particles=n // 2), net,
                        positions=start[k * n // 2:(k + 1) * n // 2]) for k in (0, 1)]
    for k in range(12):
        g = (0.6 * math.cos(k), 0.6 * math.sin(k), 0.3)
        for t in (big, *halves):
            t.major_step(g)
    assert big._perm is not None
    both = np.concatenate([h.positions for h in halves])
    assert np.array_equal(big.positions, both)
    assert np.array_equal(big.status, np.concatenate([h.status for h in halves]))
