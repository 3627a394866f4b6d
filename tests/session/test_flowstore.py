"""Flow fields on disk: field files, the solve cache, CSV import and export."""

from __future__ import annotations

import json

import numpy as np
import pytest

from swarmcli.core.flow import field as flow_module
from swarmcli.core.flow.field import FlowSpec
from swarmcli.core.grid.raster import rasterise
from swarmcli.core.network.vessels import load_network, parse_network
from swarmcli.errors import FlowFieldError
from swarmcli.session import flowstore
from tests.conftest import DATA, raster_of


@pytest.fixture
def solves(monkeypatch, tmp_path):
    """Count FEM solves; each test gets an empty cache of its own."""
    monkeypatch.setenv("SWARM_CACHE_DIR", str(tmp_path / "cache"))
    calls = []
    real = flow_module.solve_flow

    def counting(*args, **kwargs):
        calls.append(args)
        return real(*args, **kwargs)

    monkeypatch.setattr(flow_module, "solve_flow", counting)
    return calls


def test_a_cached_solve_is_not_solved_again_and_every_key_change_is(solves):
    raster = raster_of("straight")
    base = FlowSpec("navier-stokes", 0.01, 2e-4)
    first = flowstore.cached_flow(raster, base)
    again = flowstore.cached_flow(raster, base)
    assert len(solves) == 1 and not first.info["cached"] and again.info["cached"]
    np.testing.assert_array_equal(first.velocity, again.velocity)
    assert again.info["key"] == first.info["key"]
    changes = [FlowSpec("stokes", 0.01, 2e-4), FlowSpec("navier-stokes", 0.011, 2e-4),
               FlowSpec("navier-stokes", 0.01, 1.5e-4),
               FlowSpec("navier-stokes", 0.01, 2e-4, viscosity_Pa_s=2e-3),
               FlowSpec("navier-stokes", 0.01, 2e-4, density_kg_m3=1050.0)]
    for n, spec in enumerate(changes, start=2):
        assert not flowstore.cached_flow(raster, spec).info["cached"]
        assert len(solves) == n
    # the grid and the network file's content are part of the key too
    flowstore.cached_flow(rasterise(load_network("straight"), 25e-6), base)
    net = load_network("straight")
    edited = parse_network(net.text.replace('"version": 1', '"version": 1 '), "edited.json")
    flowstore.cached_flow(rasterise(edited, 20e-6), base)
    assert len(solves) == len(changes) + 3
    flowstore.cached_flow(raster, base, use_cache=False)  # --no-cache solves
    assert len(solves) == len(changes) + 4
    files, size = flowstore.clear_cache()
    assert files == len(changes) + 3 and size > 0
    assert not flowstore.cached_flow(raster, base).info["cached"]


def test_a_damaged_cache_file_is_solved_again(solves):
    raster = raster_of("straight")
    spec = FlowSpec("stokes", 0.01, 2e-4)
    flowstore.cached_flow(raster, spec)
    path = flowstore.cache_dir() / "flow" / f"{spec.key(raster)}.npz"
    path.write_bytes(path.read_bytes()[:100])
    warnings = []
    assert not flowstore.cached_flow(raster, spec, warn=warnings.append).info["cached"]
    assert len(solves) == 2 and "damaged cache file" in warnings[0]


