"""3-D CFD tables read as written (issue 33 item 2): a straight tube's Poiseuille profile
written in COMSOL's, ParaView's and OpenFOAM's exact forms comes back on a 3-D grid (a regular
export reshaped exactly, scattered points interpolated linearly); chains in that field drift
as in the built-in Poiseuille field, pulsed too, and split alike at a junction; a table
without z or w, flat, with NaN inside the lumen, or not covering the network is refused in
one line."""

from __future__ import annotations

import json

import numpy as np
import pytest

from swarmcli.core.engine.tubes import TubeTrial
from swarmcli.core.flow.cfd_grid3d import MODEL, TableField3D, grid_field, parse_table_3d
from swarmcli.core.kernels import tube_grid
from swarmcli.core.kernels.region import FIRST_OUTLET
from swarmcli.core.kernels.tube_tables import FlowGrid
from swarmcli.core.model.params import Params
from swarmcli.core.network.tubes import parse_tubes
from swarmcli.errors import FlowFieldError, ParameterError

R_MM, L_MM, PEAK_MM_S = 0.5, 5.0, 5.0  # the tube: radius, length along x; centre-line speed
BUOYANT = 4800.0  # kg/m^3: a fluid as dense as the chains (no sinking), as in test_tubes3d
# Interpolation errors allowed (shares of the peak): the table's own grid (0.05 mm lattice,
# or a Delaunay mesh of 20,000 scattered points) and the trial's grid (r / 6) under it; the
# nodes outside the lumen are zero, so the cells that straddle the wall read a little slow.
PEAK_ERROR = 0.02
MEAN_ERROR = 0.03
# Exit times of chains within 0.6 r of the axis: the lattice is read as it is (1%); scattered
# points are interpolated twice (their tetrahedra, then the grid's cells: each linear, so
# each low on the parabola by about (h / r)^2 / 4 of the peak), 3%.
DRIFT_RTOL = {"comsol": 0.01, "paraview": 0.03}


def tube_net():
    return parse_tubes(json.dumps({
        "format": "swarm-network", "version": 2, "name": "tube",
        "nodes": {"in": [0, 0, 0], "out": [L_MM, 0, 0]},
        "vessels": [{"from": "in", "to": "out", "radius": R_MM}],
        "inlet": "in", "outlets": ["out"]}))


def poiseuille(y, z):
    """u (mm/s) at (y, z) mm; NaN outside the lumen, as a tool writes there."""
    rho2 = (y * y + z * z) / (R_MM * R_MM)
    return np.where(rho2 <= 1.0, PEAK_MM_S * (1.0 - rho2), np.nan)


def comsol_text(h=0.05, x_to=L_MM, z_column=True, w_column=True, flat=False) -> str:
    """COMSOL's Export > Data of a Grid 3D data set, spreadsheet format, mm and mm/s: NaN
    outside the geometry, columns aligned with runs of spaces."""
    xs = np.arange(0.0, x_to + 1e-9, h)
    ys = np.arange(-R_MM - h, R_MM + h + 1e-9, h)
    zs = np.array([0.0]) if flat else ys
    z, y, x = (a.ravel() for a in np.meshgrid(zs, ys, xs, indexing="ij"))
    u = poiseuille(y, z)
    vw = np.where(np.isnan(u), np.nan, 0.0)
    names = ["x", "y", *(["z"] if z_column else []), "u (mm/s)", "v (mm/s)",
             *(["w (mm/s)"] if w_column else [])]
    cols = [x, y, *([z] if z_column else []), u, vw, *([vw] if w_column else [])]
    head = ["% Model:              tube.mph", "% Version:            COMSOL 6.2.0.290",
            "% Dimension:          3", f"% Nodes:              {len(x)}",
            "% Length unit:        mm", "% " + "".join(f"{n:<25}" for n in names).rstrip()]
    rows = ["".join(f"{v:<25.17g}" for v in row).rstrip() for row in zip(*cols, strict=True)]
    return "\n".join(head + rows) + "\n"


