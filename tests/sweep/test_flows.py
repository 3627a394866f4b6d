"""Cold sweeps: the flow fields a sweep lacks are solved in parallel on its workers, once per
cache key, into the shared cache; the rows equal those of a serial run."""

from __future__ import annotations

import csv
import os
import re
import shutil

import pytest

from swarmcli.core.flow import fem
from swarmcli.errors import FlowFieldError
from swarmcli.session import flowstore
from swarmcli.sweep import executor, flows
from swarmcli.sweep.executor import Backend
from swarmcli.sweep.study import prepare, run_sweep
from swarmcli.sweep.worker import raster_of, solve_flow_job
from tests.sweep.conftest import small_plan

# Navier-Stokes in the y network on a coarse mesh: about a second a solve
NS = dict(flow_model="navier-stokes", mesh_size=0.2)
SOLVED = re.compile(r"flow field (\d+)/(\d+)(?: \(and (.+), the same field\))?: "
                    r"navier-stokes at ([0-9.]+) m/s(?: \(mesh [0-9.]+ mm\))? in \S+: "
                    r"solved in [0-9.]+ s by worker process (\d+): \d+ Newton steps from (.+)$")


@pytest.fixture
def cache(tmp_path, monkeypatch):
    """An empty cache of this test's own (the workers, spawned later, inherit it), and none of
    the fields an earlier test of this process prepared kept in memory (worker.prepared's)."""
    from collections import OrderedDict

    from swarmcli.sweep import worker

    folder = tmp_path / "cache"
    monkeypatch.setenv("SWARM_CACHE_DIR", str(folder))
    monkeypatch.setattr(worker, "_flows", OrderedDict())
    return folder / "flow"


def _plan(flows=("0.004", "0.008", "0.012"), **kw):
    return small_plan(vary=(f"flow={','.join(flows)}", "gradient-limit=200,800"), trials=2,
                      options=NS, logs=False, **kw)


def _rows(folder) -> list[dict]:
    with open(folder / "summary.csv", newline="") as f:
        rows = [{k: v for k, v in r.items() if k != "wall_s"} for r in csv.DictReader(f)]
    return sorted(rows, key=lambda r: (int(r["point"]), int(r["trial"])))


@pytest.mark.parametrize("backend", [Backend("processes", 2), Backend("dask", 2, "local")],
                         ids=["processes", "dask"])
@pytest.mark.slow
def test_uncached_flows_are_solved_in_parallel_by_two_workers(tmp_path, cache, backend):
    plan = _plan()
    lines: list[str] = []
    prepare(plan, lines.append, backend=backend)
    assert lines[0] == ("flow fields: 3 of 3 not in the cache; solving them in parallel on "
                        f"{backend.describe()}")
    solved = [SOLVED.match(line) for line in lines[1:4]]
    assert all(solved), lines
    assert sorted(m[4] for m in solved) == ["0.004", "0.008", "0.012"]
    pids = {int(m[5]) for m in solved}
    assert len(pids) == 2 and os.getpid() not in pids  # two worker processes did the solves
    # 0.004 goes out first (from Stokes: nothing is nearer); the runs 0.004-0.008 and 0.012
    # are taken in turns, so a worker's second solve starts from a solved neighbour (in its
    # memory, or the other worker's in the cache)
    starts = {m[4]: m[6] for m in solved}
    assert starts["0.004"] == "Stokes"
    # (with a secant step from a second neighbour, as the workers' timing decides)
    neighbour = (r"the field at 0\.0(04|08|12) m/s \((in memory|from the cache)\)"
                 r"(, extrapolated from 0\.0(04|08|12) m/s \((in memory|from the cache)\))?")
    assert any(re.fullmatch(neighbour, starts[v]) for v in ("0.008", "0.012")), starts
    assert lines[4:] == []  # the checks read the cache and say nothing more
    assert len(list(cache.glob("*.npz"))) == 3 and not list(cache.glob(".*"))

    # the rows are those of a serial run, whose fields are solved here, one after another
    parallel = run_sweep(plan, tmp_path / "parallel", backend=backend)
    shutil.rmtree(cache)
    lines = []
    prepare(plan, lines.append, backend=Backend("serial", 1))
    assert [line for line in lines if "flow field" in line] == [
        f"flow field {k}/3: navier-stokes at {v} m/s in y" for k, v in
        enumerate(["0.004", "0.008", "0.012"], 1)]
    serial = run_sweep(plan, tmp_path / "serial", backend=Backend("serial", 1))
    assert parallel.ran == serial.ran == 12
    assert _rows(tmp_path / "parallel") == _rows(tmp_path / "serial")


