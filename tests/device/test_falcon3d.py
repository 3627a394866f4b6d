"""The Falcon in a 3-D network (issue 33 item 4): its z axis steers the vertical gradient, and a
live 3-D session with the simulated Falcon logs GZ from the grip's depth."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from typer.testing import CliRunner

from swarmcli.cli.app import app
from swarmcli.device.falcon.grip import GripMapping
from swarmcli.device.falcon.input import HapticSettings
from swarmcli.device.falcon.kinematics import WORKSPACE_CENTRE_M, WORKSPACE_HALF_M
from swarmcli.device.falcon3d import GripMapping3D, MockFalconInput3D
from swarmcli.errors import ParameterError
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


def test_guide_haptics_refused_in_3d():
    with pytest.raises(ParameterError, match="guide"):
        MockFalconInput3D(0.5, HapticSettings("guide"))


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
