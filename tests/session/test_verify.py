"""swarm replay --verify: a fresh recording is reproduced exactly; an altered one fails."""

from __future__ import annotations

import io
import json
import shutil

import h5py
import pytest
from rich.console import Console
from typer.testing import CliRunner

from swarmcli.cli.app import app
from swarmcli.replay.meta import LogRequest
from swarmcli.replay.reader import LogReader
from swarmcli.session.settings import resolve
from swarmcli.session.verify import _gradient_T_per_m, verify_log

runner = CliRunner()
STEER = ["steer", "--headless", "--network", "straight", "--particles", "20", "--duration", "1",
         "--flow-model", "poiseuille", "--flow", "0.002", "--input", "constant:700,120",
         "--seed", "3"]


@pytest.fixture(scope="module")
def headless_log(tmp_path_factory):
    path = tmp_path_factory.mktemp("verify") / "headless.h5"
    result = runner.invoke(app, [*STEER, "--log", str(path)])
    assert result.exit_code == 0, result.output
    return path


class FakeClock:
    def __init__(self):
        self.t = 0.0

    def __call__(self):
        return self.t

    def sleep(self, dt):
        self.t += max(dt, 0.0)


@pytest.fixture(scope="module")
def live_log(tmp_path_factory):
    """Two trials of the live loop (fake clock), seeds 3 and 4, a turning scripted input."""
    from swarmcli.session.steering import run_live

    folder = tmp_path_factory.mktemp("live")
    script = folder / "in.csv"
    script.write_text("t_s,gx_mT_per_m,gy_mT_per_m\n0,333.3,-71.7\n0.4,-12.9,456.1\n")
    settings = resolve({"network": "y", "particles": 30, "duration": 0.8, "seed": 3,
                        "flow-model": "poiseuille", "flow": 0.001, "input": f"script:{script}"})
    clock = FakeClock()
    path = folder / "live.h5"
    result = run_live(settings, trials=2, log=LogRequest(path), console=Console(
        file=io.StringIO()), stdin_is_terminal=False, clock=clock, sleep=clock.sleep,
        say=lambda s: None)
    assert len(result.outcomes) == 2
    return path


def test_a_fresh_headless_recording_verifies_with_zero_difference(headless_log):
    result = runner.invoke(app, ["replay", str(headless_log), "--verify"])
    assert result.exit_code == 0, result.output
    assert "largest position difference 0 m" in result.output and "OK" in result.output
    js = runner.invoke(app, ["replay", str(headless_log), "--verify", "--json"])
    d = json.loads(js.stdout)
    assert d["ok"] is True and d["max_diff_m"] == 0.0
    assert [(t["trial"], t["seed"], t["frames"]) for t in d["trials"]] == [(1, 3, 21)]


def test_a_multi_trial_live_session_verifies_per_trial(live_log):
    with LogReader(live_log) as r:
        assert [s.trial for s in r.spans()] == [1, 2] and r.attrs["mode"] == "live"
    v = verify_log(live_log)
    assert v.ok and v.max_diff_m == 0
    assert [(t.trial, t.seed) for t in v.trials] == [(1, 3), (2, 4)]  # seed + trial - 1
    assert all(t.status_mismatches == 0 and t.time_mismatches == 0 for t in v.trials)


def test_a_session_with_irregular_gradients_verifies(written):
    """The shared fixture's input turns continuously (values like 499.38 mT/m)."""
    v = verify_log(written.path)
    assert v.ok, v.text()
    assert v.trials[0].frames == len(written.times)


