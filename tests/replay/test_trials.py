"""Several trials in one session log: writer API, per-trial outcomes, check, recover, export."""

from __future__ import annotations

import json
import shutil
from dataclasses import dataclass, replace
from pathlib import Path

import h5py
import numpy as np
import pytest

from swarmcli.core.engine.simulation import Simulation
from swarmcli.device.inputs import Input
from swarmcli.replay.check import check_log
from swarmcli.replay.export import export_log
from swarmcli.replay.info import describe, text
from swarmcli.replay.logfile import SessionWriter
from swarmcli.replay.meta import LogRequest, from_simulation
from swarmcli.replay.reader import LogReader
from swarmcli.replay.recover import recover_log
from swarmcli.session.headless import run_headless
from swarmcli.session.settings import resolve
from swarmcli.session.setup import prepare_flow
from tests.replay.paced_writer import meta

GOLDEN = Path(__file__).parents[1] / "data" / "golden-v1.h5"
SEEDS = (3, 4, 5)
STOPS = ("time limit reached", "no particle left in the network", "stopped by the operator")


@dataclass
class Session:
    path: Path
    outcomes: list  # the engine's Outcome of each trial
    exit_times: list  # each trial's engine exit times (trial-local, NaN: never left)
    offsets: list  # each trial's start in session time


@pytest.fixture(scope="module")
def three(tmp_path_factory) -> Session:
    """straight, 40 chains, 500 mT/m towards the inlet in still fluid for up to 1.5 s; three
    trials with their own start (seed), the last one stopped by the operator after 1.3 s."""
    settings = resolve({"network": "straight", "particles": 40, "flow": 0.0,
                        "flow-model": "poiseuille", "duration": 1.5})
    raster, flow, params = prepare_flow(settings)
    path = tmp_path_factory.mktemp("trials") / "three.h5"
    outcomes, exits, offsets = [], [], []
    sim = Simulation(params, raster, flow)
    with SessionWriter(path, from_simulation(sim, "constant:-500,0"), 40) as w:
        for number, seed in enumerate(SEEDS, start=1):
            sim = Simulation(replace(params, seed=seed), raster, flow)
            t0 = w.next_trial_start_s
            offsets.append(t0)
            w.begin_trial(number, t0, f"40 particles, seed {seed}")
            w.frame(t0, (0.0, 0.0), sim.positions, sim.status)
            while not sim.finished and not (number == 3 and sim.major_steps == 26):
                sim.major_step((-0.5, 0.0))
                w.frame(t0 + sim.time_s, (-500.0, 0.0), sim.positions, sim.status,
                        exit_time=sim.exit_time + t0)
            w.end_trial(t0 + sim.time_s, "stopped by the operator" if number == 3 else
                        "no particle left in the network" if sim.active == 0
                        else "time limit reached")
            outcomes.append(sim.outcome())
            exits.append(sim.exit_time.copy())
    return Session(path, outcomes, exits, offsets)


