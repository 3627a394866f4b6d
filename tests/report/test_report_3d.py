"""``swarm report`` of 3-D sessions (issue 33 item 6): the density in three projections with
each trial's centroid track, the input's third component, and the overview's layout; every
number read back from the log it came from."""

from __future__ import annotations

import csv
import json
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from swarmcli.cli.app import app
from swarmcli.plots.report import draw
from swarmcli.replay import format as fmt
from swarmcli.replay.reader import LogReader
from swarmcli.report import make_report

runner = CliRunner()


@pytest.fixture(scope="module")
def log3d(tmp_path_factory) -> Path:
    path = tmp_path_factory.mktemp("r3d") / "s.h5"
    r = runner.invoke(app, ["steer", "--headless", "--network", "tree5-3d", "--particles",
                            "60", "--duration", "2", "--seed", "3", "--input",
                            "constant:300,150,200", "--log", str(path)])
    assert r.exit_code == 0, r.output
    return path


def _chains(path: Path) -> tuple[np.ndarray, np.ndarray]:
    """Every frame's positions (mm) and the active mask, straight from the log."""
    with LogReader(path) as r:
        pos, status = [], []
        for _, b in r.blocks(names=("positions", "status")):
            pos.append(fmt.decode_positions(b["positions"], r.offset_um) * 1e3)
            status.append(b["status"])
    return np.concatenate(pos), np.concatenate(status) == 0


def test_density_of_a_3d_log_is_three_projections_of_every_active_chain(log3d):
    result = make_report([log3d], kind="density")
    (panel,) = result.panels
    assert panel.kind == "projections"
    pos, active = _chains(log3d)
    assert panel.extra["chain_frames"] == int(active.sum()) > 0
    planes = panel.data["planes"]
    assert list(planes) == ["xy", "xz", "yz"]
    for plane, (a, b) in (("xy", (0, 1)), ("xz", (0, 2)), ("yz", (1, 2))):
        p = planes[plane]
        # each plane bins every active chain-frame: shares sum to 100 over shown bins
        rows = [row for row in panel.rows if row["plane"] == plane]
        assert sum(row["count"] for row in rows) == int(active.sum())
        assert sum(row["share_percent"] for row in rows) == pytest.approx(100.0)
        # a bin's count is the chains whose projection falls in it
        top = max(rows, key=lambda row: row["count"])
        h = panel.extra["bin_mm"] / 2
        pts = pos[active][:, [a, b]]
        d = np.abs(pts - [top["u_mm"], top["v_mm"]]).max(axis=1)
        # positions are whole micrometres, so some lie on a bin's edge: between the two
        assert int((d < h - 1e-9).sum()) <= top["count"] <= int((d <= h + 1e-9).sum())
        assert top["count"] > 0
        assert p["share"].shape == (len(p["edges_v_mm"]) - 1, len(p["edges_u_mm"]) - 1)
    # the centroid track is the mean of the active chains, frame by frame
    (track,) = panel.data["tracks"]
    for k in (0, len(pos) // 2, len(pos) - 1):
        if active[k].any():
            np.testing.assert_allclose(track["centroid_mm"][k], pos[k][active[k]].mean(axis=0))


def test_input_of_a_3d_log_has_gz_and_the_3d_magnitude(log3d):
    (panel,) = make_report([log3d], kind="input").panels
    rows = panel.rows[1:]  # the first frame is the trial's start (no gradient yet)
    assert {row["gz_mT_per_m"] for row in rows} == {200.0}
    assert rows[0]["magnitude_mT_per_m"] == pytest.approx(float(np.linalg.norm([300, 150,
                                                                               200])))
    fig = draw(make_report([log3d], kind="input"))
    assert [ax.get_ylabel() for ax in fig.axes] == ["gx (mT/m)", "gy (mT/m)", "gz (mT/m)",
                                                    "|g| (mT/m)"]


def test_overview_of_a_3d_log_draws_three_planes_and_three_panels(log3d):
    fig = draw(make_report([log3d]))
    titles = [ax.get_title() for ax in fig.axes]
    for want in ("top (x-y)", "front (x-z)", "side (y-z)", "where the chains went",
                 "input: commanded gradient", "time to goal (o4)"):
        assert want in titles
    gids = {a.get_gid() for ax in fig.axes for a in ax.get_children()}
    assert {"density:xy", "density:xz", "density:yz"} <= gids
    assert any(str(g).startswith("track:xz:") for g in gids)


def test_cli_report_of_a_3d_log_writes_figure_and_table(log3d, tmp_path):
    out = tmp_path / "r.png"
    r = runner.invoke(app, ["report", str(log3d), "-o", str(out), "--kind", "density",
                            "--table", "csv"])
    assert r.exit_code == 0, r.output
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    with open(tmp_path / "r.csv", newline="") as f:
        rows = list(csv.DictReader(f))
    assert {row["plane"] for row in rows} == {"xy", "xz", "yz"}
    r = runner.invoke(app, ["report", str(log3d), "-o", str(tmp_path / "o.png"), "--table",
                            "json"])
    assert r.exit_code == 0, r.output
    d = json.loads((tmp_path / "o.json").read_text())
    assert "projections" in json.dumps(d)


def test_a_3d_and_a_2d_log_in_one_density_is_refused(log3d, tmp_path):
    two = tmp_path / "two.h5"
    r = runner.invoke(app, ["steer", "--headless", "--network", "y", "--particles", "10",
                            "--duration", "0.5", "--flow-model", "poiseuille", "--log",
                            str(two)])
    assert r.exit_code == 0, r.output
    r = runner.invoke(app, ["report", str(log3d), str(two), "-o", str(tmp_path / "x.png"),
                            "--kind", "density"])
    assert r.exit_code == 2
    assert "2-D session" in r.output and "one network" in r.output
    assert not (tmp_path / "x.png").exists()
