"""Invariants under random networks, gradients and flows (hypothesis)."""

from __future__ import annotations

import math

import numpy as np
import shapely
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st
from shapely.geometry import LineString

from swarmcli.core.engine.simulation import Simulation
from swarmcli.core.kernels import minor_loop as kernels
from swarmcli.core.model.params import Params
from swarmcli.errors import ParameterError
from tests.conftest import DATA, flow_of, raster_of

# The shipped networks, and user networks with bends (mitres, a bevel), a five-way junction,
# unequal widths and a dead end.
NETWORKS = ["tree5", "straight", "y", *(str(DATA / f"networks/{n}.json")
                                        for n in ("bends", "star", "mixed"))]

TOL = 1e-12  # metres: a picometre of floating-point slack against shapely's own rounding


@settings(max_examples=100, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    network=st.sampled_from(NETWORKS),
    model=st.sampled_from(["poiseuille", "uniform", "zero"]),
    flow=st.sampled_from([0.0, 0.005, 0.02, 0.06]),
    angle=st.floats(0, 2 * math.pi),
    size=st.floats(0, 1.0),
    limit=st.sampled_from([0.1, 0.5, 1.0]),
    friction=st.sampled_from([0.0, 0.3, 2.0]),
    start=st.sampled_from(["clump", "split", "everywhere"]),
    turn=st.floats(-3, 3),
    seed=st.integers(0, 2**32),
    dt_ms=st.sampled_from([2.0, 2.0, 6.0, 20.0]),
)
def test_particles_stay_inside_and_are_conserved(network, model, flow, angle, size, limit,
                                                 friction, start, turn, seed, dt_ms):
    raster = raster_of(network)
    net = raster.network
    params = Params(particles=150, flow_m_per_s=flow, gradient_limit_T_per_m=limit,
                    friction=friction, seed=seed, dt_s=dt_ms * 1e-3)
    positions = None
    if start == "everywhere":  # all over the network, so that every corner is visited
        rng = np.random.default_rng(seed)
        minx, miny, maxx, maxy = net.polygon.bounds
        pts = np.column_stack([rng.uniform(minx, maxx, 6000), rng.uniform(miny, maxy, 6000)])
        positions = pts[raster.contains(pts)][:150]
        start = "clump"
    elif start not in net.start_names:
        start = "clump"
    try:
        sim = Simulation(params, raster, flow_of(network, model, flow), start=start,
                         positions=positions)
    except ParameterError:  # a step too long for this network: refused, as it should be
        assume(False)
    region = net.polygon
    caps = [LineString([c.a, c.b]) for c in net.caps]
    for step in range(12):
        a = angle + turn * step  # the gradient turns, as an operator's would
        sim.major_step((limit * size * math.cos(a), limit * size * math.sin(a)))
        active = sim.status == kernels.ACTIVE
        pts = shapely.points(sim.positions)
        assert shapely.distance(pts[active], region).max(initial=0) <= TOL
        for c, cap in enumerate(caps):
            done = sim.status == kernels.INLET + c
            assert shapely.distance(pts[done], cap).max(initial=0) <= TOL
        counts = sim.outlet_counts
        assert sim.active + sim.inlet_count + sum(counts.values()) == params.particles
        assert np.isnan(sim.exit_time[active]).all()
        assert (sim.exit_time[~active] <= sim.time_s + 1e-12).all()
