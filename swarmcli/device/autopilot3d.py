"""The autopilot in a 3-D network: ``--input autopilot[:expert]`` follows the route's centre line.

The 2-D controllers (``core.control``) plan on a raster of the plane; in a network of tubes the
route is the chain of centre lines from the inlet to the goal (``route_line``). Each major step
``RouteFollower`` finds, for each chain still in the network, the point of the route nearest
it and the direction from the chain to the point ``LOOKAHEAD_M`` further along (which also
pulls it back to the centre line); the command is the mean of those directions, plus the
vertical gradient that holds the chains' weight less buoyancy
(``engine.tubes.submerged_weight_N``), so that the swarm neither sinks onto the lower wall nor
loses the push along the route; the sum is as long as the gradient limit allows. A look-ahead
of 4 mm (``LOOKAHEAD_M``) turns the swarm into a branch before its leaders pass the junction:
in tree5-3d (200 chains, 60 s, seed 1) it sends 96 chains to o4 and 1 to o5 (1 mm: 36 and 42).
``autopilot:none`` commands nothing. The 2-D ``greedy`` and ``operator`` autopilots have no
3-D counterpart yet and are refused in one line.
"""

from __future__ import annotations

import math
from collections import deque

import numpy as np

from swarmcli.device.inputs import Input
from swarmcli.errors import InputSpecError

LOOKAHEAD_M = 4e-3
ROUTE_NAMES = ("expert", "route")  # the 3-D route follower
NAMES_3D = ("none", *ROUTE_NAMES)


def route_line(network, goal: str) -> np.ndarray:
    """(k, 3) m: the centre lines from the inlet to ``goal``, joined in order (the network's
    graph searched breadth first: in a tree, the one path)."""
    parent: dict[str, tuple[str, int] | None] = {network.inlet: None}
    todo = deque([network.inlet])
    while todo:
        node = todo.popleft()
        for i, t in enumerate(network.tubes):
            for a, b in ((t.start, t.end), (t.end, t.start)):
                if a == node and b not in parent:
                    parent[b] = (a, i)
                    todo.append(b)
    if goal not in parent:
        raise InputSpecError(f"goal {goal!r} cannot be reached from the inlet")
    pieces = []
    node = goal
    while parent[node] is not None:
        prev, i = parent[node]  # type: ignore[misc]
        t = network.tubes[i]
        line = t.line if t.start == prev else t.line[::-1]
        pieces.append(line)
        node = prev
    pieces.reverse()
    return np.vstack([pieces[0], *[p[1:] for p in pieces[1:]]])


def along(line: np.ndarray, points: np.ndarray) -> np.ndarray:
    """(n,) m: the arc length along ``line`` of its point nearest each of ``points`` (n, 3)."""
    a, d = line[:-1], np.diff(line, axis=0)
    lengths = np.linalg.norm(d, axis=1)
    rel = points[:, None, :] - a[None]  # (n, segments, 3)
    u = np.clip(np.einsum("nsj,sj->ns", rel, d) / np.maximum(lengths ** 2, 1e-30), 0, 1)
    gap = np.linalg.norm(rel - u[..., None] * d[None], axis=2)
    k = np.argmin(gap, axis=1)
    ends = np.concatenate([[0.0], np.cumsum(lengths)])
    return ends[k] + u[np.arange(len(points)), k] * lengths[k]


def point_at(line: np.ndarray, s: np.ndarray) -> np.ndarray:
    """(n, 3): the points of ``line`` at arc lengths ``s`` (n,), clipped to its ends."""
    lengths = np.linalg.norm(np.diff(line, axis=0), axis=1)
    ends = np.concatenate([[0.0], np.cumsum(lengths)])
    s = np.clip(s, 0.0, ends[-1])
    k = np.minimum(np.searchsorted(ends, s, side="right") - 1, len(lengths) - 1)
    u = (s - ends[k]) / np.where(lengths[k] > 0, lengths[k], 1.0)
    return line[k] + u[:, None] * (line[k + 1] - line[k])


def route_gradient(direction: np.ndarray, hold_T_per_m: float, limit: float) -> np.ndarray:
    """``hold`` T/m up plus the longest push along ``direction`` (unit) within ``limit``."""
    hold = min(max(hold_T_per_m, -limit), limit)
    dz = float(direction[2])
    push = -hold * dz + math.sqrt(max((hold * dz) ** 2 - hold * hold + limit * limit, 0.0))
    return np.array([0.0, 0.0, hold]) + push * direction


class RouteFollower(Input):
    """``--input autopilot[:expert]`` in a 3-D network (``observe`` gets an
    ``engine.tubes.TubeTrial``); ``autopilot:none`` commands a zero gradient."""

    kind = "autopilot"
    dims = 3

    def __init__(self, name: str, limit_T_per_m: float):
        self.name, self.limit = name, float(limit_T_per_m)
        self._trial = None
        self._line: np.ndarray | None = None
        self._hold = 0.0

    @property
    def peak_T_per_m(self) -> float:
        return self.limit

    def observe(self, trial) -> None:
        if trial is not self._trial:
            from swarmcli.core.engine.tubes import submerged_weight_N

            self._trial = trial
            self._line = route_line(trial.network, trial.goal)
            p = trial.params
            self.limit = p.gradient_limit_T_per_m
            self._hold = submerged_weight_N(p) / p.derived.force_per_gradient_N_per_T_per_m

    def gradient_at(self, t_s: float) -> tuple[float, float, float]:  # type: ignore[override]
        trial, line = self._trial, self._line
        if self.name == "none" or trial is None or line is None:
            return (0.0, 0.0, 0.0)
        active = trial.status == 0
        if not active.any():
            return (0.0, 0.0, 0.0)
        pts = trial.positions[active]
        aims = point_at(line, along(line, pts) + LOOKAHEAD_M) - pts
        aims /= np.maximum(np.linalg.norm(aims, axis=1), 1e-12)[:, None]
        aim = aims.mean(axis=0)
        size = float(np.linalg.norm(aim))
        if size == 0.0:
            return (0.0, 0.0, 0.0)
        g = route_gradient(aim / size, self._hold, self.limit)
        return (float(g[0]), float(g[1]), float(g[2]))


def parse_autopilot_3d(spec: str, limit_T_per_m: float) -> RouteFollower:
    """``autopilot``, ``autopilot:expert`` (or ``:route``) and ``autopilot:none`` in 3-D."""
    _, sep, name = spec.partition(":")
    if name not in NAMES_3D and not (name == "" and not sep):
        raise InputSpecError(f"--input {spec!r} in a 3-D network; allowed: autopilot, "
                             f"autopilot:{', autopilot:'.join(NAMES_3D)} (the route's centre "
                             "line; greedy and operator are 2-D only)")
    return RouteFollower(name or "expert", limit_T_per_m)
