"""Engine against analytic cases: free drift, Poiseuille transit, symmetric split, outcomes."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from swarmcli.core.engine.simulation import Simulation
from swarmcli.core.flow.field import FlowField
from swarmcli.core.kernels import minor_loop as kernels
from swarmcli.core.model.params import Params
from swarmcli.errors import NetworkError, ParameterError

# design.md 3: drift speed (mm/s) for (B mT, gradient mT/m)
WORKED = [(3, 1000, 1.822), (3, 500, 0.911), (3, 100, 0.1822), (2, 1000, 1.711)]


@pytest.mark.parametrize(("field_mT", "gradient", "speed_mm_s"), WORKED)
def test_free_drift_matches_the_worked_numbers(field_mT, gradient, speed_mm_s, rasters, flows):
    params = Params.from_user({"field": field_mT, "gradient-limit": gradient,
                               "particles": 200, "duration": 200, "seed": 4})
    sim = Simulation(params, rasters("straight"), flows("straight", "zero", 0.0))
    x_start = sim.positions[:, 0].copy()
    g = (gradient * 1e-3, 0.0)
    sim.major_step(g)
    speed = (sim.positions[:, 0] - x_start) / params.major_period_s
    assert speed == pytest.approx(speed_mm_s * 1e-3, rel=2e-3)
    outcome = sim.run(lambda t: g)
    assert outcome.outlets == {"out": 200} and outcome.in_network == 0
    # Each particle exits after (10 mm - its start x) / speed; the mean matches.
    expected = (10e-3 - x_start) / (speed_mm_s * 1e-3)
    assert outcome.exit_time_s["out"]["mean"] == pytest.approx(expected.mean(), rel=2e-3)
    assert sim.exit_time == pytest.approx(expected, rel=2e-3)


def test_poiseuille_transit_time(rasters, flows):
    speed = 0.005
    # Heights up to 0.4 mm: closer to the wall, bilinear interpolation of the parabola between
    # nodes 20 um apart errs by more than 0.2% of the (small) local speed.
    heights = np.array([0.0, 0.1e-3, -0.2e-3, 0.3e-3, -0.4e-3, 0.37e-3])
    start = np.column_stack([np.full(len(heights), 1e-3), heights])
    params = Params(particles=len(heights), flow_m_per_s=speed)
    sim = Simulation(params, rasters("straight"), flows("straight", "poiseuille", speed),
                     positions=start)
    sim.run(lambda t: (0.0, 0.0))
    u = speed * (1 - (2 * heights / 1e-3) ** 2)
    assert sim.exit_time == pytest.approx((10e-3 - 1e-3) / u, rel=2e-3)
    assert (sim.status == kernels.FIRST_OUTLET).all()
    assert np.allclose(sim.positions[:, 1], heights)  # laminar: no drift across streamlines


def test_symmetric_y_splits_evenly_without_gradient(rasters, flows):
    n = 4000
    params = Params(particles=n, flow_m_per_s=0.01, duration_s=20, seed=11)
    sim = Simulation(params, rasters("y"), flows("y", "poiseuille", 0.01))
    outcome = sim.run(lambda t: (0.0, 0.0))
    up, down = outcome.outlets["up"], outcome.outlets["down"]
    out = up + down
    assert out > 0.9 * n
    sigma = math.sqrt(out * 0.25)  # binomial, p = 1/2
    assert abs(up - out / 2) < 4 * sigma


def test_trial_ends_at_the_time_limit(rasters, flows):
    params = Params(particles=50, duration_s=1.0)
    sim = Simulation(params, rasters("tree5"), flows("tree5", "zero", 0.0))
    outcome = sim.run(lambda t: (0.0, 0.0))
    assert sim.major_steps == 20 and outcome.duration_s == pytest.approx(1.0)
    assert outcome.in_network == 50 and outcome.success_percent == 0.0
    assert all(v is None for v in outcome.exit_time_s.values())


def test_a_trial_shorter_than_a_major_step_runs_one(rasters, flows):
    params = Params(particles=5, duration_s=1e-6)
    sim = Simulation(params, rasters("tree5"), flows("tree5", "zero", 0.0))
    assert sim.run(lambda t: (0.0, 0.0)).duration_s == pytest.approx(0.05)


def test_outcome_counts_add_up_and_name_the_goal(rasters, flows):
    params = Params(particles=300, flow_m_per_s=0.02, duration_s=10, seed=5)
    sim = Simulation(params, rasters("tree5"), flows("tree5", "poiseuille", 0.02), goal="o3")
    outcome = sim.run(lambda t: (0.0, 0.0))
    d = outcome.to_dict()
    assert sum(d["outlets"].values()) + d["inlet"] + d["in_network"] == 300
    assert d["goal"] == "o3"
    assert d["success_percent"] == pytest.approx(100 * d["outlets"]["o3"] / 300)
    for name, t in d["exit_time_s"].items():
        if d["outlets"][name]:
            assert 0 < t["first"] <= t["mean"] <= t["last"] <= outcome.duration_s


def test_start_configurations(rasters, flows):
    raster, flow = rasters("tree5"), flows("tree5", "zero", 0.0)
    clump = Simulation(Params(particles=1000, seed=1), raster, flow, start="clump")
    assert np.abs(clump.positions - np.array([1.5e-3, 0])).max() <= 0.4e-3
    again = Simulation(Params(particles=1000, seed=1), raster, flow, start="clump")
    assert np.array_equal(clump.positions, again.positions)
    other = Simulation(Params(particles=1000, seed=2), raster, flow, start="clump")
    assert not np.array_equal(clump.positions, other.positions)
    split = Simulation(Params(particles=1001, seed=1), raster, flow, start="split")
    in_clump = np.abs(split.positions - np.array([1.5e-3, 0])).max(axis=1) <= 0.4e-3
    assert in_clump.sum() in (500, 501)
    rest = split.positions[~in_clump]
    assert np.hypot(*(rest - raster.network.regions["branch"].center).T).max() <= 0.57e-3
    assert raster.contains(split.positions).all()
    with pytest.raises(NetworkError, match="allowed: branch, clump, split"):
        Simulation(Params(particles=10), raster, flow, start="middle")


def test_gradient_is_clipped_to_the_limit(rasters, flows):
    params = Params(particles=20, gradient_limit_T_per_m=0.2, seed=3)
    a = Simulation(params, rasters("straight"), flows("straight", "zero", 0.0))
    b = Simulation(params, rasters("straight"), flows("straight", "zero", 0.0))
    a.major_step((0.6, 0.8))  # 1000 mT/m -> scaled to 200 mT/m along the same direction
    b.major_step((0.12, 0.16))
    assert np.array_equal(a.positions, b.positions)
    assert a.clipped_steps == 1 and b.clipped_steps == 0


def test_too_long_steps_are_refused(rasters, flows):
    params = Params(particles=5, dt_s=0.05, flow_m_per_s=0.06)
    with pytest.raises(ParameterError, match=r"dt = 50 ms .* allowed: at most 0.25 mm"):
        Simulation(params, rasters("straight"), flows("straight", "uniform", 0.06))


def test_given_positions_must_be_inside(rasters, flows):
    with pytest.raises(ParameterError, match="inside the vessels"):
        Simulation(Params(particles=1), rasters("straight"), flows("straight", "zero", 0.0),
                   positions=[[5e-3, 2e-3]])


def test_small_swarms_step_in_one_part_on_the_calling_thread(rasters, flows):
    """Below PARALLEL_MIN_PARTICLES chains a major step is one call of the kernel, on the
    thread that steps the trial; from there on it is shared among numba's thread count."""
    import threading

    from swarmcli.core.engine import simulation as engine_module
    from swarmcli.core.kernels.region import PARALLEL_MIN_PARTICLES, threads_for

    seen = []
    real = engine_module.kernels.advance

    def spy(*args):
        seen.append((args[-2:], threading.current_thread() is threading.main_thread()))
        return real(*args)

    engine_module.kernels.advance = spy
    try:
        sim = Simulation(Params(particles=50), rasters("straight"),
                         flows("straight", "poiseuille", 0.005))
        sim.major_step((0.1, 0.0))
    finally:
        engine_module.kernels.advance = real
    assert seen == [((0, 1), True)]
    assert threads_for(PARALLEL_MIN_PARTICLES - 1) == 1


