"""Run a sweep plan into its folder, in one direction: plan, flows, trials, summary.

The order, each step handing its result to the next and none calling back into an earlier
one: ``executor.local_pool`` opens the sweep's workers (they start meanwhile); ``plan`` says
what to run (the caller made it: ``plan.make_plan``); ``flows`` says which flow fields are
missing, ``executor.run_tasks`` solves them on the workers (``worker.solve_flow_job``) and
``flows.check_points`` reads every field and checks every point; the folder says which trials
are done; ``executor.run_tasks`` runs the rest (``worker.run_job``), each row appended as it
comes; the summary is written last, also when the run is interrupted.

The terminal is the caller's: it passes ``say`` (status lines), ``progress`` (flow-solve lines)
and ``tracker`` (start(total, done, done_keys), advance(row), close()), all optional.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

from swarmcli.errors import DiskFullError, ParameterError, SwarmError
from swarmcli.fileio import temporaries
from swarmcli.session.settings import is_3d
from swarmcli.session.warm import KernelWarmup, announce
from swarmcli.sweep import executor, flows
from swarmcli.sweep.executor import Backend, choose, local_pool
from swarmcli.sweep.outputs import LOG_DIR, SweepDir, columns, rows_on_disk, summarize
from swarmcli.sweep.plan import PlannedPoint, SweepPlan
from swarmcli.sweep.worker import run_job, solve_flow_job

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
    is re-raised. A full disk or file-size limit (a log, a row, a summary) is a
    ``DiskFullError`` saying what is kept; the logs begun are removed. A local pool has no more
    workers than trials to run (``executor.capped``), and a scheduler is tried first
    (``executor.reach``).
    """
    t0 = time.perf_counter()
    settings = plan.settings()
    same = SweepDir.same(out, settings, force=force)  # refuse another sweep's folder early
    left = plan.total_trials - (rows_on_disk(out) if same else 0)
    backend = executor.capped(backend or choose(),
                              left if max_trials is None else min(left, max_trials))
    executor.reach(backend)  # a scheduler that is not there: before anything is prepared
    # one pool for the flow solves and the trials, its workers starting while we prepare
    try:
        with local_pool(backend if plan.points else Backend("serial", 1)) as pool:
            return _run(plan, settings, out, force, backend, pool, tracker, say, progress,
                        warn, max_trials, batch, t0)
    except DiskFullError:
        # the workers are stopped: the logs they had begun go, to give the room back
        if backend.kind != "dask" and plan.logs:
            for tmp in temporaries(Path(out) / LOG_DIR, "p*-t*.h5"):
                tmp.unlink(missing_ok=True)
        raise


def prepare(plan: SweepPlan, say: Callable[[str], None] | None = None,
            progress: Callable[[str], None] | None = None,
            warn: Callable[[str], None] | None = None,
            backend: Backend | None = None, pool=None,
            planned: Callable[[], None] | None = None) -> list[str]:
    """Solve (or find in the cache) every flow field of the plan, then build every point's
    trial once to check its network, goal, start and step length. Returns the outlets of the
    sweep's networks, in order.

    With a ``backend`` of several workers, the fields not in the cache (two at least) are
    solved in parallel on its workers first, each into the cache; else, and for the rest,
    one after another here (None: here, as one worker); ``pool``: the backend's open
    ``executor.local_pool``, if the caller holds one; ``planned``: called once the fields to
    solve are known (their networks rasterised), before any is solved."""
    flows.check_names(plan)  # goals and starts first: before any flow is solved
    groups = flows.field_groups(plan)
    solved: set[int] = set()
    solves = None
    if backend is not None and backend.kind != "serial":
        solves = flows.missing(groups, backend.workers, say, warn)
    if planned is not None:
        planned()
    # one field alone is solved here, with its progress lines
    if backend is not None and solves is not None and len(solves.jobs) >= 2:
        if say is not None:
            say(f"flow fields: {len(solves.jobs)} of {len(groups)} not in the cache; "
                f"solving them in parallel on {backend.describe()}")
        executor.run_tasks(solves.jobs, solve_flow_job, backend, solves, pool)
        solved = solves.in_cache()
        if say is not None and len(solved) < len(solves.done):
            from swarmcli.session.flowstore import cache_dir

            say(f"flow fields: {len(solves.done) - len(solved)} solved by the workers are "
                f"not in this machine's cache ({cache_dir()}); solving them here")
    outlets = flows.check_points(groups, solved, say, progress, warn)
    return [*outlets, *(name for name in flows.check_tube_points(plan, say)
                        if name not in outlets)]


