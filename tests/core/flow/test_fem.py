"""FEM flow: Poiseuille in a straight channel, conservation, symmetric split, low-Re limit."""

from __future__ import annotations

import numpy as np
import pytest

from swarmcli.core.flow import fem
from swarmcli.core.flow.field import FlowSpec, build_flow, cap_fluxes
from swarmcli.core.network.vessels import load_network
from swarmcli.errors import FlowFieldError, ParameterError

MODELS = ("stokes", "navier-stokes")


@pytest.mark.parametrize("model", MODELS)
def test_straight_channel_is_poiseuille_in_its_middle_third(rasters, fems, model):
    """u(y) = v_f (1 - (2y/w)^2), v = 0 at every grid node in the middle third, within 1% of
    v_f, at 0.06 m/s (Re 60): what the kernels read, sampled from the P2 solution."""
    raster, flow = rasters("straight"), fems("straight", model, 0.06)
    g = raster.grid
    iy, ix = np.nonzero(raster.inside)
    x, y = g.x0 + ix * g.spacing, g.y0 + iy * g.spacing
    mid = (x > 10e-3 / 3) & (x < 20e-3 / 3)
    assert mid.sum() > 5000
    exact = 0.06 * (1 - (2 * y[mid] / 1e-3) ** 2)
    u, v = flow.velocity[iy[mid], ix[mid]].T
    assert np.abs(u - exact).max() < 0.01 * 0.06
    assert np.abs(v).max() < 0.01 * 0.06
    assert flow.info["reynolds"] == pytest.approx(998 * 0.06 * 1e-3 / 1e-3)


@pytest.mark.parametrize("model", MODELS)
@pytest.mark.parametrize("network", ["tree5", "straight", "y"])
def test_mass_is_conserved(rasters, fems, network, model):
    """Inlet flux = sum of the outlet fluxes within 0.5%: of the FEM solution and of the grid
    field the particles move in; the inlet carries the parabola's flux, 2/3 v_f w."""
    flow = fems(network, model, 0.02)
    info = flow.info
    inflow = 2 / 3 * 0.02 * 1e-3
    assert info["fem_inlet_flux_m2_per_s"] == pytest.approx(inflow, rel=1e-6)
    fem_out = sum(info["fem_outlet_flux_m2_per_s"].values())
    assert abs(info["fem_inlet_flux_m2_per_s"] - fem_out) < 5e-3 * inflow
    grid = cap_fluxes(flow, rasters(network))
    assert -grid[0] == pytest.approx(inflow, rel=5e-3)
    assert abs(-grid[0] - sum(grid[1:])) < 5e-3 * -grid[0]
    assert info["unlocated_nodes"] == 0


@pytest.mark.parametrize("model", MODELS)
def test_symmetric_y_splits_evenly(fems, model):
    shares = fems("y", model, 0.06).info["outlet_share_percent"]
    assert set(shares) == {"up", "down"}
    for share in shares.values():
        assert share == pytest.approx(50.0, abs=0.5)


@pytest.mark.slow
def test_navier_stokes_at_low_speed_is_stokes_scaled(rasters, fems):
    """At Re 0.01 the convective term is negligible: the field equals the Stokes field times
    the speed ratio within 0.5%; at Re 60 it is not (inertia moves flux between outlets)."""
    slow = build_flow(rasters("tree5"), FlowSpec("navier-stokes", 1e-5))
    stokes = fems("tree5", "stokes", 0.02)
    scaled = stokes.velocity * (1e-5 / 0.02)
    assert np.abs(slow.velocity - scaled).max() < 5e-3 * 1e-5
    fast_ns, fast_stokes = fems("tree5", "navier-stokes", 0.06), build_flow(
        rasters("tree5"), FlowSpec("stokes", 0.06))
    moved = max(abs(fast_ns.info["outlet_share_percent"][k]
                    - fast_stokes.info["outlet_share_percent"][k]) for k in ("o3", "o4"))
    assert moved > 0.5