def test_field_file_round_trip_and_bad_files(tmp_path, fems):
    raster, flow = raster_of("y"), fems("y", "stokes", 0.02)
    path = tmp_path / "y.npz"
    flowstore.save_field(path, flow, raster.network)
    back = flowstore.load_field(path, raster)
    np.testing.assert_array_equal(back.velocity, flow.velocity)
    assert back.model == "stokes" and back.inlet_speed_m_per_s == 0.02
    assert back.info["key"] == flow.info["key"]
    assert flowstore.field_network(path).text == raster.network.text
    with pytest.raises(FlowFieldError, match="was made for network 'y'"):
        flowstore.load_field(path, raster_of("straight"))
    with pytest.raises(FlowFieldError, match="grid of 20 um; this trial uses 25 um"):
        flowstore.load_field(path, rasterise(raster.network, 25e-6))
    junk = tmp_path / "junk.npz"
    junk.write_text("not a zip")
    with pytest.raises(FlowFieldError, match="junk.npz is not a swarm flow-field file \\(an NPZ"):
        flowstore.load_field(junk, raster)
    cut = tmp_path / "cut.npz"
    cut.write_bytes(path.read_bytes()[:2000])
    with pytest.raises(FlowFieldError, match="cut.npz is not a readable swarm flow-field"):
        flowstore.load_field(cut, raster)
    other = tmp_path / "other.npz"
    np.savez(other, a=np.zeros(3))
    with pytest.raises(FlowFieldError, match="is not a swarm flow-field file"):
        flowstore.load_field(other, raster)
    with np.load(path) as z:
        arrays = dict(z)
    arrays["version"] = np.array(7)
    future = tmp_path / "future.npz"
    np.savez(future, **arrays)
    with pytest.raises(FlowFieldError, match="format version 7; this swarm reads version 1"):
        flowstore.load_field(future, raster)
    with pytest.raises(FlowFieldError, match="does not exist"):
        flowstore.load_field(tmp_path / "missing.npz", raster)


@pytest.mark.slow
def test_exported_table_reimports_to_the_same_field(tmp_path, fems):
    """Every inside node exported: the import reproduces the field at every node; every 4th
    node in x and y (about 7000 points, like the paper's table): within interpolation error."""
    raster, flow = raster_of("tree5"), fems("tree5", "navier-stokes", 0.02)
    full = tmp_path / "full.csv"
    assert flowstore.write_table(full, flow, raster) == raster.inside.sum()
    back = flowstore.read_table(full, raster)
    assert np.abs(back.velocity - flow.velocity).max() < 1e-9
    assert back.model == "imported"
    assert back.inlet_speed_m_per_s == pytest.approx(0.02, rel=2e-3)
    coarse = tmp_path / "coarse.csv"
    rows = flowstore.write_table(coarse, flow, raster, stride=4)
    assert 6000 < rows < 8000
    approx = flowstore.read_table(coarse, raster)
    err = np.abs(approx.velocity - flow.velocity)[raster.inside]
    # largest near the crotch tips, where the flow turns within one table spacing
    assert err.max() < 0.05 * 0.02 and np.percentile(err, 99) < 0.01 * 0.02
    shares = approx.info["outlet_share_percent"]
    for name, share in flow.info["outlet_share_percent"].items():
        assert shares[name] == pytest.approx(share, abs=0.5)


def _table(tmp_path, text: str, name: str = "t.csv"):
    path = tmp_path / name
    path.write_text(text)
    return path


def test_comsol_style_tables_with_units_in_the_header(tmp_path, fems):
    """A COMSOL export: % comments, a length-unit line, whitespace columns, mm and mm/s."""
    raster, flow = raster_of("straight"), fems("straight", "stokes", 0.01)
    iy, ix = np.nonzero(raster.inside)
    g = raster.grid
    lines = ["% Model: channel.mph", "% Length unit: mm",
             "% x                y                u (mm/s)          v (mm/s)"]
    for j, i in zip(iy[::3], ix[::3], strict=True):
        u, v = flow.velocity[j, i] * 1e3
        lines.append(f"{(g.x0 + i * g.spacing) * 1e3:.6f}  {(g.y0 + j * g.spacing) * 1e3:.6f}"
                     f"  {u:.9g}  {v:.9g}")
    path = _table(tmp_path, "\n".join(lines) + "\n", "comsol.txt")
    back = flowstore.read_table(path, raster)
    assert back.info["length_unit"] == "mm" and back.info["velocity_unit"] == "mm/s"
    assert np.abs(back.velocity - flow.velocity)[raster.inside].max() < 0.02 * 0.01


