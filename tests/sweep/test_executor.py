"""Backends: the same rows serially, in a process pool and on a real Dask LocalCluster,
through one loop (executor.run_tasks) for flow solves and trials alike."""

from __future__ import annotations

import ast
import csv
import os
import sys
from importlib import resources

import numpy as np
import pytest

from swarmcli.core.flow import fem
from swarmcli.errors import ParameterError, SwarmError
from swarmcli.sweep import executor, flows
from swarmcli.sweep.executor import Backend, choose, cores
from swarmcli.sweep.study import run_sweep
from swarmcli.sweep.worker import FlowJob, run_job, solve_flow_job
from tests.sweep import jobs as test_jobs
from tests.sweep.conftest import small_plan

BACKENDS = [Backend("serial", 1), Backend("processes", 2), Backend("dask", 2, "local")]
IDS = ["serial", "processes", "dask"]


def _deterministic(summary: dict) -> dict:
    """A summary without wall times and the record of the run."""
    out = {k: v for k, v in summary.items() if k not in ("wall_s", "last_run")}
    out["points"] = [{k: v for k, v in p.items() if k != "wall_s"} for p in summary["points"]]
    return out


def _rows(folder) -> list[dict]:
    with open(folder / "summary.csv", newline="") as f:
        rows = [{k: v for k, v in r.items() if k != "wall_s"} for r in csv.DictReader(f)]
    return sorted(rows, key=lambda r: (int(r["point"]), int(r["trial"])))


@pytest.mark.slow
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
    with pytest.raises(ParameterError, match="--scheduler tcp://127.0.0.1:9: cannot connect"):
        run_sweep(small_plan(logs=False, trials=1), tmp_path / "s",
                  backend=choose(scheduler="tcp://127.0.0.1:9"))
    assert not (tmp_path / "s").exists()  # refused before the folder or a flow field


@pytest.mark.parametrize("address, words", [
    ("tcp://127.0.0.1:1", "cannot connect ("),
    ("tcp://127.0.0.1", "no host and port"),
    ("tcp://127.0.0.1:99999", "Port out of range"),
])
def test_reach_refuses_a_scheduler_address_where_none_listens(address, words):
    with pytest.raises(ParameterError, match=r"allowed: the address of a running") as e:
        executor.reach(choose(scheduler=address), timeout_s=1)
    assert str(e.value).startswith(f"--scheduler {address}: ") and words in str(e.value)


def test_reach_lets_a_listening_scheduler_port_through():
    import socket

    with socket.create_server(("127.0.0.1", 0)) as server:
        port = server.getsockname()[1]
        executor.reach(choose(scheduler=f"tcp://127.0.0.1:{port}"), timeout_s=1)
    executor.reach(choose(dask="local", workers=2))  # nothing to reach: no error


def test_capped_gives_no_more_local_workers_than_jobs():
    assert executor.capped(Backend("processes", 6), 1) == Backend("serial", 1)
    assert executor.capped(Backend("processes", 6), 0) == Backend("serial", 1)
    assert executor.capped(Backend("processes", 6), 4) == Backend("processes", 4)
    assert executor.capped(Backend("processes", 2), 9) == Backend("processes", 2)
    dask = Backend("dask", 6, "local")
    assert executor.capped(dask, 1) == dask


def test_a_resumed_sweep_opens_a_pool_only_as_large_as_the_trials_left(tmp_path, monkeypatch):
    from swarmcli.sweep import study

    opened = []

    def spy(backend):
        opened.append(backend)
        return executor.local_pool(backend)

    monkeypatch.setattr(study, "local_pool", spy)
    plan = small_plan(vary=("flow=0.004,0.008",), trials=2, logs=False)
    out = tmp_path / "s"
    run_sweep(plan, out, backend=Backend("serial", 1), max_trials=3)
    run_sweep(plan, out, backend=Backend("processes", 6))  # one trial left
    assert opened[-1] == Backend("serial", 1)
    assert len((out / "summary.csv").read_text().splitlines()) == 1 + 4


