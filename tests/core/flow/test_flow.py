"""Analytic flow fields: exact Poiseuille in straight vessels, fluxes split as designed."""

from __future__ import annotations

import numpy as np
import pytest

from swarmcli.core.engine.simulation import Simulation
from swarmcli.core.flow.field import (
    FlowSpec,
    analytic_flow,
    flux_summary,
    flux_summary_of,
    sample_bilinear,
)
from swarmcli.core.grid.raster import grid_of, rasterise
from swarmcli.core.kernels import minor_loop as kernels
from swarmcli.core.model.params import Params
from swarmcli.core.network.vessels import load_network
from swarmcli.errors import FlowFieldError, ParameterError
from tests.conftest import DATA


def _flux(flow, raster, a, b, frac=0.5, width=1e-3):
    """Flux (m^2/s) through the cross-section of vessel a-b at fraction frac of its length."""
    net = raster.network
    pa, pb = np.array(net.nodes[a]), np.array(net.nodes[b])
    e = (pb - pa) / np.linalg.norm(pb - pa)
    n = np.array([-e[1], e[0]])
    s = np.linspace(-width / 2, width / 2, 4001)
    u = sample_bilinear(flow.velocity, raster.grid, pa + frac * (pb - pa) + s[:, None] * n) @ e
    return float(np.sum((u[1:] + u[:-1]) / 2 * np.diff(s)))


def test_straight_vessel_is_exact_poiseuille(rasters, flows):
    raster, flow = rasters("straight"), flows("straight", "poiseuille", 0.02)
    xs = np.linspace(1e-3, 9e-3, 9)
    ys = np.linspace(-0.5e-3, 0.5e-3, 41)
    pts = np.array([(x, y) for x in xs for y in ys])
    u = sample_bilinear(flow.velocity, raster.grid, pts)
    expected = 0.02 * (1 - (2 * pts[:, 1] / 1e-3) ** 2)
    assert np.abs(u[:, 0] - expected).max() < 1e-3 * 0.02  # bilinear between 20 um nodes
    assert np.abs(u[:, 1]).max() < 1e-12


@pytest.mark.parametrize(("network", "shares"), [
    ("tree5", {("b2", "o1"): 0.25, ("b2", "o2"): 0.25, ("b3", "o3"): 0.25,
               ("b4", "o4"): 0.125, ("b4", "o5"): 0.125, ("b1", "b2"): 0.5, ("b1", "b3"): 0.5}),
    ("y", {("b", "up"): 0.5, ("b", "down"): 0.5}),
])
def test_flux_splits_equally_at_each_junction(rasters, flows, network, shares):
    raster, flow = rasters(network), flows(network, "poiseuille", 0.01)
    inflow = 2 / 3 * 0.01 * 1e-3
    first = "b1" if network == "tree5" else "b"
    assert _flux(flow, raster, "in", first, 0.3) == pytest.approx(inflow, rel=2e-3)
    for (a, b), share in shares.items():
        assert _flux(flow, raster, a, b) == pytest.approx(share * inflow, rel=5e-3)


def test_dead_end_carries_nothing_and_does_not_still_the_main_channel():
    raster = rasterise(load_network(DATA / "networks/mixed.json"))
    flow = analytic_flow(raster, "poiseuille", 0.01)
    inflow = 2 / 3 * 0.01 * 2e-3
    assert abs(_flux(flow, raster, "s", "dead", 0.7, 0.8e-3)) < 1e-3 * inflow
    # s-j (3 mm long, 2 mm wide) lies wholly in junction zones, where the grid's potential
    # flow, sampled across, carries the flux to within 2%.
    assert _flux(flow, raster, "s", "j", 0.5, 2e-3) == pytest.approx(inflow, rel=2e-2)
    assert _flux(flow, raster, "j", "up", 0.8) == pytest.approx(inflow / 2, rel=5e-3)
    assert _flux(flow, raster, "j", "down", 0.8, 0.6e-3) == pytest.approx(inflow / 2, rel=5e-3)


def test_uniform_and_zero(rasters):
    raster = rasters("y")
    uniform = analytic_flow(raster, "uniform", 0.03)
    assert np.allclose(uniform.velocity[raster.inside], [0.03, 0.0])
    assert not analytic_flow(raster, "zero", 0.0).velocity.any()
    with pytest.raises(FlowFieldError, match="allowed: poiseuille, uniform, zero"):
        analytic_flow(raster, "fem", 0.01)


def test_poiseuille_refuses_networks_with_loops(tmp_path):
    doc = ('{"format": "swarm-network", "version": 1, "nodes": {"in": [0, 0], "a": [3, 0], '
           '"b": [6, 2], "c": [6, -2], "d": [9, 0], "out": [12, 0]}, "vessels": ['
           + ", ".join(f'{{"from": "{p}", "to": "{q}", "width": 1}}' for p, q in
                       [("in", "a"), ("a", "b"), ("a", "c"), ("b", "d"), ("c", "d"), ("d", "out")])
           + '], "inlet": "in", "outlets": ["out"]}')
    path = tmp_path / "loop.json"
    path.write_text(doc)
    raster = rasterise(load_network(path))
    with pytest.raises(FlowFieldError, match="has a loop; use --flow-model uniform or zero"):
        analytic_flow(raster, "poiseuille", 0.01)
    assert analytic_flow(raster, "uniform", 0.01).max_speed_m_per_s == pytest.approx(0.01)


