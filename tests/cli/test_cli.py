"""The command line: version, lazy imports, headless trials, config files and bad input."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest
from typer.testing import CliRunner

import swarmcli
from swarmcli import __version__
from swarmcli.cli.app import app

runner = CliRunner()
REQUIRED = {"particles", "duration_s", "goal", "success_percent", "outlets", "inlet",
            "in_network", "exit_time_s", "seed"}


@pytest.fixture(autouse=True)
def _in_tmp_cwd(tmp_path, monkeypatch):
    """steer logs to ./sessions/ by default: run every test in a fresh folder, not the repo."""
    monkeypatch.chdir(tmp_path)


def swarm(*args: str) -> subprocess.CompletedProcess:
    """Run the real console entry point in a fresh interpreter."""
    return subprocess.run([sys.executable, "-m", "swarmcli", *args], capture_output=True,
                          text=True, timeout=300)


def test_version():
    result = runner.invoke(app, ["--version"])
    assert result.exit_code == 0 and result.output.strip() == f"swarm {__version__}"


def test_help_does_not_import_heavy_packages():
    code = ("import sys\nfrom swarmcli.cli.app import main\n"
            "try:\n    main(['--help'])\nexcept SystemExit as e:\n    assert e.code == 0\n"
            "heavy = [m for m in ('numba', 'h5py', 'matplotlib', 'numpy', 'rich.live', 'usb')\n"
            "         if m in sys.modules]\n"
            "print('heavy=' + ','.join(heavy))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True).stdout.strip().splitlines()[-1]
    assert out == "heavy="
    steer_help = runner.invoke(app, ["steer", "--help"])
    assert steer_help.exit_code == 0 and "--gradient-limit" in steer_help.output


def test_headless_json_is_one_object_with_the_required_keys():
    result = runner.invoke(app, ["steer", "--headless", "--json", "--network", "straight",
                                 "--input", "constant:1000,0", "--gradient-limit", "1000",
                                 "--particles", "64", "--flow", "0", "--seed", "7"])
    assert result.exit_code == 0, result.output
    report = json.loads(result.stdout)  # exactly one JSON document
    assert REQUIRED <= report.keys()
    assert report["particles"] == 64 and report["seed"] == 7 and report["goal"] == "out"
    assert report["outlets"] == {"out": 64} and report["success_percent"] == 100.0
    assert report["inlet"] == 0 and report["in_network"] == 0
    times = report["exit_time_s"]["out"]
    # 8.1-8.9 mm from the clump to the outlet at 1.822 mm/s
    assert 8.1 / 1.822 < times["first"] <= times["mean"] <= times["last"] < 8.9 / 1.822 + 0.01
    assert report["duration_s"] == pytest.approx(times["last"], abs=0.05)


def test_headless_summary_for_humans():
    result = runner.invoke(app, ["steer", "--headless", "--network", "y", "--particles", "100",
                                 "--input", "constant:300,400", "--duration", "20"])
    assert result.exit_code == 0, result.output
    assert "success:" in result.stdout and "<- goal" in result.stdout
    assert "up" in result.stdout and "down" in result.stdout


def test_config_file_is_used_and_options_override_it(tmp_path):
    cfg = tmp_path / "trial.toml"
    cfg.write_text('network = "straight"\nparticles = 30\nflow = 0.0\ngradient_limit = 1000\n'
                   'input = "constant:1000,0"\nseed = 3\n')
    base = ["steer", "--headless", "--json", "--config", str(cfg)]
    from_file = json.loads(runner.invoke(app, base).stdout)
    assert from_file["particles"] == 30 and from_file["network"] == "straight"
    assert from_file["gradient_limit_mT_per_m"] == 1000 and from_file["seed"] == 3
    overridden = json.loads(runner.invoke(app, [*base, "--particles", "12"]).stdout)
    assert overridden["particles"] == 12 and overridden["network"] == "straight"


def test_script_input_end_to_end(tmp_path):
    script = tmp_path / "push.csv"
    script.write_text("t_s,gx_mT_per_m,gy_mT_per_m\n0,0,0\n1.0,500,0\n")
    result = runner.invoke(app, ["steer", "--headless", "--json", "--network", "straight",
                                 "--flow", "0", "--particles", "20", "--input",
                                 f"script:{script}"])
    report = json.loads(result.stdout)
    # Nothing moves for the first second, then 8.1-8.9 mm at 0.911 mm/s.
    assert report["exit_time_s"]["out"]["first"] > 1.0 + 8.1 / 0.911 - 0.01


def test_a_gradient_above_the_limit_is_clipped_with_a_warning():
    result = runner.invoke(app, ["steer", "--headless", "--json", "--network", "straight",
                                 "--flow", "0", "--particles", "10", "--input",
                                 "constant:800,0", "--duration", "1"])
    assert result.exit_code == 0
    assert "clipped to the limit" in result.stderr
    assert json.loads(result.stdout)["clipped_steps"] == 20


BAD_OPTIONS = [
    (["--flow", "-1"], "flow = -1 m/s is out of range; allowed: 0 <= flow <= 0.2 m/s"),
    (["--flow", "nan"], "flow = nan is not finite"),
    (["--field", "inf"], "field = inf is not finite"),
    (["--particles", "0"], "particles = 0 is out of range"),
    (["--gradient-limit", "2000"], "allowed: 0 < gradient-limit <= 1000 mT/m"),
    (["--duration", "0"], "duration = 0 s is out of range"),
    (["--friction", "-2"], "friction = -2 is out of range"),
    (["--flow", "abc"], "'--flow'"),
    (["--network", "nowhere"], "network 'nowhere' is neither a shipped network"),
    (["--goal", "o9"], "goal 'o9' is not an outlet of network 'tree5'"),
    (["--start", "middle"], "start 'middle' is not defined by network 'tree5'"),
    (["--input", "falcon"], "--input 'falcon' is not available here"),
    (["--flow-model", "fem"], "flow model 'fem' is not known"),
    (["--drag-diameter", "big"], "drag-diameter = 'big' is not allowed"),
]


@pytest.mark.parametrize(("args", "expected"), BAD_OPTIONS)
def test_bad_input_gets_one_line_and_exit_code_2(args, expected):
    result = swarm("steer", "--headless", *args)
    assert result.returncode == 2, result.stderr
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("swarm: error: ")
    assert expected in lines[0]
    assert result.stdout == ""


def _tree5(*changes) -> dict:
    doc = json.loads((Path(swarmcli.__file__).parent / "networks/tree5.json").read_text())
    for change in changes:
        change(doc)
    return doc


BAD_NETWORKS = {
    "version.json": ('{"format": "swarm-network", "version": 9}', "version 9 is not supported"),
    "broken.json": ('{"format": "swarm-network", "version": 1, "nodes": ', "not valid JSON"),
    "no-inlet.json": (_tree5(lambda d: d.pop("inlet")), "missing required key 'inlet'"),
    "unknown-node.json": (
        _tree5(lambda d: d["vessels"].append({"from": "b4", "to": "b9", "width": 1})),
        "vessel 9 names unknown node 'b9'"),
    "zero-length.json": (
        _tree5(lambda d: d["nodes"].__setitem__("x", [5, 0]),
               lambda d: d["vessels"].append({"from": "b1", "to": "x", "width": 1})),
        "vessel 9 (b1-x) has zero length"),
    "merged.json": (_tree5(lambda d: d["nodes"].__setitem__("o1", [14.2, -3.4])),
                    "merges 'o1' with 'o2'"),
    "disconnected.json": (
        _tree5(lambda d: d["nodes"].update(p=[30, 30], q=[35, 30]),
               lambda d: d["vessels"].append({"from": "p", "to": "q", "width": 1})),
        "node(s) p, q cannot be reached from the inlet"),
}


@pytest.mark.parametrize("name", sorted(BAD_NETWORKS))
def test_bad_network_files_through_the_cli(tmp_path, name):
    content, expected = BAD_NETWORKS[name]
    path = tmp_path / name
    path.write_text(content if isinstance(content, str) else json.dumps(content))
    result = runner.invoke(app, ["steer", "--headless", "--network", str(path)])
    assert result.exit_code == 2
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and expected in lines[0] and str(path) in lines[0]


@pytest.mark.slow
def test_a_wall_thinner_than_a_step_is_refused(tmp_path):
    """Two vessels 30 um apart, joined by one 0.3 mm wide: a step of 50 um (dt 3 ms, 15.7 mm/s
    in the narrow vessel) could jump the wall between them; at dt 2 ms and a third of the flow
    the longest step (13 um) does not reach across, and the trial runs."""
    doc = {"format": "swarm-network", "version": 1,
           "nodes": {"in": [0, 0], "b": [8, 0], "c": [8, 1.03], "out": [0, 1.03]},
           "vessels": [{"from": a, "to": b, "width": w}
                       for a, b, w in [("in", "b", 1), ("b", "c", 0.3), ("c", "out", 1)]],
           "inlet": "in", "outlets": ["out"]}
    path = tmp_path / "u.json"
    path.write_text(json.dumps(doc))
    result = runner.invoke(app, ["steer", "--headless", "--network", str(path), "--dt", "3"])
    assert result.exit_code == 2 and "thinner than the longest minor step" in result.stderr
    result = runner.invoke(app, ["steer", "--headless", "--network", str(path), "--dt", "2",
                                 "--flow", "0.0017", "--duration", "1"])
    assert result.exit_code == 0, result.stderr


def test_bad_config_files(tmp_path):
    cfg = tmp_path / "c.toml"
    for text, expected in [("speed = 3\n", "unknown key 'speed'"),
                           ("flow = 'fast'\n", "flow = 'fast' is not a number"),
                           ("flow = 3\n", "flow = 3 m/s is out of range"),
                           ("flow = \n", "not valid TOML"),
                           ("network = 5\n", "network = 5 must be a string")]:
        cfg.write_text(text)
        result = runner.invoke(app, ["steer", "--headless", "--config", str(cfg)])
        assert result.exit_code == 2
        assert expected in result.stderr and str(cfg) in result.stderr
    result = runner.invoke(app, ["steer", "--headless", "--config", str(tmp_path / "no.toml")])
    assert result.exit_code == 2 and "does not exist" in result.stderr


@pytest.mark.parametrize("args, expected", [
    (["steer", "--headless", "--input", "keyboard"], "--input keyboard needs the live view"),
    (["steer", "--headless", "--trials", "3"], "--trials 3 needs the live loop"),
    (["steer", "--real-time"], "--real-time is for --headless trials"),
    (["steer", "--input", "keyboard:fast"], "keyboard takes no argument"),
])
def test_live_and_headless_options_that_do_not_mix(args, expected):
    result = runner.invoke(app, [*args, "--no-log", "--network", "straight",
                                 "--flow-model", "zero"])
    assert result.exit_code == 2, result.output
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and expected in lines[0], lines


def test_trials_must_be_positive():
    out_of_range = swarm("steer", "--trials", "0")  # click's own check, through main()
    assert out_of_range.returncode == 2 and "--trials" in out_of_range.stderr
    assert len(out_of_range.stderr.strip().splitlines()) == 1


FAST = ["steer", "--headless", "--network", "straight", "--flow-model", "poiseuille",
        "--particles", "20", "--flow", "0", "--input", "constant:500,0", "--duration", "2"]


def test_steer_logs_to_sessions_by_default_and_says_where(tmp_path):
    result = runner.invoke(app, [*FAST, "--json"])
    assert result.exit_code == 0, result.output
    logs = list((tmp_path / "sessions").glob("*-straight.h5"))
    assert len(logs) == 1
    report = json.loads(result.stdout)  # still exactly one JSON object on stdout
    assert report["log"] == str(Path("sessions") / logs[0].name)
    lines = result.stderr.strip().splitlines()
    assert lines[0] == f"swarm: logging to {report['log']}"
    assert lines[-1].startswith(f"swarm: log written: {report['log']} (41 frames, ")
    info = json.loads(runner.invoke(app, ["info", "--json", report["log"]]).stdout)
    assert info["frames"] == 41 and info["duration_s"] == pytest.approx(2.0)
    assert info["closed_cleanly"] is True and info["particles"] == 20
    assert info["success_percent"] == report["success_percent"]
    assert info["outlets"] == report["outlets"] and info["network"] == "straight"


def test_steer_log_file_labels_and_no_log(tmp_path):
    log = tmp_path / "p1.h5"
    result = runner.invoke(app, [*FAST, "--log", str(log), "--participant", "P1", "--trial",
                                 "4", "--note", "first try"])
    assert result.exit_code == 0, result.output
    info = json.loads(runner.invoke(app, ["info", "--json", str(log)]).stdout)
    assert (info["participant"], info["trial"], info["note"]) == ("P1", "4", "first try")
    assert runner.invoke(app, ["check", str(log)]).exit_code == 0
    again = runner.invoke(app, [*FAST, "--log", str(log)])
    assert again.exit_code == 2 and "exists already" in again.stderr
    result = runner.invoke(app, [*FAST, "--no-log"])
    assert result.exit_code == 0 and "logging" not in result.stderr
    assert not (tmp_path / "sessions").exists()
    both = runner.invoke(app, [*FAST, "--no-log", "--log", "x.h5"])
    assert both.exit_code == 2 and "exclude each other" in both.stderr


@pytest.mark.parametrize("where, expected", [
    ("nodir/x.h5", "swarm: error: cannot create log nodir/x.h5: folder nodir does not exist"),
    ("afolder", "swarm: error: --log afolder is a folder, not a log file; give a file name, "
                "e.g. afolder/session.h5"),
])
def test_steer_checks_the_log_path_before_setting_anything_up(tmp_path, monkeypatch, where,
                                                              expected):
    monkeypatch.setenv("SWARM_CACHE_DIR", str(tmp_path / "cache"))
    (tmp_path / "afolder").mkdir()

    def no_setup(*args, **kwargs):
        raise AssertionError("the flow solve and trial setup ran before --log was checked")

    monkeypatch.setattr("swarmcli.session.headless.run_headless", no_setup)
    monkeypatch.setattr("swarmcli.session.steering.run_live", no_setup)
    for mode in ([*FAST], ["steer", "--input", "none"]):
        result = runner.invoke(app, [*mode, "--log", where])
        assert result.exit_code == 2, result.output
        assert result.stderr.strip().splitlines() == [expected]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["afolder"]


def test_info_check_export_on_a_steered_session(tmp_path):
    log = tmp_path / "s.h5"
    assert runner.invoke(app, [*FAST, "--log", str(log)]).exit_code == 0
    text = runner.invoke(app, ["info", str(log)]).stdout
    assert "closed cleanly (finished)" in text and "41 over 2.00 s (20.0 Hz" in text
    check = runner.invoke(app, ["check", "--json", str(log)])
    assert json.loads(check.stdout)["valid"] is True and check.exit_code == 0
    result = runner.invoke(app, ["export", str(log), "--format", "csv", "-o", "out"])
    assert result.exit_code == 0, result.output
    rows = (tmp_path / "out" / "positions.csv").read_text().splitlines()
    assert rows[0] == "frame,time_s,particle,x_mm,y_mm,status,trial"
    assert len(rows) == 1 + 41 * 20 and rows[-1].endswith(",1")
    result = runner.invoke(app, ["export", str(log), "--format", "npz", "--every", "10"])
    assert result.exit_code == 0, result.output
    import numpy as np

    data = np.load(tmp_path / "s.npz", allow_pickle=False)
    assert data["positions_mm"].shape == (5, 20, 2) and data["time_s"].tolist() == [
        0.0, 0.5, 1.0, 1.5, 2.0]
    again = runner.invoke(app, ["export", str(log), "--format", "npz"])
    assert again.exit_code == 2 and "exists already" in again.stderr
    bad = runner.invoke(app, ["export", str(log), "--format", "xlsx"])
    assert bad.exit_code == 2 and "'xlsx' is not known" in bad.stderr
