"""``swarm sweep`` and ``swarm sensitivity`` in a 3-D network (issue 33 item 6): the trials are
``engine.tubes.TubeTrial``'s, each the one ``swarm steer --network tree5-3d --headless`` runs
with the same seed, on every backend; ``swarm report`` reads the folder unchanged; what a 3-D
trial cannot take is one line, exit 2, before any trial."""

from __future__ import annotations

import csv
import json
from dataclasses import replace

import pytest
from typer.testing import CliRunner

from swarmcli.cli.app import app
from swarmcli.core.engine.tubes import run_tube_trial
from swarmcli.core.network.tubes import load_any
from swarmcli.sweep.executor import Backend
from swarmcli.sweep.plan import make_plan
from swarmcli.sweep.sensitivity import FLAT_ONLY, make_sensitivity_plan
from swarmcli.sweep.study import run_sweep

runner = CliRunner()
# 40 chains for 8 s: some reach the outlets, and the two flows give different outcomes
TRIAL = {"network": "tree5-3d", "particles": 40, "duration": 8.0}
TRIAL_ARGS = ["--network", "tree5-3d", "--particles", "40", "--duration", "8"]
OUTLETS = ["o1", "o2", "o3", "o4", "o5"]


def plan_3d(controller="expert", logs=False, trials=2):
    return make_plan(TRIAL, vary=["flow=0.02,0.04"], trials=trials, controller=controller,
                     logs=logs)


def _csv(path) -> list[dict]:
    with open(path, newline="") as f:
        rows = [{k: v for k, v in r.items() if k != "wall_s"} for r in csv.DictReader(f)]
    return sorted(rows, key=lambda r: (int(r["point"]), int(r["trial"])))


def _outcome(row: dict) -> tuple:
    return (float(row["success_percent"]), *(int(row[f"outlet_{o}"]) for o in OUTLETS),
            int(row["inlet"]), int(row["in_network"]))


def test_a_3d_sweep_has_a_row_per_trial_and_each_is_steer_headless_with_its_seed(tmp_path):
    plan = plan_3d()
    r = run_sweep(plan, tmp_path / "s", backend=Backend("serial", 1))
    assert r.ran == 4 and r.summary["complete"]
    rows = _csv(tmp_path / "s" / "summary.csv")
    assert [(int(x["point"]), int(x["trial"])) for x in rows] == [(0, 0), (0, 1), (1, 0),
                                                                 (1, 1)]
    assert list(rows[0]) == ["point", "flow", "trial", "seed", "goal", "success_percent",
                             *(f"outlet_{o}" for o in OUTLETS), "inlet", "in_network",
                             "duration_s", "log"]
    assert {x["goal"] for x in rows} == {"o4"}
    assert len({_outcome(x) for x in rows}) > 1  # the trials differ: the comparison means much
    assert sum(sum(_outcome(x)[1:6]) for x in rows) > 0  # chains left through the outlets
    for x in rows:
        steer = runner.invoke(app, ["steer", "--headless", "--no-log", "--json", *TRIAL_ARGS,
                                    "--flow", x["flow"], "--input", "autopilot:expert",
                                    "--seed", x["seed"]])
        assert steer.exit_code == 0, steer.output
        d = json.loads(steer.stdout)
        assert (d["success_percent"], *(d["outlets"][o] for o in OUTLETS), d["inlet"],
                d["in_network"]) == _outcome(x), x


def test_a_3d_sweep_without_steering_is_run_tube_trial_under_no_gradient(tmp_path):
    """--controller none: each row is the engine's own headless trial of its seed."""
    plan = plan_3d(controller="none")
    run_sweep(plan, tmp_path / "s", backend=Backend("serial", 1))
    net = load_any("tree5-3d")
    for x, p in zip(_csv(tmp_path / "s" / "summary.csv"),
                    [p for p in plan.points for _ in range(2)], strict=True):
        params = replace(p.settings.params, seed=int(x["seed"]))
        out = run_tube_trial(params, net, (0.0, 0.0, 0.0)).outcome
        assert (out.success_percent, *(out.outlets[o] for o in OUTLETS), out.inlet,
                out.in_network) == _outcome(x)


def test_serial_and_a_process_pool_give_the_same_3d_table(tmp_path):
    plan = plan_3d()
    for name, backend in (("serial", Backend("serial", 1)), ("pool", Backend("processes", 2))):
        r = run_sweep(plan, tmp_path / name, backend=backend)
        assert r.ran == 4 and r.summary["last_run"]["backend"] == backend.describe()
    assert _csv(tmp_path / "pool" / "summary.csv") == _csv(tmp_path / "serial" / "summary.csv")


def test_a_real_dask_cluster_gives_the_serial_3d_table(tmp_path):
    distributed = pytest.importorskip("dask.distributed")
    plan = plan_3d()
    run_sweep(plan, tmp_path / "serial", backend=Backend("serial", 1))
    with distributed.LocalCluster(n_workers=1, threads_per_worker=1, processes=False,
                                  dashboard_address=None) as cluster:
        r = run_sweep(plan, tmp_path / "dask", backend=Backend("dask", 0,
                                                               cluster.scheduler_address))
    assert r.ran == 4 and r.summary["complete"]
    assert _csv(tmp_path / "dask" / "summary.csv") == _csv(tmp_path / "serial" / "summary.csv")