def test_three_trials_round_trip_with_the_engines_outcomes(three):
    result = check_log(three.path)
    assert result.ok, result.text()
    with LogReader(three.path) as log:
        numbers = log.trial_numbers
        assert numbers.tolist() == sorted(numbers.tolist()) and set(numbers) == {1, 2, 3}
        assert [t["trial"] for t in log.trials] == [1, 2, 3]
        assert [t["stop_reason"] for t in log.trials] == ["time limit reached"] * 2 + [
            "stopped by the operator"]
        for trial, outcome, t0, exit_time in zip(log.trials, three.outcomes, three.offsets,
                                                 three.exit_times, strict=True):
            frames = log.trial_frames(trial["trial"])
            assert (frames.start, len(frames)) == (trial["first_frame"], trial["frames"])
            assert log.frame(frames.start).trial == trial["trial"]
            assert log.frame(frames.start).time_s == pytest.approx(t0)
            assert not log.frame(frames.start).status.any()  # every trial starts afresh
            assert trial["start_time_s"] == pytest.approx(t0)
            o = outcome.to_dict()
            for key in ("outlets", "inlet", "in_network", "success_percent", "duration_s"):
                assert trial[key] == pytest.approx(o[key]), (trial["trial"], key)
            rows = log.trial_exits(trial["trial"])
            left = np.flatnonzero(np.isfinite(exit_time))
            assert sorted(rows["particle"]) == left.tolist()
            np.testing.assert_allclose(rows["time"], exit_time[rows["particle"]] + t0)
        assert 0 < three.outcomes[0].inlet < 40  # some chains left, in every trial
        assert len({o.inlet for o in three.outcomes}) > 1  # the trials differ
        # later trials start one major period after the previous trial's last frame
        t = log.times
        for trial in log.trials[1:]:
            k = trial["first_frame"]
            assert t[k] - t[k - 1] == pytest.approx(0.05)
        # the summary: every trial, and the last trial's outcome at the top
        s = log.stored_summary
        assert s == log.computed_summary() and s["trials"] == log.trials
        last = three.outcomes[-1].to_dict()
        for key in ("outlets", "inlet", "in_network", "success_percent"):
            assert s[key] == pytest.approx(last[key])
        assert s["frames"] == log.frames and s["events"]["trial-stop"] == 3
        starts = [e for e in log.events() if e.kind == "trial-start"]
        assert [e.text for e in starts] == [f"trial {k}: 40 particles, seed {s}"
                                            for k, s in enumerate(SEEDS, start=1)]
        stops = [e for e in log.events() if e.kind == "trial-stop"]
        body = json.loads(stops[1].text[stops[1].text.index("{"):])
        second = three.outcomes[1]
        assert body == {"trial": 2, "success_percent": round(second.success_percent, 3),
                        "outlets": second.outlets, "inlet": second.inlet,
                        "in_network": second.in_network}
        with pytest.raises(IndexError, match="has no trial 4; its trials: 1, 2, 3"):
            log.trial_frames(4)


def test_begin_trial_resets_exit_detection(tmp_path):
    """The same particle leaves in trial 1 and again in trial 2: two exits rows. (Chunks of 3
    frames: trial 2 starts at a chunk, where swarm check reads a new block.)"""
    path = tmp_path / "again.h5"
    pos = np.zeros((3, 2))
    gone = np.array([1, 0, 0], dtype=np.int16)
    with SessionWriter(path, meta(3), 3, chunk_frames=3) as w:
        assert (w.trial, w.next_trial_start_s) == (1, 0.0)
        w.begin_trial(1, 0.0)
        w.frame(0.0, (0, 0), pos, np.zeros(3, np.int16))
        w.frame(0.05, (0, 0), pos, gone, exit_time=np.array([0.03, np.nan, np.nan]))
        w.frame(0.10, (0, 0), pos, gone)
        w.end_trial(0.10, "done")
        assert w.next_trial_start_s == pytest.approx(0.15)
        w.begin_trial(2, 0.15, "trial 2: again")
        w.frame(0.15, (0, 0), pos, np.zeros(3, np.int16))
        w.frame(0.20, (0, 0), pos, gone + np.array([0, 2, 0], np.int16))
        assert w.exit_count == 3
    assert check_log(path).ok, check_log(path).text()
    with LogReader(path) as log:
        rows = log.exits()
        assert rows["particle"].tolist() == [0, 0, 1]
        np.testing.assert_allclose(rows["time"], [0.03, 0.20, 0.20])
        assert rows["outlet"].tolist() == [-1, -1, 0]
        assert [e.text for e in log.events() if e.kind == "trial-start"] == [
            "trial 1", "trial 2: again"]
        t1, t2 = log.trials
        assert (t1["inlet"], t1["in_network"], t1["stop_reason"]) == (1, 2, "done")
        assert (t2["inlet"], t2["outlets"], t2["stop_reason"]) == (1, {"out": 1}, None)
        assert log.summary["exit_time_s"]["out"]["first"] == pytest.approx(0.20)
        assert log.summary["success_percent"] == pytest.approx(100 / 3)


