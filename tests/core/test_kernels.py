"""The minor-loop kernel: wall reflection and friction, and compiled == interpreted."""

from __future__ import annotations

import json
import math
import os
import subprocess
import sys

import numpy as np
import pytest

from swarmcli.core import kernels
from swarmcli.core.engine import Simulation
from swarmcli.core.params import Params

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


def _kernel_args(sim, gradient):
    mobility = sim.params.derived.drift_per_gradient_m_per_s_per_T_per_m
    p = sim.params
    return (mobility * gradient[0], mobility * gradient[1], 0.0, p.dt_s, 150, p.friction,
            sim._grid, sim._flow, sim._walls, sim._region, sim._caps)


def test_compiled_kernel_agrees_with_its_python_function(rasters, flows):
    params = Params(particles=120, flow_m_per_s=0.03, friction=0.3, seed=9)
    sim = Simulation(params, rasters("tree5"), flows("tree5", "poiseuille", 0.03))
    # Put particles all over the network, so walls, corners and caps all play a part.
    rng = np.random.default_rng(0)
    minx, miny, maxx, maxy = sim.network.polygon.bounds
    pts = np.column_stack([rng.uniform(minx, maxx, 20_000), rng.uniform(miny, maxy, 20_000)])
    sim.positions[:] = pts[sim.raster.contains(pts)][:120]
    args = _kernel_args(sim, (0.3, -0.4))
    state = [(sim.positions.copy(), sim.status.copy(), sim.exit_time.copy()) for _ in range(2)]
    kernels.advance(*state[0], *args)
    kernels.advance.py_func(*state[1], *args)
    (pos_c, st_c, t_c), (pos_p, st_p, t_p) = state
    assert np.array_equal(st_c, st_p)
    assert (st_c != kernels.ACTIVE).sum() > 5  # some particles left through caps
    assert np.allclose(pos_c, pos_p, rtol=0, atol=1e-12)
    assert np.allclose(t_c, t_p, rtol=0, atol=1e-12, equal_nan=True)


_PURE = """
import json, sys
from swarmcli.core.flow import analytic_flow
from swarmcli.core.grid import rasterise
from swarmcli.core.network import load_network
from swarmcli.core.engine import Simulation
from swarmcli.core.params import Params
r = rasterise(load_network("y"), 50e-6)
f = analytic_flow(r, "poiseuille", 0.02)
s = Simulation(Params(particles=12, flow_m_per_s=0.02, seed=3, grid_spacing_m=50e-6), r, f)
for _ in range(int(sys.argv[1])):
    s.major_step((0.2, 0.3))
print(json.dumps({"pos": s.positions.tolist(), "status": s.status.tolist(),
                  "t": [None if t != t else t for t in s.exit_time.tolist()]}))
"""


def test_whole_chain_without_jit_matches_compiled():
    """NUMBA_DISABLE_JIT=1 runs raster, flow and kernel as plain Python: same results."""
    steps = 16
    env = {**os.environ, "NUMBA_DISABLE_JIT": "1"}
    pure = json.loads(subprocess.run([sys.executable, "-c", _PURE, str(steps)], env=env,
                                     capture_output=True, text=True, check=True).stdout)
    jit = json.loads(subprocess.run([sys.executable, "-c", _PURE, str(steps)],
                                    capture_output=True, text=True, check=True).stdout)
    assert pure["status"] == jit["status"]
    assert np.allclose(pure["pos"], jit["pos"], rtol=0, atol=1e-12)
    tp = [math.nan if t is None else t for t in pure["t"]]
    tj = [math.nan if t is None else t for t in jit["t"]]
    assert np.allclose(tp, tj, rtol=0, atol=1e-12, equal_nan=True)