def scattered(n=20_000, seed=3):
    """n points uniformly in the tube (mm) and their velocities (mm/s)."""
    rng = np.random.default_rng(seed)
    pts = np.column_stack([rng.uniform(0, L_MM, 2 * n), rng.uniform(-R_MM, R_MM, (2 * n, 2))])
    pts = pts[np.hypot(pts[:, 1], pts[:, 2]) < R_MM][:n]
    return pts, poiseuille(pts[:, 1], pts[:, 2])


def paraview_csv(n=20_000) -> str:
    """ParaView's Save Data (CSV) of an OpenFOAM case's cell centres: SI, no units, the
    pressure and the validity mask beside U and Points."""
    pts, u = scattered(n)
    head = '"p","U:0","U:1","U:2","vtkValidPointMask","Points:0","Points:1","Points:2"'
    rows = [f"0,{a * 1e-3:.9g},0,0,1,{x * 1e-3:.9g},{y * 1e-3:.9g},{z * 1e-3:.9g}"
            for a, (x, y, z) in zip(u, pts, strict=True)]
    return "\n".join([head, *rows]) + "\n"


def openfoam_csv(n=20_000) -> str:
    """OpenFOAM's sample (setFormat csv) of a cloud: x,y,z,U_0,U_1,U_2 in metres and m/s."""
    pts, u = scattered(n, seed=5)
    rows = [f"{x * 1e-3:.9g},{y * 1e-3:.9g},{z * 1e-3:.9g},{a * 1e-3:.9g},0,0"
            for a, (x, y, z) in zip(u, pts, strict=True)]
    return "\n".join(["x,y,z,U_0,U_1,U_2", *rows]) + "\n"


def field_of(text, name, **units) -> TableField3D:
    return grid_field(tube_net(), parse_table_3d(text, name, **units), name, "0" * 64)


@pytest.fixture(scope="module")
def fields():
    return {"comsol": field_of(comsol_text(), "tube.txt"),
            "paraview": field_of(paraview_csv(), "tube.csv", length_unit="m",
                                 velocity_unit="m/s"),
            "openfoam": field_of(openfoam_csv(), "cloud_U.csv")}


def sample(grid: FlowGrid, pts_m: np.ndarray) -> np.ndarray:
    out = np.zeros_like(pts_m)
    tube_grid.grid_flow_points(pts_m, out, grid)
    return out


@pytest.mark.parametrize("dialect", ["comsol", "paraview", "openfoam"])
def test_profile_comes_back_within_the_interpolation_error(fields, dialect):
    """Across the tube at mid-length: the peak is the centre-line speed and the mean over
    the cross-section half of it (Poiseuille), within PEAK_ERROR and MEAN_ERROR; v and w
    stay zero; the inlet speed is the centre line's."""
    f = fields[dialect]
    peak = PEAK_MM_S * 1e-3
    assert f.model == MODEL and f.info["dialect"] == dialect
    rng = np.random.default_rng(0)
    s = np.sqrt(rng.uniform(0, 1, 4000)) * R_MM * 1e-3 * (1 - 1e-9)
    a = rng.uniform(0, 2 * np.pi, 4000)
    disc = np.column_stack([np.full(4000, 2.5e-3), s * np.cos(a), s * np.sin(a)])
    got = sample(f.grid, disc)
    assert abs(got[:, 0].mean() / (peak / 2) - 1) < MEAN_ERROR
    centre = sample(f.grid, np.array([[2.5e-3, 0.0, 0.0]]))[0, 0]
    assert abs(centre / peak - 1) < PEAK_ERROR
    assert abs(f.inlet_speed_m_per_s / peak - 1) < PEAK_ERROR
    assert np.abs(got[:, 1:]).max() < 1e-3 * peak
    assert f.max_speed_m_per_s <= peak * (1 + 1e-9)