@pytest.mark.slow
def test_the_one_loop_gives_the_same_flows_and_rows_on_every_backend(tmp_path, monkeypatch):
    """Flow jobs and trial jobs through executor.run_tasks alone: each backend solves the
    fields into an empty cache of its own, then runs the trials on them."""
    plan = small_plan(vary=("flow=0.004,0.008",), trials=2, logs=False,
                      options={"flow_model": "stokes", "mesh_size": 0.2})
    flow_jobs = [FlowJob(k, g[0].settings) for k, g in enumerate(flows.field_groups(plan), 1)]
    trial_jobs = [plan.job(p, plan.seeds(p), None) for p in plan.points]
    got = {}
    for name, backend in zip(IDS, BACKENDS, strict=True):
        cache = tmp_path / name
        monkeypatch.setenv("SWARM_CACHE_DIR", str(cache))  # the workers, started later, too
        records: list[dict] = []
        rows: list[dict] = []
        executor.run_tasks(flow_jobs, solve_flow_job, backend, records.append)
        if name == "serial":  # a flow worker keeps its mesh's matrices for its next solve
            assert fem._LAST_SETUP.setup is not None
        executor.run_tasks(trial_jobs, run_job, backend, rows.extend)
        if name == "serial":  # ... until its trials begin
            assert fem._LAST_SETUP.setup is None and not fem._LAST_SETUP.keep
        pids = {r["pid"] for r in records}
        assert (pids == {os.getpid()}) == (name == "serial"), name  # where they ran
        records = sorted(({k: r[k] for k in ("index", "key", "solved", "error", "warnings")}
                          for r in records), key=lambda r: r["index"])
        assert [(r["index"], r["solved"], r["error"]) for r in records] == [
            (1, True, None), (2, True, None)], name
        fields = {}
        for path in sorted((cache / "flow").glob("*.npz")):
            with np.load(path) as npz:
                fields[path.name] = {k: npz[k] for k in npz.files  # not its date
                                     if npz[k].dtype.kind in "biuf"}
        assert len(fields) == 2, name
        rows = sorted(({k: v for k, v in r.items() if k != "wall_s"} for r in rows),
                      key=lambda r: (r["point"], r["trial"]))
        got[name] = records, fields, rows
    serial_records, serial_fields, serial_rows = got["serial"]
    assert len({r["seed"] for r in serial_rows}) == 4  # four trials, four seeds
    assert all(any(a.size > 1 and np.abs(a).max() > 0 for a in arrays.values())
               for arrays in serial_fields.values())  # solved fields, not empty files
    for name in IDS[1:]:
        records, fields, rows = got[name]
        assert records == serial_records, name
        assert fields.keys() == serial_fields.keys(), name
        for file, arrays in fields.items():
            for k, a in arrays.items():
                assert np.array_equal(a, serial_fields[file][k]), (name, file, k)
        assert rows == serial_rows, name


@pytest.mark.parametrize("backend", BACKENDS, ids=IDS)
def test_an_exception_in_the_callback_stops_the_other_jobs(tmp_path, backend):
    """Ctrl-C in the callback (as the progress tracker would raise it) ends the run: no
    later result, and the jobs not yet done are not run to the end."""
    jobs = [(str(tmp_path / f"done-{k}"), 0.3) for k in range(12)]
    seen: list[str] = []

    def on_result(path: str) -> None:
        seen.append(path)
        raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        executor.run_tasks(jobs, test_jobs.marked, backend, on_result)
    assert len(seen) == 1
    finished = list(tmp_path.glob("done-*"))
    if backend.kind == "serial":
        assert [str(p) for p in finished] == seen == [jobs[0][0]]  # in order, the first only
    else:  # a pool closed normally, or Dask futures left alone, would finish all twelve
        assert 1 <= len(finished) < len(jobs)


