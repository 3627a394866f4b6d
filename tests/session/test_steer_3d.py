"""``swarm steer --network tree5-3d`` headless (issue 33 item 4): the CLI's trial is
``TubeTrial``'s, the inputs take a third component, the version-4 log round-trips z and
``info``/``check``/``export`` read it; bad input is one line, exit 2, and no log is left."""

from __future__ import annotations

import csv
import json
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from swarmcli.cli.app import app
from swarmcli.core.engine.tubes import TubeTrial
from swarmcli.core.model.params import Params
from swarmcli.core.network.tubes import load_any
from swarmcli.replay import format as fmt
from swarmcli.replay.reader import LogReader

runner = CliRunner()
CHEAP = ["--network", "tree5-3d", "--particles", "40", "--duration", "1.5", "--seed", "7"]


@pytest.fixture(autouse=True)
def _in_tmp_cwd(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)


def steer(*args: str):
    return runner.invoke(app, ["steer", "--headless", *CHEAP, *args])


def direct(gradient_at) -> TubeTrial:
    trial = TubeTrial(Params(particles=40, duration_s=1.5, seed=7), load_any("tree5-3d"))
    trial.run(gradient_at)
    return trial


def test_headless_trial_is_tube_trials_with_the_same_seed():
    r = steer("--input", "constant:250,200,380", "--json", "--no-log")
    assert r.exit_code == 0, r.output
    d = json.loads(r.stdout)
    trial = direct(lambda t: (0.25, 0.2, 0.38))
    assert d["dimensions"] == 3 and d["flow_model"] == "poiseuille-tubes"
    assert d["major_steps"] == trial.major_steps == 30
    want = trial.outcome().to_dict()
    for key in ("outlets", "inlet", "in_network", "exit_time_s", "success_percent"):
        assert d[key] == want[key]


def test_two_components_mean_gz_zero_and_none_is_zero(tmp_path):
    for spec, g in (("constant:250,200", (0.25, 0.2, 0.0)), ("none", (0.0, 0.0, 0.0))):
        log = tmp_path / f"{spec.partition(':')[0]}.h5"
        r = steer("--input", spec, "--log", str(log))
        assert r.exit_code == 0, r.output
        with LogReader(log) as reader:
            got = reader.frame(-1).positions_m
        np.testing.assert_allclose(got, direct(lambda t, g=g: g).positions, atol=0.6e-6)


def test_log_round_trips_z_and_info_check_export_read_it(tmp_path):
    log = tmp_path / "s.h5"
    r = steer("--input", "constant:250,200,380", "--log", str(log))
    assert r.exit_code == 0, r.output
    trial = direct(lambda t: (0.25, 0.2, 0.38))
    with LogReader(log) as reader:
        assert reader.version == fmt.TUBES_VERSION and reader.dims == 3
        assert reader.frames == 31 and not reader.defects
        last = reader.frame(-1)
        assert last.positions_m.shape == (40, 3) and last.gradient_mT_per_m.shape == (3,)
        np.testing.assert_allclose(last.gradient_mT_per_m, [250, 200, 380])
        # integer micrometres: within half a micrometre of the engine's positions, z too
        np.testing.assert_allclose(last.positions_m, trial.positions, atol=0.6e-6)
        assert np.ptp(last.positions_m[:, 2]) > 1e-4
        assert reader.summary["outlets"] == trial.outcome().outlets
    info = runner.invoke(app, ["info", str(log), "--json"])
    assert info.exit_code == 0, info.output
    d = json.loads(info.stdout)
    assert d["format_version"] == 4 and d["dimensions"] == 3 and d["particles"] == 40
    assert "3-D" in runner.invoke(app, ["info", str(log)]).stdout
    check = runner.invoke(app, ["check", str(log)])
    assert check.exit_code == 0 and "valid swarm-log v4" in check.stdout, check.output
    out = tmp_path / "csv"
    assert runner.invoke(app, ["export", str(log), "--format", "csv", "-o", str(out)]
                         ).exit_code == 0
    with open(out / "positions.csv") as f:
        rows = list(csv.DictReader(f))
    assert list(rows[0]) == ["frame", "time_s", "particle", "x_mm", "y_mm", "z_mm", "status",
                             "trial"]
    end = [r for r in rows if int(r["frame"]) == 30]
    z = np.array([float(r["z_mm"]) for r in end])
    np.testing.assert_allclose(z, trial.positions[:, 2] * 1e3, atol=1.1e-3)
    with open(out / "inputs.csv") as f:
        header = f.readline().strip().split(",")
    assert header[3:6] == ["gx_mT_per_m", "gy_mT_per_m", "gz_mT_per_m"]
    npz = tmp_path / "s.npz"
    assert runner.invoke(app, ["export", str(log), "--format", "npz", "-o", str(npz)]
                         ).exit_code == 0
    with np.load(npz) as z3:
        assert z3["positions_mm"].shape == (31, 40, 3)
        assert z3["gradient_mT_per_m"].shape == (31, 3)


