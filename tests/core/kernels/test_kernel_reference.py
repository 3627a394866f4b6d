"""The optimised CPU minor loop against the previous implementation (reference_kernels.py).

The optimisation changes no decision and no arithmetic: a step takes the fast path
(kernels.fast_step) only where the reference would accept it without a test, and computes it
with the reference's own expressions; every other step runs the reference's own code. The
results are bit-identical here (same statuses, positions and exit times to the last bit). The
tolerances, 1e-12 m and 1e-12 s, only allow for the compiler rounding the same expression
differently in another function (one ulp of a mm-scale position is 2e-18 m); a real change of
the physics moves chains by micrometres and flips statuses.
"""

from __future__ import annotations

import numpy as np
import pytest
import shapely

from swarmcli.core.engine.simulation import Simulation
from swarmcli.core.engine.swarm import SORT_EVERY, SORT_MIN_PARTICLES, HostSwarm, kernel_tables
from swarmcli.core.flow.field import analytic_flow
from swarmcli.core.grid.raster import rasterise
from swarmcli.core.kernels import minor_loop as kernels
from swarmcli.core.kernels import raster as kernels_raster
from swarmcli.core.model.params import Params
from swarmcli.core.network.vessels import load_network
from tests.core.kernels import reference_kernels as reference

POSITION_TOL_M = 1e-12
TIME_TOL_S = 1e-12


def _spread(raster, n, seed=0):
    rng = np.random.default_rng(seed)
    lo = np.array(raster.network.polygon.bounds[:2])
    hi = np.array(raster.network.polygon.bounds[2:])
    out = np.zeros((0, 2))
    while len(out) < n:
        pts = lo + (hi - lo) * rng.uniform(0, 1, (2 * n + 256, 2))
        out = np.concatenate([out, pts[raster.contains(pts)]])
    return out[:n]


def _gradient(k):  # strong and turning: chains press on walls, slide, leave through caps
    return (0.8 * np.cos(0.35 * k), 0.8 * np.sin(0.35 * k))


def _both(network, n, steps, speed, spacing=50e-6):
    raster = rasterise(load_network(network), spacing)
    flow = analytic_flow(raster, "poiseuille", speed)
    params = Params(particles=n, flow_m_per_s=speed, friction=0.3, grid_spacing_m=spacing,
                    gradient_limit_T_per_m=1.0, duration_s=1e3)
    start = _spread(raster, n)
    sim = Simulation(params, raster, flow, positions=start)
    # the reference reads the same named tables by index, as it read plain tuples
    tables = kernel_tables(raster, flow)
    pos, status, exit_time = start.copy(), np.zeros(n, np.int16), np.full(n, np.nan)
    mobility = params.derived.drift_per_gradient_m_per_s_per_T_per_m
    on_wall = 0
    for k in range(steps):
        g = _gradient(k)
        reference.advance(pos, status, exit_time, mobility * g[0], mobility * g[1],
                          k * params.major_period_s, params.dt_s, params.minor_steps,
                          params.friction, tables.grid, tables.flow, tables.walls,
                          tables.region, tables.caps)
        sim.major_step(g)
        free = pos[status == kernels.ACTIVE]
        near = shapely.distance(raster.network.polygon.boundary, shapely.points(free)) < 1e-6
        on_wall = max(on_wall, int(near.sum()))
    return sim, (pos, status, exit_time), on_wall


@pytest.mark.parametrize(("network", "particles", "speed"),
                         [("straight", 400, 0.01), ("y", 600, 0.005), ("tree5", 800, 0.01)])
def test_the_optimised_kernel_gives_the_reference_results(network, particles, speed):
    sim, (pos, status, exit_time), on_wall = _both(network, particles, 40, speed)
    assert np.array_equal(sim.status, status)
    assert np.abs(sim.positions - pos).max() <= POSITION_TOL_M
    assert np.allclose(sim.exit_time, exit_time, rtol=0, atol=TIME_TOL_S, equal_nan=True)
    assert on_wall >= 10  # chains were pressed on walls
    counts = np.bincount(status, minlength=2 + len(sim.network.outlets))
    assert counts[kernels.ACTIVE] > 0
    if network != "straight":
        assert counts[kernels.FIRST_OUTLET:].sum() >= 5  # chains left through outlets


def test_a_sorted_swarm_keeps_each_chain_in_its_place():
    """From SORT_MIN_PARTICLES chains on, the engine keeps its state sorted by cell and
    re-sorts it every SORT_EVERY major steps; positions, statuses and exit times still come
    back in the particles' own order, and still as the reference computes them."""
    n = SORT_MIN_PARTICLES + 1000
    steps = 2 * SORT_EVERY + 2
    sim, (pos, status, exit_time), _ = _both("y", n, steps, 0.005)
    assert isinstance(sim._swarm, HostSwarm)
    perm = sim._swarm._perm  # the order of the chains in the kernel's slots
    assert perm is not None and not np.array_equal(perm, np.arange(n))
    assert np.array_equal(sim.status, status)
    assert np.abs(sim.positions - pos).max() <= POSITION_TOL_M
    assert np.allclose(sim.exit_time, exit_time, rtol=0, atol=TIME_TOL_S, equal_nan=True)
    assert (status != kernels.ACTIVE).sum() >= 50
    assert not sim.positions.flags.writeable  # a copy: writing to it would change nothing
    outcome = sim.outcome()
    assert outcome.in_network == int((status == kernels.ACTIVE).sum())


def test_free_cells_are_those_whose_neighbourhood_is_inside():
    raster = rasterise(load_network("y"), 50e-6)
    free = kernels_raster.free_cells(raster.cell_kind).reshape(raster.cell_kind.shape)
    kind = np.pad(raster.cell_kind, 1, constant_values=kernels.CELL_OUTSIDE)
    near_wall = (raster.cell_kind == kernels.CELL_INSIDE) & (free == 0)
    assert free.sum() > 1000 and near_wall.sum() > 100
    rng = np.random.default_rng(1)
    for mask, all_inside in ((free == 1, True), (near_wall, False)):
        cells = np.argwhere(mask)
        for j, i in cells[rng.choice(len(cells), 200)]:  # padded: kind[j + 1, i + 1] is (j, i)
            assert (kind[j:j + 3, i:i + 3] == kernels.CELL_INSIDE).all() == all_inside


def test_cell_order_sorts_active_chains_by_cell_and_puts_the_rest_last():
    raster = rasterise(load_network("y"), 50e-6)
    g = raster.grid.scalars()
    pos = _spread(raster, 3000, seed=4)
    status = np.zeros(len(pos), np.int16)
    status[::7] = kernels.FIRST_OUTLET
    count = np.empty((g.nx - 1) * (g.ny - 1) + 2, np.int64)
    order = np.empty(len(pos), np.int64)
    kernels_raster.cell_order(pos, status, g, count, order)
    assert np.array_equal(np.sort(order), np.arange(len(pos)))
    cell = (((pos[:, 1] - g.y0) * g.inv_h).astype(int) * (g.nx - 1)
            + ((pos[:, 0] - g.x0) * g.inv_h).astype(int))
    key = np.where(status == kernels.ACTIVE, cell, np.iinfo(np.int64).max)
    assert np.array_equal(order, np.argsort(key, kind="stable"))