def test_graded_mesh_puts_ten_elements_across_narrow_vessels(tmp_path):
    """A 0.3 mm vessel after a 1 mm one: no triangle larger than an equilateral one of edge
    0.03 mm in the narrow vessel, of 0.1 mm in the wide one."""
    from swarmcli.core.network.vessels import parse_network

    text = ('{"format": "swarm-network", "version": 1, "nodes": {"in": [0, 0], "b": [5, 0], '
            '"out": [10, 0]}, "vessels": [{"from": "in", "to": "b", "width": 1}, {"from": "b", '
            '"to": "out", "width": 0.3}], "inlet": "in", "outlets": ["out"]}')
    pts, tris = fem.mesh_network(parse_network(text), 1e-4)
    a, b, c = (pts[tris[:, k]] for k in range(3))
    e, f = b - a, c - a
    area = np.abs(e[:, 0] * f[:, 1] - e[:, 1] * f[:, 0]) / 2  # mm^2
    centres = (a + b + c)[:, 0] / 3
    wide, narrow = centres < 4.5, centres > 5.5
    assert area[narrow].max() <= np.sqrt(3) / 4 * 0.03**2 * (1 + 1e-9)
    assert area[wide].max() <= np.sqrt(3) / 4 * 0.1**2 * (1 + 1e-9)
    assert area[wide].mean() > 4 * area[narrow].mean()


def test_a_solve_that_does_not_converge_says_so(monkeypatch):
    monkeypatch.setattr(fem, "NEWTON_MAX_STEPS", 1)
    with pytest.raises(FlowFieldError, match=r"did not converge at Re = 59.9 .*lower --flow"):
        fem.solve_flow(load_network("y"), 0.06, "navier-stokes", 2e-4, 1e-3, 998.0)


def test_bad_solver_settings_are_refused():
    with pytest.raises(ParameterError, match="about .* triangles"):
        fem.mesh_network(load_network("tree5"), 1e-7)
    with pytest.raises(FlowFieldError, match="allowed: navier-stokes, stokes, poiseuille"):
        FlowSpec("fem", 0.01)


def _agree(a, b) -> tuple[float, float]:
    """The largest velocity difference over the largest speed; the largest difference of the
    outlet shares (percentage points)."""
    du = float(np.abs(a.velocity - b.velocity).max()) / b.max_speed_m_per_s
    shares = a.info["outlet_share_percent"]
    return du, max(abs(v - b.info["outlet_share_percent"][k]) for k, v in shares.items())


# What "the same field" means for a continued solve: Newton stops when its update is below
# fem.NEWTON_TOL (1e-10) of the solution, and converges quadratically, so both solves end at the
# discrete solution to about 1e-13 of the largest speed (measured: 1e-15); allowed here: 1e-9
CONTINUED_TOL = 1e-9


@pytest.mark.slow
def test_continuation_gives_the_field_from_stokes_in_fewer_steps(rasters):
    """tree5 (0.2 mm mesh) at 0.055 m/s, started from the solve at 0.05 m/s (its dofs kept in
    memory, or its grid field as the cache holds it) or from the line through the solves at
    0.045 and 0.05 m/s, is the field solved from Stokes, to the solver's tolerance, in no more
    Newton steps and without the Stokes solve."""
    from swarmcli.core.flow import field as flow_module

    raster = rasters("tree5")
    spec = FlowSpec("navier-stokes", 0.055, 2e-4)
    plain = build_flow(raster, spec, continuation=False)
    assert plain.info["newton_start"] == "stokes"
    flow_module.forget_solutions()
    before = build_flow(raster, FlowSpec("navier-stokes", 0.05, 2e-4))
    said: dict[str, list[str]] = {"memory": [], "cache": []}
    memory = build_flow(raster, spec, said["memory"].append)
    flow_module.forget_solutions()
    cache = build_flow(raster, spec, said["cache"].append, nearby=[before])
    flow_module.forget_solutions()
    for v in (0.045, 0.05):
        build_flow(raster, FlowSpec("navier-stokes", v, 2e-4))
    said["secant"] = []
    secant = build_flow(raster, spec, said["secant"].append)
    assert secant.info["newton_steps"] <= memory.info["newton_steps"]
    for name, flow, start in [("memory", memory, "0.05 m/s (in memory)"),
                              ("cache", cache, "0.05 m/s (from the cache)"),
                              ("secant", secant, "0.05 m/s (in memory), extrapolated from "
                               "0.045 m/s (in memory)")]:
        assert flow.info["newton_start"] == start, name
        assert any(line.startswith(f"starting Newton from the solution at {start}")
                   for line in said[name])
        assert "solving Stokes" not in said[name]
        assert flow.info["newton_steps"] <= plain.info["newton_steps"]
        du, dshare = _agree(flow, plain)
        assert du < CONTINUED_TOL and dshare < 1e-7, (name, du, dshare)
        assert flow.info["key"] == plain.info["key"]  # the same field: the same cache key
    flow_module.forget_solutions()


