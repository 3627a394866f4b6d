"""One sweep job: trials of a grid point as rows, their logs, thinned frames, determinism."""

from __future__ import annotations

import os
import pickle

import numpy as np

from swarmcli.fileio import temporary_path
from swarmcli.replay.info import describe
from swarmcli.sweep.study import prepare
from swarmcli.sweep.worker import Thinned, log_name, run_job
from tests.sweep.conftest import small_plan


def _job(plan, point=0, log_dir=None, trials=None):
    p = plan.points[point]
    return plan.job(p, trials or plan.seeds(p), log_dir)


def test_rows_hold_each_trials_outcome_with_its_seed():
    plan = small_plan(trials=3)
    prepare(plan)
    p = plan.points[3]  # flow 0.008, gradient limit 800
    rows = run_job(_job(plan, 3))
    assert [(r["point"], r["trial"], r["seed"]) for r in rows] == [
        (3, i, s) for i, s in plan.seeds(p)]
    for r in rows:
        assert r["goal"] == "up" and set(r["outlets"]) == {"up", "down"}
        assert sum(r["outlets"].values()) + r["inlet"] + r["in_network"] == 40
        assert r["success_percent"] == 100 * r["outlets"]["up"] / 40
        assert 0 < r["duration_s"] <= 2.5 + 1e-9 and r["wall_s"] > 0 and r["log"] == ""
    assert len({r["seed"] for r in rows}) == 3
    assert len({tuple(r["outlets"].values()) for r in rows}) > 1  # the seeds differ


def test_a_job_is_picklable_and_gives_the_same_rows_again():
    plan = small_plan()
    job = _job(plan, 2)
    again = pickle.loads(pickle.dumps(job))
    strip = [{k: v for k, v in r.items() if k != "wall_s"} for r in run_job(job)]
    assert strip == [{k: v for k, v in r.items() if k != "wall_s"} for r in run_job(again)]


def test_a_jobs_trials_run_as_one_batch_with_the_rows_of_each_alone(monkeypatch):
    """Without logs a job's trials are one batch of swarms (one kernel call per major step
    for all of them), each stepped by its own autopilot: the rows are those of each trial
    run alone, as ``swarm steer --headless`` runs it."""
    from swarmcli.core.engine import swarm as swarm_module
    from swarmcli.sweep.worker import prepared, run_trial

    plan = small_plan(trials=3)
    prepare(plan)
    job = _job(plan, 3)
    raster, flow, params = prepared(job.settings)
    alone = [run_trial(job, raster, flow, params, t, s) for t, s in job.trials]
    calls = []
    real = swarm_module.kernels.advance

    def spy(*args):
        calls.append(len(args[0]))  # chains stepped by the call
        return real(*args)

    monkeypatch.setattr(swarm_module.kernels, "advance", spy)
    together = run_job(job)
    strip = [{k: v for k, v in r.items() if k != "wall_s"} for r in together]
    assert strip == [{k: v for k, v in r.items() if k != "wall_s"} for r in alone]
    assert set(calls) == {3 * 40}  # every call stepped the three trials' chains at once
    assert len(calls) == max(round(r["duration_s"] / params.major_period_s) for r in alone)
    assert len({tuple(r["outlets"].values()) for r in together}) > 1  # the trials differ


class _Recorder:
    """Stands in for a SessionWriter: the times of the frames written."""

    def __init__(self):
        self.frames, self.ended = [], None

    def begin_trial(self, number, t, text=""):
        self.begun = (number, t)

    def frame(self, t, *args, **kwargs):
        self.frames.append(t)

    def end_trial(self, t, reason):
        self.ended = (t, reason)


class _Sim:
    """The engine as the log reads it: a time and the particles' arrays."""

    def __init__(self):
        self.time_s = 0.0
        self.positions, self.status = np.zeros((2, 2)), np.zeros(2, np.int16)
        self.exit_time = np.full(2, np.nan)
        self.inlet_speed_m_per_s = 0.005


def _thinned_frames(steps: int) -> _Recorder:
    rec, sim = _Recorder(), _Sim()
    w = Thinned(rec, 3)
    w.start_trial(1, sim, 0.0, "trial 1")  # the start frame, at t = 0
    for t in range(1, steps + 1):
        sim.time_s = float(t)
        w.frame_of(sim, 0.0, (0.0, 0.0))
    w.end_trial(float(steps), "done")
    return rec


def test_thinned_keeps_the_first_every_kth_and_the_last_frame():
    rec = _thinned_frames(7)
    assert rec.begun == (1, 0.0)
    assert rec.frames == [0, 3, 6, 7] and rec.ended == (7, "done")
    rec = _thinned_frames(6)  # the last frame is a kept one: not written twice
    assert rec.frames == [0, 3, 6]


def test_logged_trials_are_sweep_logs_with_their_outcome(tmp_path):
    plan = small_plan(log_every=4)
    prepare(plan)
    logs = tmp_path / "logs"
    logs.mkdir()
    stale = temporary_path(logs / log_name(1, 0), pid=os.getpid() + 1)
    stale.write_bytes(b"left by an interrupted run")
    rows = run_job(_job(plan, 1, str(logs)))
    assert not stale.exists() and not list(logs.glob(".*"))  # no temporary left
    for r in rows:
        assert r["log"] == f"logs/{log_name(1, r['trial'])}"
        d = describe(tmp_path / r["log"])
        assert d["mode"] == "sweep" and d["closed_cleanly"] and d["seed"] == r["seed"]
        assert d["outlets"] == r["outlets"] and d["in_network"] == r["in_network"]
        assert d["input"] == f"autopilot:{plan.controller}"
        steps = round(r["duration_s"] / 0.05)
        assert d["frames"] == steps // 4 + 1 + (steps % 4 != 0)
        assert d["duration_s"] == r["duration_s"]
