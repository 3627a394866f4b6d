"""The expert autopilot's per-chain pass, compiled: one loop over the chains per command.

For every chain still in the network it finds the vessel frame it is in (the plan's node
labels), how far it is short of the goal side of the next bifurcation, how long it has until
that bifurcation splits (from its observed speed along the vessel) and so how urgent it is, and
sums the urgency per vessel. SI units; see ``control.ExpertController`` for the rules.

``expert_pass`` and ``mean_direction`` hand the compiled passes their arrays read-only and
their scalars as floats, so that each pass is compiled for one signature whatever its caller
holds (numba compiles a version per writability: the positions of a large or a GPU trial
are read-only copies, and the expert's ``prev`` alternates between those and its own copy).
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING, NamedTuple

import numpy as np
from numba import njit

from swarmcli.core.kernels.region import ACTIVE, KERNEL, canonical_grid, readonly
from swarmcli.core.kernels.stamp import tie_caches

if TYPE_CHECKING:
    from swarmcli.core.kernels.tables import GridScalars

DECIDE, DONE, LOST = 0, 1, 2  # roles of a vessel in the expert's plan


class ExpertKnobs(NamedTuple):
    """The expert's scalar knobs as expert_pass reads them (control.ExpertTuning says more)."""

    target: float  # half-widths past the centre line where the goal side begins
    hopeless: float  # chains that need more than this x the possible drift are given up
    slack_s: float  # s: a chain weighs 1 / (its slack, at least this) ** urgency_power
    urgency_power: float
    harm: float  # weight of a safe chain near its bifurcation against pushes off its side
    harm_time_s: float  # s: "near": it reaches its bifurcation within this time
    recover: float  # weight of a chain resting in a wrong branch just off the route (0: off)
    rest_share: float  # "resting": moving on slower than this x the possible drift


class ExpertTables(NamedTuple):
    """What expert_pass reads of the grid and the plan, as its kernel is compiled for it
    (canonical grid numbers, every array read-only): made once per trial, not per command."""

    grid: GridScalars
    label: np.ndarray  # (ny, nx) vessel of each node
    direction: np.ndarray  # (ny, nx, 2) descent direction of the goal map
    role: np.ndarray
    start: np.ndarray
    down: np.ndarray
    goal_side: np.ndarray
    half: np.ndarray
    length: np.ndarray
    reach: np.ndarray
    away: np.ndarray


def expert_tables(grid: GridScalars, label: np.ndarray, direction: np.ndarray,
                  role: np.ndarray, start: np.ndarray, down: np.ndarray, goal_side: np.ndarray,
                  half: np.ndarray, length: np.ndarray, reach: np.ndarray,
                  away: np.ndarray) -> ExpertTables:
    """The grid and the plan's arrays as expert_pass takes them."""
    plan = (readonly(a) for a in (label, direction, role, start, down, goal_side, half, length,
                                  reach, away))
    return ExpertTables(canonical_grid(grid), *plan)


def expert_knobs(knobs: ExpertKnobs) -> ExpertKnobs:
    """The knobs as expert_pass takes them: every one a float."""
    return ExpertKnobs(*map(float, knobs))


def expert_pass(pos: np.ndarray, status: np.ndarray, prev: np.ndarray, dt: float,
                tables: ExpertTables, knobs: ExpertKnobs, possible: float,
                prev_g: tuple[float, float], limit: float, weight: np.ndarray,
                harm: np.ndarray, samples: np.ndarray) -> tuple[int, float, float, int, bool]:
    """Sum the chains' urgency (weight) and fragility (harm) per vessel, in place.

    prev (N, 2): the positions at the last command, dt seconds ago (dt <= 0: none yet).
    tables: from expert_tables (the plan's per-vessel arrays: control.RoutePlan); knobs: an
    ExpertKnobs of floats (expert_knobs). A chain resting (at a wall, held by friction:
    moving on slower than rest_share x possible) in a wrong branch just off the route
    (away[k] != 0) weighs ``recover``; possible: the sideways drift speed at the limit (m/s;
    <= 0: not known yet); prev_g: the last command. samples receives estimates of the drift
    per gradient from chains in mid-vessel (every stride-th chain, stride = len(status) //
    len(samples) + 1). Returns (number of chains on the route, their summed descent direction
    x, y, number of samples written, whether any weight or harm is not zero: weight.any() or
    harm.any(), which cost more than the pass itself at a few hundred chains).
    """
    return _expert_pass(readonly(pos), readonly(status), readonly(prev), float(dt), *tables,
                        knobs, float(possible), (float(prev_g[0]), float(prev_g[1])),
                        float(limit), weight, harm, samples)