def test_the_writer_refuses_what_breaks_the_trial_rules(tmp_path):
    pos, zero = np.zeros((2, 2)), np.zeros(2, np.int16)
    with SessionWriter(tmp_path / "rules.h5", meta(2), 2) as w:
        with pytest.raises(ValueError, match="a trial starts at time 0"):
            w.begin_trial(1, 0.5)
        with pytest.raises(ValueError, match="no frames yet"):
            w.end_trial(0.0, "nothing")
        w.frame(0.0, (0, 0), pos, zero)  # without begin_trial: trial 1
        with pytest.raises(ValueError, match="trial 1 does not follow trial 1: trial numbers "
                                             "must increase"):
            w.begin_trial(1, 0.05)
        with pytest.raises(ValueError, match="one major period after the last frame, at 0.05"):
            w.begin_trial(2, 0.1)
        with pytest.raises(ValueError, match="a whole number from 1 to 32767"):
            w.begin_trial(40000, 0.05)
        with pytest.raises(ValueError, match="outside its frames"):
            w.end_trial(0.05, "later")
        w.end_trial(0.0, "x" * 300)  # the text is cut to 240 bytes
        with pytest.raises(ValueError, match="has stopped already"):
            w.end_trial(0.0, "again")
        with pytest.raises(ValueError, match="begin_trial comes before more frames"):
            w.frame(0.05, (0, 0), pos, zero)
        w.begin_trial(3, 0.05)
        with pytest.raises(ValueError, match="first frame of trial 3 is its start state"):
            w.frame(0.1, (0, 0), pos, zero)
        w.frame(0.05, (0, 0), pos, zero)
        with pytest.raises(ValueError, match="outside the major step .* session times"):
            w.frame(0.1, (0, 0), pos, np.array([1, 0], np.int16),  # a trial-local exit time
                    exit_time=np.array([0.02, np.nan]))
        w.frame(0.1, (0, 0), pos, np.array([1, 0], np.int16))
        assert w.trial == 3
    with LogReader(tmp_path / "rules.h5") as log:
        stop = [e.text for e in log.events() if e.kind == "trial-stop"]
        assert len(stop) == 1 and len(stop[0].encode()) == 240
        assert [t["trial"] for t in log.trials] == [1, 3]
        assert log.trials[0]["stop_reason"] == "x" * 240  # its outcome JSON was cut off
        assert log.trials[1]["inlet"] == 1
    assert check_log(tmp_path / "rules.h5").ok


def _edited(tmp_path, change):
    path = tmp_path / "bad.h5"
    shutil.copy(GOLDEN, path)
    with h5py.File(path, "r+") as f:
        change(f)
    return path


def _set_trial(i, value):
    def change(f):
        f["frames/trial"][i] = value
    return change


def _summary_trial_inlet(f):
    s = json.loads(f["summary"][:].tobytes())
    s["trials"][0]["inlet"] = 15
    data = np.frombuffer(json.dumps(s).encode(), dtype=np.uint8)
    f["summary"].resize((len(data),))
    f["summary"][:] = data


def _rename_start(f):
    events = f["events"][:]
    events["text"][3] = b"trial 7: renamed"
    f["events"][:] = events


@pytest.mark.parametrize(("change", "expected"), [
    (_set_trial(30, 1), "frames: 1 trial numbers that decrease"),
    (_set_trial(5, 0), "frames: 1 trial numbers below 1"),
    (_summary_trial_inlet, "summary trials: trial 1 inlet = 15, but the datasets give 16"),
    (_rename_start, "names trial 7, but its frames are trial 2"),
])
def test_check_catches_bad_trials(tmp_path, change, expected):
    result = check_log(_edited(tmp_path, change))
    assert not result.valid and any(expected in p for p in result.problems), result.text()


def test_check_wants_a_trial_start_event_for_each_of_several_trials(tmp_path):
    def drop_second_start(f):
        events = f["events"][:]
        keep = events[events["text"] != events["text"][3]]
        f["events"].resize((len(keep),))
        f["events"][:] = keep
    result = check_log(_edited(tmp_path, drop_second_start))
    assert "trials: trial 2 has no trial-start event at its first frame (1.05 s)" in (
        result.problems), result.text()