@pytest.mark.parametrize("text, units, expected", [
    ("x (m),y (m),u (m/s)\n0,0,1\n", {}, "no column 'v' in the header"),
    ("a,b,c,d\n1,2,3,4\n", {}, "no header line naming the columns x, y, u, v"),
    # NaN marks points outside the fluid (dropped, counted); infinity is no velocity
    ("x (m),y (m),u (m/s),v (m/s)\n0.001,0,nan,0\n", {}, "all 1 points lie outside the fluid "
     "(NaN); allowed: a table with points inside the vessels"),
    ("x (m),y (m),u (m/s),v (m/s)\n0.001,0,0.01,0\n0.002,0,inf,0\n", {}, "1 rows hold "
     "infinite values, the first at line 3 (u)"),
    ("x (m),y (m),u (m/s),v (m/s)\n0.001,0,fast,0\n", {}, "line 2: u = 'fast' is not a number"),
    ("x,y,u,v\n0.001,0,0.01,0\n", {}, "the length unit is not given"),
    ("x (m),y (m),u (m/s),v (m/s)\n0.001,0,0.01,0\n", {"length_unit": "mm"},
     "the header gives the length in m but the option says mm"),
    ("x (ft),y (ft),u (m/s),v (m/s)\n0.001,0,0.01,0\n", {}, "length unit 'ft' is not known"),
])
def test_bad_tables_are_refused(tmp_path, text, units, expected):
    with pytest.raises(FlowFieldError, match=expected.replace("(", r"\(").replace(")", r"\)")):
        flowstore.read_table(_table(tmp_path, text), raster_of("straight"), **units)


def _grid_table(raster, flow, scale_xy=1.0, scale_uv=1.0, stride=2, keep=None):
    g = raster.grid
    iy, ix = np.nonzero(raster.inside)
    iy, ix = iy[::stride], ix[::stride]
    if keep is not None:
        mask = keep(g.x0 + ix * g.spacing, g.y0 + iy * g.spacing)
        iy, ix = iy[mask], ix[mask]
    rows = ["x (m),y (m),u (m/s),v (m/s)"]
    for j, i in zip(iy, ix, strict=True):
        u, v = flow.velocity[j, i] * scale_uv
        rows.append(f"{(g.x0 + i * g.spacing) * scale_xy:.9g},"
                    f"{(g.y0 + j * g.spacing) * scale_xy:.9g},{u:.9g},{v:.9g}")
    return "\n".join(rows) + "\n"


def test_tables_that_do_not_fit_the_network_are_refused(tmp_path, fems):
    raster, flow = raster_of("straight"), fems("straight", "stokes", 0.01)
    cases = [
        # lengths written in mm but labelled m: the points sit 1000 times too far out
        (_grid_table(raster, flow, scale_xy=1e3), "lie outside network 'straight'; allowed: "
         "at most 50% (wrong length unit or wrong network?)"),
        # velocities in mm/s labelled m/s: 10 m/s
        (_grid_table(raster, flow, scale_uv=1e3), "speeds up to 10 m/s; allowed: at most 0.2 "
         "m/s (are the velocities in mm/s?"),
        # only the first half of the channel
        (_grid_table(raster, flow, keep=lambda x, y: x < 5e-3), "do not cover its vessels: the "
         "nearest point to (9.98, -0.5) mm is 5.02 mm away"),
        # far too few points
        ("x (m),y (m),u (m/s),v (m/s)\n0.001,0,0.01,0\n0.009,0,0.01,0\n", "2 points inside "
         "network 'straight' do not cover its vessels"),
    ]
    for text, expected in cases:
        with pytest.raises(FlowFieldError, match=expected.replace("(", r"\(").replace(
                ")", r"\)").replace("?", r"\?")):
            flowstore.read_table(_table(tmp_path, text), raster)


def test_field_info_is_json(fems):
    info = fems("y", "navier-stokes", 0.06).info
    assert json.loads(json.dumps(info, allow_nan=False)) == info
    assert {"key", "reynolds", "triangles", "grid_points", "solve_s"} <= info.keys()


