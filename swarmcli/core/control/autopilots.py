"""Autopilots: controllers that play the operator, one gradient per major step.

A controller sees what the operator sees: the network (its geometry and raster), the goal
outlet and the particle positions and statuses; not the flow field. ``reset`` is called once
per trial, ``command`` once per major step before the step runs; the gradient it returns (T/m)
is never larger than the limit it was reset with. Controllers are deterministic: the same
trial gives the same commands, serially, in a process pool or on a cluster.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import numpy as np

from swarmcli.core.control.expert_pass import (
    DECIDE,
    DONE,
    LOST,
    ExpertKnobs,
    expert_knobs,
    expert_pass,
    expert_tables,
    gather_at_nodes,
    mean_direction,
)
from swarmcli.core.control.maps import GoalMap, goal_map
from swarmcli.core.grid.raster import Raster
from swarmcli.core.kernels.region import ACTIVE


class Controller:
    """The interface every autopilot implements; this base is the ``none`` autopilot."""

    name = "none"
    summary = "zero input: the swarm splits with the flow"

    def reset(self, raster: Raster, goal: str, limit_T_per_m: float, seed: int = 0) -> None:
        """Start a trial in ``raster.network`` toward ``goal`` with this gradient limit; the
        trial's seed is for controllers that draw random numbers (these do not)."""
        self.raster, self.goal, self.limit = raster, goal, float(limit_T_per_m)

    def command(self, t_s: float, positions: np.ndarray, status: np.ndarray,
                previous: tuple | None = None) -> tuple[float, float]:
        """The gradient (T/m) for the major step that starts at trial time ``t_s``.

        ``positions`` (N, 2) in m and ``status`` (N,) (0 = still in the network) of every
        chain. ``previous``: where these chains were dt seconds ago, (positions, dt), for a
        caller that knows it otherwise than from the last command's positions (a simulated
        person who sees no identities estimates it from the picture), and optionally the
        gradient that acted meanwhile, (positions, dt, (gx, gy)) (a person's hand applies its
        commands late); None: from the last command. Returns at most ``limit`` in
        magnitude.
        """
        return (0.0, 0.0)


def clip_to_limit(gx: float, gy: float, limit: float) -> tuple[float, float]:
    """(gx, gy) scaled down to the limit if larger; NaN becomes zero."""
    if not (math.isfinite(gx) and math.isfinite(gy)):
        return (0.0, 0.0)
    size = math.hypot(gx, gy)
    if size > limit:
        s = limit / size
        return (gx * s, gy * s)
    return (float(gx), float(gy))


class GreedyController(Controller):
    """The mean of the chains' directions down the geodesic distance map, at the limit."""

    name = "greedy"
    summary = "mean direction down the geodesic distance to the goal, at the limit"

    def reset(self, raster: Raster, goal: str, limit_T_per_m: float, seed: int = 0) -> None:
        super().reset(raster, goal, limit_T_per_m)
        self.map = goal_map(raster, goal)

    def command(self, t_s: float, positions: np.ndarray, status: np.ndarray,
                previous: tuple | None = None) -> tuple[float, float]:
        pos = np.ascontiguousarray(positions, dtype=np.float64)
        sx, sy, _ = mean_direction(pos, status, self.raster.grid.scalars(), self.map.direction)
        return at_limit(sx, sy, self.limit)


def at_limit(dx: float, dy: float, limit: float) -> tuple[float, float]:
    """The direction (dx, dy) scaled to the limit; zero for a zero (or non-finite) direction."""
    size = math.hypot(dx, dy)
    if not (math.isfinite(size) and size > 0):
        return (0.0, 0.0)
    return clip_to_limit(dx * limit / size, dy * limit / size, limit)


SPEED_WINDOW_S = 0.5  # the expert reads the flow's pace from the chains' first half second


@dataclass(frozen=True)
class ExpertTuning:
    """The expert's knobs (defaults tuned on tree5 at the paper's points, bench/autopilot.py)."""

    target: float = 0.3  # the safe side begins this many half-widths past the centre line
    hopeless: float = 3.0  # give up on chains that need more than this x the drift sideways
    slack_s: float = 0.05  # a chain weighs 1 / (the time it can wait, at least this) ** power
    urgency_power: float = 2.0
    harm: float = 0.5  # weight (same scale) of a safe chain near its bifurcation against ...
    harm_time_s: float = 0.5  # ... pushes off its side, "near": there within this time
    tilt: float = 0.0  # rad: push this much upstream of straight sideways
    crotch: float = 1.0  # the flow splits this far toward the crotch's tip past the node
    angles: int = 360  # candidate directions per command
    samples: int = 512  # chains sampled per command to learn the drift per gradient
    recover: float = 1.0  # weight of a chain resting in a wrong branch just off the route,
    recover_ratio: float = 0.075  # ... only while the drift at the limit is at least this
    #                       share of the chains' speed seen in the inlet vessel (leading chains
    #                       back up a branch against a strong flow only costs chains) ...
    rest_share: float = 0.5  # ... "resting": moving on slower than this x the drift at the limit
    give_up_s: float = 2.0  # lead chains in wrong branches back while they gain ground ...
    gain_m: float = 50e-6  # ... at least this much mean distance to the goal per give_up_s