def test_one_solve_per_cache_key_and_cached_fields_are_not_solved(tmp_path, cache):
    """The y network by name and by its file are two networks of the sweep, one cache key."""
    from importlib import resources

    copy = tmp_path / "y-copy.json"
    copy.write_text(resources.files("swarmcli.networks").joinpath("y.json").read_text())
    plan = small_plan(vary=(f"network=y,{copy}", "flow=0.004,0.008,0.012"), trials=1,
                      options={**NS, "network": None}, logs=False)
    solved = plan.points[0].settings  # network y at 0.004 m/s: in the cache already
    flowstore.cached_flow(raster_of(solved), flowstore.spec_of(solved))
    lines: list[str] = []
    prepare(plan, lines.append, backend=Backend("processes", 2))
    assert lines[0].startswith("flow fields: 2 of 6 not in the cache; solving them in parallel")
    done = [SOLVED.match(line) for line in lines if SOLVED.match(line)]
    # one solve each, for both networks
    assert sorted((m[1], m[3], m[4]) for m in done) == [("2", "5/6", "0.008"),
                                                        ("3", "6/6", "0.012")]
    assert len(list(cache.glob("*.npz"))) == 3
    # the fields in the cache before (both networks' 0.004) are said as today
    assert [line for line in lines[1:] if not SOLVED.match(line)] == [
        "flow field 1/6: navier-stokes at 0.004 m/s in y",
        f"flow field 4/6: navier-stokes at 0.004 m/s in {copy}"]


def test_one_worker_or_one_missing_field_solves_here_as_before(cache):
    plan = _plan(flows=("0.004", "0.008"))
    flowstore.cached_flow(raster_of(plan.points[0].settings),
                          flowstore.spec_of(plan.points[0].settings))
    lines: list[str] = []
    progress: list[str] = []
    prepare(plan, lines.append, progress.append, backend=Backend("processes", 2))
    assert lines == ["flow field 1/2: navier-stokes at 0.004 m/s in y",
                     "flow field 2/2: navier-stokes at 0.008 m/s in y"]
    assert any(p.startswith("flow field from the cache") for p in progress)
    assert any(p.startswith("starting Newton from the solution at 0.004 m/s") for p in progress)


def test_a_failed_solve_names_its_point(cache, monkeypatch):
    monkeypatch.setattr(fem, "NEWTON_MAX_STEPS", 1)
    plan = _plan(flows=("0.03", "0.06"))
    solves = flows.missing(flows.field_groups(plan))
    assert [job.index for job in solves.jobs] == [1, 2]  # one field per speed
    with pytest.raises(FlowFieldError, match=r"^sweep point flow=0.03 gradient-limit=200: the "
                       r"Navier-Stokes solve did not converge"):
        # the record's error, raised by the callback with its point; serially, in this
        # process: the patch holds
        executor.run_tasks(solves.jobs, solve_flow_job, Backend("serial", 1), solves)


def test_the_solves_go_out_as_runs_of_neighbouring_speeds():
    """Seven speeds (given out of order) on two workers: runs 0-3 and 4-6, taken in turns."""
    plan = _plan(flows=[f"{0.002 * k:g}" for k in (3, 1, 7, 2, 5, 4, 6)])
    first = {f"key{k}": (plan.points[2 * i], float(k))
             for i, k in enumerate((3, 1, 7, 2, 5, 4, 6))}
    assert flows.continuation_order(first, 2) == [f"key{k}" for k in (1, 5, 2, 6, 3, 7, 4)]
    assert flows.continuation_order(first, 1) == [f"key{k}" for k in range(1, 8)]
    assert flows.continuation_order(first, 9) == [f"key{k}" for k in range(1, 8)]


def test_a_cold_sweep_solves_and_runs_on_one_pool_of_workers(tmp_path, cache, monkeypatch):
    """One pool for the whole sweep (executor.local_pool), opened before the flows are
    prepared: the same worker processes solve the missing fields and then run the trials,
    both through the one loop (executor.run_tasks), in that order."""
    from swarmcli.sweep import study

    opened, ran = [], []
    real_pool, real_run = executor.local_pool, executor.run_tasks

    def counted(backend):
        opened.append(backend.kind)
        return real_pool(backend)

    def run_tasks(jobs, fn, backend, on_result, pool=None):
        ran.append((fn.__name__, len(jobs), pool is not None))
        return real_run(jobs, fn, backend, on_result, pool)

    monkeypatch.setattr(executor, "local_pool", counted)  # what run_tasks would open
    monkeypatch.setattr(study, "local_pool", counted)
    monkeypatch.setattr(executor, "run_tasks", run_tasks)
    lines: list[str] = []
    result = run_sweep(_plan(flows=("0.004", "0.008")), tmp_path / "out",
                       backend=Backend("processes", 2), say=lines.append)
    assert opened == ["processes"]  # once, by the sweep: neither the solves nor the trials
    #                                 opened a pool of their own
    # the two fields, then the 8 trials (as 8 jobs: about 8 per worker), on the sweep's pool
    assert ran == [("solve_flow_job", 2, True), ("run_job", 8, True)]
    assert result.ran == 8
    solvers = {int(m[5]) for m in map(SOLVED.match, lines) if m}
    # solved in the pool's workers, not here; by one worker or both (a worker still starting
    # when the first solve is done may find the second taken: the pool decides)
    assert 1 <= len(solvers) <= 2 and os.getpid() not in solvers
