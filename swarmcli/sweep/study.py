"""Run a sweep plan into its folder: prepare the flows, skip what is done, run the rest, sum up.

The terminal is the caller's: it passes ``say`` (status lines), ``progress`` (flow-solve lines)
and ``tracker`` (start(total, done, done_keys), advance(row), close()), all optional.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

from swarmcli.errors import ParameterError
from swarmcli.session.warm import KernelWarmup, announce
from swarmcli.sweep.executor import Backend, choose, local_pool, run_jobs
from swarmcli.sweep.outputs import SweepDir, columns, summarize
from swarmcli.sweep.plan import SweepPlan, prepare

JOBS_PER_WORKER = 8


@dataclass(frozen=True)
class SweepResult:
    folder: Path
    summary: dict
    ran: int  # trials run by this call
    simulated_s: float  # their simulated time
    skipped: int  # trials found complete in the folder
    elapsed_s: float  # wall time of the trials of this call (flow solves not included)
    prepare_s: float  # flow fields (solve or cache) and the check of every point
    rows: dict  # (point, trial) -> row: every trial the folder holds now, this call's too


def run_sweep(plan: SweepPlan, out: str | Path, *, force: bool = False,
              backend: Backend | None = None, tracker=None,
              say: Callable[[str], None] | None = None,
              progress: Callable[[str], None] | None = None,
              warn: Callable[[str], None] | None = None,
              max_trials: int | None = None, batch: bool = True) -> SweepResult:
    """Run the trials of ``plan`` that ``out`` does not hold yet (at most ``max_trials``).

    Without logs the trials of a job run as one batch (``worker.run_batch``; ``batch=False``:
    one after the other, as bench/sweep.py's baseline), with the same rows either way.

    Each row is appended to summary.csv as its trial finishes; summary.json is written at
    the end, also when the run is interrupted (then ``complete`` is false) and the exception
    is re-raised.
    """
    backend = backend or choose()
    t0 = time.perf_counter()
    SweepDir.same(out, plan.settings(), force=force)  # refuse another sweep's folder early
    # one pool for the flow solves and the trials, its workers starting while we prepare
    with local_pool(backend if plan.points else Backend("serial", 1)) as pool:
        return _run(plan, out, force, backend, pool, tracker, say, progress, warn,
                    max_trials, batch, t0)


def _run(plan: SweepPlan, out: str | Path, force: bool, backend: Backend, pool, tracker,
         say, progress, warn, max_trials: int | None, batch: bool, t0: float) -> SweepResult:
    # the kernels compile here, once, while the flow fields are prepared; the workers load them
    kernels = KernelWarmup([p.settings for p in plan.points]) if plan.points else None
    outlets = prepare(plan, say, progress, warn, backend=backend, pool=pool)
    if kernels is not None:
        announce(kernels, None if say is None else
                 (lambda text: say(text.rstrip("\n").removeprefix("swarm: "))))
    folder = SweepDir.open(out, plan.settings(), columns([a.key for a in plan.axes], outlets),
                           {p.point.index: p.point.values for p in plan.points}, force,
                           plan.logs)
    done = folder.completed()
    _check_rows(plan, done, folder)
    prepare_s = time.perf_counter() - t0
    skipped = len(done)
    todo, budget = [], max_trials
    for p in plan.points:
        left = [(i, s) for i, s in plan.seeds(p) if (p.point.index, i) not in done]
        if budget is not None:
            left, budget = left[:budget], budget - len(left[:budget])
        if left:
            todo.append((p, left))
    # Jobs of whole points, or smaller ones when there are few trials per local worker (about
    # 8 jobs per worker or more), so that rows come back steadily and Ctrl-C loses little. On
    # a cluster of unknown size, whole points: each worker prepares a point's flow once. On
    # the GPU, whole points too: a point's trials run as one batch.
    size = plan.trials
    if backend.workers and not any(p.settings.backend == "cuda" for p in plan.points):
        size = max(1, math.ceil(sum(len(t) for _, t in todo)
                                / (JOBS_PER_WORKER * backend.workers)))
    log_dir = str(folder.log_dir.resolve()) if plan.logs else None
    jobs = [plan.job(p, left[k:k + size], log_dir, batch=batch)
            for p, left in todo for k in range(0, len(left), size)]
    if tracker is not None:
        tracker.start(plan.total_trials, skipped, list(done))
    ran, simulated = 0, 0.0

    def on_rows(rows: list[dict]) -> None:
        nonlocal ran, simulated
        for row in rows:
            folder.append(row)
            done[(row["point"], row["trial"])] = row
            ran += 1
            simulated += row["duration_s"]
            if tracker is not None:
                tracker.advance(row)

    t1 = time.perf_counter()
    try:
        if say is not None and jobs:
            left = sum(len(j.trials) for j in jobs)
            say(f"running {left} of {plan.total_trials} trials on {backend.describe()}"
                + (f" ({skipped} done already)" if skipped else ""))
        if jobs:
            run_jobs(jobs, backend, on_rows, pool)
        elif pool is not None:
            pool.terminate()  # nothing left to run: the workers need not finish starting
    finally:
        elapsed = time.perf_counter() - t1
        if tracker is not None:
            tracker.close()
        summary = summarize(plan, done)
        summary["last_run"] = {"trials_run": ran, "trials_skipped": skipped,
                               "simulated_s": simulated,
                               "elapsed_s": elapsed, "prepare_s": prepare_s,
                               "backend": backend.describe()}
        folder.write_summary(summary)
    return SweepResult(folder.root, summary, ran, simulated, skipped, elapsed, prepare_s, done)


def _check_rows(plan: SweepPlan, done: dict, folder: SweepDir) -> None:
    """Rows on disk must be trials of this plan, with this plan's seeds."""
    seeds = {(p.point.index, i): s for p in plan.points for i, s in plan.seeds(p)}
    for key, row in done.items():
        if seeds.get(key) != row["seed"]:
            raise ParameterError(f"{folder.csv_path}: the row of point {key[0]} trial "
                                 f"{key[1]} (seed {row['seed']}) is not a trial of this sweep; "
                                 "allowed: rows this sweep wrote (or --force to start over)")
