"""The 3-D minor loop's walls (issue 33 item 3): a million chain-steps of strong gradients
that turn every major step, driving chains into the bends and junctions of tree5-3d and of a
network with curved vessels of unequal radii, steps near the longest allowed: no chain ever
ends a step outside the lumen, and every chain that leaves does so on an end disc."""

from __future__ import annotations

import itertools
import json
import math

import numpy as np
import pytest

from swarmcli.core.engine.tubes import TubeTrial
from swarmcli.core.grid.tubes import distances, in_network
from swarmcli.core.kernels.region import ACTIVE, FIRST_OUTLET, INLET
from swarmcli.core.kernels.tube_tables import SEG_RADIUS
from swarmcli.core.model.params import Params
from swarmcli.core.network.tubes import load_any, parse_tubes


def curved() -> str:
    """A Y whose branches curve out of plane (centre-line points), of unequal radii."""
    up = [[4 + 4 * math.sin(a), 3 * (1 - math.cos(a)), 2 * math.sin(2 * a)]
          for a in np.linspace(0.2, 1.4, 7)]
    down = [[4 + k, -0.6 * k, -0.5 * k * k / 3] for k in (1.0, 2.0, 3.0)]
    return json.dumps({
        "format": "swarm-network", "version": 2, "name": "curved",
        "nodes": {"in": [0, 0, 0], "j": [4, 0, 0], "up": [8, 3, -1], "down": [8, -2.8, -3]},
        "vessels": [{"from": "in", "to": "j", "radius": 0.5},
                    {"from": "j", "to": "up", "radius": 0.4, "points": up},
                    {"from": "j", "to": "down", "radius": 0.3, "points": down}],
        "inlet": "in", "outlets": ["up", "down"]})


DIRECTIONS = np.array([d for d in itertools.product((-1, 0, 1), repeat=3) if any(d)], float)
DIRECTIONS /= np.linalg.norm(DIRECTIONS, axis=1)[:, None]


def spread(trial: TubeTrial, n: int, rng) -> np.ndarray:
    lo, hi = trial.network.bounds_m()[:, 0], trial.network.bounds_m()[:, 1]
    out = np.zeros((0, 3))
    while len(out) < n:
        pts = rng.uniform(lo, hi, (20 * n, 3))
        out = np.concatenate([out, pts[in_network(pts, trial.tables.capsules,
                                                  trial.tables.discs)]])
    return out[:n]


@pytest.mark.parametrize(("network", "dt_ms", "friction"),
                         [("tree5-3d", 20.0, 0.3), ("curved", 7.0, 0.0), ("tree5-3d", 20.0, 2.0)])
def test_a_million_steps_into_bends_and_junctions_leave_no_chain_outside(network, dt_ms,
                                                                           friction):
    net = load_any(network) if network == "tree5-3d" else parse_tubes(curved())
    n, majors, minors = 2000, 100, 5
    p = Params(particles=n, gradient_limit_T_per_m=1.0, dt_s=dt_ms * 1e-3,
               minor_steps=minors, friction=friction, duration_s=1e4)
    probe = TubeTrial(Params(particles=1), net)
    trial = TubeTrial(p, net, positions=spread(probe, n, np.random.default_rng(1)))
    caps, discs = trial.tables.capsules, trial.tables.discs
    longest = 0.0
    rng = np.random.default_rng(2)
    for k in range(majors):
        before = trial.positions.copy()
        trial.major_step(tuple(DIRECTIONS[rng.integers(len(DIRECTIONS))]))
        active = trial.status == ACTIVE
        d, _ = distances(trial.positions[active], caps)
        assert (d <= caps.rows[:, SEG_RADIUS]).any(axis=1).all(), f"major step {k}"
        assert in_network(trial.positions[active], caps, discs).all()  # none past a disc
        longest = max(longest, float(np.linalg.norm(trial.positions[active] - before[active],
                                                    axis=1).max(initial=0.0)) / minors)
    left = trial.status != ACTIVE
    assert left.sum() < n  # most stay in, pressed into the walls
    codes = trial.status[left]
    assert set(codes.tolist()) <= {INLET, *range(FIRST_OUTLET, FIRST_OUTLET + len(net.outlets))}
    disc = np.where(codes == INLET, 0, codes - FIRST_OUTLET + 1)
    rel = trial.positions[left] - discs.centre[disc]
    axial = np.einsum("nk,nk->n", rel, discs.outward[disc])
    assert np.abs(axial).max() < 1e-15
    assert (np.linalg.norm(rel, axis=1) <= discs.radius[disc] * (1 + 1e-12)).all()
    assert longest > 0.3 * trial.tables.cells.margin  # the steps were long