def test_junctions_keep_no_slip_and_no_speed_spikes(rasters, flows):
    raster, flow = rasters("tree5"), flows("tree5", "poiseuille", 0.01)
    speed = np.hypot(flow.velocity[..., 0], flow.velocity[..., 1])
    assert speed.max() <= 1.02 * 0.01
    on_wall = raster.seg_on_cap[raster.nearest_segment] == 0  # nearest to a wall, not a cap
    near_wall = raster.inside & (raster.sdf < 1.01 * raster.grid.spacing) & on_wall
    # A parabola gives 0.08 U one cell from the wall; flow turning round the outer corner of a
    # bifurcation gives 0.21 U there; slipping (potential) flow would give about U.
    assert speed[near_wall].max() < 0.3 * 0.01


def test_chains_follow_their_streamlines_through_the_junctions(rasters, flows):
    """Without a gradient a chain stays on its streamline: its place across the inlet decides
    its outlet (bands of 1/4, 1/4, 1/4, 1/8, 1/8 of the flux, from o1 to o5)."""
    raster = rasters("tree5")
    n = 400
    s = np.linspace(0.03, 0.97, n)  # across the inlet, right (y < 0) to left, looking down
    start = np.column_stack([np.full(n, 1.0e-3), (s - 0.5) * 1e-3])
    params = Params(particles=n, flow_m_per_s=0.005, friction=0.0, duration_s=120)
    sim = Simulation(params, raster, flows("tree5", "poiseuille", 0.005), positions=start)
    sim.run(lambda t: (0.0, 0.0))
    psi = 3 * s ** 2 - 2 * s ** 3
    band = np.searchsorted([0.25, 0.5, 0.75, 0.875], psi)
    expected = kernels.FIRST_OUTLET + band
    assert (sim.status == expected).mean() > 0.97


@pytest.mark.parametrize("network", ["tree5", "y", "straight"])
@pytest.mark.parametrize("spacing", [20e-6, 33e-6])
def test_the_grid_alone_is_the_rasters_grid_and_keys_the_same(rasters, network, spacing):
    raster = rasters(network, spacing)
    assert grid_of(raster.network, spacing) == raster.grid
    spec = FlowSpec("navier-stokes", 0.004)
    assert spec.key_of(raster.network, raster.grid) == spec.key(raster)


@pytest.mark.parametrize("spacing", [0.0, -1e-6, float("nan"), 250e-6, 0.3e-6])
def test_the_grid_alone_refuses_what_rasterise_refuses(spacing):
    """Too coarse for a 1 mm vessel, a grid too large, or not a spacing: the same line."""
    network = load_network("straight")
    with pytest.raises(ParameterError) as alone:
        grid_of(network, spacing)
    with pytest.raises(ParameterError) as raster:
        rasterise(network, spacing)
    assert str(alone.value) == str(raster.value)


def test_fluxes_without_the_raster_are_the_rasters(rasters, flows):
    raster, flow = rasters("tree5"), flows("tree5", "poiseuille", 0.01)
    light = flux_summary_of(flow, raster.network, raster.grid, int(raster.inside.sum()))
    assert light == flux_summary(flow, raster)


def test_max_speed_is_the_largest_speed_computed_once(rasters):
    flow = analytic_flow(rasters("y"), "poiseuille", 0.02)
    v = flow.velocity
    assert flow.max_speed_m_per_s == float(np.sqrt((v ** 2).sum(axis=-1)).max(initial=0.0))
    assert "max_speed_m_per_s" in vars(flow)  # kept: a trial asks for it once more
    assert analytic_flow(rasters("y"), "zero", 0.0).max_speed_m_per_s == 0.0


def test_a_field_cached_before_ramps_is_not_taken_for_one_with_them(monkeypatch):
    """Ramps (where vessels of different widths meet) change the region of such a network,
    so its fields' key changes with them; networks of one width keep their keys."""
    import json

    from swarmcli.core.network import geometry
    from swarmcli.core.network.vessels import parse_network

    step = json.dumps({"format": "swarm-network", "version": 1, "nodes": {
        "in": [0, 0], "j": [5, 0], "out": [10, 0]}, "vessels": [
        {"from": "in", "to": "j", "width": 1.0}, {"from": "j", "to": "out", "width": 0.8}],
        "inlet": "in", "outlets": ["out"]})
    spec = FlowSpec("navier-stokes", 0.005)

    def keys():
        nets = (parse_network(step), load_network("tree5"))
        return [spec.key_of(n, grid_of(n)) for n in nets]

    with_ramps = keys()
    monkeypatch.setattr(geometry, "RAMP_MIN", float("inf"))
    without = keys()
    assert with_ramps[0] != without[0] and with_ramps[1] == without[1]
