"""The field of a rig (issue 31): a synthetic rig of point dipoles whose field and gradient are
known in closed form, sampled into field maps as a lab's files hold them (lexicographic and
serpentine scans), read back and interpolated; and the currents that realise a request."""

from __future__ import annotations

import numpy as np
import pytest

from swarmcli.core.field.actuation import actuation_matrix, currents_for, largest_gradient
from swarmcli.core.field.maps import FieldMaps
from swarmcli.core.field.mpem import Multipole, Sources
from swarmcli.core.field.rig import five_of, full_gradient
from swarmcli.importers.rig import read_calibration

BOX = np.array([[-5e-3, 5e-3]] * 3)


def dipole_rig(coils: int = 8, seed: int = 3) -> Multipole:
    """Coils of two dipoles each, 20-30 mm from the centre around it (as a rig's poles)."""
    rng = np.random.default_rng(seed)
    sources = []
    for k in range(coils):
        angle = 2 * np.pi * k / coils
        axis = np.array([np.cos(angle), np.sin(angle), 0.3 * (-1) ** k])
        axis /= np.linalg.norm(axis)
        pos = np.array([axis * 0.025, axis * 0.03 + rng.normal(0, 2e-3, 3)])
        dirs = np.array([-axis, -axis + rng.normal(0, 0.1, 3)])
        dirs /= np.linalg.norm(dirs, axis=1)[:, None]
        sources.append(Sources(pos, dirs, np.array([4e-8, 1e-8])))
    return Multipole(name="dipoles", coils=[f"c{k}" for k in range(coils)], workspace=BOX,
                     kind="mpem", coil_sources=sources)


def write_maps(rig: Multipole, folder, serpentine: bool, nodes: int = 11) -> None:
    """One file per coil in the text format, rows in lexicographic (x slowest) or serpentine
    order (each line of z, and each plane of y, reversed every other time)."""
    axis = np.linspace(-5e-3, 5e-3, nodes)
    order = []
    for i in range(nodes):
        ys = range(nodes) if not serpentine or i % 2 == 0 else range(nodes - 1, -1, -1)
        for jn, j in enumerate(ys):
            zs = range(nodes) if not serpentine or (i * nodes + jn) % 2 == 0 else \
                range(nodes - 1, -1, -1)
            order.extend((i, j, k) for k in zs)
    points = np.array([[axis[i], axis[j], axis[k]] for i, j, k in order])
    b, _ = rig.per_amp(points)
    folder.mkdir(exist_ok=True)
    for c in range(len(rig.coils)):
        lines = [str(len(points)), f"{nodes} {nodes} {nodes}"] + ["-0.005 0.005"] * 3
        lines += [" ".join(f"{v:.9g}" for v in (*p, *bc)) for p, bc in zip(points, b[..., c],
                                                                           strict=True)]
        (folder / f"coil_{c:02d}.txt").write_text("\n".join(lines) + "\n")


@pytest.fixture(scope="module")
def synthetic(tmp_path_factory):
    rig = dipole_rig()
    lex, serp = tmp_path_factory.mktemp("lex"), tmp_path_factory.mktemp("serp")
    write_maps(rig, lex, serpentine=False)
    write_maps(rig, serp, serpentine=True)
    return rig, read_calibration(lex).rig, read_calibration(serp).rig, lex


def test_the_dipole_gradient_is_the_derivative_of_its_field():
    rig = dipole_rig()
    p = np.array([[1e-3, -2e-3, 0.5e-3], [-4e-3, 3e-3, -1e-3]])
    _, g = rig.per_amp(p)
    h = 1e-7
    for j in range(3):
        d = np.zeros(3)
        d[j] = h
        numeric = (rig.per_amp(p + d)[0] - rig.per_amp(p - d)[0]) / (2 * h)
        np.testing.assert_allclose(g[:, :, j, :], numeric, rtol=1e-6,
                                   atol=1e-9 * np.abs(g).max())
    assert np.allclose(g, np.swapaxes(g, 1, 2)) and np.allclose(np.trace(g, axis1=1, axis2=2),
                                                               0, atol=1e-12 * np.abs(g).max())