def test_a_large_swarm_is_shared_among_threads_with_the_results_of_one(rasters, flows):
    """The parts of a major step (kernels_region.in_parts) hold every chain once: the same
    results on two threads as on one."""
    import numba

    raster = rasters("y")
    flow = flows("y", "poiseuille", 0.005)
    rng = np.random.default_rng(3)
    bounds = np.array(raster.network.polygon.bounds)
    pts = bounds[:2] + (bounds[2:] - bounds[:2]) * rng.uniform(0, 1, (60_000, 2))
    pts = pts[raster.contains(pts)][:20_000]
    runs = []
    threads = numba.get_num_threads()
    for n in (1, 2):
        numba.set_num_threads(min(n, numba.config.NUMBA_NUM_THREADS))
        try:
            sim = Simulation(Params(particles=len(pts)), raster, flow, positions=pts)
            for k in range(6):
                sim.major_step((0.4 * np.cos(k), 0.4 * np.sin(k)))
        finally:
            numba.set_num_threads(threads)
        runs.append((sim.positions.copy(), sim.status.copy()))
    assert np.array_equal(runs[0][0], runs[1][0]) and np.array_equal(runs[0][1], runs[1][1])


def test_a_cpu_batch_gives_each_trial_the_outcome_it_has_alone(rasters, flows):
    """The cpu swarm batches trials as the cuda one does (same engine code path): stepped
    together, each trial under its own gradient, every trial ends as it would alone."""
    from dataclasses import replace

    raster, flow = rasters("y"), flows("y", "poiseuille", 0.02)
    params = Params(particles=40, flow_m_per_s=0.02, duration_s=1.5, friction=0.3)
    seeds = [3, 4, 5]

    def gradient(seed, t):
        return (0.3 * math.cos(seed + 7 * t), 0.8 * math.sin(seed * t))

    alone = [Simulation(replace(params, seed=s), raster, flow).run(
        lambda t, s=s: gradient(s, t)) for s in seeds]
    batch = Simulation.batch(params, raster, flow, seeds, backend="cpu")
    with pytest.raises(ParameterError, match="step_batch"):
        batch[0].major_step((0.0, 0.0))
    with pytest.raises(ParameterError, match="all the trials of one batch"):
        Simulation.step_batch(batch[:2], [(0.0, 0.0)] * 2)
    while not all(s.finished for s in batch):
        Simulation.step_batch(batch, [gradient(s, b.time_s) for s, b in zip(seeds, batch,
                                                                            strict=True)])
    assert [b.outcome() for b in batch] == alone
    assert len({tuple(o.outlets.values()) for o in alone}) >= 2  # the trials differ
    fresh = Simulation.batch(params, raster, flow, seeds, backend="cpu")
    for b, s in zip(fresh, seeds, strict=True):  # each trial starts where it would alone
        assert np.array_equal(b.positions, Simulation(replace(params, seed=s), raster,
                                                      flow).positions)


