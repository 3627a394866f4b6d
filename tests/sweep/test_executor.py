"""Backends: the same rows serially, in a process pool and on a real Dask LocalCluster."""

from __future__ import annotations

import csv
import sys

import pytest

from swarmcli.errors import ParameterError, SwarmError
from swarmcli.sweep.executor import Backend, choose, cores
from swarmcli.sweep.study import run_sweep
from tests.sweep.conftest import small_plan


def _deterministic(summary: dict) -> dict:
    """A summary without wall times and the record of the run."""
    out = {k: v for k, v in summary.items() if k not in ("wall_s", "last_run")}
    out["points"] = [{k: v for k, v in p.items() if k != "wall_s"} for p in summary["points"]]
    return out


def _rows(folder) -> list[dict]:
    with open(folder / "summary.csv", newline="") as f:
        rows = [{k: v for k, v in r.items() if k != "wall_s"} for r in csv.DictReader(f)]
    return sorted(rows, key=lambda r: (int(r["point"]), int(r["trial"])))


def test_serial_two_processes_and_dask_give_the_same_results(tmp_path):
    plan = small_plan(logs=False)
    results = {}
    for name, backend in [("serial", Backend("serial", 1)),
                          ("processes", Backend("processes", 2)),
                          ("dask", Backend("dask", 2, "local"))]:
        r = run_sweep(plan, tmp_path / name, backend=backend)
        assert r.ran == plan.total_trials == 8 and r.summary["complete"]
        assert r.summary["last_run"]["backend"] == backend.describe()
        results[name] = r
    serial = _deterministic(results["serial"].summary)
    assert [p["trials"] for p in serial["points"]] == [2, 2, 2, 2]
    means = [p["success_percent"]["mean"] for p in serial["points"]]
    assert len(set(means)) > 1  # the points differ: the comparison below means something
    for name in ("processes", "dask"):
        assert _deterministic(results[name].summary) == serial, name
        assert _rows(tmp_path / name) == _rows(tmp_path / "serial"), name


def test_choose_reads_workers_scheduler_and_dask():
    assert choose(1) == Backend("serial", 1)
    assert choose(3) == Backend("processes", 3)
    assert choose() == (Backend("serial", 1) if cores() == 1 else
                        Backend("processes", cores()))
    assert choose(2, dask="local") == Backend("dask", 2, "local")
    assert choose(scheduler="tcp://10.0.0.1:8786").scheduler == "tcp://10.0.0.1:8786"
    for kw, words in [({"workers": 0}, "at least 1"),
                      ({"scheduler": "tcp://h:1", "dask": "local"}, "exclude each other"),
                      ({"dask": "remote"}, "allowed: local"),
                      ({"scheduler": "localhost"}, "tcp://HOST:8786")]:
        with pytest.raises(ParameterError, match=words):
            choose(**kw)


def test_without_dask_the_message_says_what_to_install(tmp_path, monkeypatch):
    monkeypatch.setitem(sys.modules, "dask.distributed", None)  # import fails
    with pytest.raises(SwarmError, match=r"install it with: pip install 'swarmcli\[cluster\]'"):
        run_sweep(small_plan(logs=False), tmp_path / "s", backend=Backend("dask", 2, "local"))


def test_an_unreachable_scheduler_is_one_line(tmp_path, monkeypatch):
    monkeypatch.setattr("swarmcli.sweep.executor.CONNECT_TIMEOUT_S", 1)
    with pytest.raises(SwarmError, match="--scheduler tcp://127.0.0.1:9: cannot connect"):
        run_sweep(small_plan(logs=False, trials=1), tmp_path / "s",
                  backend=choose(scheduler="tcp://127.0.0.1:9"))