# -- CFD exports (tests/data/cfd/, made by make_cfd_tables.py) --------------------------------

CFD = DATA / "cfd"
U_TABLES = 0.005  # m/s: the centre-line speed of the tables' Poiseuille flow


@pytest.mark.parametrize("name, options, factor", [
    ("comsol-chip.txt", {}, 1.0),
    ("comsol-transient.csv", {"solution": "t=0.5"}, 0.5),
    ("comsol-duct-3d.txt", {"plane": 0.5}, 1.0),
    ("comsol-duct-3d.txt", {"plane": 0.25}, 0.75),
    ("paraview-slice.csv", {"length_unit": "m", "velocity_unit": "m/s"}, 1.0),
    ("openfoam-cloud_U.csv", {}, 1.0),
    ("openfoam-zNormal_U.raw", {}, 1.0),
    ("fluent-nodes.csv", {}, 1.0),
    ("fluent-nodes.txt", {}, 1.0),
])
def test_cfd_exports_import_to_the_known_field(name, options, factor):
    """At the table's points (nodes of the grid) the field is the Poiseuille flow of the table;
    the flux is that of its profile (linear between the table's rows, zero at the walls) and
    leaves through the outlet as it came in."""
    raster = raster_of("straight")
    g = raster.grid
    field = flowstore.read_table(CFD / name, raster, **options)
    info = field.info
    assert info["source"] == str(CFD / name) and info["points_used"] > 100
    assert info["points_outside"] == 0
    points = _table_points(name, options)
    ix = np.rint((points[:, 0] - g.x0) / g.spacing).astype(int)
    iy = np.rint((points[:, 1] - g.y0) / g.spacing).astype(int)
    assert np.abs(g.x0 + ix * g.spacing - points[:, 0]).max() < 1e-12  # on grid nodes
    expected = factor * U_TABLES * (1 - (2 * points[:, 1] / 1e-3) ** 2)
    # not on the walls (zero there) nor on the caps (the field continues through them)
    inside = (np.abs(points[:, 1]) < 0.5e-3 - 1e-9) & (np.abs(points[:, 0] - 5e-3) < 5e-3 - 1e-9)
    assert inside.sum() >= 69  # 23 x 3 at least
    np.testing.assert_allclose(field.velocity[iy, ix, 0][inside], expected[inside], rtol=1e-9)
    np.testing.assert_allclose(field.velocity[iy, ix, 1], 0, atol=1e-15)
    rows = np.unique(np.round(points[:, 1], 9))
    profile_y = np.unique(np.concatenate([[-0.5e-3, 0.5e-3], rows]))
    profile_u = factor * U_TABLES * (1 - (2 * profile_y / 1e-3) ** 2)
    flux = float(np.sum(np.diff(profile_y) * (profile_u[1:] + profile_u[:-1]) / 2))
    inlet, (outlet,) = info["inlet_flux_m2_per_s"], info["outlet_flux_m2_per_s"].values()
    assert inlet == pytest.approx(flux, rel=0.01)
    assert abs(outlet - inlet) < 1e-4 * inlet


def _table_points(name: str, options: dict) -> np.ndarray:
    """The points (m) a table holds inside the fluid (of its plane), from its own numbers."""
    from swarmcli.core.flow.imported import parse_table

    data = (CFD / name).read_bytes()
    text = data.decode("cp1252" if name == "comsol-transient.csv" else "utf-8-sig")
    xy, _, _ = parse_table(text, name, **options)
    return xy


