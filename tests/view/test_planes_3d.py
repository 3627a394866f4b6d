"""The view in three planes (issue 33 item 5): the projections, the depth gauge and the layout,
and ``swarm steer --network tree5-3d`` live in a real pty at 80x24 and 160x48, steered up with
the keyboard's vertical key."""

from __future__ import annotations

import io
import re

import numpy as np
import pytest

from swarmcli.core.network.tubes import load_any
from swarmcli.device.keyboard import KeyboardInput
from swarmcli.replay.reader import LogReader
from swarmcli.view import planes
from tests.session.test_steering import run_in_pty

BRAILLE = re.compile("[\u2801-\u28ff]")


@pytest.fixture(scope="module")
def net():
    return load_any("tree5-3d")


@pytest.mark.parametrize(("cols", "rows", "shown"), [(80, 24, ("xy", "xz")),
                                                     (160, 48, ("xy", "xz", "yz"))])
def test_render_fits_the_terminal_with_its_planes(net, cols, rows, shown):
    lay = planes.layout(cols, rows)
    assert lay.planes == shown
    st = planes.PlaneStatics(net, lay)
    pos = np.array([[2.5e-3, 0.0, 0.0], [8.7e-3, 2.1e-3, 2.4e-3]])
    lines = planes.render(st, pos, np.zeros(2, dtype=np.int16), (0.3, 0.0, 0.4), 0.5,
                          ["head", "keys"], cols)
    assert len(lines) <= rows and max(len(s) for s in lines) <= cols
    title = lines[2]
    for p in shown:
        assert planes.PLANES[p] in title
    assert "depth" in title
    assert sum(bool(BRAILLE.search(s)) for s in lines) > rows // 3
    assert any(">" in s for s in lines[3:])  # the swarm's mean depth on the gauge


def test_each_plane_projects_its_axes(net):
    lay = planes.layout(160, 48)
    st = planes.PlaneStatics(net, lay)
    empty = np.zeros((0, 3))
    base = {p: planes.plane_lines(st, p, empty, np.zeros(0), (0, 0, 0), 0.5)
            for p in lay.planes}
    high = np.array([[8.7e-3, 2.1e-3, 2.4e-3]])  # in b1-b3, above the plane z = 0
    moved = {p: planes.plane_lines(st, p, high, np.zeros(1), (0, 0, 0), 0.5)
             for p in lay.planes}
    for p in lay.planes:
        assert moved[p] != base[p]  # a chain shows in each projection
    # a vertical gradient draws a line in the front and side views, not in the top one
    up = {p: planes.plane_lines(st, p, empty, np.zeros(0), (0, 0, 0.5), 0.5)
          for p in lay.planes}
    assert up["xy"] == base["xy"] and up["xz"] != base["xz"] and up["yz"] != base["yz"]


def test_gauge_marks_the_mean_depth():
    lines = planes.gauge_lines((-5e-3, 5e-3), np.array([4e-3, 4.2e-3]), 12)
    assert lines[0].startswith("+5.0mm") and lines[-1].startswith("-5.0mm")
    marked = [k for k, s in enumerate(lines) if ">" in s]
    assert marked and marked[0] <= 3  # near the top: the chains are high


def test_keyboard_vertical_keys_in_3d_and_ignored_in_2d():
    k3 = KeyboardInput(0.5, dims=3, clock=lambda: 0.0)
    k3.feed(b"\x1b[5~", now=0.0)  # PgUp
    (g, cmds) = k3.poll(now=0.1)
    assert g == (0.0, 0.0, 0.25) and cmds == []
    k3.feed(b"c", now=1.0)
    assert k3.poll(now=1.1)[0] == (0.0, 0.0, -0.25)
    k2 = KeyboardInput(0.5, clock=lambda: 0.0)
    k2.feed(b"e\x1b[6~w", now=0.0)
    assert k2.poll(now=0.1) == ((0.0, 0.25), [])


def test_live_loop_draws_and_logs(tmp_path, net):
    from swarmcli.core.model.params import Params
    from swarmcli.replay.meta import LogRequest
    from swarmcli.session.live3d import run_live_3d
    from swarmcli.session.settings import TrialSettings
    from swarmcli.session.tubes3d import parse_input_3d

    settings = TrialSettings("tree5-3d", None, "clump", "constant:0,0,400", "navier-stokes",
                             Params(particles=20, duration_s=0.5, seed=2))
    out = io.StringIO()
    t = [0.0]
    res = run_live_3d(settings, net, None, LogRequest(tmp_path / "l.h5"), out=out,
                      size=(80, 24), clock=lambda: t[0],
                      sleep=lambda s: t.__setitem__(0, t[0] + s),
                      source=parse_input_3d("constant:0,0,400", 0.5))
    assert res.ticks == 10 and res.overruns == 0 and len(res.outcomes) == 1
    assert "front (x-z)" in out.getvalue()
    with LogReader(tmp_path / "l.h5") as r:
        assert r.attrs["mode"] == "live" and r.frames == 11
        assert (r.frame(-1).gradient_mT_per_m == [0, 0, 400]).all()


@pytest.mark.parametrize(("cols", "rows"), [(80, 24), (160, 48)])
def test_live_3d_in_a_pty(tmp_path, cols, rows):
    log = tmp_path / "live.h5"
    args = ["steer", "--network", "tree5-3d", "--input", "keyboard", "--particles", "50",
            "--duration", "60", "--log", str(log)]
    code, out = run_in_pty(args, cols=cols, rows=rows, timeout=180,
                           keys=[("top (x-y)", b" "), ("t   0.50 s", b"e"),
                                 ("+0, +250)", b"q")])
    text = out.decode("utf-8", "replace")
    assert code == 0, text[-3000:]
    assert "front (x-z)" in text and BRAILLE.search(text)
    assert ("side (y-z)" in text) == (cols >= 120)
    assert "PgUp/e" in text
    with LogReader(log) as r:
        assert r.closed_cleanly and r.attrs["mode"] == "live" and r.dims == 3
        gz = np.array([r.frame(i).gradient_mT_per_m[2] for i in range(r.frames)])
    assert (gz == 250).any()  # e held: half the limit upward


def test_a_late_live_loop_counts_and_logs_each_overrun(tmp_path, net):
    """Every step taking longer than the major period (a clock that jumps 80 ms per look):
    each is an overrun, counted and logged as an event, and never caught up."""
    from swarmcli.core.model.params import Params
    from swarmcli.replay.meta import LogRequest
    from swarmcli.session.live3d import run_live_3d
    from swarmcli.session.settings import TrialSettings
    from swarmcli.session.tubes3d import parse_input_3d

    settings = TrialSettings("tree5-3d", None, "clump", "constant:0,0,400", "navier-stokes",
                             Params(particles=20, duration_s=0.5, seed=2))
    t = [0.0]

    def clock():
        t[0] += 0.08
        return t[0]

    slept: list[float] = []
    res = run_live_3d(settings, net, None, LogRequest(tmp_path / "late.h5"),
                      out=io.StringIO(), size=(80, 24), clock=clock, sleep=slept.append,
                      source=parse_input_3d("constant:0,0,400", 0.5))
    assert res.ticks == 10 and res.overruns == 10 and slept == []
    with LogReader(tmp_path / "late.h5") as r:
        kinds = [e.kind for e in r.events()]
    assert kinds.count("overrun") == 10