def test_recover_keeps_the_trials(tmp_path):
    """A multi-trial log whose writer died in trial 2: the copy keeps the trial numbers, the
    exits of both trials and the stop reasons."""
    path = _edited(tmp_path, lambda f: (f["state"].__setitem__((), b"recording"),
                                        f["summary"].resize((0,))))
    fixed = tmp_path / "fixed.h5"
    report = recover_log(path, fixed)
    assert report.frames == 37 and report.exits == 19
    assert check_log(fixed).ok, check_log(fixed).text()
    with LogReader(GOLDEN) as src, LogReader(fixed) as log:
        assert log.trial_numbers.tolist() == src.trial_numbers.tolist()
        assert log.trials == src.trials
        assert log.exits().tolist() == src.exits().tolist()
        assert log.summary["trials"] == src.summary["trials"]


def test_export_and_info_show_the_trials(tmp_path):
    out, _ = export_log(GOLDEN, "csv", tmp_path / "csv")
    rows = (out / "positions.csv").read_text().splitlines()
    assert rows[0] == "frame,time_s,particle,x_mm,y_mm,status,trial"
    assert len(rows) == 1 + 37 * 16 and rows[-1].endswith(",2") and rows[1].endswith(",1")
    inputs = (out / "inputs.csv").read_text().splitlines()
    assert inputs[0].endswith(",buttons,force_x_N,force_y_N,force_z_N,trial")
    assert [r.rsplit(",", 1)[1] for r in inputs[1:]] == ["1"] * 21 + ["2"] * 16
    npz, names = export_log(GOLDEN, "npz", tmp_path / "g.npz", every=5)
    data = np.load(npz, allow_pickle=False)
    assert "trial" in names and data["trial"].tolist() == [1, 1, 1, 1, 1, 2, 2, 2]
    d = describe(GOLDEN)
    assert [(t["trial"], t["frames"]) for t in d["trials"]] == [(1, 21), (2, 16)]
    lines = text(d).splitlines()
    assert "  trial 1    1.00 s, 0.0% through out, no particle left in the network" in lines
    assert "  trial 2    0.75 s, 0.0% through out, stopped by the operator" in lines
    assert any(x.startswith("  outcome    (trial 2) 0.0% through out") for x in lines)


def test_a_single_trial_log_exports_its_trial_column_too(written, tmp_path):
    """The trial column is there whether a log holds one trial or several: one layout."""
    out, _ = export_log(written.path, "csv", tmp_path / "one")
    rows = (out / "positions.csv").read_text().splitlines()
    assert rows[0] == "frame,time_s,particle,x_mm,y_mm,status,trial"
    assert rows[1].endswith(",1") and rows[-1].endswith(",1")
    inputs = (out / "inputs.csv").read_text().splitlines()
    assert inputs[0].endswith(",force_z_N,trial") and inputs[-1].endswith(",1")
    d = describe(written.path)
    assert len(d["trials"]) == 1 and d["trials"][0]["stop_reason"] == "time limit reached"
    assert "trial 1 " not in text(d)


class _Constant(Input):
    kind = "constant"

    def gradient_at(self, t):
        return (-0.5, 0.0)


def test_headless_trials_use_begin_and_end_trial(tmp_path):
    settings = resolve({"network": "straight", "particles": 20, "flow": 0.0,
                        "flow-model": "poiseuille", "duration": 0.5,
                        "input": "constant:-500,0"})
    result = run_headless(settings, _Constant(), log=LogRequest(tmp_path / "h.h5"))
    assert check_log(result.log_path).ok
    with LogReader(result.log_path) as log:
        kinds = [(e.kind, e.text) for e in log.events()]
        assert kinds[0] == ("trial-start", "trial 1: 20 particles, input constant:-500,0")
        assert kinds[1][0] == "trial-stop" and kinds[1][1].startswith(
            'time limit reached {"trial":1,"success_percent":0.0,"outlets":{"out":0},')
        assert log.trials[0]["stop_reason"] == "time limit reached"
        assert set(log.trial_numbers) == {1} and log.frame(-1).trial == 1