def test_encodings_byte_order_marks_and_line_endings_read_alike(tmp_path):
    raster = raster_of("straight")
    text = (CFD / "comsol-chip.txt").read_text(encoding="utf-8")
    base = flowstore.read_table(CFD / "comsol-chip.txt", raster).velocity
    accented = text.replace("chip.mph", "puce_étude_µ.mph")
    variants = {"crlf.txt": text.replace("\n", "\r\n").encode(),
                "bom.txt": "\ufeff".encode() + text.encode(),
                "utf16.txt": accented.encode("utf-16"),
                "cp1252.txt": accented.replace("\n", "\r\n").encode("cp1252"),
                "utf8.txt": accented.encode("utf-8")}
    for name, data in variants.items():
        (tmp_path / name).write_bytes(data)
        back = flowstore.read_table(tmp_path / name, raster)
        np.testing.assert_array_equal(back.velocity, base, err_msg=name)
        assert back.info["points_outside_fluid"] == 104
    # the committed tables in cp1252 with µm (and CRLF), and in UTF-8 with a BOM and µm/s
    transient = flowstore.read_table(CFD / "comsol-transient.csv", raster, solution="t=1")
    assert transient.info["length_unit"] == "µm"
    duct = flowstore.read_table(CFD / "comsol-duct-3d.txt", raster, plane=0.5)
    assert duct.info["velocity_unit"] == "µm/s"
    assert duct.inlet_speed_m_per_s == pytest.approx(0.96 * U_TABLES)  # rows at y = +-0.1 mm


def test_a_warning_about_w_reaches_the_caller(tmp_path):
    lines = (CFD / "comsol-duct-3d.txt").read_text(encoding="utf-8-sig").splitlines()
    out = []
    for line in lines:
        cells = line.split()
        if line[:1].isdigit() and cells[2] == "0.25":
            cells[5] = repr(0.1 * float(cells[3]))  # w = u / 10 in the plane z = 0.25
            line = "  ".join(cells)
        out.append(line)
    (tmp_path / "w.txt").write_text("\n".join(out) + "\n", encoding="utf-8")
    said: list[str] = []
    field = flowstore.read_table(tmp_path / "w.txt", raster_of("straight"), plane=0.25,
                                 warn=said.append)
    assert field.info["w_share"] == pytest.approx(0.1)
    assert len(said) == 1 and "w reaches 10% of the largest in-plane speed in the plane " \
        "z=0.25" in said[0]


def test_a_solve_starts_from_the_nearest_cached_field_and_is_cached_as_the_plain_one(solves):
    """A process that holds no solution (a sweep's worker) starts a Navier-Stokes solve from the
    cached field of the same network, grid and mesh at the nearest Reynolds number, when that
    is nearer than Stokes; the field is the plain solve's to the solver's tolerance, and the
    cache file is the one of its key."""
    from swarmcli.core.flow.field import build_flow

    raster = raster_of("y")
    for spec in (FlowSpec("navier-stokes", 0.02, 2e-4), FlowSpec("navier-stokes", 0.04, 2e-4),
                 FlowSpec("navier-stokes", 0.034, 2.5e-4), FlowSpec("stokes", 0.034, 2e-4)):
        flowstore.cached_flow(raster, spec)
    flow_module.forget_solutions()  # as a fresh process: only the cache
    spec = FlowSpec("navier-stokes", 0.035, 2e-4)
    said: list[str] = []
    flow = flowstore.cached_flow(raster, spec, progress=said.append)
    assert flow.info["newton_start"] == "0.04 m/s (from the cache)"  # not the other mesh's
    assert "solving Stokes" not in said
    flow_module.forget_solutions()
    plain = build_flow(raster, spec, continuation=False)
    assert np.abs(flow.velocity - plain.velocity).max() < 1e-9 * plain.max_speed_m_per_s
    assert flow.info["key"] == plain.info["key"]
    stored = flowstore.cached_flow(raster, spec)
    assert stored.info["cached"] and stored.info["key"] == plain.info["key"]
    assert flowstore.cache_path(raster, spec).name == f"{plain.info['key']}.npz"
    flow_module.forget_solutions()
    # 0.008: the nearest cached field (0.02) is farther than Stokes (Re 0)
    assert flowstore.cached_flow(raster, FlowSpec("navier-stokes", 0.008, 2e-4)).info[
        "newton_start"] == "stokes"
    flow_module.forget_solutions()
