"""Steering through the coils (issue 31 item 3), the model's side: a command as a request,
the coils' lag, the network in the calibrated volume, the drift table against the force
evaluated directly, and the straight channel's drift exit time against the integral of the
mapped force along the path."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.integrate import quad

from swarmcli.core.engine.coils import CoilDrive, RigOptions
from swarmcli.core.engine.simulation import Simulation
from swarmcli.core.field.actuation import currents_for
from swarmcli.core.field.rig import full_gradient
from swarmcli.core.field.steering import Placement, first_order_lag, request_for
from swarmcli.core.model.params import Params, magnetization_eq5
from swarmcli.errors import ParameterError
from swarmcli.importers.rig import read_calibration
from tests.conftest import flow_of, raster_of


@pytest.fixture(scope="module")
def maps():
    return read_calibration("minimag-maps").rig


@pytest.mark.parametrize("g, b", [((0.5, 0.0), (1.0, 0.0)), ((0.3, -0.4), (0.6, -0.8)),
                                  ((0.2, 0.1), (0.0, 1.0))])
def test_request_pulls_as_commanded_with_a_free_space_gradient(g, b):
    field, five = request_for(3e-3, g, b)
    np.testing.assert_allclose(field, 3e-3 * np.array([*b, 0.0]))
    grad = full_gradient(five)
    np.testing.assert_allclose(grad @ np.array([*b, 0.0]), [*g, 0.0], atol=1e-15)
    assert np.allclose(grad, grad.T) and abs(np.trace(grad)) < 1e-15
    if np.allclose(np.cross([*g, 0], [*b, 0]), 0):  # along b: the axisymmetric gradient
        u = np.array([*b, 0.0])
        want = math.hypot(*g) * (1.5 * np.outer(u, u) - 0.5 * np.eye(3))
        np.testing.assert_allclose(grad, want, atol=1e-15)


def test_first_order_lag_mean_and_end_are_the_exponential_response():
    start, command = np.array([0.0, 4.0]), np.array([2.0, -1.0])
    period, tau = 0.05, 0.08
    mean, end = first_order_lag(start, command, period, tau)
    t = np.linspace(0.0, period, 20001)
    path = command + (start - command) * np.exp(-t / tau)[:, None]
    np.testing.assert_allclose(end, path[-1], rtol=1e-12)
    np.testing.assert_allclose(mean, np.trapezoid(path, t, axis=0) / period, rtol=1e-7)
    np.testing.assert_array_equal(first_order_lag(start, command, period, 0.0)[0], command)


def test_the_network_sits_centred_and_what_leaves_the_volume_is_refused(maps):
    straight = raster_of("straight").network.polygon.bounds
    place = Placement.centred(maps, straight)
    np.testing.assert_allclose(place.to_rig(np.array([[5e-3, 0.0]]))[0], maps.centre,
                               atol=1e-12)
    assert place.outside(maps, straight) is None
    tree = raster_of("tree5").network.polygon
    with pytest.raises(ParameterError, match="leaves the calibrated volume"):
        CoilDrive(maps, RigOptions(), Params(), tree, "network 'tree5'")
    mpem = read_calibration("minimag-mpem").rig
    with pytest.raises(ParameterError, match="allow-extrapolation"):
        CoilDrive(mpem, RigOptions(), Params(), tree)
    CoilDrive(mpem, RigOptions(allow_extrapolation=True), Params(), tree)  # extrapolates
    with pytest.raises(ParameterError, match="does not extrapolate"):
        CoilDrive(maps, RigOptions(allow_extrapolation=True), Params(), tree)


@pytest.mark.parametrize("bad, match", [({"max_current_A": 0.0}, "--max-current"),
                                        ({"coil_tau_s": -0.1}, "--coil-tau"),
                                        ({"target": "middle"}, "--rig-target")])
def test_bad_options_are_one_line_errors(bad, match):
    with pytest.raises(ParameterError, match=match) as e:
        RigOptions(**bad)
    assert "\n" not in str(e.value)


def _force_drift(rig, params, currents, point_rig):
    """The drift (m/s, 3-D) at a rig point from the model's force, evaluated directly:
    F = V M(|B|) rho G b_hat, over the drag (the paper's mobility)."""
    b, g = rig.field(np.atleast_2d(point_rig), currents)
    b, g = b[0], g[0]
    size = np.linalg.norm(b)
    d = params.derived
    force = d.volume_m3 * params.particle_density_kg_m3 * magnetization_eq5(size) * (g @ (b / size))
    return force / d.drag_coefficient_N_s_per_m


def test_the_drift_table_is_the_force_where_the_chain_is(maps):
    params = Params(flow_m_per_s=0.0)
    drive = CoilDrive(maps, RigOptions(), params, raster_of("straight").network.polygon)
    table = drive.step((0.5, 0.0), None)
    rng = np.random.default_rng(1)
    pts = np.column_stack([rng.uniform(0.2e-3, 9.8e-3, 40), rng.uniform(-0.45e-3, 0.45e-3, 40)])
    from swarmcli.core.kernels.rig_loop import drift_at

    for x, y in pts:
        want = _force_drift(maps, params, drive.last.currents_A, drive.placement.to_rig([[x, y]]))
        got = drift_at.py_func(x, y, table)  # a helper: no CPython wrapper
        np.testing.assert_allclose(got, want[:2], rtol=2e-3, atol=2e-3 * abs(want[0]))


def test_straight_channel_drift_exit_time_is_the_integral_of_the_mapped_force(maps):
    """Chains on the straight channel's centre line, no flow, a constant pull along x:
    each exits when the integral of dx / v_x(x) from its start, with v the mapped force over
    the drag (evaluated from the calibration here, not by the kernel), says so (2 %)."""
    raster, flow = raster_of("straight"), flow_of("straight", "zero", 0.0)
    starts = np.array([0.5e-3, 2e-3, 4e-3, 6e-3, 8e-3])
    params = Params(flow_m_per_s=0.0, particles=len(starts), friction=0.0, duration_s=30.0)
    bounds = raster.network.polygon.bounds
    drive = CoilDrive(maps, RigOptions(), params, raster.network.polygon)
    sim = Simulation(params, raster, flow, positions=np.column_stack([starts, 0 * starts]),
                     drive=drive)
    while not sim.finished:
        sim.major_step((0.5, 0.0))
    assert sim.outlet_counts["out"] == len(starts)
    request = request_for(params.field_T, (0.5, 0.0), (1.0, 0.0))
    currents = currents_for(maps, maps.centre, *request, 10.0).currents_A
    np.testing.assert_allclose(drive.last.currents_A, currents)
    end = bounds[2]

    def slowness(x):
        return 1.0 / _force_drift(maps, params, currents, drive.placement.to_rig([[x, 0.0]]))[0]

    want = np.array([quad(slowness, x0, end, limit=200)[0] for x0 in starts])
    got = sim.exit_time
    np.testing.assert_allclose(got, want, rtol=0.02)
    # the force varies along the channel: a uniform field would give times in proportion
    # to the distance, which the mapped ones are not
    speed = (end - starts) / want
    assert speed.max() / speed.min() > 1.2
