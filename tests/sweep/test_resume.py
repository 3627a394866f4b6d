"""Resume: an interrupted sweep completes only the rest; other settings are refused."""

from __future__ import annotations

import json

import pytest

from swarmcli.errors import ParameterError
from swarmcli.sweep.executor import Backend
from swarmcli.sweep.outputs import MANIFEST, SweepDir
from swarmcli.sweep.study import run_sweep
from tests.sweep.conftest import small_plan

SERIAL = Backend("serial", 1)


def _lines(folder) -> list[str]:
    return (folder / "summary.csv").read_text().splitlines()


def _keys(lines: list[str]) -> list[tuple[str, str]]:
    return sorted((f.split(",")[0], f.split(",")[3]) for f in lines[1:])  # point, trial


def test_a_stopped_sweep_completes_the_rest_only(tmp_path):
    plan = small_plan()
    out = tmp_path / "s"
    first = run_sweep(plan, out, backend=SERIAL, max_trials=3)
    assert (first.ran, first.skipped) == (3, 0)
    assert not first.summary["complete"] and first.summary["trials"]["done"] == 3
    before = _lines(out)
    assert len(before) == 1 + 3
    second = run_sweep(plan, out, backend=SERIAL)
    assert (second.ran, second.skipped) == (plan.total_trials - 3, 3)
    after = _lines(out)
    assert after[:4] == before  # the rows of the first run are kept as they were
    assert len(after) == 1 + plan.total_trials and len(set(_keys(after))) == plan.total_trials
    assert second.summary["complete"]
    assert len(list((out / "logs").glob("p*-t*.h5"))) == plan.total_trials
    third = run_sweep(plan, out, backend=SERIAL)  # nothing left to do
    assert (third.ran, third.skipped) == (0, plan.total_trials) and _lines(out) == after


class _StopAfter:
    """A progress tracker that interrupts the sweep (as Ctrl-C would) after k rows."""

    def __init__(self, k: int):
        self.k, self.seen, self.closed = k, 0, False

    def start(self, total, done, done_keys=()):
        self.total = total

    def advance(self, row):
        self.seen += 1
        if self.seen == self.k:
            raise KeyboardInterrupt

    def close(self):
        self.closed = True


@pytest.mark.parametrize("backend", [SERIAL, Backend("processes", 2)],
                         ids=["serial", "processes"])
@pytest.mark.slow
def test_an_interrupt_keeps_the_completed_rows_and_a_rerun_runs_the_others(tmp_path, backend):
    plan = small_plan()
    out = tmp_path / "s"
    tracker = _StopAfter(3)
    with pytest.raises(KeyboardInterrupt):
        run_sweep(plan, out, backend=backend, tracker=tracker)
    assert tracker.closed
    assert len(_lines(out)) == 1 + 3
    summary = json.loads((out / "summary.json").read_text())
    assert summary["complete"] is False and summary["trials"]["done"] == 3
    rerun = run_sweep(plan, out, backend=backend)
    assert (rerun.ran, rerun.skipped) == (plan.total_trials - 3, 3)
    assert not list((out / "logs").glob(".*"))  # logs of trials cut short are gone
    assert len(list((out / "logs").glob("p*-t*.h5"))) == plan.total_trials
    assert len(set(_keys(_lines(out)))) == plan.total_trials == len(_lines(out)) - 1


def test_a_torn_last_line_is_dropped_and_its_trial_run_again(tmp_path):
    plan = small_plan(logs=False)
    out = tmp_path / "s"
    run_sweep(plan, out, backend=SERIAL)
    whole = _lines(out)
    csv_path = out / "summary.csv"
    csv_path.write_bytes(csv_path.read_bytes()[:-9])  # a crash in mid-write
    again = run_sweep(plan, out, backend=SERIAL)
    assert (again.ran, again.skipped) == (1, plan.total_trials - 1)
    fixed = _lines(out)
    assert fixed[:-1] == whole[:-1] and _keys(fixed) == _keys(whole)
    assert fixed[-1].split(",")[:6] == whole[-1].split(",")[:6]  # same trial, same seed


def test_a_row_that_is_not_this_sweeps_trial_is_refused(tmp_path):
    plan = small_plan(logs=False, trials=1)
    out = tmp_path / "s"
    run_sweep(plan, out, backend=SERIAL)
    lines = _lines(out)
    fields = lines[1].split(",")
    fields[4] = "12345"  # another seed
    (out / "summary.csv").write_text("\n".join([lines[0], ",".join(fields), *lines[2:]]) + "\n")
    with pytest.raises(ParameterError, match="seed 12345.*is not a trial of this sweep"):
        run_sweep(plan, out, backend=SERIAL)


def test_other_settings_are_refused_unless_forced(tmp_path):
    plan = small_plan(trials=1)
    out = tmp_path / "s"
    run_sweep(plan, out, backend=SERIAL)
    (out / "notes.txt").write_text("mine")
    other = small_plan(trials=1, options={"particles": 30})
    with pytest.raises(ParameterError) as e:
        run_sweep(other, out, backend=SERIAL)
    assert "other settings (fixed.particles: 40 there, 30 now)" in str(e.value)
    assert "--force" in str(e.value)
    assert json.loads((out / MANIFEST).read_text())["settings"]["fixed"]["particles"] == 40
    forced = run_sweep(other, out, backend=SERIAL, force=True)
    assert (forced.ran, forced.skipped) == (other.total_trials, 0)
    assert json.loads((out / MANIFEST).read_text())["settings"]["fixed"]["particles"] == 30
    assert (out / "notes.txt").read_text() == "mine"  # only the sweep's own files go
    assert len(list((out / "logs").glob("*.h5"))) == other.total_trials
    for line in _lines(out)[1:]:  # outlets, inlet, in network: 30 chains
        assert sum(int(v) for v in line.split(",")[7:11]) == 30


def test_a_changed_grid_or_seed_is_other_settings(tmp_path):
    out = tmp_path / "s"
    run_sweep(small_plan(trials=1, logs=False), out, backend=SERIAL)
    for plan, why in [(small_plan(vary=("flow=0.004",), trials=1, logs=False), "axes"),
                      (small_plan(trials=1, logs=False, seed=5), "seed: 0 there, 5 now"),
                      (small_plan(trials=1, logs=True), "logs: false there, true now")]:
        with pytest.raises(ParameterError, match=why):
            SweepDir.same(out, plan.settings())
