"""The minor-loop kernel: wall reflection and friction, and compiled == interpreted."""

from __future__ import annotations

import json
import math
import os
import subprocess
import sys

import numpy as np
import pytest

from swarmcli.core.engine.simulation import Simulation
from swarmcli.core.flow.field import analytic_flow
from swarmcli.core.grid.raster import rasterise
from swarmcli.core.kernels import minor_loop as kernels
from swarmcli.core.model.params import Params
from swarmcli.core.network.vessels import load_network
from tests.conftest import DATA

WALL = -0.5e-3  # the lower wall of `straight`


def _one_step(rasters, flows, start, gradient, friction, network="straight", dt=0.01):
    """One minor step of dt from `start` in still fluid; returns (end, step without walls)."""
    params = Params(particles=1, dt_s=dt, minor_steps=1, friction=friction,
                    gradient_limit_T_per_m=1.0)
    sim = Simulation(params, rasters(network), flows(network, "zero", 0.0),
                     positions=[start])
    sim.major_step(gradient)
    free = params.derived.drift_per_gradient_m_per_s_per_T_per_m * np.array(gradient) * dt
    return sim.positions[0], free


def test_reflection_keeps_the_tangential_and_mirrors_the_normal_component(rasters, flows):
    start = np.array([5e-3, WALL + 10e-6])
    end, d = _one_step(rasters, flows, start, (0.6, -0.8), friction=0.0)
    assert d[1] < -10e-6  # the free step would cross the wall
    overshoot = WALL - (start[1] + d[1])
    assert end[0] == pytest.approx(start[0] + d[0], abs=1e-15)
    assert end[1] == pytest.approx(WALL + overshoot, abs=1e-15)


def test_reflection_at_a_slanted_wall(rasters, flows):
    net = rasters("y").network
    b, up = np.array(net.nodes["b"]), np.array(net.nodes["up"])
    u = (up - b) / np.hypot(*(up - b))
    n_in = np.array([u[1], -u[0]])  # the upper wall's inward normal
    wall_point = (b + up) / 2 - 0.5e-3 * n_in
    start = wall_point + 8e-6 * n_in
    gradient = tuple(-0.9 * n_in + 0.3 * u)
    end, d = _one_step(rasters, flows, start, gradient, friction=0.0, network="y")
    dn, dt = d @ n_in, d @ u
    assert dn < -8e-6
    assert (end - start) @ u == pytest.approx(dt, abs=1e-15)
    assert (end - wall_point) @ n_in == pytest.approx(-(8e-6 + dn), abs=1e-15)


@pytest.mark.parametrize("friction", [0.1, 0.5])
def test_friction_removes_mu_times_the_normal_component(rasters, flows, friction):
    start = np.array([5e-3, WALL + 10e-6])
    end, d = _one_step(rasters, flows, start, (0.6, -0.8), friction)
    expected = d[0] - friction * abs(d[1])
    assert expected > 0
    assert end[0] - start[0] == pytest.approx(expected, abs=1e-15)


def test_friction_never_reverses_the_motion(rasters, flows):
    start = np.array([5e-3, WALL + 10e-6])
    end, d = _one_step(rasters, flows, start, (0.6, -0.8), friction=1.0)
    assert d[0] - abs(d[1]) < 0
    assert end[0] == start[0]


def test_steady_sliding_speed_along_a_wall(rasters, flows):
    """Pressed against the wall, a chain slides at v_t - mu |v_n| (Coulomb, overdamped)."""
    mu, g = 0.3, (0.8, -0.6)
    params = Params(particles=10, friction=mu, gradient_limit_T_per_m=1.0, seed=2)
    sim = Simulation(params, rasters("straight"), flows("straight", "zero", 0.0))
    for _ in range(30):  # 1.5 s: every chain reaches the lower wall (0.9 mm at 1.1 mm/s)
        sim.major_step(g)
    assert (sim.positions[:, 1] < WALL + 5e-6).all()
    x0 = sim.positions[:, 0].copy()
    sim.major_step(g)
    v = params.derived.drift_speed_m_per_s(1.0)
    expected = v * (g[0] - mu * abs(g[1]))
    assert (sim.positions[:, 0] - x0) / params.major_period_s == pytest.approx(expected,
                                                                                 rel=1e-9)


def test_long_steps_slide_out_through_an_outlet_corner(rasters, flows):
    """Steps longer than a cell near a cap corner: the crossed wall is found exactly, so
    chains pressed into the corner slide out through the cap instead of sticking there."""
    rng = np.random.default_rng(1)
    pts = np.column_stack([rng.uniform(9.8e-3, 10e-3, 3000), rng.uniform(-0.5e-3, 0.5e-3, 3000)])
    raster = rasters("straight")
    pts = pts[raster.contains(pts)][:2000]
    params = Params(particles=len(pts), dt_s=0.012, friction=0.0, gradient_limit_T_per_m=1.0,
                    duration_s=10)
    sim = Simulation(params, raster, flows("straight", "zero", 0.0), positions=pts)
    sim.run(lambda t: (0.96, 0.28))
    assert sim.active == 0 and sim.outlet_counts == {"out": len(pts)}


