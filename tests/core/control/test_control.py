"""Autopilots: the geodesic map, the controllers' commands, and whole trials they steer."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from swarmcli.core.control.autopilots import (
    CONTROLLERS,
    DEFAULT_AUTOPILOT,
    Controller,
    ExpertController,
    ExpertTuning,
    controller_names,
    make_controller,
    route_plan,
)
from swarmcli.core.control.expert_pass import DECIDE, DONE, LOST
from swarmcli.core.control.maps import goal_map
from swarmcli.core.engine.simulation import Simulation
from swarmcli.core.flow.field import cap_fluxes
from swarmcli.core.kernels import minor_loop as kernels
from swarmcli.core.model.params import Params
from tests.conftest import fem_of, flow_of, raster_of


def run(controller: Controller, network: str, flow, params: Params, start: str = "clump"):
    """A whole trial under the controller; the commands it gave, and the outcome."""
    raster = raster_of(network)
    sim = Simulation(params, raster, flow, start=start)
    controller.reset(raster, sim.goal, params.gradient_limit_T_per_m)
    commands = []
    while not sim.finished:
        g = controller.command(sim.time_s, sim.positions, sim.status)
        commands.append(g)
        sim.major_step(g)
    assert sim.clipped_steps == 0
    return commands, sim.outcome()


# -- the map ------------------------------------------------------------------------------


def node(raster, x_mm: float, y_mm: float) -> tuple[int, int]:
    g = raster.grid
    return (round((y_mm * 1e-3 - g.y0) / g.spacing), round((x_mm * 1e-3 - g.x0) / g.spacing))


def test_geodesic_distance_runs_along_the_vessels_to_the_goal():
    raster = raster_of("tree5")
    m = goal_map(raster, "o4")
    assert goal_map(raster, "o4") is m  # built once per raster and goal
    d = lambda x, y: m.distance[node(raster, x, y)]  # noqa: E731
    # the route is 20 mm of centre line; the geodesic cuts the corners, by less than 1 mm
    assert 19e-3 < d(0.1, 0.0) < 20e-3
    assert d(16.0, 9.2) < 0.4e-3  # at the goal cap
    # down the route the distance falls; a wrong branch's end is farther than the inlet
    assert d(0.1, 0) > d(5, 0) > d(9.33, 2.5) > d(11.83, 6.83) > d(16.0, 9.2)
    assert d(11.83, -6.5) > d(0.1, 0.0)
    assert np.isfinite(m.distance[raster.inside]).all()
    # descent directions: in the inlet vessel toward the inner corner of the turn at b1, where
    # the upper walls meet at (4.866, 0.5) mm (10 degrees up from (2, 0)); up the o1 branch
    gx, gy = m.direction[node(raster, 2.0, 0.0)]
    assert math.degrees(math.atan2(gy, gx)) == pytest.approx(10.0, abs=5.0)
    up_o1 = np.subtract((9.33, -2.5), (11.83, -6.83))
    assert m.direction[node(raster, 10.6, -4.7)] @ (up_o1 / np.hypot(*up_o1)) > 0.97


def test_expert_plan_knows_the_goal_side_of_each_bifurcation():
    raster = raster_of("tree5")
    net = raster.network
    plan = route_plan(goal_map(raster, "o4"))
    vessel = {frozenset((a, b)): i for i, (a, b, _) in enumerate(net.vessels)}
    v = lambda a, b: vessel[frozenset((a, b))]  # noqa: E731
    assert plan.role[v("in", "b1")] == DECIDE and plan.role[v("b1", "b3")] == DECIDE
    assert plan.role[v("b3", "b4")] == DECIDE and plan.role[v("b4", "o4")] == DONE
    assert plan.role[v("b1", "b2")] == LOST and plan.role[v("b4", "o5")] == LOST
    # o4 lies up at b1 (left), left at b3, right at b4 (the b4-o4 branch turns clockwise)
    assert plan.goal_side[v("in", "b1")] == pytest.approx([0.0, 1.0])
    assert plan.goal_side[v("b1", "b3")] == pytest.approx([-0.5, math.sqrt(3) / 2], abs=1e-3)
    assert plan.goal_side[v("b3", "b4")] == pytest.approx([math.sqrt(3) / 2, -0.5], abs=1e-3)
    # a chain just past b1 in the wrong branch, short of the crotch, still counts as deciding
    assert plan.label[node(raster, 5.5, -0.2)] == v("in", "b1")
    assert plan.label[node(raster, 7.5, -1.5)] == v("b1", "b2")


# -- commands -----------------------------------------------------------------------------


def test_registry_and_default():
    assert controller_names() == ("none", "greedy", "expert")
    assert DEFAULT_AUTOPILOT == "expert"
    for name in CONTROLLERS:
        assert make_controller(name).name == name
    with pytest.raises(ValueError, match="unknown; allowed: none, greedy, expert"):
        make_controller("pilot")


def test_greedy_pushes_down_the_map_at_the_limit():
    raster = raster_of("tree5")
    c = make_controller("greedy")
    c.reset(raster, "o4", 0.4)
    inlet = np.array([[2e-3, 0.1e-3], [2.5e-3, -0.2e-3]])
    gx, gy = c.command(0.0, inlet, np.zeros(2, dtype=np.int16))
    assert math.hypot(gx, gy) == pytest.approx(0.4)
    assert math.degrees(math.atan2(gy, gx)) == pytest.approx(10.0, abs=5.0)  # see above
    # exited chains do not count; with none left the command is zero
    status = np.array([kernels.FIRST_OUTLET, kernels.ACTIVE], dtype=np.int16)
    mixed = np.array([[10.6e-3, -4.7e-3], [2e-3, 0.0]])
    alone = c.command(0.05, mixed[1:], np.zeros(1, dtype=np.int16))
    assert c.command(0.05, mixed, status) == pytest.approx(alone)
    assert c.command(0.1, mixed, np.full(2, kernels.INLET, dtype=np.int16)) == (0.0, 0.0)


def test_expert_pushes_the_clump_toward_the_goal_side_first():
    raster = raster_of("tree5")
    c = make_controller("expert")
    c.reset(raster, "o4", 0.5)
    clump = np.column_stack([np.linspace(1.2e-3, 1.8e-3, 20), np.linspace(-0.3e-3, 0.3e-3, 20)])
    gx, gy = c.command(0.0, clump, np.zeros(20, dtype=np.int16))
    assert (gx, gy) == pytest.approx((0.0, 0.5), abs=0.01)  # straight up, toward b3's side


limits = st.floats(1e-4, 1.0, allow_nan=False)


@settings(max_examples=60, deadline=None,
          suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow])
@given(name=st.sampled_from(sorted(CONTROLLERS)), limit=limits, n=st.integers(0, 40),
       seed=st.integers(0, 2**32 - 1), exited=st.floats(0.0, 1.0), steps=st.integers(1, 4))
def test_no_controller_exceeds_the_limit(name, limit, n, seed, exited, steps):
    """Random positions (inside, outside, off the grid), statuses and limits, over several
    commands: every command is finite and within the limit; empty and exited swarms too."""
    raster = raster_of("tree5")
    rng = np.random.default_rng(seed)
    c = make_controller(name)
    c.reset(raster, "o4", limit)
    minx, miny, maxx, maxy = raster.network.polygon.bounds
    for k in range(steps):
        pos = np.column_stack([rng.uniform(minx - 2e-3, maxx + 2e-3, n),
                               rng.uniform(miny - 2e-3, maxy + 2e-3, n)])
        status = np.where(rng.uniform(size=n) < exited,
                          rng.integers(1, 2 + len(raster.network.outlets), n), 0)
        gx, gy = c.command(0.05 * k, pos, status.astype(np.int16))
        assert math.isfinite(gx) and math.isfinite(gy)
        assert math.hypot(gx, gy) <= limit * (1 + 1e-12)
        if n == 0 or exited == 1.0:
            assert (gx, gy) == (0.0, 0.0)


def test_commands_are_deterministic():
    flow = flow_of("tree5", "poiseuille", 0.02)
    params = Params(flow_m_per_s=0.02, gradient_limit_T_per_m=0.6, particles=200, seed=3,
                    duration_s=3.0)
    for name in ("greedy", "expert"):
        first, a = run(make_controller(name), "tree5", flow, params)
        again, b = run(make_controller(name), "tree5", flow, params)
        assert first == again and a == b
        c = make_controller(name)  # one controller, reset between trials
        run(c, "tree5", flow, params)
        third, _ = run(c, "tree5", flow, params)
        assert third == first


def test_expert_pass_says_whether_any_vessel_is_served(monkeypatch):
    """The pass's last value is weight.any() or harm.any() of what it summed, at every command
    of a trial (the expert reads it instead of the two array reductions)."""
    from swarmcli.core.control import expert_pass as control_kernel

    flow = flow_of("tree5", "poiseuille", 0.02)
    params = Params(flow_m_per_s=0.02, gradient_limit_T_per_m=0.6, particles=100, seed=3,
                    duration_s=30.0)
    seen = []
    real = control_kernel.expert_pass

    def checked(*args):
        out = real(*args)
        weight, harm = args[9], args[10]
        seen.append(bool(weight.any() or harm.any()))
        assert out[4] == seen[-1]
        return out

    monkeypatch.setattr("swarmcli.core.control.autopilots.expert_pass", checked)
    run(make_controller("expert"), "tree5", flow, params)
    assert True in seen and False in seen  # both answers were given


def test_nodes_of_clips_to_the_grid_as_np_clip():
    m = goal_map(raster_of("tree5"), "o4")
    g = m.raster.grid
    rng = np.random.default_rng(0)
    span = np.array([g.nx, g.ny]) * g.spacing
    pts = np.array([g.x0, g.y0]) - 0.5 * span + 2 * span * rng.uniform(size=(2000, 2))
    iy, ix = m.nodes_of(pts)
    want_x = np.clip(np.rint((pts[:, 0] - g.x0) / g.spacing).astype(np.intp), 0, g.nx - 1)
    want_y = np.clip(np.rint((pts[:, 1] - g.y0) / g.spacing).astype(np.intp), 0, g.ny - 1)
    assert (ix == want_x).all() and (iy == want_y).all()
    assert ix.min() == 0 and ix.max() == g.nx - 1  # points on both sides of the grid


def test_gather_at_nodes_gives_what_indexing_by_nodes_of_gives():
    """The expert's one-pass gather against numpy's fancy indexing at GoalMap.nodes_of, on
    chains inside, outside and off the grid, some of them no longer active; and the
    reductions the expert takes of both are bit-identical."""
    from swarmcli.core.control.expert_pass import gather_at_nodes

    m = goal_map(raster_of("tree5"), "o4")
    g = m.raster.grid
    rng = np.random.default_rng(2)
    span = np.array([g.nx, g.ny]) * g.spacing
    pts = np.array([g.x0, g.y0]) - 0.2 * span + 1.4 * span * rng.uniform(size=(3000, 2))
    status = np.where(rng.uniform(size=3000) < 0.3, 2, 0).astype(np.int16)
    vectors, finite = np.empty((3000, 2)), np.empty(3000)
    for field in (m.direction, m.raster.normal):
        n, k = gather_at_nodes(pts, status, g.scalars(), field, m.distance, vectors, finite)
        iy, ix = m.nodes_of(pts[status == 0])
        d = m.distance[iy, ix]
        want = d[np.isfinite(d)]
        assert n == len(iy) and k == len(want) and 0 < k < n
        assert np.array_equal(vectors[:n], field[iy, ix])
        assert np.array_equal(finite[:k], want)
        assert float(np.add.reduce(finite[:k])) / k == float(want.mean())
        assert np.array_equal(vectors[:n].sum(axis=0), field[iy, ix].sum(axis=0))
        assert np.array_equal(vectors[:n].mean(axis=0), field[iy, ix].mean(axis=0))


# -- trials -------------------------------------------------------------------------------


def test_none_on_the_y_splits_with_the_flow():
    raster = raster_of("y")
    flow = fem_of("y", "navier-stokes", 0.005)
    fluxes = cap_fluxes(flow, raster)
    share = np.array(fluxes[1:]) / sum(fluxes[1:])
    assert share == pytest.approx([0.5, 0.5], abs=0.01)  # symmetric
    params = Params(flow_m_per_s=0.005, particles=400, seed=1, duration_s=20.0)
    commands, out = run(make_controller("none"), "y", flow, params)
    assert set(commands) == {(0.0, 0.0)}
    got = np.array([out.outlets[o] for o in raster.network.outlets]) / params.particles
    # 400 chains: the binomial SD of a 50% share is 2.5%
    assert got == pytest.approx(share, abs=0.08)
    assert out.inlet == 0 and out.in_network <= 2  # a chain may rest where the flow is nil


def test_expert_learns_the_drift_and_beats_none():
    flow = fem_of("tree5", "navier-stokes", 0.005)
    params = Params(flow_m_per_s=0.005, gradient_limit_T_per_m=1.0, particles=500, seed=0)
    c = ExpertController()
    _, out = run(c, "tree5", flow, params)
    assert out.success_percent >= 95.0
    truth = params.derived.drift_per_gradient_m_per_s_per_T_per_m
    assert c.mobility == pytest.approx(truth, rel=0.15)
    _, idle = run(make_controller("none"), "tree5", flow, params)
    assert idle.success_percent < 30.0


def test_expert_leads_chains_resting_in_a_wrong_branch_back():
    """Chains that rest at a wall just past b1 in the b1-b2 branch (friction holds them) are
    not given up: the expert pushes them back up the branch and toward the crotch wall."""
    raster = raster_of("tree5")
    net = raster.network
    plan = route_plan(goal_map(raster, "o4"))
    w = next(i for i, (a, b, _) in enumerate(net.vessels) if {a, b} == {"b1", "b2"})
    away = np.subtract(net.nodes["b2"], net.nodes["b1"])
    assert plan.away[w] == pytest.approx(away / np.hypot(*away))
    assert plan.push[w] @ plan.away[w] < -0.5  # back up the branch ...
    assert plan.push[w] @ np.array([0.5, math.sqrt(3) / 2]) > 0.5  # ... and onto its crotch wall
    assert not plan.away[plan.role != LOST].any()  # only wrong branches have one
    resting = np.array([[6.5e-3, -0.6e-3], [6.7e-3, -0.75e-3], [7.0e-3, -0.9e-3]])
    status = np.zeros(3, dtype=np.int16)
    for recover, back in ((1.0, True), (0.0, False)):
        c = ExpertController(ExpertTuning(recover=recover, give_up_s=0.0))
        c.reset(raster, "o4", 0.5)
        c.mobility = 1e-3  # as if learnt
        c.command(0.0, resting, status)
        gx, gy = c.command(0.05, resting, status)  # they did not move: resting
        assert math.hypot(gx, gy) == pytest.approx(0.5)
        got = np.array([gx, gy]) / 0.5
        assert (got @ plan.push[w] > 0.99) == back
