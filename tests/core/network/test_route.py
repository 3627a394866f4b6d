"""The route to the goal and the next junction the swarm faces on it."""

from __future__ import annotations

import numpy as np
import pytest

from swarmcli.core.network.route import route_to
from swarmcli.core.network.vessels import load_network


def test_tree5_route_to_o4_and_the_next_junction():
    net = load_network("tree5")
    route = route_to(net, "o4")
    assert route.nodes == ("in", "b1", "b3", "b4", "o4")
    assert [route.nodes[j] for j in route.junctions] == ["b1", "b3", "b4"]
    assert route.arc[-1] == pytest.approx(20e-3, rel=1e-3)  # four vessels of 5 mm
    b1, b3, b4 = (np.asarray(net.nodes[n]) for n in ("b1", "b3", "b4"))
    clump = np.array([[1.5e-3, 0.0]]) + np.random.default_rng(0).uniform(-4e-4, 4e-4, (50, 2))
    assert route.next_junction(clump) == pytest.approx(tuple(b1))
    between = b1 + 0.5 * (b3 - b1) + np.zeros((10, 2))
    assert route.next_junction(between) == pytest.approx(tuple(b3))
    past = b4 + 0.5 * (np.asarray(net.nodes["o4"]) - b4) + np.zeros((10, 2))
    assert route.next_junction(past) is None
    # the median decides: most of the swarm still before b1
    mixed = np.concatenate([clump, between[:5]])
    assert route.next_junction(mixed) == pytest.approx(tuple(b1))


def test_route_in_a_straight_network_has_no_junction():
    route = route_to(load_network("straight"), "out")
    assert route.nodes == ("in", "out") and route.junctions == ()
    assert route.next_junction(np.array([[1e-3, 0.0]])) is None
