"""The 3-D minor loop in lanes (kernels.tube_lanes, issue 33's speed at 10^6 chains) against
what it replaces: each lane's fast step is fast_move's, bit for bit; a point in a capsule's
cells' stretch always falls in a cell of that capsule's fast path; and the kernel steps every
chain as the chain-by-chain loop it replaced (reference_tube_loop.py), bit for bit, through
walls, junctions and end discs, with Brownian kicks, several trials and two threads."""

from __future__ import annotations

import math
from types import FunctionType
from typing import Any

import numpy as np
import pytest

from swarmcli.core.engine.tubes import TubeTrial, brownian_kicks_3d, drift_3d
from swarmcli.core.grid.tubes import distances
from swarmcli.core.kernels import tube_lanes, tube_loop, tube_walls
from swarmcli.core.kernels.region import in_parts, readonly
from swarmcli.core.kernels.tube_lanes import (
    GENERAL,
    L_DX,
    L_Q2,
    L_TQ,
    L_VX,
    L_X,
    LANE_FIELDS,
    LANE_OFF,
    MOVED,
    WALL,
)
from swarmcli.core.kernels.tube_tables import (
    SEG_CELLS_HI,
    SEG_CELLS_LO,
    SEG_LENGTH,
    SEG_RADIUS,
    SEG_ZONE_HI,
    SEG_ZONE_LO,
)
from swarmcli.core.model.params import Params
from swarmcli.core.network.tubes import load_any, parse_tubes
from tests.core.kernels import reference_tube_loop
from tests.core.kernels.test_tube_walls import curved, spread


def _trial(network: str, **options: Any) -> TubeTrial:
    net = load_any("tree5-3d") if network == "tree5-3d" else parse_tubes(curved(), "curved")
    return TubeTrial(Params(particles=1, **options), net)  # type: ignore[arg-type]


def _plain() -> dict[str, Any]:
    """The helpers as plain Python calling one another (as test_tube_speed does)."""
    ns = {**vars(tube_walls), **vars(tube_loop)}
    for name in ("capsule_d2", "zone_move", "fast_move"):
        module = tube_walls if name == "capsule_d2" else tube_loop
        ns[name] = FunctionType(getattr(module, name).py_func.__code__, ns)
    for name in ("candidate", "inside_or_nearest", "crossed_disc", "reflect_off"):
        ns[name] = FunctionType(getattr(tube_walls, name).py_func.__code__, ns)
    for name in ("cell_of", "flow_at", "take_step", "minor_step"):
        ns[name] = FunctionType(getattr(tube_loop, name).py_func.__code__, ns)
    lanes = dict(vars(tube_lanes))
    for name in ("load_lane", "zone_lanes", "wall_lanes", "load_junction", "junction_lanes"):
        lanes[name] = FunctionType(getattr(tube_lanes, name).py_func.__code__, lanes)
    return {"fast_move": ns["fast_move"], "minor_step": ns["minor_step"],
            "reflect_off": ns["reflect_off"],
            **{name: lanes[name] for name in ("load_lane", "zone_lanes", "wall_lanes",
                                              "load_junction", "junction_lanes")}}


PLAIN = _plain()


@pytest.mark.parametrize("network", ["tree5-3d", "curved"])
def test_each_lanes_fast_step_is_fast_moves_bit_for_bit(network):
    trial = _trial(network, flow_m_per_s=0.01)
    rows, cells, speed = trial.tables.capsules.rows, trial.tables.cells, trial._speed
    rng = np.random.default_rng(5)
    n = 64
    lane = np.zeros((LANE_FIELDS, n))
    alive = np.ones(n, np.int8)
    alive[::9] = 0
    code = np.zeros(n, np.int8)
    fast_sq = cells.margin * cells.margin
    ends = (float(cells.nx), float(cells.ny), float(cells.nz))
    seen = set()
    for _ in range(12):
        pts = spread(trial, n, rng)
        d, _ = distances(pts, trial.tables.capsules)
        home = np.where(rng.random(n) < 0.8, np.argmin(d - rows[:, SEG_RADIUS], axis=1),
                        rng.integers(-1, len(rows), n)).astype(np.int32)
        # velocities: drift-sized, some pressing far into the wall, some longer than the
        # margin (a Brownian kick's)
        v = rng.normal(0.0, 3e-3, (n, 3)) * rng.choice([0.3, 1.0, 5.0], (n, 1))
        for m in range(n):
            lane[L_X:L_X + 3, m] = pts[m]
            lane[L_VX:L_VX + 3, m] = v[m]
            PLAIN["load_lane"](lane, m, home[m], rows, speed)
        PLAIN["zone_lanes"](lane, alive, code, n, trial.params.dt_s, fast_sq)
        for m in range(n):
            seen.add(int(code[m]))
            if code[m] in (GENERAL, LANE_OFF):
                assert np.array_equal(lane[L_X:L_X + 3, m], pts[m])
                assert code[m] == (LANE_OFF if alive[m] == 0 else GENERAL)
                continue
            xyz = pts[m].copy()
            h = home[m:m + 1].copy()
            got, s, dx, dy, dz, q2, tq = PLAIN["fast_move"](
                xyz, 0, 0, *v[m], trial.params.dt_s, cells.x0, cells.y0, cells.z0,
                cells.inv_h, ends, np.uint64(cells.nx), np.uint64(cells.ny), fast_sq,
                cells.fast, cells.lone, h, rows, speed)
            assert got == code[m] and s == home[m] and h[0] == home[m]
            assert (dx, dy, dz) == tuple(lane[L_DX:L_DX + 3, m])
            if got == WALL:
                assert (q2, tq) == (lane[L_Q2, m], lane[L_TQ, m])
            assert np.array_equal(xyz, lane[L_X:L_X + 3, m])
        # the reflections of the WALL lanes, all at once, against reflect_off's
        friction = float(rng.choice([0.0, 0.3, 2.0]))
        before = lane.copy()
        PLAIN["wall_lanes"](lane, code, n, friction)
        for m in range(n):
            end = lane[L_X:L_X + 3, m]
            if code[m] != WALL:
                assert np.array_equal(end, before[L_X:L_X + 3, m])
                continue
            want = PLAIN["reflect_off"](*pts[m], *before[L_DX:L_DX + 3, m], friction,
                                        home[m], rows, before[L_Q2, m], before[L_TQ, m])
            assert tuple(end) == want
    assert seen == {MOVED, WALL, GENERAL, LANE_OFF}


