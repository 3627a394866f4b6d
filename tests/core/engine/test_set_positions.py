"""Simulation.set_positions / HostSwarm.set_positions: the chains still in the network placed
at given positions, in the chains' order, whether the swarm keeps its slots sorted or not and
whichever trial of a batch; bad positions and a GPU swarm refused in one line."""

from __future__ import annotations

from dataclasses import replace
from types import SimpleNamespace

import numpy as np
import pytest

from swarmcli.core.engine.simulation import Simulation, start_positions
from swarmcli.core.kernels import minor_loop as kernels
from swarmcli.core.model.params import Params
from swarmcli.errors import ParameterError


def _elsewhere(params, raster, k):
    """k positions inside the vessels, other than the trial's own."""
    return start_positions(replace(params, seed=params.seed + 99), raster, "clump")[:k]


def test_the_active_chains_move_and_those_that_left_stay(rasters, flows):
    raster, flow = rasters("y"), flows("y", "poiseuille", 0.01)
    params = Params(particles=200, flow_m_per_s=0.01, friction=0.3)
    sim = Simulation(params, raster, flow)
    sim.major_step((0.0, 0.0))
    assert sim._swarm._perm is None  # small: the slots are the chains
    sim._swarm._status[:5] = kernels.FIRST_OUTLET  # as if five had left
    left = sim.positions[:5].copy()
    new = _elsewhere(params, raster, 195)
    assert sim.set_positions(new) == 195
    np.testing.assert_array_equal(sim.positions[5:], new)
    np.testing.assert_array_equal(sim.positions[:5], left)
    assert (sim.status[:5] == kernels.FIRST_OUTLET).all()
    sim.major_step((0.0, 0.0))
    assert np.abs(sim.positions[5:] - new).max() < 1e-3  # stepped on from there


def test_a_sorted_batch_places_each_trials_chains_in_their_own_order(rasters, flows):
    from swarmcli.core.engine.swarm import SORT_MIN_PARTICLES

    raster, flow = rasters("y"), flows("y", "poiseuille", 0.01)
    params = Params(particles=SORT_MIN_PARTICLES, flow_m_per_s=0.01, friction=0.3)
    batch = Simulation.batch(params, raster, flow, [1, 2])
    Simulation.step_batch(batch, [(0.0, 0.0)] * 2)
    assert batch[0]._swarm._perm is not None  # sorted by cell
    before = batch[0].positions.copy()
    active = np.flatnonzero(batch[1].status == kernels.ACTIVE)
    new = _elsewhere(params, raster, len(active))
    assert batch[1].set_positions(new) == len(active)
    np.testing.assert_array_equal(batch[1].positions[active], new)
    np.testing.assert_array_equal(batch[0].positions, before)  # the other trial: untouched
    Simulation.step_batch(batch, [(0.0, 0.0)] * 2)
    assert np.abs(batch[1].positions[active] - new).max() < 1e-3


def test_bad_positions_and_a_gpu_swarm_are_refused(rasters, flows):
    raster, flow = rasters("y"), flows("y", "poiseuille", 0.01)
    params = Params(particles=50, flow_m_per_s=0.01, friction=0.3)
    sim = Simulation(params, raster, flow)
    start = sim.positions.copy()
    with pytest.raises(ParameterError, match=r"allowed: \(50, 2\)"):
        sim.set_positions(start[:10])
    outside = start.copy()
    outside[3] = (1.0, 1.0)  # a metre away
    outside[4] = np.nan
    with pytest.raises(ParameterError, match="2 of 50 positions outside the vessels"):
        sim.set_positions(outside)
    np.testing.assert_array_equal(sim.positions, start)  # nothing moved
    with pytest.raises(ParameterError, match="chain 50; allowed: 0 to 49"):
        sim._swarm.set_positions(0, np.array([50]), np.zeros((1, 2)))
    sim._swarm = SimpleNamespace(status=lambda trial: np.zeros(50, np.int16))
    sim.backend = "cuda"
    with pytest.raises(ParameterError, match="needs the cpu backend"):
        sim.set_positions(start)