class ExpertController(Controller):
    """Triage before every bifurcation: push the chains that can still make it to the goal
    side of their vessel, those that can least afford to wait first.

    Every vessel on the route before a bifurcation has a goal side (the wall on the side of the
    goal branch; the safe side begins ``target`` half-widths past the centre line). A chain
    short of it needs ``need`` metres sideways and has ``time_left`` until the flow splits
    (the distance to the crotch over its speed along the vessel, observed between commands).
    With the sideways drift speed ``possible`` at the limit (learnt from the chains in
    mid-vessel, where the flow runs along the vessel) its slack is ``time_left - need /
    possible``; chains that need more than ``hopeless`` x possible are given up (outliers),
    the others weigh 1 / slack ** power. Safe chains about to reach their bifurcation weigh
    against pushes off their side. The command is the direction, among ``angles`` candidates,
    that best serves the weighted pushes of all vessels, at the limit. With nobody to serve it
    follows the geodesic map; with only chains in wrong branches left it pushes them off the
    walls so the flow takes them out.
    """

    name = "expert"
    summary = ("triage before each bifurcation: push the chains that can still reach the goal "
               "side, least slack first")

    def __init__(self, tuning: ExpertTuning | None = None):
        self.tuning = tuning or ExpertTuning()

    def reset(self, raster: Raster, goal: str, limit_T_per_m: float, seed: int = 0) -> None:
        super().reset(raster, goal, limit_T_per_m)
        t = self.tuning
        self.map = goal_map(raster, goal)
        self.plan = route_plan(self.map, t.tilt, t.crotch)
        self.knobs = expert_knobs(ExpertKnobs(t.target, t.hopeless, t.slack_s,
                                              t.urgency_power, t.harm, t.harm_time_s,
                                              t.recover, t.rest_share))
        self.knobs_no_recover = self.knobs._replace(recover=0.0)
        plan = self.plan
        self.tables = expert_tables(raster.grid.scalars(), plan.label, self.map.direction,
                                    plan.role, plan.start, plan.down, plan.goal_side,
                                    plan.half_width, plan.length, plan.reach, plan.away)
        self.prev = np.zeros((0, 2))
        self.prev_t = 0.0
        self.prev_g = (0.0, 0.0)
        self.lost_since: float | None = None  # when only chains in wrong branches were left
        self.best_d = math.inf  # their least mean geodesic distance to the goal since then
        self.mobility = 0.0  # drift speed per gradient (m/s per T/m), learnt; 0: not yet
        self.speed = 0.0  # the chains' median speed (m/s) over the first commands: the flow's
        a = np.linspace(0.0, 2 * math.pi, t.angles, endpoint=False)
        self.candidates = np.column_stack([np.cos(a), np.sin(a)])
        self.cos = self.candidates @ self.plan.push.T  # (angles, vessels)
        self.cos_against = np.minimum(self.cos, 0.0)  # harm counts only against pushes
        k = len(self.plan.role)
        self.weight, self.harm = np.zeros(k), np.zeros(k)
        self.samples = np.zeros(t.samples)
        self._vectors, self._finite = np.empty((0, 2)), np.empty(0)  # for _at_nodes

    def command(self, t_s: float, positions: np.ndarray, status: np.ndarray,
                previous: tuple | None = None) -> tuple[float, float]:
        pos = np.ascontiguousarray(positions, dtype=np.float64)
        if previous is None:
            dt = t_s - self.prev_t if len(self.prev) == len(pos) else 0.0
            prev = self.prev if dt > 0 else pos
        else:
            prev = np.ascontiguousarray(previous[0], dtype=np.float64)
            dt = float(previous[1]) if len(prev) == len(pos) else 0.0
            prev = prev if dt > 0 else pos
        if dt > 0 and t_s <= SPEED_WINDOW_S:
            moving = status == ACTIVE
            if moving.any():
                v = np.hypot(*(pos[moving] - prev[moving]).T) / dt
                self.speed = max(self.speed, float(np.median(v)))
        drift = self.mobility * self.limit
        recover = drift >= self.tuning.recover_ratio * self.speed
        knobs = self.knobs if recover else self.knobs_no_recover
        applied = self.prev_g if previous is None or len(previous) < 3 else previous[2]
        on, sx, sy, m, served = expert_pass(pos, status, prev, dt, self.tables, knobs, drift,
                                    applied, self.limit, self.weight, self.harm,
                                    self.samples)
        if m >= 5:
            est = float(np.median(self.samples[:m]))
            if est > 0:
                self.mobility = est if self.mobility == 0 else 0.7 * self.mobility + 0.3 * est
        self.prev = pos.copy()
        self.prev_t = t_s
        if served:
            # harm counts only against pushes off a safe chain's side
            score = self.cos @ self.weight + self.cos_against @ self.harm
            gx, gy = self.candidates[int(np.argmax(score))]
        elif on:
            gx, gy = sx, sy
        else:
            gx, gy = self._win_back(t_s, pos, status)
        self.prev_g = at_limit(gx, gy, self.limit)
        return self.prev_g

    def _win_back(self, t_s: float, pos: np.ndarray, status: np.ndarray
                  ) -> tuple[float, float]:
        """With only chains in wrong branches left: lead them back down the map (where the flow
        at the walls is weak, friction holds them and the push walks them back to the route)
        while that gains ground; once it has not for ``give_up_s``, push them off the walls."""
        n, m = self._at_nodes(pos, status, self.map.direction)
        if n == 0:
            return (0.0, 0.0)
        # the mean of the finite distances, exactly as ndarray.mean gives it (its sum, divided)
        mean_d = float(np.add.reduce(self._finite[:m])) / m if m else math.inf
        if self.lost_since is None:
            self.lost_since, self.best_d = t_s, mean_d
        if mean_d < self.best_d - self.tuning.gain_m:
            self.lost_since, self.best_d = t_s, mean_d
        if t_s - self.lost_since > self.tuning.give_up_s or not math.isfinite(mean_d):
            return self._off_the_walls(pos, status)
        gx, gy = self._vectors[:n].sum(axis=0)
        return (float(gx), float(gy))

    def _off_the_walls(self, pos: np.ndarray, status: np.ndarray) -> tuple[float, float]:
        """The mean wall normal (into the vessels) at the chains still in the network."""
        n, _ = self._at_nodes(pos, status, self.raster.normal)
        if n == 0:
            return (0.0, 0.0)
        gx, gy = self._vectors[:n].mean(axis=0)
        return (float(gx), float(gy))

    def _at_nodes(self, pos: np.ndarray, status: np.ndarray, vector: np.ndarray
                  ) -> tuple[int, int]:
        """vector at the active chains' nearest nodes into self._vectors[:n], their finite
        distances to the goal into self._finite[:m] (expert_pass.gather_at_nodes: what
        indexing by GoalMap.nodes_of gives, in one compiled pass); returns (n, m)."""
        if len(self._finite) < len(pos):
            self._vectors, self._finite = np.empty((len(pos), 2)), np.empty(len(pos))
        return gather_at_nodes(pos, status, self.tables.grid, vector, self.map.distance,
                               self._vectors, self._finite)


