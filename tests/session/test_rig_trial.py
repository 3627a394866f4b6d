"""``swarm steer --rig`` (issue 31 item 3): the ideal rig reproduces a trial without --rig bit
for bit; a trial through the real calibration logs its currents and the realised field
(log version 3), which check, info, export, recover, replay --verify and report read; bad rig
options are one line, exit 2, and leave no log; the view shows the coils; --actuator gets
every step's currents and zero last."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from typer.testing import CliRunner

from swarmcli.cli.app import app
from swarmcli.core.field.actuation import currents_for
from swarmcli.core.field.steering import request_for
from swarmcli.importers.rig import read_calibration
from swarmcli.replay import format as fmt
from swarmcli.replay.check import check_log
from swarmcli.replay.info import describe
from swarmcli.replay.reader import LogReader
from swarmcli.view.state import coil_line

STRAIGHT = ["--network", "straight", "--flow-model", "poiseuille", "--flow", "0.002",
            "--particles", "120", "--duration", "2"]
CONSTANT = ["--input", "constant:400,50"]


def swarm(*args: str):
    return CliRunner().invoke(app, list(args))


def steer(tmp_path, name: str, *extra: str) -> tuple[dict, object]:
    log = tmp_path / f"{name}.h5"
    r = swarm("steer", "--headless", *STRAIGHT, *CONSTANT, "--json", "--log", str(log), *extra)
    assert r.exit_code == 0, r.output
    return json.loads(r.stdout), log


def _frames(log) -> dict[str, np.ndarray]:
    with LogReader(log) as r:
        out: dict[str, list] = {}
        for _, b in r.blocks(names=fmt.FRAME_NAMES):
            for k, v in b.items():
                out.setdefault(k, []).append(v)
    return {k: np.concatenate(v) for k, v in out.items()}


def test_the_ideal_rig_reproduces_a_trial_without_rig_bit_for_bit(tmp_path):
    plain, log_plain = steer(tmp_path, "plain")
    ideal, log_ideal = steer(tmp_path, "ideal", "--rig", "ideal")
    for key in ("outlets", "inlet", "in_network", "exit_time_s", "major_steps"):
        assert ideal[key] == plain[key]
    assert ideal["rig"]["form"] == "ideal" and plain["rig"] is None
    a, b = _frames(log_plain), _frames(log_ideal)
    for name in ("positions", "status", "gradient", "time", "trial"):
        np.testing.assert_array_equal(a[name], b[name])
    with LogReader(log_ideal) as r:
        assert r.version == fmt.FORMAT_VERSION and r.coil_currents() is None


@pytest.fixture(scope="module")
def rig_log(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("rig")
    doc, log = steer(tmp, "maps", "--rig", "minimag-maps", "--rig-target", "swarm")
    return doc, log


def test_a_rig_trial_logs_its_currents_and_the_realised_field(rig_log):
    doc, log = rig_log
    maps = read_calibration("minimag-maps").rig
    rig = doc["rig"]
    assert rig["coils"] == maps.coils and rig["target"] == "swarm" and rig["steps"] >= 40
    with LogReader(log) as r:
        assert r.version == fmt.RIG_VERSION
        use = r.coil_currents()
        assert use.currents_A.shape == (r.frames, 8)
        np.testing.assert_array_equal(use.currents_A[0], 0.0)  # the start frame
        assert use.saturated[0] == -1 and set(use.saturated[1:]) == {0}
        # frame k's currents met the request at the centroid before step k (target swarm)
        for k in (1, 10):
            before = r.frame(k - 1)
            centroid = before.positions_m[before.status == 0].mean(axis=0)
            shift = np.array(maps.centre[:2]) - np.array([5e-3, 0.0])  # bbox centre -> centre
            point = np.array([*(centroid + shift), maps.centre[2]])
            want = currents_for(maps, point, *request_for(3e-3, (0.4, 0.05),
                                                          (0.4, 0.05) / np.hypot(0.4, 0.05)),
                                10.0).currents_A
            np.testing.assert_allclose(use.currents_A[k], want, atol=1e-3)
            after = r.frame(k)
            centroid = after.positions_m[after.status == 0].mean(axis=0)
            b, _ = maps.field(np.array([[*(centroid + shift), maps.centre[2]]]),
                              use.currents_A[k])
            np.testing.assert_allclose(use.field_mT[k], b[0] * 1e3, rtol=1e-3, atol=1e-4)
        assert np.isclose(np.linalg.norm(use.field_mT[1]), 3.0, rtol=0.02)  # met at the swarm
    assert check_log(log).ok
    info = describe(log)
    assert info["format_version"] == 3 and info["rig"]["source"] == "minimag-maps"
    assert info["rig"]["peak_current_A"] == pytest.approx(rig["peak_current_A"])


def test_export_recover_and_report_read_the_coils(rig_log, tmp_path):
    _, log = rig_log
    out = tmp_path / "csv"
    assert swarm("export", str(log), "-o", str(out)).exit_code == 0
    table = np.loadtxt(out / "coils.csv", delimiter=",", skiprows=1)
    with LogReader(log) as r:
        np.testing.assert_allclose(table[:, 2:10], r.coil_currents().currents_A, rtol=1e-5,
                                   atol=1e-6)
    npz = tmp_path / "x.npz"
    assert swarm("export", str(log), "--format", "npz", "-o", str(npz)).exit_code == 0
    assert np.load(npz)["coil_currents_A"].shape[1] == 8
    copy = tmp_path / "copy.h5"
    r = swarm("recover", str(log), "-o", str(copy))
    assert r.exit_code == 0, r.output
    with LogReader(copy) as a, LogReader(log) as b:
        assert a.version == 3 and a.rig == b.rig
        np.testing.assert_array_equal(a.coil_currents().currents_A, b.coil_currents().currents_A)
    r = swarm("replay", str(log), "--verify")  # the rig read again: the same trial exactly
    assert r.exit_code == 0 and "difference 0 m" in r.stdout, r.output
    png = tmp_path / "currents.png"
    r = swarm("report", str(log), "--kind", "currents", "-o", str(png))
    assert r.exit_code == 0, r.output
    assert png.stat().st_size > 1000


def test_report_currents_of_a_log_without_a_rig_is_refused(tmp_path):
    _, log = steer(tmp_path, "plain")
    r = swarm("report", str(log), "--kind", "currents", "-o", str(tmp_path / "c.png"))
    assert r.exit_code == 2 and "steered through a rig" in r.stderr
    assert len(r.stderr.strip().splitlines()) == 1


def test_the_coils_lag_behind_the_command(tmp_path):
    tau = 0.2
    doc, log = steer(tmp_path, "lag", "--rig", "minimag-maps", "--coil-tau", str(tau))
    maps = read_calibration("minimag-maps").rig
    g = np.array([0.4, 0.05])
    command = currents_for(maps, maps.centre, *request_for(3e-3, g, g / np.hypot(*g)),
                           10.0).currents_A
    period = 0.05
    with LogReader(log) as r:
        use = r.coil_currents().currents_A
    share = 1.0 - tau / period * (1.0 - math.exp(-period / tau))  # step 1's mean, from zero
    np.testing.assert_allclose(use[1], command * share, rtol=1e-9, atol=1e-12)
    assert np.all(np.abs(use[-1] - command) < np.abs(use[1] - command) + 1e-12)


@pytest.mark.parametrize("args, words", [
    (["--network", "tree5", "--rig", "minimag-maps"], "leaves the calibrated volume"),
    (["--network", "tree5", "--rig", "minimag-mpem"], "--allow-extrapolation"),
    (["--rig", "minimag-maps", "--coil-tau", "-1"], "--coil-tau"),
    (["--rig", "minimag-maps", "--rig-target", "middle"], "--rig-target"),
    (["--rig", "minimag-maps", "--max-current", "0"], "--max-current"),
    (["--max-current", "5"], "without --rig"),
    (["--rig", "no-such-rig.toml"], "does not exist"),
])
def test_bad_rig_input_is_one_line_exit_2_and_leaves_no_log(tmp_path, args, words):
    log = tmp_path / "bad.h5"
    base = ["--network", "straight", "--flow-model", "poiseuille", "--particles", "10",
            "--duration", "1", *CONSTANT]
    r = swarm("steer", "--headless", *base, *args, "--log", str(log))
    assert r.exit_code == 2, r.output
    assert words in r.stderr and len(r.stderr.strip().splitlines()) == 1, r.stderr
    assert not log.exists()


def test_a_multipole_model_extrapolates_when_allowed(tmp_path):
    r = swarm("steer", "--headless", "--network", "tree5", "--flow-model", "poiseuille",
              "--particles", "20", "--duration", "0.2", *CONSTANT, "--no-log", "--json",
              "--rig", "minimag-mpem", "--allow-extrapolation")
    assert r.exit_code == 0, r.output
    assert json.loads(r.stdout)["rig"]["allow_extrapolation"] is True


def test_the_view_line_shows_the_currents_and_a_saturated_request():
    line = coil_line([9.99, -10.0, 1.25], (1,), False, 10.0)
    assert "+10.0 -10.0 +1.2" in line and "SATURATED (coil 2 at 10 A)" in line
    assert coil_line([1.0], (), True, 10.0).endswith("ok")
    from tests.view.test_terminal import known_state, screen

    _, rows = screen(known_state(coils=line), 160, 48)
    assert any("SATURATED (coil 2" in plain for plain, _ in rows)


def test_the_actuator_gets_every_steps_currents_and_zero_last(tmp_path):
    lines = tmp_path / "currents.jsonl"
    doc, log = steer(tmp_path, "act", "--rig", "minimag-maps", "--coil-tau", "0.1",
                     "--actuator", f"log:{lines}")
    sent = [json.loads(line) for line in lines.read_text().splitlines()]
    with LogReader(log) as r:
        use = r.coil_currents()
    assert len(sent) == doc["major_steps"] + 1 == len(use.time_s)
    np.testing.assert_allclose([s["currents_A"] for s in sent[:-1]], use.currents_A[1:],
                               rtol=1e-12)
    np.testing.assert_allclose([s["t"] for s in sent[:-1]], use.time_s[1:])
    assert [s["seq"] for s in sent] == list(range(len(sent)))
    assert sent[-1]["currents_A"] == [0.0] * 8


@pytest.mark.parametrize("args, words", [
    (["--actuator", "null"], "needs --rig"),
    (["--rig", "ideal", "--actuator", "null"], "needs --rig"),
    (["--rig", "minimag-maps", "--actuator", "no-such-actuator"], "unknown name"),
])
def test_bad_actuator_is_one_line_exit_2(tmp_path, args, words):
    r = swarm("steer", "--headless", "--network", "straight", "--flow-model", "poiseuille",
              "--particles", "10", "--duration", "0.2", *CONSTANT, "--no-log", *args)
    assert r.exit_code == 2, r.output
    assert words in r.stderr and len(r.stderr.strip().splitlines()) == 1, r.stderr


def test_a_rig_trial_warms_the_rig_kernels_too():
    from swarmcli.session import warm
    from swarmcli.session.coils import trial_rig
    from swarmcli.session.settings import resolve

    plain = resolve({})
    assert "rig" not in warm.needs(plain)
    import dataclasses

    ideal = dataclasses.replace(plain, rig=trial_rig("ideal"))
    maps = dataclasses.replace(plain, rig=trial_rig("minimag-maps"))
    assert "rig" not in warm.needs(ideal) and warm.needs(maps)["rig"] is True
    from swarmcli.core.compile import warm_kernels
    from swarmcli.core.kernels import rig_loop

    warm_kernels(autopilot=False, sort=False, rig=True)
    assert rig_loop.advance_rig.signatures and rig_loop.node_drift.signatures