def test_a_start_farther_than_stokes_or_of_another_mesh_is_not_used(rasters):
    from swarmcli.core.flow import field as flow_module

    raster = rasters("y")
    flow_module.forget_solutions()
    build_flow(raster, FlowSpec("navier-stokes", 0.04, 2e-4))
    build_flow(raster, FlowSpec("navier-stokes", 0.02, 2.5e-4))
    assert build_flow(raster, FlowSpec("navier-stokes", 0.015, 2e-4)).info[
        "newton_start"] == "stokes"  # 0.04 is farther than Stokes; 0.02 is another mesh
    assert build_flow(raster, FlowSpec("navier-stokes", 0.035, 2e-4)).info[
        "newton_start"] == "0.04 m/s (in memory)"
    flow_module.forget_solutions()


@pytest.mark.filterwarnings("ignore:Matrix is exactly singular")
def test_a_start_newton_fails_from_falls_back_to_stokes():
    """A guess Newton cannot converge from (here NaN) costs its steps, then the solve is the
    plain one, exactly."""
    net = load_network("y")
    plain = fem.solve_flow(net, 0.04, "navier-stokes", 2e-4, 1e-3, 998.0)
    said: list[str] = []
    bad = fem.Guess("nowhere", 10.0, velocity=lambda pts: np.full((len(pts), 2), np.nan))
    again = fem.solve_flow(net, 0.04, "navier-stokes", 2e-4, 1e-3, 998.0, said.append, bad)
    assert "Newton did not converge from that solution: solving from Stokes" in said
    assert again.started_from == "stokes" and again.newton_steps == plain.newton_steps
    np.testing.assert_array_equal(again.dofs, plain.dofs)


def test_a_curved_tapering_drawn_vessel_meshes(tmp_path):
    """A drawn vessel is a chain of short vessels whose widths step down (ramps fill the
    ledges) meshes; the union of strips that meet at an angle can have vertex pairs 1e-16 mm
    apart, on which the mesher crashed: they are one vertex to it now, and polygons without
    such pairs keep every vertex."""
    import json
    import math

    from shapely.geometry.polygon import orient

    nodes, vessels, prev = {"in": [0, 0], "j": [6, 0]}, [{"from": "in", "to": "j",
                                                          "width": 1.0}], "j"
    for k in range(1, 9):  # a quarter ellipse (8 by 5 mm), 1.0 mm wide down to 0.7 mm
        a = math.pi / 2 * k / 8
        nodes[f"u{k}"] = [round(6 + 8 * math.sin(a), 4), round(5 - 5 * math.cos(a), 4)]
        vessels.append({"from": prev, "to": f"u{k}", "width": round(1.0 - 0.3 * k / 8, 3)})
        prev = f"u{k}"
    nodes["out"] = [18, 5]
    vessels.append({"from": prev, "to": "out", "width": 0.7})
    prev = "out"
    path = tmp_path / "curved.json"
    path.write_text(json.dumps({"format": "swarm-network", "version": 1, "nodes": nodes,
                                "vessels": vessels, "inlet": "in", "outlets": [prev]}))
    net = load_network(str(path))
    assert net.width_steps == 16  # each step down in width gets a ramp on either wall
    vertices, triangles = fem.mesh_network(net, 1e-4)
    assert len(triangles) > 1000 and np.isfinite(vertices).all()
    # a ring with a vertex 1e-16 mm after the one before (as unions of strips that meet at an
    # angle give) loses that vertex, and only that one
    ring = np.array([[0.0, 0.0], [1.0, 0.0], [1.0, 1e-16], [1.0, 1.0], [0.0, 1.0], [0.0, 1e-17]])
    assert np.array_equal(fem._distinct_vertices(ring), ring[[0, 1, 3, 4]])
    for name in ("tree5", "y", "straight"):  # nothing to merge: meshed as before
        ring = np.asarray(orient(load_network(name).polygon, 1.0).exterior.coords)[:-1]
        assert np.array_equal(fem._distinct_vertices(ring * 1e3), ring * 1e3)