def test_altered_positions_fail_with_exit_1_naming_where(headless_log, tmp_path):
    bad = tmp_path / "tampered.h5"
    shutil.copy(headless_log, bad)
    with h5py.File(bad, "r+") as f:
        pos = f["frames/positions"]
        row = pos[7]
        row[4, 1] += 37  # chain 4, 37 um off in y, frame 7
        pos[7] = row
    result = runner.invoke(app, ["replay", str(bad), "--verify"])
    assert result.exit_code == 1, result.output
    out = result.output
    assert "FAILED" in out and "3.7e-05 m" in out
    assert "frame 7" in out and "chain 4" in out and "trial 1" in out
    d = verify_log(bad).to_dict()
    assert d["ok"] is False and d["trials"][0]["at_frame"] == 7


def test_altered_gradient_fails(live_log, tmp_path):
    bad = tmp_path / "steered.h5"
    shutil.copy(live_log, bad)
    with LogReader(bad) as r:
        k = r.trial_frames(2).start + 3
    with h5py.File(bad, "r+") as f:
        g = f["frames/gradient"]
        g[k] = [-900.0, 0.0]
    v = verify_log(bad)
    assert not v.ok and v.trials[0].ok and not v.trials[1].ok
    assert v.worst.trial == 2 and v.worst.at_frame >= k


def test_a_field_that_cannot_be_rebuilt_is_refused(headless_log, tmp_path):
    bad = tmp_path / "imported.h5"
    shutil.copy(headless_log, bad)
    with h5py.File(bad, "r+") as f:
        f.attrs["flow_model"] = "imported"
        f.attrs["flow_key"] = "imported-0123456789abcdef"
    result = runner.invoke(app, ["replay", str(bad), "--verify"])
    assert result.exit_code == 2
    line = result.output.strip()
    assert "\n" not in line and "cannot be reproduced" in line and "--flow-field" in line


def test_verify_takes_no_playback_options(headless_log):
    result = runner.invoke(app, ["replay", str(headless_log), "--verify", "--speed", "2"])
    assert result.exit_code == 2 and "--speed" in result.output


def test_recorded_gradients_come_back_exactly():
    """The gradient handed to the engine again gives the recorded mT/m value when multiplied
    by 1000, as the loops computed it when they logged it."""
    for g in (0.49938, -0.3333333333333333, 1e-7, 0.1 + 0.2, 0.0, 0.7, 0.12):
        recorded = [g * 1e3, -g * 1e3]
        back = _gradient_T_per_m(recorded)
        assert [b * 1e3 for b in back] == recorded
        assert abs(back[0] - g) <= abs(g) * 1e-15


def test_a_tree5_session_with_many_chains_is_reproduced_exactly(tmp_path):
    """Enough chains in tree5 that a raster rebuilt from parameters read back in user units
    (20 um -> 1.9999999999999998e-05 m, before the fix) showed as a 20-um difference."""
    path = tmp_path / "tree5.h5"
    result = runner.invoke(app, ["steer", "--headless", "--particles", "1000", "--duration", "2",
                                 "--flow-model", "poiseuille", "--input", "constant:300,100",
                                 "--log", str(path)])
    assert result.exit_code == 0, result.output
    check = verify_log(path)
    assert check.ok and check.max_diff_m == 0.0, check.text()


def test_a_thinned_sweep_log_is_refused_not_failed(tmp_path, monkeypatch):
    """swarm sweep --log-every 2 keeps every other frame: the autopilot's gradients between
    are not recorded, so the log cannot be re-run; one line, exit 2 (it was a FAILED
    difference of millimetres, exit 1)."""
    monkeypatch.chdir(tmp_path)
    swept = runner.invoke(app, ["sweep", "--network", "y", "--flow-model", "poiseuille",
                                "--particles", "16", "--duration", "1", "--trials", "1",
                                "--workers", "1", "--log-every", "2", "--out", "s"])
    assert swept.exit_code == 0, swept.output
    (log,) = (tmp_path / "s" / "logs").glob("*.h5")
    r = runner.invoke(app, ["replay", str(log), "--verify"])
    assert r.exit_code == 2, r.output
    line = r.output.strip()
    assert "\n" not in line and "2 major steps apart" in line and "--log-every 1" in line