@njit(**KERNEL)
def _expert_pass(pos, status, prev, dt, grid, label, direction, role, start, down, goal_side,
                 half, length, reach, away, knobs, possible, prev_g, limit, weight, harm, samples):
    x0 = grid.x0
    y0 = grid.y0
    inv_h = grid.inv_h
    nx = grid.nx
    ny = grid.ny
    target = knobs.target
    hopeless = knobs.hopeless
    slack_min = knobs.slack_s
    power = knobs.urgency_power
    harm_w = knobs.harm
    harm_time = knobs.harm_time_s
    recover = knobs.recover
    rest_share = knobs.rest_share
    n = pos.shape[0]
    stride = n // samples.shape[0] + 1
    weight[:] = 0.0
    harm[:] = 0.0
    on = 0
    sx = 0.0
    sy = 0.0
    m = 0
    known = dt > 0.0 and possible > 0.0
    for i in range(n):
        if status[i] != ACTIVE:
            continue
        px = pos[i, 0]
        py = pos[i, 1]
        ix = min(max(int(math.floor((px - x0) * inv_h + 0.5)), 0), nx - 1)
        iy = min(max(int(math.floor((py - y0) * inv_h + 0.5)), 0), ny - 1)
        k = label[iy, ix]
        r = role[k]
        if r == LOST:
            if known and (away[k, 0] != 0.0 or away[k, 1] != 0.0):
                on_ = ((px - prev[i, 0]) * away[k, 0] + (py - prev[i, 1]) * away[k, 1]) / dt
                if on_ < rest_share * possible:
                    weight[k] += recover
            continue
        on += 1
        sx += direction[iy, ix, 0]
        sy += direction[iy, ix, 1]
        if r != DECIDE:
            continue
        rx = px - start[k, 0]
        ry = py - start[k, 1]
        along = rx * down[k, 0] + ry * down[k, 1]
        side = rx * goal_side[k, 0] + ry * goal_side[k, 1]
        hw = half[k]
        need = max(target * hw - side, 0.0)
        left = max(reach[k] - along, hw)
        if dt > 0.0:
            vx = (px - prev[i, 0]) / dt
            vy = (py - prev[i, 1]) / dt
            if i % stride == 0 and m < samples.shape[0] and abs(side) < 0.5 * hw:
                g_side = prev_g[0] * goal_side[k, 0] + prev_g[1] * goal_side[k, 1]
                if (abs(g_side) > 0.5 * limit and along > 2 * hw
                        and along < length[k] - 2 * hw):
                    samples[m] = (vx * goal_side[k, 0] + vy * goal_side[k, 1]) / g_side
                    m += 1
        if not known:
            if need > 0.0:
                weight[k] += 1.0
            continue
        fast = max(vx * down[k, 0] + vy * down[k, 1], 1e-6)
        time_left = left / fast
        if need > 0.0:
            if need / time_left <= hopeless * possible:  # it can still make it
                slack = time_left - need / possible
                weight[k] += max(slack, slack_min) ** -power
        elif time_left < harm_time:
            harm[k] += harm_w * max(time_left, slack_min) ** -power
    served = False
    for k in range(weight.shape[0]):
        if weight[k] != 0.0 or harm[k] != 0.0:  # NaN too, as ndarray.any() counts it
            served = True
            break
    return on, sx, sy, m, served


def mean_direction(pos: np.ndarray, status: np.ndarray, grid: GridScalars,
                   direction: np.ndarray) -> tuple[float, float, int]:
    """Sum of the descent directions at the nearest nodes of the active chains, and their
    number: (sx, sy, count)."""
    return _mean_direction(readonly(pos), readonly(status), canonical_grid(grid),
                           readonly(direction))


@njit(**KERNEL)
def _mean_direction(pos, status, grid, direction):
    x0 = grid.x0
    y0 = grid.y0
    inv_h = grid.inv_h
    nx = grid.nx
    ny = grid.ny
    sx = 0.0
    sy = 0.0
    count = 0
    for i in range(pos.shape[0]):
        if status[i] != ACTIVE:
            continue
        ix = min(max(int(math.floor((pos[i, 0] - x0) * inv_h + 0.5)), 0), nx - 1)
        iy = min(max(int(math.floor((pos[i, 1] - y0) * inv_h + 0.5)), 0), ny - 1)
        sx += direction[iy, ix, 0]
        sy += direction[iy, ix, 1]
        count += 1
    return sx, sy, count


def gather_at_nodes(pos: np.ndarray, status: np.ndarray, grid: GridScalars,
                    vector: np.ndarray, scalar: np.ndarray, vectors: np.ndarray,
                    finite: np.ndarray) -> tuple[int, int]:
    """For the active chains, in their order: vector[iy, ix] at each one's nearest grid node
    into vectors[:n], and the finite values of scalar[iy, ix] into finite[:m]; returns (n, m).

    The nodes are GoalMap.nodes_of's, computed the same way ((x - x0) times grid.inv_h, the
    reciprocal of the spacing, rounded half to even, clipped to the grid), so that numpy's
    reductions of ``vectors[:n]`` and ``finite[:m]`` give exactly what they give of the
    fancy-indexed arrays (the expert's phase with only chains in wrong branches left, once a
    command, where those numpy calls cost more than the work)."""
    return _gather_at_nodes(readonly(pos), readonly(status), canonical_grid(grid),
                            readonly(vector), readonly(scalar), vectors, finite)


@njit(**KERNEL)
def _gather_at_nodes(pos, status, grid, vector, scalar, vectors, finite):
    n = 0
    m = 0
    for i in range(pos.shape[0]):
        if status[i] != ACTIVE:
            continue
        ix = min(max(int(np.rint((pos[i, 0] - grid.x0) * grid.inv_h)), 0), grid.nx - 1)
        iy = min(max(int(np.rint((pos[i, 1] - grid.y0) * grid.inv_h)), 0), grid.ny - 1)
        vectors[n, 0] = vector[iy, ix, 0]
        vectors[n, 1] = vector[iy, ix, 1]
        n += 1
        d = scalar[iy, ix]
        if math.isfinite(d):
            finite[m] = d
            m += 1
    return n, m


tie_caches(globals(), __name__)  # last: before any kernel here is compiled or loaded