def test_a_hole_of_no_area_left_by_the_union_is_no_wall_and_the_network_meshes():
    """An imported network (swarm network from-image of docs/chip.jpg) whose vessels meet so
    that the union of their pieces left a hole of about 1e-30 mm^2 at a junction, on which
    the mesher returned no triangles: such holes are rounding, not walls, and are dropped."""
    from pathlib import Path

    path = Path(__file__).parents[2] / "data" / "networks" / "chip-imported.json"
    net = load_network(str(path))
    assert len(net.polygon.interiors) == 0
    vertices, triangles = fem.mesh_network(net, 2e-4)
    assert len(triangles) > 1000
    e1 = vertices[triangles[:, 1]] - vertices[triangles[:, 0]]
    e2 = vertices[triangles[:, 2]] - vertices[triangles[:, 0]]
    area = 0.5 * np.abs(e1[:, 0] * e2[:, 1] - e1[:, 1] * e2[:, 0]).sum()
    assert area == pytest.approx(net.polygon.area * 1e6, rel=1e-9)  # mm^2: all of it meshed


def test_the_newton_steps_matrices_are_scikit_fem_forms():
    """fem_forms' convection form and condensed Jacobian, at a random velocity, are the ones
    scikit-fem's BilinearForm, bmat and condense give, to rounding."""
    from scipy.sparse import bmat
    from skfem import BilinearForm, condense
    from skfem.helpers import dot, grad

    from swarmcli.core.flow.fem_forms import CondensedJacobian, Convection

    fem.forget_setup()
    st = fem._setup(load_network("y"), 2e-4, lambda _: None)
    n_u = st.n_u

    def mul(A, x):  # sum_j A_ij x_j over the leading axes
        return np.einsum("ij...,j...->i...", A, x)

    @BilinearForm
    def linearised(du, v, w):  # (w . grad) du . v + (du . grad) w . v
        return dot(mul(grad(du), w["w"]) + mul(w["w"].grad, du), v)

    w = np.random.default_rng(3).standard_normal(n_u)
    ref = linearised.assemble(st.basis_u, w=st.basis_u.interpolate(w))
    conv = Convection(st.basis_u)
    mine = conv.matrix(w)
    scale = abs(ref).max()
    assert abs(ref - mine).max() < 1e-14 * scale
    stokes = st.stokes
    jac = bmat([[stokes[:n_u, :n_u] + 30.0 * ref, stokes[:n_u, n_u:]],
                [stokes[n_u:, :n_u], None]], "csr")
    A, _, _, inner = condense(jac, np.zeros(jac.shape[0]), x=np.zeros(jac.shape[0]),
                              D=st.fixed)
    J = CondensedJacobian(conv, stokes, n_u, st.fixed)
    np.testing.assert_array_equal(J.inner, inner)
    mine_jac = J.matrix(conv.data(w), 30.0)
    assert mine_jac.format == "csc" and mine_jac.has_sorted_indices
    assert abs(A.tocsc() - mine_jac).max() < 1e-14 * abs(A).max()
    fem.forget_setup()


def test_a_solve_after_another_on_the_mesh_reuses_its_setup_and_is_a_fresh_solve():
    """Where the thread keeps its setups (a sweep's flow worker), the second solve on a mesh
    starts from the first's matrices (said in its progress lines) and gives, exactly, what a
    process that never solved before gives; elsewhere nothing is kept."""
    net = load_network("y")
    said: list[str] = []
    fem.keep_setups(False)  # by default a process keeps nothing (swarm steer solves once)
    fem.solve_flow(net, 0.02, "navier-stokes", 2e-4, 1e-3, 998.0)
    fem.solve_flow(net, 0.03, "navier-stokes", 2e-4, 1e-3, 998.0, said.append)
    assert not any("as for the solve before" in line for line in said)
    fem.keep_setups()  # a sweep's flow worker
    try:
        fem.solve_flow(net, 0.02, "navier-stokes", 2e-4, 1e-3, 998.0)
        said.clear()
        second = fem.solve_flow(net, 0.03, "navier-stokes", 2e-4, 1e-3, 998.0, said.append)
        assert any(line.endswith("unknowns (as for the solve before)") for line in said)
        fem.forget_setup()
        said.clear()
        fresh = fem.solve_flow(net, 0.03, "navier-stokes", 2e-4, 1e-3, 998.0, said.append)
        assert not any("as for the solve before" in line for line in said)
        np.testing.assert_array_equal(second.dofs, fresh.dofs)
        other = fem.solve_flow(load_network("straight"), 0.03, "stokes", 2e-4, 1e-3, 998.0)
        assert other.mesh_digest != fresh.mesh_digest  # another mesh: a setup of its own
        # its dofs are its own, not the kept setup's boundary values (which the next solve on
        # that mesh writes into)
        assert not np.shares_memory(other.dofs, fem._LAST_SETUP.setup.x_fixed)
    finally:
        fem.keep_setups(False)
