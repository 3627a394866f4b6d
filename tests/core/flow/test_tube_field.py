"""The 3-D Poiseuille field of a network of tubes (issue 33 item 2): the profile's mean and
peak exact in a tilted tube, the flux through each vessel the network solve's (so conserved
at junctions), continuity through a junction, and the kernels' field the same as numpy's."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from swarmcli.core.engine.tubes import TubeTrial
from swarmcli.core.flow.tube_field import tube_field
from swarmcli.core.grid.tubes import contains
from swarmcli.core.kernels import tube_loop
from swarmcli.core.model.params import Params
from swarmcli.core.network.tubes import load_any, parse_tubes

AXIS = np.array([0.6, 0.48, 0.64])  # a unit vector, tilted out of every coordinate plane


def tilted_tube(length_mm: float = 10.0, radius_mm: float = 0.5) -> str:
    end = (AXIS * length_mm).round(12).tolist()
    return json.dumps({"format": "swarm-network", "version": 2, "name": "tilted",
                       "nodes": {"in": [0, 0, 0], "out": end},
                       "vessels": [{"from": "in", "to": "out", "radius": radius_mm}],
                       "inlet": "in", "outlets": ["out"]})


def frame(axis: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Two unit vectors across the axis."""
    e1 = np.cross(axis, [0.0, 0.0, 1.0])
    e1 /= np.linalg.norm(e1)
    return e1, np.cross(axis, e1)


def cross_section(centre, axis, radius, n_r=4, n_theta=16):
    """Gauss-Legendre points in s (weight s ds) and equal angles over a disc: exact for the
    parabola (a polynomial of degree 2 in s, a trigonometric one of degree 0 in theta)."""
    e1, e2 = frame(axis)
    x, w = np.polynomial.legendre.leggauss(n_r)
    s = (x + 1.0) / 2.0 * radius
    ws = w / 2.0 * radius * s  # s ds
    th = np.arange(n_theta) * 2.0 * math.pi / n_theta
    pts = (centre + s[:, None, None] * (np.cos(th)[None, :, None] * e1
                                        + np.sin(th)[None, :, None] * e2)).reshape(-1, 3)
    weights = np.repeat(ws, n_theta) * 2.0 * math.pi / n_theta
    return pts, weights


def test_the_profile_in_a_tilted_tube_is_poiseuilles_with_the_exact_mean_and_peak():
    net = parse_tubes(tilted_tube())
    f = tube_field(net, 0.004)
    r = 0.5e-3
    u_mean = f.flow.mean_speed_m_per_s[0]
    assert u_mean == pytest.approx(0.002, rel=1e-12)  # Q / (pi r^2): half the centre speed
    centre = AXIS * 5e-3
    e1, e2 = frame(AXIS)
    s = np.linspace(0.0, r, 11)
    pts = centre + s[:, None] * (0.6 * e1 + 0.8 * e2)
    v = f.velocity_at(pts)
    np.testing.assert_allclose(v, (2 * u_mean * (1 - (s / r) ** 2))[:, None] * AXIS,
                               rtol=1e-12, atol=1e-15)
    assert np.linalg.norm(v[0]) == pytest.approx(2 * u_mean, rel=1e-12)  # peak on the axis
    pts, w = cross_section(centre, AXIS, r)
    flux = (f.velocity_at(pts) @ AXIS) @ w
    assert flux / (math.pi * r * r) == pytest.approx(u_mean, rel=1e-12)
    assert flux == pytest.approx(f.flow.flow_m3_per_s[0], rel=1e-12)
    # outside the lumen: no flow
    assert not f.velocity_at(centre + 1.01 * r * e1).any()


def test_the_flux_through_every_vessel_of_tree5_3d_is_the_solves_so_junctions_conserve_it():
    net = load_any("tree5-3d")
    f = tube_field(net, 0.005)
    flux = {}
    for t in net.tubes:
        a, b = t.line[0], t.line[-1]
        axis = (b - a) / np.linalg.norm(b - a)
        pts, w = cross_section((a + b) / 2, axis, t.radius_m)  # mid-vessel: one capsule
        flux[(t.start, t.end)] = (f.velocity_at(pts) @ axis) @ w
        assert flux[(t.start, t.end)] == pytest.approx(f.flow.flow_m3_per_s[t.index],
                                                       rel=1e-12)
    for node in ("b1", "b2", "b3", "b4"):
        into = sum(q for (a, b), q in flux.items() if b == node)
        out = sum(q for (a, b), q in flux.items() if a == node)
        assert out == pytest.approx(into, rel=1e-12)


def test_the_field_is_continuous_through_a_junction_and_never_faster_than_a_peak():
    net = load_any("tree5-3d")
    f = tube_field(net, 0.005)
    b1, b3 = net.nodes["b1"], net.nodes["b3"]
    # from the parent's axis 1.5 mm before b1 through the junction onto the branch's axis,
    # 0.1 mm off both axes
    path = np.concatenate([np.linspace(b1 - [1.5e-3, 0, 0], b1, 3001),
                           np.linspace(b1, b1 + 1.5e-3 * (b3 - b1) / 5e-3, 3001)])
    path = path + [0.0, 0.0, 0.1e-3]
    v = f.velocity_at(path)
    assert contains(path, f.capsules).all()
    step = np.linalg.norm(np.diff(path, axis=0), axis=1).max()
    jumps = np.linalg.norm(np.diff(v, axis=0), axis=1)
    # Lipschitz: the speed changes by at most a few (peak speed / radius) per unit length
    assert jumps.max() <= 10 * f.max_speed_m_per_s / 0.5e-3 * step
    assert np.linalg.norm(v, axis=1).max() <= f.max_speed_m_per_s * (1 + 1e-12)
    # it turns: along the parent before the junction, along the branch after it
    axis3 = (b3 - b1) / np.linalg.norm(b3 - b1)
    assert v[0] / np.linalg.norm(v[0]) == pytest.approx([1, 0, 0], abs=1e-12)
    assert v[-1] / np.linalg.norm(v[-1]) == pytest.approx(axis3, abs=1e-12)


def test_the_kernels_field_is_the_numpy_field():
    net = load_any("tree5-3d")
    trial = TubeTrial(Params(particles=1), net)
    rng = np.random.default_rng(5)
    lo, hi = net.bounds_m()[:, 0], net.bounds_m()[:, 1]
    pts = rng.uniform(lo, hi, (100_000, 3))
    pts = pts[contains(pts, trial.tables.capsules)]
    assert len(pts) > 500
    out = np.zeros_like(pts)
    tube_loop.flow_points(pts, out, trial.tables.cells, trial.tables.capsules.rows,
                          trial.field.speed_m_per_s)
    np.testing.assert_allclose(out, trial.field.velocity_at(pts), rtol=0, atol=1e-15)