@pytest.mark.parametrize("network", ["tree5-3d", "curved"])
def test_a_junction_lanes_step_is_minor_steps_bit_for_bit(network):
    trial = _trial(network, flow_m_per_s=0.01)
    tb, speed, dt = trial.tables, trial._speed, trial.params.dt_s
    cells, rows = tb.cells, tb.capsules.rows
    pts = spread(trial, 20000, np.random.default_rng(8))
    f = np.floor((pts - [cells.x0, cells.y0, cells.z0]) * cells.inv_h).astype(np.int64)
    c = (f[:, 2] * cells.ny + f[:, 1]) * cells.nx + f[:, 0]
    listed = np.diff(cells.ptr)[c]
    at = ((cells.fast[c] < 0) & (cells.cap[c] == -1)
          & (listed <= tube_lanes.JUNCTION_LIST))
    pts, c = pts[at][:64], c[at][:64]
    assert len(pts) == 64 and len(set(listed[at][:64].tolist())) >= 2
    v = np.random.default_rng(9).normal(0.0, 4e-3, (64, 3))
    v[::7] *= 8.0  # steps longer than the margin
    junction = np.zeros((tube_lanes.J_FIELDS, 64))
    for q in range(64):
        PLAIN["load_junction"](junction, q, *pts[q], *v[q], cells.ptr[c[q]],
                               cells.ptr[c[q] + 1], cells.ids, rows, speed)
    PLAIN["junction_lanes"](junction, 64, dt, cells.margin * cells.margin)
    moved = junction[tube_lanes.J_MOVED] != 0.0
    assert 0 < moved.sum() < 64
    for q in np.flatnonzero(moved):
        pos = pts[q:q + 1].copy()
        status, exit_time = np.zeros(1, np.int16), np.full(1, np.nan)
        PLAIN["minor_step"](0, 0, pos, status, exit_time, *v[q], 0.0, dt, 0.3, cells, rows,
                            tb.discs, speed)
        assert status[0] == 0
        assert np.array_equal(pos[0], junction[tube_lanes.J_X:tube_lanes.J_Z + 1, q])


@pytest.mark.parametrize("network", ["tree5-3d", "curved"])
def test_a_point_in_a_capsules_cells_stretch_lies_in_a_cell_of_its_fast_path_alone(network):
    trial = _trial(network)
    rows, cells = trial.tables.capsules.rows, trial.tables.cells
    rng = np.random.default_rng(2)
    longer = 0.0
    for s, row in enumerate(rows):
        lo, hi = row[SEG_CELLS_LO], row[SEG_CELLS_HI]
        if lo > hi:  # none
            continue
        assert 0.0 <= lo <= hi <= row[SEG_LENGTH]
        longer += (hi - lo) - max(0.0, row[SEG_ZONE_HI] - row[SEG_ZONE_LO])
        u = row[3:6]
        e1 = np.cross(u, [0.3, 0.5, 0.8])
        e1 /= np.linalg.norm(e1)
        e2 = np.cross(u, e1)
        k = 20000
        t = np.concatenate([[lo, hi], rng.uniform(lo, hi, k - 2)])
        rad = row[SEG_RADIUS] * np.where(rng.random(k) < 0.3, 1.0 - 1e-12,
                                         np.sqrt(rng.random(k)))
        phi = rng.uniform(0.0, 2.0 * math.pi, k)
        pts = (row[0:3] + t[:, None] * u + (rad * np.cos(phi))[:, None] * e1
               + (rad * np.sin(phi))[:, None] * e2)
        f = np.floor((pts - [cells.x0, cells.y0, cells.z0]) * cells.inv_h).astype(np.int64)
        c = (f[:, 2] * cells.ny + f[:, 1]) * cells.nx + f[:, 0]
        assert (cells.fast[c] == s).all() and (cells.lone[c] == 1).all()
    assert longer > 0.0  # the stretches reach past the zones


