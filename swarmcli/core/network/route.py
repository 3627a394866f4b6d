"""The route to the goal: the vessels from the inlet to the goal outlet, and the next junction.

The live view marks the bifurcation the swarm faces next on its way to the goal. The route is
the chain of centre-line nodes from the inlet to the goal outlet's node (the network is a tree,
or the shortest path when it has loops); the swarm's progress is the median, over the chains
still in the network, of the arc length of their nearest point on the route; the next junction
is the first node of the route with three or more vessels beyond that progress.
"""

from __future__ import annotations

import heapq
from dataclasses import dataclass

import numpy as np

from swarmcli.core.network.vessels import Network


@dataclass(frozen=True)
class Route:
    nodes: tuple[str, ...]
    points: np.ndarray  # (K, 2) m, the route's nodes
    arc: np.ndarray  # (K,) m, arc length of each node from the inlet
    junctions: tuple[int, ...]  # indices into nodes of the bifurcations on the route

    def progress(self, positions: np.ndarray) -> float:
        """Median arc length (m) of the points' nearest points on the route."""
        if len(positions) == 0:
            return float(self.arc[-1])
        a, b = self.points[:-1], self.points[1:]
        e = b - a
        length2 = (e * e).sum(axis=1)
        t = np.clip(((positions[:, None, :] - a) * e).sum(axis=2) / length2, 0.0, 1.0)
        near = a + t[..., None] * e  # (N, S, 2)
        d2 = ((positions[:, None, :] - near) ** 2).sum(axis=2)
        seg = d2.argmin(axis=1)
        rows = np.arange(len(positions))
        s = self.arc[seg] + t[rows, seg] * np.sqrt(length2[seg])
        return float(np.median(s))

    def next_junction(self, positions: np.ndarray) -> tuple[float, float] | None:
        """The first junction ahead of the swarm (m), or None once it is past the last."""
        s = self.progress(positions)
        for j in self.junctions:
            if self.arc[j] > s:
                return (float(self.points[j, 0]), float(self.points[j, 1]))
        return None


def route_to(network: Network, goal: str) -> Route:
    """The route from the inlet node to the node of the goal outlet."""
    network.check_goal(goal)
    target = network.caps[1 + network.outlets.index(goal)].node
    adjacent: dict[str, list[tuple[str, float]]] = {n: [] for n in network.nodes}
    for a, b, _ in network.vessels:
        d = float(np.hypot(*np.subtract(network.nodes[b], network.nodes[a])))
        adjacent[a].append((b, d))
        adjacent[b].append((a, d))
    best = {network.inlet: 0.0}
    came: dict[str, str] = {}
    queue = [(0.0, network.inlet)]
    while queue:
        d, n = heapq.heappop(queue)
        if n == target:
            break
        if d > best[n]:
            continue
        for m, w in adjacent[n]:
            if d + w < best.get(m, np.inf):
                best[m], came[m] = d + w, n
                heapq.heappush(queue, (d + w, m))
    path = [target]
    while path[-1] != network.inlet:
        path.append(came[path[-1]])
    path.reverse()
    points = np.array([network.nodes[n] for n in path], dtype=np.float64)
    arc = np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(points, axis=0).T))])
    junctions = tuple(i for i, n in enumerate(path) if len(adjacent[n]) >= 3)
    return Route(tuple(path), points, arc, junctions)