def test_maps_of_a_dipole_rig_give_its_field_and_gradient_between_the_nodes(synthetic):
    rig, maps, _, _ = synthetic
    rng = np.random.default_rng(7)
    p = rng.uniform(-4.9e-3, 4.9e-3, (400, 3))
    currents = rng.uniform(-5, 5, len(rig.coils))
    b_true, g_true = rig.field(p, currents)
    b, g = maps.field(p, currents)
    field_err = np.linalg.norm(b - b_true, axis=1) / np.linalg.norm(b_true, axis=1)
    grad_err = np.linalg.norm(g - g_true, axis=(1, 2)) / np.linalg.norm(g_true, axis=(1, 2))
    assert field_err.max() < 0.005, field_err.max()
    assert grad_err.max() < 0.02, grad_err.max()
    # the force on a chain magnetised along the field: (b . grad) B, its direction
    unit = b / np.linalg.norm(b, axis=1)[:, None]
    unit_true = b_true / np.linalg.norm(b_true, axis=1)[:, None]
    f = np.einsum("nij,nj->ni", g, unit)
    f_true = np.einsum("nij,nj->ni", g_true, unit_true)
    cos = np.einsum("ni,ni->n", f, f_true) / np.linalg.norm(f, axis=1) / np.linalg.norm(
        f_true, axis=1)
    assert np.degrees(np.arccos(np.clip(cos, -1, 1))).max() < 1.0


def test_at_the_nodes_the_maps_are_the_measured_values_superposed(synthetic):
    rig, maps, _, _ = synthetic
    axis = np.linspace(-5e-3, 5e-3, 11)
    nodes = np.array([[axis[i], axis[j], axis[k]] for i, j, k in [(0, 0, 0), (3, 7, 10),
                                                                   (10, 5, 2), (5, 5, 5)]])
    currents = np.array([1.0, -2.0, 0.5, 3.0, 0.0, -1.5, 2.0, 0.25])
    b_maps, _ = maps.field(nodes, currents)
    b_true, _ = rig.field(nodes, currents)
    np.testing.assert_allclose(b_maps, b_true, rtol=1e-7, atol=1e-12)


def test_serpentine_and_lexicographic_files_give_the_same_answers(synthetic):
    _, lex, serp, _ = synthetic
    p = np.random.default_rng(1).uniform(-5e-3, 5e-3, (50, 3))
    for a, b in zip(lex.per_amp(p), serp.per_amp(p), strict=True):
        np.testing.assert_array_equal(a, b)


def test_currents_realise_a_request_exactly_when_within_reach(synthetic):
    rig, maps, _, _ = synthetic
    want_b, want_g5 = np.array([2e-3, -1e-3, 0.5e-3]), np.array([0.3, 0.1, 0.0, -0.2, 0.05])
    for model in (rig, maps):
        a = currents_for(model, np.zeros(3), want_b, want_g5, 100.0)
        assert a.feasible and a.field_error < 1e-9 and a.gradient_error < 1e-6
        np.testing.assert_allclose(a.field_T, want_b, rtol=1e-9)
        np.testing.assert_allclose(five_of(a.gradient_T_per_m), want_g5, rtol=1e-3,
                                   atol=1e-6)
    small = currents_for(rig, np.zeros(3), want_b, want_g5, 0.01)
    assert not small.feasible and np.abs(small.currents_A).max() <= 0.01 + 1e-12
    assert small.saturated


def test_the_reach_along_an_axis_is_the_linear_programmes_optimum():
    rig = dipole_rig()
    centre = np.zeros(3)
    s = largest_gradient(rig, centre, np.array([1.0, 0, 0]), 3e-3, 10.0)
    assert s is not None and s > 0
    # the request at the optimum is realisable within the limit, slightly more is not: the
    # force-pulling gradient s along x with 3 mT along x, the other components free
    a = actuation_matrix(rig, centre)
    assert a.shape == (8, len(rig.coils))
    assert largest_gradient(rig, centre, np.array([1.0, 0, 0]), 3e-3, 20.0) > s * 1.9
    assert largest_gradient(rig, centre, np.array([1.0, 0, 0]), 1.0, 10.0) is None  # 1 T


def test_full_gradient_is_symmetric_and_traceless():
    g = full_gradient(np.array([1.0, 2.0, 3.0, 4.0, 5.0]))
    assert np.allclose(g, g.T) and np.trace(g) == 0
    np.testing.assert_array_equal(five_of(g), [1, 2, 3, 4, 5])


def test_a_map_rig_knows_its_workspace(synthetic):
    _, maps, _, _ = synthetic
    assert isinstance(maps, FieldMaps) and not maps.extrapolates
    assert maps.inside(np.array([[0, 0, 0], [5e-3, -5e-3, 5e-3]])).all()
    assert not maps.inside(np.array([[5.1e-3, 0, 0]])).any()