def test_paraviews_units_can_be_written_into_its_header():
    """swarm steer has no unit options: a ParaView CSV with "(m)" and "(m/s)" in its header
    reads as one read with length_unit="m", velocity_unit="m/s"."""
    text = paraview_csv(3000)
    head, _, rows = text.partition("\n")
    named = head.replace(':0"', ':0 (m)"').replace(':1"', ':1 (m)"').replace(':2"', ':2 (m)"')
    named = named.replace('U:0 (m)', 'U:0 (m/s)').replace('U:1 (m)', 'U:1 (m/s)').replace(
        'U:2 (m)', 'U:2 (m/s)')
    a = field_of(f"{named}\n{rows}", "named.csv")
    b = field_of(text, "plain.csv", length_unit="m", velocity_unit="m/s")
    assert a.info["length_unit"] == "m" and a.info["velocity_unit"] == "m/s"
    np.testing.assert_array_equal(a.grid.velocity, b.grid.velocity)


def test_a_regular_export_is_its_own_grid_reshaped_exactly(fields):
    """COMSOL's lattice (0.05 mm) is the grid: each node inside the lumen holds the table's
    row exactly, every node outside it zero (the table's NaN there too)."""
    f = fields["comsol"]
    g = f.grid
    assert f.info["regular"] is True
    assert (g.nx, g.ny, g.nz) == (101, 23, 23)
    np.testing.assert_allclose([1 / g.inv_hx, 1 / g.inv_hy, 1 / g.inv_hz], 5e-5, rtol=1e-9)
    x = g.x0 + np.arange(g.nx) / g.inv_hx
    y = g.y0 + np.arange(g.ny) / g.inv_hy
    z = g.z0 + np.arange(g.nz) / g.inv_hz
    zz, yy, _ = np.meshgrid(z, y, x, indexing="ij")
    want = poiseuille(yy * 1e3, zz * 1e3) * 1e-3
    inside = np.isfinite(want)
    assert (g.velocity[..., 0][inside] == pytest.approx(want[inside], rel=1e-12, abs=1e-15))
    assert (g.velocity[~inside] == 0).all() and (g.velocity[..., 1:] == 0).all()
    assert f.info["points_outside_fluid"] > 0  # the NaN rows: outside the lumen, accepted
    assert fields["paraview"].info["regular"] is False


def test_trilinear_interpolation_is_exact_for_a_linear_field_and_the_py_func_agrees():
    """The kernel's lookup reproduces a field linear in x, y, z (trilinear is exact for it),
    clamps outside the box, and its Python source (the helper's py_func: a compiled
    helper has no wrapper to call from Python) gives the same numbers."""
    nx, ny, nz, h = 5, 4, 3, 1e-4
    x0, y0, z0 = -2e-4, 1e-4, 3e-4
    z, y, x = np.meshgrid(z0 + np.arange(nz) * h, y0 + np.arange(ny) * h,
                          x0 + np.arange(nx) * h, indexing="ij")
    vel = np.stack([x + 2 * y, 3 * z - y, x - z + 1e-3], axis=-1)
    grid = FlowGrid(x0, y0, z0, 1 / h, 1 / h, 1 / h, nx, ny, nz, vel)
    rng = np.random.default_rng(1)
    pts = np.column_stack([rng.uniform(x0, x0 + 4 * h, 50), rng.uniform(y0, y0 + 3 * h, 50),
                           rng.uniform(z0, z0 + 2 * h, 50)])
    want = np.column_stack([pts[:, 0] + 2 * pts[:, 1], 3 * pts[:, 2] - pts[:, 1],
                            pts[:, 0] - pts[:, 2] + 1e-3])
    np.testing.assert_allclose(sample(grid, pts), want, rtol=1e-12, atol=1e-18)
    py = np.array([tube_grid.grid_flow_at.py_func(*p, grid) for p in pts])
    np.testing.assert_allclose(py, sample(grid, pts), rtol=1e-13, atol=1e-20)
    far = sample(grid, np.array([[1.0, 1.0, 1.0]]))  # clamped: the far corner's value
    np.testing.assert_allclose(far[0], vel[-1, -1, -1], rtol=1e-12)


