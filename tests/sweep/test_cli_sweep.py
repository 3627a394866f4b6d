"""``swarm sweep``: outputs, bad grids, refused folders, per-trial reruns, Ctrl-C."""

from __future__ import annotations

import csv
import json
import shlex
import signal
import subprocess
import sys
import time

import pytest
from typer.testing import CliRunner

from swarmcli.cli.app import app
from swarmcli.sweep.plan import make_plan
from tests.sweep.conftest import CONTROLLER, SMALL_ARGS

runner = CliRunner()
GRID = ["--vary", "flow=0.004:0.008:0.004", "--vary", "gradient_limit=200,800",
        "--trials", "2", "--workers", "1"]


def sweep(*args: str):
    return runner.invoke(app, ["sweep", *SMALL_ARGS, *args])


def _csv(path) -> list[dict]:
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


def test_a_sweep_writes_rows_logs_and_summaries(tmp_path):
    out = tmp_path / "s"
    result = sweep(*GRID, "--out", str(out), "--log-every", "5")
    assert result.exit_code == 0, result.output
    rows = _csv(out / "summary.csv")
    assert len(rows) == 8
    assert list(rows[0])[:6] == ["point", "flow", "gradient-limit", "trial", "seed", "goal"]
    assert {"success_percent", "outlet_up", "outlet_down", "inlet", "in_network",
            "duration_s", "wall_s", "log"} <= set(rows[0])
    assert all((out / r["log"]).is_file() for r in rows)
    summary = json.loads((out / "summary.json").read_text())
    assert summary["complete"] and len(summary["points"]) == 4
    p = summary["points"][3]
    assert p["parameters"] == {"flow": 0.008, "gradient-limit": 800.0} and p["trials"] == 2
    mine = [float(r["success_percent"]) for r in rows if r["point"] == "3"]
    assert p["success_percent"]["mean"] == pytest.approx(sum(mine) / 2)
    assert set(p["outlets_mean"]) == {"up", "down"} and p["simulated_s"] > 0
    assert summary["settings"]["controller"] == CONTROLLER
    # the table on stdout: one line per point with its mean success
    lines = result.stdout.strip().splitlines()
    assert lines[0].split() == ["point", "flow", "gradient-limit", "trials", "success", "%",
                                "SD"]
    assert lines[4].split()[:4] == ["3", "0.008", "800", "2"]
    assert float(lines[4].split()[4]) == pytest.approx(p["success_percent"]["mean"], abs=0.05)


def test_json_prints_summary_json_and_a_rerun_resumes(tmp_path):
    out = tmp_path / "s"
    first = sweep(*GRID, "--out", str(out), "--no-logs", "--json")
    assert first.exit_code == 0, first.output
    printed = json.loads(first.stdout)
    assert printed == json.loads((out / "summary.json").read_text())
    assert not (out / "logs").exists()
    again = sweep(*GRID, "--out", str(out), "--no-logs", "--json")
    assert again.exit_code == 0, again.output
    assert json.loads(again.stdout)["last_run"]["trials_skipped"] == 8
    assert json.loads(again.stdout)["last_run"]["trials_run"] == 0


def test_each_row_is_reproduced_by_rerunning_its_trial_alone(tmp_path):
    out = tmp_path / "s"
    assert sweep(*GRID, "--out", str(out), "--no-logs").exit_code == 0
    summary = json.loads((out / "summary.json").read_text())
    for row in _csv(out / "summary.csv")[::3]:
        template = summary["points"][int(row["point"])]["rerun"]
        args = shlex.split(template.replace("SEED", row["seed"]))[1:] + ["--json"]
        alone = runner.invoke(app, args)
        assert alone.exit_code == 0, alone.output
        got = json.loads(alone.stdout)
        assert got["seed"] == int(row["seed"])
        assert got["outlets"] == {"up": int(row["outlet_up"]), "down": int(row["outlet_down"])}
        assert (got["inlet"], got["in_network"]) == (int(row["inlet"]), int(row["in_network"]))
        assert got["success_percent"] == float(row["success_percent"])
        assert got["duration_s"] == float(row["duration_s"])
        assert got["input"] == f"autopilot:{CONTROLLER}"