def test_sliding_chains_go_round_an_obtuse_corner():
    """Pressed onto the outer wall of a 34 degree bend and sliding along it, chains go round
    the corner onto the next wall instead of stopping at it (friction 0)."""
    raster = rasterise(load_network(DATA / "networks/bends.json"))
    flow = analytic_flow(raster, "zero", 0.0)
    start = np.column_stack([np.linspace(3.0e-3, 3.9e-3, 50), np.full(50, -0.499e-3)])
    params = Params(particles=50, friction=0.0, gradient_limit_T_per_m=1.0, duration_s=3)
    sim = Simulation(params, raster, flow, positions=start)
    for _ in range(60):
        sim.major_step((1.0, -0.1))
    assert (sim.positions[:, 0] > 4.5e-3).all()  # past the corner at x = 4.15 mm


def test_no_step_cuts_through_the_tip_of_a_crotch(rasters, flows):
    """Chains in the upper branch of `y`, pushed down onto the crotch, never jump across its
    tip into the lower branch in one step (they may go round it, through the junction)."""
    raster = rasters("y")
    apex_x = 5e-3 + 0.5e-3 / math.sin(math.pi / 6)
    slope = math.tan(math.pi / 6)

    def beyond(p, sign):  # past the apex, on the upper (+1) or lower (-1) side of the crotch
        return (p[:, 0] > apex_x) & (sign * p[:, 1] > (p[:, 0] - apex_x) * slope)

    rng = np.random.default_rng(2)
    pts = np.column_stack([rng.uniform(6.0e-3, 6.4e-3, 4000), rng.uniform(0.0, 0.3e-3, 4000)])
    pts = pts[raster.contains(pts) & beyond(pts, +1)][:500]
    params = Params(particles=len(pts), dt_s=0.02, minor_steps=1, friction=0.0,
                    gradient_limit_T_per_m=1.0)
    sim = Simulation(params, raster, flows("y", "zero", 0.0), positions=pts)
    for _ in range(100):
        before = beyond(sim.positions, +1)
        sim.major_step((-0.2, -0.98))
        assert not (before & beyond(sim.positions, -1)).any()
    assert beyond(sim.positions, -1).sum() > 10  # many did reach it: round, the long way


_PURE = """
import json, sys
import numpy as np
from swarmcli.core.engine.simulation import Simulation
from swarmcli.core.flow.field import analytic_flow
from swarmcli.core.grid.raster import rasterise
from swarmcli.core.network.vessels import load_network
from swarmcli.core.model.params import Params
r = rasterise(load_network(sys.argv[1]), 50e-6)
f = analytic_flow(r, "poiseuille", 0.03)
rng = np.random.default_rng(0)
lo, hi = np.array(r.network.polygon.bounds[:2]), np.array(r.network.polygon.bounds[2:])
pts = lo + (hi - lo) * rng.uniform(0, 1, (4000, 2))
pts = pts[r.contains(pts)][:int(sys.argv[2])]
p = Params(particles=len(pts), flow_m_per_s=0.03, friction=0.3, grid_spacing_m=50e-6)
s = Simulation(p, r, f, positions=pts)
for k in range(int(sys.argv[3])):
    s.major_step((0.4 * np.cos(k), 0.4 * np.sin(k)))
print(json.dumps({"pos": s.positions.tolist(), "status": s.status.tolist(),
                  "t": [None if t != t else t for t in s.exit_time.tolist()]}))
"""


@pytest.mark.parametrize("network", ["tree5", "y"])
def test_compiled_kernel_matches_plain_python(network):
    """NUMBA_DISABLE_JIT=1 runs raster, flow and kernel as plain Python: same results.

    Chains start all over the network under a turning gradient, so that walls, corners,
    friction and caps all play a part (some leave, some press on walls).
    """
    args = [sys.executable, "-c", _PURE, network, "60", "12"]
    env = {**os.environ, "NUMBA_DISABLE_JIT": "1"}
    pure = json.loads(subprocess.run(args, env=env, capture_output=True, text=True,
                                     check=True).stdout)
    jit = json.loads(subprocess.run(args, capture_output=True, text=True, check=True).stdout)
    assert pure["status"] == jit["status"]
    assert sum(s != kernels.ACTIVE for s in jit["status"]) >= 3
    assert np.allclose(pure["pos"], jit["pos"], rtol=0, atol=1e-12)
    tp = [math.nan if t is None else t for t in pure["t"]]
    tj = [math.nan if t is None else t for t in jit["t"]]
    assert np.allclose(tp, tj, rtol=0, atol=1e-12, equal_nan=True)