@dataclass(frozen=True)
class RoutePlan:
    """Per vessel of the network: how the expert treats chains in it (arrays indexed by vessel)."""

    role: np.ndarray  # DECIDE: on the route, a bifurcation ahead; DONE: last stretch; LOST
    start: np.ndarray  # (K, 2) m: the vessel's upstream end on the route
    down: np.ndarray  # (K, 2) unit, downstream along the route
    goal_side: np.ndarray  # (K, 2) unit normal toward the goal branch of the next bifurcation
    push: np.ndarray  # (K, 2) unit: the push wanted for chains short of the goal side
    half_width: np.ndarray  # (K,) m
    length: np.ndarray  # (K,) m
    reach: np.ndarray  # (K,) m: arc length from `start` to where the next bifurcation splits
    label: np.ndarray  # (ny, nx) int16: the vessel whose frame a chain at that node is in
    away: np.ndarray  # (K, 2) unit along a wrong branch off the route, away from its junction
    #                   (0 elsewhere); `push` there leads resting chains back to the junction


@functools.lru_cache(maxsize=4)
def route_plan(gmap: GoalMap, tilt: float = 0.0, crotch: float = 1.0) -> RoutePlan:
    """The expert's plan: every vessel's role and frame. A chain in a wrong branch that has not
    yet passed the crotch of its bifurcation still counts as in the vessel before it."""
    network = gmap.raster.network
    route = gmap.route
    nodes = {n: np.asarray(xy) for n, xy in network.nodes.items()}
    K = len(network.vessels)
    role = np.full(K, LOST, dtype=np.int8)
    start = np.zeros((K, 2))
    down = np.zeros((K, 2))
    goal_side = np.zeros((K, 2))
    reach = np.zeros(K)
    half = np.array([w / 2 for _, _, w in network.vessels])
    length = np.array([float(np.hypot(*(nodes[b] - nodes[a]))) for a, b, _ in network.vessels])
    index = {frozenset((a, b)): i for i, (a, b, _) in enumerate(network.vessels)}
    neighbours: dict[str, list[str]] = {n: [] for n in nodes}
    for a, b, _ in network.vessels:
        neighbours[a].append(b)
        neighbours[b].append(a)
    path = route.nodes
    undecided = []
    for j in range(len(path) - 1):
        v = index[frozenset((path[j], path[j + 1]))]
        start[v] = nodes[path[j]]
        u = nodes[path[j + 1]] - nodes[path[j]]
        down[v] = u / np.hypot(*u)
        nxt = next((i for i in route.junctions if i > j), None)
        if nxt is None or nxt == len(path) - 1:
            role[v] = DONE
            goal_side[v] = down[v]
            continue
        role[v] = DECIDE
        goal_side[v], tip = _goal_side(nodes, neighbours, path[nxt - 1], path[nxt],
                                       path[nxt + 1], down[v])
        hw_goal = half[index[frozenset((path[nxt], path[nxt + 1]))]]
        reach[v] = route.arc[nxt] - route.arc[j] + crotch * hw_goal * tip
        if nxt == j + 1:
            undecided.append((v, path[nxt], path[nxt + 1], crotch * hw_goal * tip))
    push = np.cos(tilt) * goal_side - np.sin(tilt) * down
    label = gmap.vessel.copy()
    away = np.zeros((K, 2))
    for v, junction, after, depth in undecided:
        for n in neighbours[junction]:
            w = index[frozenset((junction, n))]
            if n == after or role[w] != LOST:
                continue
            a_w = nodes[n] - nodes[junction]
            away[w] = a_w / np.hypot(*a_w)
            g_dir = nodes[after] - nodes[junction]
            normal = g_dir - (g_dir @ away[w]) * away[w]  # toward the goal branch (crotch)
            back = normal / np.hypot(*normal) - away[w]
            push[w] = back / np.hypot(*back)
            a_from = network.vessels[w][0] == junction  # `along` runs from the junction
            past = gmap.along if a_from else length[w] - gmap.along
            label[(gmap.vessel == w) & (past < depth)] = v
    for table in (role, start, down, goal_side, push, half, length, reach, label, away):
        table.setflags(write=False)
    return RoutePlan(role, start, down, goal_side, push, half, length, reach, label, away)


