"""Flow fields on disk: field files, the solve cache, CSV import and export."""

from __future__ import annotations

import json

import numpy as np
import pytest

from swarmcli.core import flow as flow_module
from swarmcli.core.flow import FlowSpec
from swarmcli.core.grid import rasterise
from swarmcli.core.network import load_network, parse_network
from swarmcli.errors import FlowFieldError
from swarmcli.session import flowstore
from tests.conftest import raster_of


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
    ("x (m),y (m),u (m/s),v (m/s)\n0.001,0,nan,0\n", {}, "hold NaN or infinite values, the "
     "first at line 2 (u)"),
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