def _run(plan: SweepPlan, settings: dict, out: str | Path, force: bool, backend: Backend,
         pool, tracker, say, progress, warn, max_trials: int | None, batch: bool,
         t0: float) -> SweepResult:
    # the kernels compile here, once, while the flow fields are solved; the workers load them.
    # They start once the networks are rasterised: the raster's own numba kernel would wait
    # behind their compile (numba compiles under one lock), and with it every flow solve.
    started: list[KernelWarmup] = []

    def start_kernels() -> None:  # the 2-D kernels; a 3-D plan's are loaded by its check
        flat = [p.settings for p in plan.points if not is_3d(p.settings)]
        if flat:
            started.append(KernelWarmup(flat))

    outlets = prepare(plan, say, progress, warn, backend=backend, pool=pool,
                      planned=start_kernels)
    kernels = started[0] if started else None
    if kernels is not None:
        announce(kernels, None if say is None else
                 (lambda text: say(text.rstrip("\n").removeprefix("swarm: "))))
    try:
        folder = SweepDir.open(out, settings, columns([a.key for a in plan.axes], outlets),
                               {p.point.index: p.point.values for p in plan.points}, force,
                               plan.logs)
    except DiskFullError as e:
        raise DiskFullError(f"{e}; no trial was run") from None
    seeds = {p.point.index: plan.seeds(p) for p in plan.points}
    done = folder.completed()
    _check_rows(seeds, done, folder)
    prepare_s = time.perf_counter() - t0
    skipped = len(done)
    todo, budget = [], max_trials
    for p in plan.points:
        left = [(i, s) for i, s in seeds[p.point.index] if (p.point.index, i) not in done]
        if budget is not None:
            left, budget = left[:budget], budget - len(left[:budget])
        if left:
            todo.append((p, left))
    share = max(1, math.ceil(sum(len(t) for _, t in todo)
                             / (JOBS_PER_WORKER * max(1, backend.workers))))
    log_dir = str(folder.log_dir.resolve()) if plan.logs else None
    jobs = []
    for p, left in todo:
        size = _job_size(plan, p, backend, share)
        jobs += [plan.job(p, left[k:k + size], log_dir, batch=batch)
                 for k in range(0, len(left), size)]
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

    def finish(failed: bool) -> dict:
        """summary.json for the rows on disk; after a failure, one that cannot be written is
        removed (summary.csv is the record) and the first error is the one raised."""
        elapsed = time.perf_counter() - t1
        if tracker is not None:
            tracker.close()
        summary = summarize(plan, done)
        summary["last_run"] = {"trials_run": ran, "trials_skipped": skipped,
                               "simulated_s": simulated,
                               "elapsed_s": elapsed, "prepare_s": prepare_s,
                               "backend": backend.describe()}
        if not failed:
            try:
                folder.write_summary(summary)
            except DiskFullError as e:  # the old one, if any, is not this folder's state
                folder.drop_summary()
                raise DiskFullError(f"{e}; {_kept(plan, done, folder, 'write it')}") from None
            return summary
        try:
            folder.write_summary(summary)
        except (SwarmError, OSError):
            folder.drop_summary()
        return summary

    try:
        if say is not None and jobs:
            to_run = sum(len(j.trials) for j in jobs)
            say(f"running {to_run} of {plan.total_trials} trials on {backend.describe()}"
                + (f" ({skipped} done already)" if skipped else ""))
        if jobs:
            executor.run_tasks(jobs, run_job, backend, on_rows, pool)
        elif pool is not None:
            pool.terminate()  # nothing left to run: the workers need not finish starting
    except BaseException as e:
        finish(failed=True)
        if isinstance(e, DiskFullError):  # a trial's log or a row found no room
            raise DiskFullError(f"{e}; the sweep stopped: "
                                f"{_kept(plan, done, folder, 'resume')}") from None
        raise
    summary = finish(failed=False)
    elapsed = summary["last_run"]["elapsed_s"]
    return SweepResult(folder.root, summary, ran, simulated, skipped, elapsed, prepare_s, done)


def _kept(plan: SweepPlan, done: dict, folder: SweepDir, then: str) -> str:
    """What a sweep stopped for want of room keeps, and how to go on."""
    return (f"{len(done)} of {plan.total_trials} trials are done and kept in "
            f"{folder.csv_path}; free some room and run the same command again to {then}")


def _job_size(plan: SweepPlan, p: PlannedPoint, backend: Backend, share: int) -> int:
    """The trials of point ``p`` per job. On the GPU without logs, the whole point: its trials
    run as one batch. Serially, one trial: each row is kept as it finishes. On a cluster of
    unknown size (or the GPU with logs), the whole point: each worker prepares a point's flow
    once. Else ``share``, for about JOBS_PER_WORKER jobs per local worker or more, so that rows
    come back steadily and Ctrl-C loses little."""
    cuda = p.settings.backend == "cuda"
    if cuda and not plan.logs:
        return plan.trials
    if backend.kind == "serial":
        return 1
    if cuda or not backend.workers:
        return plan.trials
    return share


def _check_rows(seeds: dict[int, list[tuple[int, int]]], done: dict, folder: SweepDir) -> None:
    """Rows on disk must be trials of this plan, with this plan's seeds."""
    seed_of = {(point, i): s for point, pairs in seeds.items() for i, s in pairs}
    for key, row in done.items():
        if seed_of.get(key) != row["seed"]:
            raise ParameterError(f"{folder.csv_path}: the row of point {key[0]} trial "
                                 f"{key[1]} (seed {row['seed']}) is not a trial of this sweep; "
                                 "allowed: rows this sweep wrote (or --force to start over)")