def test_a_sorted_cpu_batch_keeps_each_chain_in_its_trial(rasters, flows):
    """Trials of SORT_MIN_PARTICLES chains or more are sorted by cell each within its own
    slots: each still comes back in its own order, as it would alone."""
    from dataclasses import replace

    from swarmcli.core.engine.swarm import SORT_EVERY, SORT_MIN_PARTICLES

    raster, flow = rasters("y"), flows("y", "poiseuille", 0.01)
    params = Params(particles=SORT_MIN_PARTICLES, flow_m_per_s=0.01, friction=0.3)
    seeds = [1, 2]
    batch = Simulation.batch(params, raster, flow, seeds, backend="cpu")
    alone = [Simulation(replace(params, seed=s), raster, flow) for s in seeds]
    for k in range(SORT_EVERY + 2):
        g = (0.5 * math.cos(k), 0.5 * math.sin(k))
        Simulation.step_batch(batch, [g, g])
        for sim in alone:
            sim.major_step(g)
    assert batch[0]._swarm._perm is not None  # sorted
    for b, a in zip(batch, alone, strict=True):
        assert np.array_equal(b.positions, a.positions)
        assert np.array_equal(b.status, a.status) and b.active == a.active
        assert np.array_equal(b.exit_time, a.exit_time, equal_nan=True)


def test_twice_the_flow_and_gradient_is_the_same_trial_twice_as_fast(rasters, flows):
    """The scaling behind bench/operator_timescale.py (Fig. 8 at 1000 mT/m and 0.02 m/s is
    Fig. 7 at 500 mT/m and 0.01 m/s played twice as fast): with every velocity doubled (the
    flow field and the gradient) and the time step halved, every chain takes the same steps,
    walls and friction included, bit for bit, and leaves at exactly half the time."""
    raster, slow = rasters("tree5"), flows("tree5", "poiseuille", 0.01)
    velocity = 2.0 * slow.velocity
    velocity.setflags(write=False)
    fast = FlowField(slow.grid, velocity, "poiseuille", 0.02)
    p = Params(particles=300, seed=4, flow_m_per_s=0.01, gradient_limit_T_per_m=0.5,
               duration_s=6.0)
    q = replace(p, flow_m_per_s=0.02, gradient_limit_T_per_m=1.0, dt_s=p.dt_s / 2,
                duration_s=3.0)
    a, b = Simulation(p, raster, slow), Simulation(q, raster, fast)
    k = 0
    while not a.finished:
        angle = 0.4 * k  # turning: chains pressed on walls and pulled off them again
        g = (0.15 * math.cos(angle), 0.15 * math.sin(angle))
        a.major_step(g)
        b.major_step((2.0 * g[0], 2.0 * g[1]))
        k += 1
        assert np.array_equal(a.positions, b.positions)
        assert np.array_equal(a.status, b.status)
    assert b.finished and b.time_s == a.time_s / 2
    assert np.array_equal(b.exit_time, a.exit_time / 2, equal_nan=True)
    assert a.outcome().outlets == b.outcome().outlets
    out = a.outcome().outlets
    assert sum(out.values()) > 150 and sum(v > 0 for v in out.values()) >= 2  # a real trial
    assert a.active > 0  # and some still in the vessels