ALONG = np.array([0.5, 1.0, 1.5, 0.8, 1.2, 0.6]) * 1e-3  # m from the inlet
OFFSET = np.array([0.0, 0.2, -0.3, 0.45, -0.6, 0.35])  # across, shares of the radius


def transit(field=None, **params) -> np.ndarray:
    p = Params(particles=len(ALONG), flow_m_per_s=PEAK_MM_S * 1e-3, duration_s=8,
               fluid_density_kg_m3=BUOYANT, **params)
    start = np.column_stack([ALONG, OFFSET * R_MM * 1e-3 * 0.8, OFFSET * R_MM * 1e-3 * 0.6])
    trial = TubeTrial(p, tube_net(), positions=start, field=field)
    trial.run(lambda t: (0.0, 0.0, 0.0))
    assert (trial.status == FIRST_OUTLET).all()
    return trial.exit_time


@pytest.mark.parametrize("dialect", ["comsol", "paraview"])
def test_chains_drift_as_in_the_builtin_poiseuille_field(fields, dialect):
    """Chains carried by the table's field leave when those in the built-in field do (and at
    the analytic (L - s0) / u(r) time), within DRIFT_RTOL."""
    builtin = transit()
    table = transit(fields[dialect])
    rho2 = OFFSET ** 2
    analytic = (L_MM * 1e-3 - ALONG) / (PEAK_MM_S * 1e-3 * (1 - rho2))
    np.testing.assert_allclose(builtin, analytic, rtol=1e-3)
    np.testing.assert_allclose(table, builtin, rtol=DRIFT_RTOL[dialect])


def test_a_pulse_scales_the_tables_field_as_it_scales_the_tubes(fields):
    """A pulsatile inflow (A = 0.5, 1.2 Hz) changes the exit times alike in both fields."""
    pulse = {"pulse_amplitude": 0.5, "pulse_frequency_Hz": 1.2}
    builtin, table = transit(**pulse), transit(fields["comsol"], **pulse)
    assert np.abs(builtin / transit() - 1).max() > 0.05  # the pulse matters
    np.testing.assert_allclose(table, builtin, rtol=DRIFT_RTOL["comsol"])


def test_the_cuda_backend_with_a_table_is_refused_in_one_line(fields):
    with pytest.raises(ParameterError, match="backend cuda with a CFD table") as e:
        TubeTrial(Params(particles=4), tube_net(), field=fields["comsol"], backend="cuda")
    assert "\n" not in str(e.value)


@pytest.mark.parametrize(("text", "units", "match"), [
    (comsol_text(z_column=False, w_column=False), {}, "no column z in the header"),
    (comsol_text(w_column=False), {}, "no column w in the header"),
    (comsol_text(flat=True), {}, "lie in one plane"),
    ('"U:0","U:1","U:2","Points:0","Points:1","Points:2"\n'
     + "".join(f"1,0,0,{x},0,0\n" for x in range(10)), {"length_unit": "mm",
                                                       "velocity_unit": "mm/s"},
     "on one line"),
    (comsol_text(x_to=2.5), {}, "do not cover the lumen"),
    (comsol_text().replace("% Length unit:        mm", "% Length unit:        m"), {},
     "lie outside network"),
    (paraview_csv(2000), {},
     r'length unit is not given; name it in the header, e\.g\. "Points:0 \(m\)"'),
])
def test_bad_tables_are_refused_in_one_line(text, units, match):
    with pytest.raises(FlowFieldError, match=match) as e:
        field_of(text, "bad.txt", **units)
    assert "\n" not in str(e.value)