def _advance_both(network: str, case: str) -> tuple[list[np.ndarray], ...]:
    options: dict[str, Any] = {"flow_m_per_s": 0.005, "gradient_limit_T_per_m": 0.5}
    if case == "brownian":
        options.update(brownian="on", particle_diameter_m=20e-9, chain_length=100,
                       flow_m_per_s=0.01, gradient_limit_T_per_m=1.0, minor_steps=5,
                       dt_s=0.01)
    trial = _trial(network, **options)
    p, tb = trial.params, trial.tables
    n = 3000
    per = n // 3 if case == "trials" else n
    start = spread(trial, n, np.random.default_rng(7))
    pos = [start.copy(), start.copy()]
    status = [np.zeros(n, np.int16), np.zeros(n, np.int16)]
    for s in status:
        s[::97] = 3  # some chains have left before
    exit_time = [np.full(n, np.nan), np.full(n, np.nan)]
    home = [np.full(n, -1, np.int32), np.full(n, -1, np.int32)]
    for step in range(24):
        a = 0.3 + 0.4 * step
        g = np.array([p.gradient_limit_T_per_m * math.cos(a),
                      p.gradient_limit_T_per_m * math.sin(a), 0.3 * math.cos(step)])
        drift = readonly(np.array([drift_3d(p, g * (1.0 - 0.3 * q))
                                   for q in range(n // per)]))
        kicks = (brownian_kicks_3d(p, step, n, g) if p.brownian == "on"
                 else np.zeros((0, 0, 3)))
        for w, kernel in enumerate((reference_tube_loop.advance_tubes,
                                    tube_loop.advance_tubes)):
            args = (pos[w], status[w], exit_time[w], home[w], drift, per,
                    step * p.major_period_s, p.dt_s, p.minor_steps, p.friction, tb.cells,
                    tb.capsules.rows, tb.discs, trial._speed, readonly(kicks))
            in_parts(kernel, args, 1 if w == 0 else 2)
    return pos, status, exit_time, home


@pytest.mark.parametrize(("network", "case"), [("tree5-3d", "steering"),
                                               ("tree5-3d", "brownian"),
                                               ("tree5-3d", "trials"),
                                               ("curved", "steering")])
def test_the_kernel_in_lanes_steps_every_chain_as_the_chain_by_chain_loop(network, case):
    pos, status, exit_time, home = _advance_both(network, case)
    assert np.array_equal(pos[0], pos[1])
    assert np.array_equal(status[0], status[1])
    assert np.array_equal(exit_time[0], exit_time[1], equal_nan=True)
    assert np.array_equal(home[0], home[1])
    left = status[0][np.arange(len(status[0])) % 97 != 0]
    assert (left != 0).sum() > 20  # chains left through the discs meanwhile


def test_a_trial_that_sorts_its_slots_twice_steps_each_chain_as_two_small_ones():
    """tubes.SORT_EVERY: 3-D trials sort seldom (a sort of 10^6 chains costs 60-130 ms);
    the second sort, after SORT_EVERY steps of the first, keeps every chain's steps."""
    from dataclasses import replace

    from swarmcli.core.engine import tubes

    net = load_any("tree5-3d")
    n = 17_000  # above SORT_MIN_PARTICLES
    p = Params(particles=n, duration_s=100, seed=4, gradient_limit_T_per_m=1.0)
    big = TubeTrial(p, net)  # type: ignore[arg-type]
    start = big.positions.copy()
    half = n // 2
    halves = [TubeTrial(replace(p, particles=half), net,  # type: ignore[arg-type]
                        positions=start[k * half:(k + 1) * half]) for k in (0, 1)]
    for k in range(tubes.SORT_EVERY + 2):
        g = (0.6 * math.cos(k), 0.6 * math.sin(k), 0.3)
        for t in (big, *halves):
            t.major_step(g)
        if k == 0:
            first = big._perm.copy()  # type: ignore[union-attr]
    assert not np.array_equal(big._perm, first)  # sorted again
    assert np.array_equal(big.positions, np.concatenate([h.positions for h in halves]))
    assert np.array_equal(big.status, np.concatenate([h.status for h in halves]))