def _goal_side(nodes, neighbours, before: str, junction: str, after: str,
               down: np.ndarray) -> tuple[np.ndarray, float]:
    """The unit normal of ``down`` that points toward the goal branch at a bifurcation (left if
    the goal branch turns left of the others, counter-clockwise, else right), and how far past
    the node the crotch beside the goal branch begins, in half-widths (1 / sin of half the
    angle between the goal branch and its neighbour)."""
    c = nodes[junction]
    incoming = c - nodes[before]
    heading = math.atan2(incoming[1], incoming[0])

    def turn(n: str) -> float:
        d = nodes[n] - c
        return (math.atan2(d[1], d[0]) - heading + math.pi) % (2 * math.pi) - math.pi

    others = [turn(n) for n in neighbours[junction] if n not in (before, after)]
    left = np.array([-down[1], down[0]])
    goal = turn(after)
    gap = min(abs(goal - o) for o in others)
    tip = 1.0 / max(math.sin(gap / 2), 0.1)
    return (left if goal >= max(others) else -left), tip


CONTROLLERS: dict[str, type[Controller]] = {"none": Controller, "greedy": GreedyController,
                                             "expert": ExpertController}
DEFAULT_AUTOPILOT = "expert"


def controller_names() -> tuple[str, ...]:
    return tuple(CONTROLLERS)


def make_controller(name: str) -> Controller:
    """A new controller by name; ValueError names the allowed ones."""
    try:
        return CONTROLLERS[name]()
    except KeyError:
        raise ValueError(f"autopilot {name!r} is unknown; allowed: "
                         f"{', '.join(CONTROLLERS)}") from None