@pytest.mark.parametrize("backend", BACKENDS[1:], ids=IDS[1:])
def test_local_workers_get_their_share_of_the_cores_as_numba_threads(backend):
    import numba

    got: list[int] = []
    executor.run_tasks([0, 1], test_jobs.numba_threads, backend, got.append)
    assert got == [min(max(1, cores() // 2), numba.config.NUMBA_NUM_THREADS)] * 2


@pytest.mark.parametrize("backend", BACKENDS[1:], ids=IDS[1:])
def test_local_workers_run_their_blas_on_their_share_of_the_cores(backend, monkeypatch):
    """Two workers on this machine: each one's BLAS (numpy's, scipy's) on cores // 2 threads,
    not on every core (their FEM solves would oversubscribe the cores); the parent's own
    environment is left as it was (Dask's nannies write theirs into it: put back), and a BLAS
    thread count the user set is kept."""
    for name in executor.BLAS_THREADS:
        monkeypatch.delenv(name, raising=False)
    before = dict(os.environ)
    got: list[list[int]] = []
    executor.run_tasks([0, 1], test_jobs.blas_threads, backend, got.append)
    assert got == [[max(1, cores() // 2)]] * 2
    assert dict(os.environ) == before
    if backend.kind == "processes":
        monkeypatch.setenv("OPENBLAS_NUM_THREADS", "3")
        got.clear()
        executor.run_tasks([0, 1], test_jobs.blas_threads, backend, got.append)
        # OpenBLAS takes at most one thread a core
        assert got == [[min(3, cores())]] * 2 and os.environ["OPENBLAS_NUM_THREADS"] == "3"


def _sweep_imports(module: str) -> set[str]:
    """The sweep modules that swarmcli.sweep.MODULE imports, at the top or inside a function."""
    tree = ast.parse(resources.files("swarmcli.sweep").joinpath(f"{module}.py").read_text())
    out = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom) and node.module == "swarmcli.sweep":
            out |= {a.name for a in node.names}
        elif isinstance(node, ast.ImportFrom) and (node.module or "").startswith(
                "swarmcli.sweep."):
            out.add(node.module.removeprefix("swarmcli.sweep."))
        elif isinstance(node, ast.Import):
            out |= {a.name.removeprefix("swarmcli.sweep.") for a in node.names
                    if a.name.startswith("swarmcli.sweep.")}
    return out


def test_the_sweep_runs_one_way_through_one_loop():
    """plan (what to run) and flows (which fields) know no executor; the worker (how one job
    runs) and the executor (where jobs run) know no other part of the sweep; the study
    drives them. Jobs go to a pool or a cluster in one function only: run_tasks."""
    assert _sweep_imports("executor") == set()
    assert _sweep_imports("worker") == set()
    assert _sweep_imports("plan") <= {"grid", "worker"}
    assert _sweep_imports("flows") <= {"plan", "worker"}
    assert {"executor", "flows", "plan", "worker"} <= _sweep_imports("study")
    tree = ast.parse(resources.files("swarmcli.sweep").joinpath("executor.py").read_text())
    senders = {f.name for f in ast.walk(tree) if isinstance(f, ast.FunctionDef)
               for node in ast.walk(f) if isinstance(node, ast.Attribute)
               and node.attr in ("imap_unordered", "map", "submit", "apply_async")}
    assert senders == {"run_tasks"}


def test_a_local_dask_cluster_leaves_port_8787_alone():
    """With 8787 taken (a user's dashboard, another sweep's cluster), a sweep's LocalCluster
    starts on a free port without a warning: it has no dashboard to offer there."""
    import socket
    import warnings

    with socket.socket() as taken:
        try:
            taken.bind(("", 8787))
        except OSError:
            pytest.skip("port 8787 is in use here already")
        taken.listen()
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            got: list[int] = []
            executor.run_tasks([1], test_jobs.numba_threads, Backend("dask", 1, "local"),
                               got.append)
    assert len(got) == 1 and got[0] >= 1  # the job ran on the cluster
    assert not [w for w in caught if "already in use" in str(w.message)]