def test_a_3d_sweep_logs_version_4_and_swarm_report_draws_it(tmp_path):
    out = tmp_path / "s"
    r = runner.invoke(app, ["sweep", *TRIAL_ARGS, "--duration", "3", "--trials", "1",
                            "--vary", "flow=0.02,0.04", "--workers", "1", "--log-every", "4",
                            "--out", str(out)])
    assert r.exit_code == 0, r.output
    rows = _csv(out / "summary.csv")
    assert [x["log"] for x in rows] == ["logs/p0000-t000.h5", "logs/p0001-t000.h5"]
    from swarmcli.replay.reader import LogReader

    with LogReader(out / rows[0]["log"]) as log:
        assert log.dims == 3
    for kind in ("success", "outlets"):
        fig = tmp_path / f"{kind}.png"
        rep = runner.invoke(app, ["report", str(out), "--kind", kind, "-o", str(fig)])
        assert rep.exit_code == 0, rep.output
        assert fig.stat().st_size > 1000


@pytest.mark.parametrize("args, words", [
    (["--floor-friction", "0.2"], "floor-friction = 0.2 in a 3-D network"),
    (["--flow-model", "poiseuille"], "flow-model poiseuille: network 'tree5-3d' is 3-D"),
    (["--vary", "flow-model=poiseuille,stokes"], "flow-model poiseuille: network"),
    (["--rig", "ideal"], "--rig: network 'tree5-3d' is 3-D"),
    (["--backend", "cuda"], "--backend cuda: network 'tree5-3d' is 3-D"),
    (["--start", "split"], "start 'split': network 'tree5-3d' is 3-D"),
    (["--controller", "greedy"], "--controller 'greedy': network 'tree5-3d' is 3-D"),
    (["--controller", "operator", "--participants", "2"], "--controller 'operator'"),
])
def test_what_a_3d_trial_cannot_take_is_one_line_before_any_trial(tmp_path, args, words):
    out = tmp_path / "s"
    r = runner.invoke(app, ["sweep", *TRIAL_ARGS, "--trials", "1", "--workers", "1",
                            "--out", str(out), *args])
    assert r.exit_code == 2, r.output
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("swarm: error:") and words in lines[0], lines
    assert not out.exists()


def test_a_3d_sensitivity_study_leaves_out_what_has_no_3d_meaning_and_its_baseline_is_a_trial(
        tmp_path):
    plan = make_sensitivity_plan(TRIAL, at=["flow=0.04"], trials=2)
    names = {d["assumption"] for d in plan.design}
    assert not names & set(FLAT_ONLY) and {"baseline", "friction", "dt", "pulse"} <= names
    assert [line.split(" ")[0] for line in plan.skipped] == list(FLAT_ONLY)
    out = tmp_path / "se"
    r = runner.invoke(app, ["sensitivity", *TRIAL_ARGS, "--at", "flow=0.04", "--assumption",
                            "friction", "--trials", "2", "--workers", "1", "--out", str(out),
                            "--json"])
    assert r.exit_code == 0, r.output
    study = json.loads(r.stdout)
    rows = _csv(out / "summary.csv")
    assert [(x["assumption"], x["value"]) for x in rows] == [
        ("baseline", "as given")] * 2 + [("friction", "0")] * 2 + [("friction", "1")] * 2
    base = [x for x in rows if x["assumption"] == "baseline"]
    for x in base:
        steer = runner.invoke(app, ["steer", "--headless", "--no-log", "--json", *TRIAL_ARGS,
                                    "--flow", "0.04", "--input", "autopilot:expert",
                                    "--seed", x["seed"]])
        assert steer.exit_code == 0, steer.output
        assert json.loads(steer.stdout)["success_percent"] == float(x["success_percent"])
    mean = sum(float(x["success_percent"]) for x in base) / 2
    assert study["sites"][0]["baseline"]["mean"] == pytest.approx(mean)
    assert "skipped" not in study  # only friction was asked for: nothing left out


@pytest.mark.parametrize("args, words", [
    (["--assumption", "floor-friction"], "--assumption floor-friction: site flow=0.04 is in "
                                         "a 3-D network"),
    (["--assumption", "dt,mesh-size"], "--assumption mesh-size"),
    (["--floor-friction", "0.1"], "floor-friction = 0.1 in a 3-D network"),
])
def test_a_3d_sensitivity_study_refuses_in_one_line(tmp_path, args, words):
    out = tmp_path / "se"
    r = runner.invoke(app, ["sensitivity", *TRIAL_ARGS, "--at", "flow=0.04", "--trials", "1",
                            "--workers", "1", "--out", str(out), *args])
    assert r.exit_code == 2, r.output
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and words in lines[0], lines
    assert not out.exists()


def test_the_default_3d_sites_leave_out_the_split_start():
    plan = make_sensitivity_plan(TRIAL, assumptions=["dt"], trials=1)
    sites = {d["site"] for d in plan.design}
    assert len(sites) == 12 + 10 and not any("split" in s for s in sites)
    assert any("split start left out" in line for line in plan.skipped)


def test_morris_in_3d_has_no_floor_friction_factor():
    pytest.importorskip("SALib")
    plan = make_sensitivity_plan(TRIAL, at=["flow=0.04"], assumptions=["dt"], trials=1,
                                 morris=2)
    assert plan.morris is not None and "floor-friction" not in plan.morris["names"]
    assert all("floor-friction" not in d["changes"] for d in plan.design)


def test_a_2d_site_of_the_same_study_keeps_the_flat_assumptions():
    plan = make_sensitivity_plan({"particles": 30, "duration": 1.0}, trials=1,
                                 at=["network=tree5-3d,flow=0.02", "network=tree5,flow=0.02"])
    per_site: dict[str, set[str]] = {}
    for d in plan.design:
        per_site.setdefault(d["site"], set()).add(d["assumption"])
    flat = set(FLAT_ONLY)
    assert not per_site["network=tree5-3d flow=0.02"] & flat
    assert flat <= per_site["network=tree5 flow=0.02"]