def nan_on_axis(text: str) -> tuple[str, int]:
    """The table with NaN for u on the axis at x = 2.5 mm, and that row's line number."""
    lines = text.splitlines()
    k = next(i for i, line in enumerate(lines) if not line.startswith("%")
             and np.allclose([float(c) for c in line.split()[:3]], [2.5, 0, 0], atol=1e-9))
    cells = lines[k].split()
    cells[3] = "NaN"
    lines[k] = "  ".join(cells)
    return "\n".join(lines) + "\n", k + 1


def test_nan_inside_the_lumen_is_refused_naming_its_line_and_place():
    """A hole in the field (NaN on the axis, at x = 2.5 mm) is not the outside of the fluid."""
    text, line = nan_on_axis(comsol_text())
    with pytest.raises(FlowFieldError, match=rf"line {line}: NaN velocity at \(2\.5, ") as e:
        field_of(text, "nan.txt")
    assert "inside the lumen" in str(e.value) and "\n" not in str(e.value)


def y_net():
    return parse_tubes(json.dumps({
        "format": "swarm-network", "version": 2, "name": "y3",
        "nodes": {"in": [0, 0, 0], "b": [3, 0, 0], "up": [6, 1.5, 1], "down": [6, -1.5, -1]},
        "vessels": [{"from": "in", "to": "b", "radius": 0.5},
                    {"from": "b", "to": "up", "radius": 0.4},
                    {"from": "b", "to": "down", "radius": 0.4}],
        "inlet": "in", "outlets": ["up", "down"]}))


def test_at_a_junction_the_table_keeps_chains_in_the_lumen_and_splits_them_alike():
    """A Y in space, its Poiseuille tubes exported as a 0.06 mm lattice (NaN outside, OpenFOAM's
    columns): through the junction (minor_step's general path) no chain ever ends a step
    outside the lumen, every chain is counted once, and the outlets' shares and mean exit
    times are those of the built-in field (within 5 points and 3%)."""
    from swarmcli.core.flow.tube_field import tube_field
    from swarmcli.core.grid.tubes import capsules, discs, in_network

    net = y_net()
    builtin = tube_field(net, PEAK_MM_S * 1e-3, 1e-3, 998.0)
    lo, hi = net.bounds_m()[:, 0], net.bounds_m()[:, 1]
    h = 6e-5
    axes = [np.arange(lo[k], hi[k] + h, h) for k in range(3)]
    z, y, x = (a.ravel() for a in np.meshgrid(axes[2], axes[1], axes[0], indexing="ij"))
    pts = np.column_stack([x, y, z])
    caps, ends = capsules(net), discs(net)
    vel = builtin.velocity_at(pts)
    vel[~in_network(pts, caps, ends)] = np.nan
    rows = "\n".join(",".join(f"{v:.10g}" for v in r) for r in np.column_stack([pts, vel]))
    field = grid_field(net, parse_table_3d(f"x,y,z,U_0,U_1,U_2\n{rows}\n", "y_U.csv"),
                       "y_U.csv")
    assert field.info["regular"] is True
    outcomes = []
    for f in (None, field):
        p = Params(particles=300, duration_s=6, flow_m_per_s=PEAK_MM_S * 1e-3,
                   fluid_density_kg_m3=BUOYANT, seed=2)
        trial = TubeTrial(p, net, field=f)
        while not trial.finished:
            trial.major_step((0.0, 0.05, 0.0))
            live = trial.status == 0
            assert in_network(trial.positions[live], caps, ends).all()
        out = trial.outcome()
        assert sum(out.outlets.values()) + out.inlet + out.in_network == 300
        outcomes.append(out)
    a, b = outcomes
    assert a.outlets["up"] > 0 and a.outlets["down"] > 0
    for k in ("up", "down"):
        assert abs(a.outlets[k] - b.outlets[k]) <= 15
        assert b.exit_time_s[k]["mean"] == pytest.approx(a.exit_time_s[k]["mean"], rel=0.03)
