"""The Falcon in a 3-D network (issue 33 item 4): its z axis steers the vertical gradient, and a
live 3-D session with the simulated Falcon logs GZ from the grip's depth."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from typer.testing import CliRunner

from swarmcli.cli.app import app
from swarmcli.device.falcon.grip import GripMapping, guide_force
from swarmcli.device.falcon.input import HapticSettings
from swarmcli.device.falcon.kinematics import WORKSPACE_CENTRE_M, WORKSPACE_HALF_M
from swarmcli.device.falcon3d import GripMapping3D, MockFalconInput3D
from swarmcli.replay.reader import LogReader

runner = CliRunner()
CX, CY, CZ = WORKSPACE_CENTRE_M


def test_z_maps_to_gz_within_the_limit():
    m = GripMapping3D(0.5)
    assert m.gradient((CX, CY, CZ)) == (0.0, 0.0, 0.0)
    gx, gy, gz = m.gradient((CX, CY, CZ + WORKSPACE_HALF_M))
    assert gx == gy == 0.0 and gz == pytest.approx(0.5)
    gx, gy, gz = m.gradient((CX, CY, CZ - 0.5 * WORKSPACE_HALF_M))
    assert gz < 0 and gz == pytest.approx(-0.5 * (0.5 - 0.05) / 0.95)
    far = m.gradient((CX + 1.0, CY + 1.0, CZ + 1.0))
    assert math.hypot(*far) == pytest.approx(0.5)
    assert m.gradient((math.nan, CY, CZ)) == (0.0, 0.0, 0.0)
    # in the plane z = centre, the 3-D mapping is the 2-D one
    p = (CX + 0.02, CY - 0.01, CZ)
    assert m.gradient(p)[:2] == pytest.approx(GripMapping(0.5).gradient(p))


def test_position_of_inverts_the_3d_deflection():
    m = GripMapping3D(0.5)
    for d in ((0.3, -0.2, 0.4), (0.0, 0.0, -0.9), (0.6, 0.6, 0.6)):
        p = m.position_of(d)
        want = np.array(d) / max(1.0, float(np.linalg.norm(d)))
        assert m.deflection_3d(p) == pytest.approx(tuple(want), abs=1e-12)
    assert m.position_of((0.0, 0.0, 0.0)) == pytest.approx(WORKSPACE_CENTRE_M)
    # two components: the 2-D inverse, at the centre's depth
    assert m.position_of((0.3, 0.1)) == pytest.approx(GripMapping(0.5).position_of((0.3, 0.1)))


def test_the_3d_guide_force_pulls_toward_the_grip_of_half_the_command():
    m = GripMapping3D(0.5)
    centre = tuple(WORKSPACE_CENTRE_M)
    f = guide_force(centre, 4.0, m, (0.0, 0.0, 0.8), strength=0.5)
    assert f[0] == pytest.approx(0.0, abs=1e-12) and f[1] == pytest.approx(0.0, abs=1e-12)
    assert f[2] > 0  # pulled up: toward the grip that commands GZ = 0.4 of the limit
    at = m.position_of((0.0, 0.0, 0.4))
    assert guide_force(at, 4.0, m, (0.0, 0.0, 0.8), strength=0.5) == pytest.approx(
        (0.0, 0.0, 0.0), abs=1e-12)


class _Loop:
    def __init__(self):
        self.guides: list[tuple[float, ...]] = []

    def set_guide(self, d):
        self.guides.append(tuple(d))


def test_guide_haptics_in_3d_follow_the_3d_autopilot():
    from swarmcli.core.engine.tubes import TubeTrial
    from swarmcli.core.model.params import Params
    from swarmcli.core.network.tubes import load_any
    from swarmcli.device.autopilot3d import RouteFollower

    falcon = MockFalconInput3D(0.5, HapticSettings("guide"))
    falcon.loop = loop = _Loop()
    trial = TubeTrial(Params(particles=30, duration_s=2.0, seed=1), load_any("tree5-3d"))
    pilot = RouteFollower("expert", 0.5)
    for _ in range(3):
        falcon.observe(trial)
        pilot.observe(trial)
        want = np.array(pilot.gradient_at(trial.time_s)) / trial.params.gradient_limit_T_per_m
        assert loop.guides[-1] == pytest.approx(tuple(want))
        assert want[2] > 0  # the route follower holds the chains' weight: the pull is up
        trial.major_step(pilot.gradient_at(trial.time_s))
    falcon.observe(trial)
    falcon.observe(trial)  # paused (no step between two looks): the spring alone
    assert loop.guides[-1] == (0.0, 0.0, 0.0)


def test_live_3d_session_with_the_guide_pulls_up_where_the_spring_pulls_back(tmp_path,
                                                                            monkeypatch):
    """The simulated grip moves the same way in both sessions; the guide's neutral point
    lies above the centre (the route follower holds the chains' weight), so its force's z
    is larger than the spring's at every frame of the trial."""
    monkeypatch.chdir(tmp_path)
    forces = {}
    for mode in ("spring", "guide"):
        r = runner.invoke(app, ["steer", "--network", "tree5-3d", "--input", "mock",
                                "--haptics", mode, "--particles", "10", "--duration", "1",
                                "--log", f"{mode}.h5", "--json"])
        assert r.exit_code == 0, r.output
        with LogReader(tmp_path / f"{mode}.h5") as log:
            forces[mode] = np.array([log.frame(i).device_force_N
                                     for i in range(1, log.frames)])  # 0: the trial's start
    guide, spring = forces["guide"], forces["spring"]
    assert np.isfinite(guide).all() and len(guide) == len(spring)
    assert np.median(guide[:, 2] - spring[:, 2]) > 0.1  # N


def test_live_3d_session_with_the_simulated_falcon(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    r = runner.invoke(app, ["steer", "--network", "tree5-3d", "--input", "mock",
                            "--particles", "10", "--duration", "2", "--log", "m.h5", "--json"])
    assert r.exit_code == 0, r.output
    d = json.loads(r.stdout)
    assert d["dimensions"] == 3 and len(d["trials"]) == 1
    with LogReader(tmp_path / "m.h5") as log:
        assert log.dims == 3 and log.attrs["input_kind"] == "mock"
        g = np.array([log.frame(i).gradient_mT_per_m for i in range(log.frames)])
        dev = np.array([log.frame(i).device_position_m for i in range(log.frames)])
    moved = np.abs(dev[:, 2] - CZ) > 0.06 * WORKSPACE_HALF_M
    assert moved.any() and (np.abs(g[moved, 2]) > 0).all()  # the grip's depth steers GZ