@pytest.mark.parametrize("args, words", [
    (["--vary", "speed=1,2"], "unknown parameter 'speed'"),
    (["--vary", "flow=0.06:0.005:0.005"], "the range is empty"),
    (["--vary", "flow=0.005:0.06:0"], "the step is 0"),
    (["--vary", "flow=0.1,0.5"], "flow = 0.5 m/s is out of range; allowed: 0 <= flow <= 0.2"),
    (["--vary", "flow"], "expected NAME=VALUES"),
    (["--preset", "fig7", "--preset", "fig8"], "presets conflict"),
    (["--preset", "fig7", "--vary", "flow=0.01"], "--preset fig7 varies flow"),
    (["--flow", "0.01", "--vary", "flow=0.01,0.02"], "--flow conflicts with --vary"),
    (["--vary", "start=clump,split"], "start 'split' is not defined by network 'y'"),
    (["--controller", "psychic"], "--controller 'psychic' is unknown"),
    (["--dask", "remote"], "--dask 'remote'; allowed: local"),
    (["--flow", "0.05", "--vary", "dt=2,20"], "sweep point dt=20: dt = 20 ms moves a particle"),
])
def test_bad_grids_get_one_line_and_exit_2(tmp_path, args, words):
    result = sweep(*args, "--trials", "1", "--out", str(tmp_path / "s"))
    assert result.exit_code == 2, result.output
    errors = [line for line in result.stderr.splitlines() if line.startswith("swarm: error:")]
    assert len(errors) == 1 and words in errors[0], result.stderr
    assert "Traceback" not in result.output
    assert not (tmp_path / "s" / "summary.csv").exists()


def test_a_scheduler_that_is_not_there_is_one_line_before_any_other(tmp_path):
    """Nothing listens on port 1: refused at once, before the plan's line or any progress."""
    out = tmp_path / "s"
    t0 = time.monotonic()
    result = sweep(*GRID, "--scheduler", "tcp://127.0.0.1:1", "--out", str(out))
    took = time.monotonic() - t0
    assert result.exit_code == 2, result.output
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1, result.stderr
    assert lines[0].startswith("swarm: error: --scheduler tcp://127.0.0.1:1: cannot connect ")
    assert "allowed: the address of a running Dask scheduler" in lines[0]
    assert result.stdout == "" and took < 5 and not out.exists()


def test_one_trial_with_six_workers_starts_no_pool(tmp_path):
    """--workers caps at the trials to run (executor.capped): one runs in this process."""
    out = tmp_path / "s"
    result = sweep("--trials", "1", "--workers", "6", "--no-logs", "--out", str(out))
    assert result.exit_code == 0, result.output
    assert "running 1 of 1 trials on 1 worker (in this process)" in result.stderr
    summary = json.loads((out / "summary.json").read_text())
    assert summary["last_run"]["backend"] == "1 worker (in this process)"


def test_a_folder_of_other_settings_is_refused_unless_forced(tmp_path):
    out = tmp_path / "s"
    assert sweep(*GRID, "--out", str(out), "--no-logs").exit_code == 0
    before = (out / "summary.csv").read_text()
    other = sweep(*GRID, "--out", str(out), "--no-logs", "--field", "5")
    assert other.exit_code == 2
    assert "other settings (fixed.field: 3.0 there, 5.0 now)" in other.stderr
    assert (out / "summary.csv").read_text() == before
    forced = sweep(*GRID, "--out", str(out), "--no-logs", "--field", "5", "--force")
    assert forced.exit_code == 0, forced.output
    assert json.loads((out / "sweep.json").read_text())["settings"]["fixed"]["field"] == 5.0
    assert len(_csv(out / "summary.csv")) == 8


def test_an_out_folder_name_too_long_is_one_line(tmp_path):
    out = tmp_path / ("s" * 300)
    result = sweep(*GRID, "--out", str(out), "--no-logs")
    assert result.exit_code == 2
    errors = [line for line in result.stderr.splitlines() if "error" in line]
    assert errors == [f"swarm: error: cannot use --out {out}: File name too long"]
    assert "Traceback" not in result.output and list(tmp_path.iterdir()) == []


def test_the_default_folder_is_under_sweeps(tmp_path):
    result = sweep("--trials", "1", "--workers", "1", "--no-logs")
    assert result.exit_code == 0, result.output
    made = list((tmp_path / "sweeps").iterdir())
    assert len(made) == 1 and (made[0] / "summary.csv").is_file()
    assert str(made[0].relative_to(tmp_path)) in result.stderr