def test_a_damaged_v4_log_is_reported(tmp_path):
    import h5py

    log = tmp_path / "s.h5"
    assert steer("--input", "none", "--log", str(log)).exit_code == 0
    with h5py.File(log, "r+") as f:
        f["frames/positions"].attrs["offset_um"] = np.array([0, 0], dtype=np.int64)
    r = runner.invoke(app, ["check", str(log)])
    assert r.exit_code != 0 and "offset_um attribute of 3 integers" in r.output


def test_script_with_a_gz_column(tmp_path):
    script = tmp_path / "up.csv"
    script.write_text("t_s,gx_mT_per_m,gy_mT_per_m,gz_mT_per_m\n0,250,0,0\n0.5,250,200,380\n")
    r = steer("--input", f"script:{script}", "--json", "--no-log")
    assert r.exit_code == 0, r.output
    trial = direct(lambda t: (0.25, 0.0, 0.0) if t < 0.5 - 1e-9 else (0.25, 0.2, 0.38))
    assert json.loads(r.stdout)["outlets"] == trial.outcome().outlets
    with LogReader(_logged(tmp_path, f"script:{script}")) as reader:
        g = np.array([reader.frame(i).gradient_mT_per_m for i in range(reader.frames)])
    assert (g[1:11] == [250, 0, 0]).all() and (g[11:] == [250, 200, 380]).all()


def _logged(tmp_path: Path, spec: str) -> Path:
    log = tmp_path / "logged.h5"
    assert steer("--input", spec, "--log", str(log)).exit_code == 0
    return log


def test_route_autopilot_reaches_the_goal():
    r = runner.invoke(app, ["steer", "--headless", "--network", "tree5-3d", "--particles",
                            "60", "--duration", "40", "--seed", "1", "--input", "autopilot",
                            "--json", "--no-log"])
    assert r.exit_code == 0, r.output
    d = json.loads(r.stdout)
    others = sum(v for k, v in d["outlets"].items() if k != d["goal"])
    assert d["outlets"][d["goal"]] > 5 * max(others, 1)


@pytest.mark.parametrize(("args", "words"), [
    (["--network", "straight", "--input", "constant:1,2,3"], "needs a 3-D network"),
    (["--input", "constant:1,2,3,4"], "constant needs two numbers"),
    (["--input", "constant:1,2,nan"], "must be finite"),
    (["--backend", "cuda"], "cuda"),
    (["--flow-model", "zero"], "flow-model zero: network 'tree5-3d' is 3-D"),
    (["--start", "inlet"], "allowed: clump"),
    (["--goal", "nosuch"], "nosuch"),
    (["--input", "autopilot:greedy"], "greedy and operator are 2-D only"),
    (["--input", "keyboard"], "needs the live view"),
    (["--trials", "2"], "a headless run is one trial"),
    (["--floor-friction", "0.2"], "floor-friction"),
])
def test_bad_input_is_one_line_exit_2_and_no_log(tmp_path, args, words):
    log = tmp_path / "bad.h5"
    base = ["steer", "--headless", "--network", "tree5-3d", "--particles", "4", "--duration",
            "0.1", "--log", str(log)]
    r = runner.invoke(app, [*base, *args])
    assert r.exit_code == 2, r.output
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and words in lines[0], r.stderr
    assert not log.exists()


def test_three_components_on_2d_refused_live_and_in_a_script(tmp_path):
    script = tmp_path / "g.csv"
    script.write_text("0,1,2,3\n")
    for args in (["--input", "constant:1,2,3"], ["--headless", "--input", f"script:{script}"]):
        r = runner.invoke(app, ["steer", "--network", "straight", "--no-log", *args])
        assert r.exit_code == 2 and "vertical gradient needs a 3-D network" in r.stderr
    r = runner.invoke(app, ["steer", "--network", "tree5-3d", "--no-log", "--real-time"])
    assert r.exit_code == 2 and "--real-time is for --headless" in r.stderr