def test_presets_sit_below_the_config_file_and_options(tmp_path):
    cfg = tmp_path / "c.toml"
    cfg.write_text('flow = 0.01\nparticles = 64\ninput = "autopilot:none"\nseed = 9\n')
    plan = make_plan({"particles": 32}, cfg, presets=["fig8"])
    assert plan.fixed["flow"] == 0.01 and plan.fixed["particles"] == 32
    assert plan.fixed["start"] == "clump" and plan.fixed["field"] == 3.0
    assert plan.controller == "none" and plan.seed == 9 and plan.trials == 10
    assert len(plan.points) == 10 and plan.points[0].settings.params.particles == 32
    cfg.write_text('input = "constant:1,0"\n')
    result = sweep("--config", str(cfg), "--trials", "1")
    assert result.exit_code == 2 and "a sweep's input is its autopilot" in result.stderr


def test_help_does_not_import_heavy_packages():
    code = ("import sys\nfrom swarmcli.cli.app import main\n"
            "try:\n    main(['sweep', '--help'])\nexcept SystemExit as e:\n    assert e.code == 0\n"
            "print('heavy=' + ','.join(m for m in ('numpy', 'numba', 'h5py', 'rich.progress', "
            "'dask') if m in sys.modules))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True).stdout
    assert "--vary" in out and out.strip().splitlines()[-1] == "heavy="


def test_ctrl_c_stops_cleanly_and_keeps_the_completed_rows(tmp_path):
    out = tmp_path / "s"
    args = [sys.executable, "-m", "swarmcli", "sweep", *SMALL_ARGS, "--duration", "60",
            "--vary", "flow=0.001,0.002", "--trials", "40", "--workers", "2", "--no-logs",
            "--out", str(out)]
    proc = subprocess.Popen(args, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    csv_path = out / "summary.csv"
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline and proc.poll() is None:
        if csv_path.exists() and len(csv_path.read_text().splitlines()) >= 3:
            break
        time.sleep(0.05)
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 130, err
    assert "stopped by SIGINT; the completed trials are kept" in err
    assert "Traceback" not in err
    kept = _csv(csv_path)
    assert 2 <= len(kept) < 80, len(kept)
    summary = json.loads((out / "summary.json").read_text())
    assert summary["complete"] is False and summary["trials"]["done"] == len(kept)


def test_progress_is_a_bar_on_a_terminal_and_lines_elsewhere():
    import io

    from swarmcli.sweep.progress import LineTracker, RichTracker, tracker_for

    plan = make_plan({"network": "y"}, vary=["flow=0.01,0.02"], trials=2)
    assert isinstance(tracker_for(plan, io.StringIO()), LineTracker)
    lines: list[str] = []
    ticks = iter([0.0, 4.0])
    plain = LineTracker(plan, lines.append, clock=lambda: next(ticks))
    plain.start(4, 1, [(0, 0)])  # trial 0 of point 0 was done before
    plain.advance({"point": 0, "trial": 1, "success_percent": 50.0})
    assert lines == ["sweep: 2/4 trials, 4 s, about 0:08 left; point 0 (flow=0.01): success "
                     "50.0% over 1 trial\n"]
    screen = io.StringIO()
    bar = tracker_for(plan, screen, terminal=True)
    assert isinstance(bar, RichTracker)
    bar.start(4, 0)
    bar.advance({"point": 1, "trial": 0, "success_percent": 25.0})
    bar.close()
    assert "1/4" in screen.getvalue() and "flow=0.02, 25.0%" in screen.getvalue()


def test_large_swarm_logs_of_a_sweep_keep_a_sample(tmp_path):
    """--log-threshold and --log-sample reach every trial's log: a fixed sample of positions,
    complete counts and exits (schemas/log-v1.md, Large swarms)."""
    from swarmcli.replay.reader import LogReader

    out = tmp_path / "s"
    result = sweep("--trials", "2", "--workers", "1", "--out", str(out),
                   "--log-threshold", "10", "--log-sample", "7")
    assert result.exit_code == 0, result.output
    rows = _csv(out / "summary.csv")
    assert len(rows) == 2
    for row in rows:
        with LogReader(out / row["log"]) as r:
            assert r.subsampled and len(r.sample) == 7
            counts = r.counts()
            assert (counts.sum(axis=1) == r.attrs["particles"]).all()
            last = counts[-1]
            assert last[1:].sum() == int(row["inlet"]) + sum(
                int(v) for k, v in row.items() if k.startswith("outlet_") and v)
    bad = sweep("--trials", "1", "--workers", "1", "--out", str(tmp_path / "b"),
                "--log-sample", "0")
    assert bad.exit_code == 2 and "--log-sample 0" in bad.output
