"""Where a sweep's jobs run: in this process, in a local process pool, or on a Dask cluster.

This is the only module that imports dask. Jobs are ``worker.PointJob``s (the trials of one grid
point); every backend runs the same function on them, so the same seeds give the same rows
serially, in parallel and on a cluster. Before them, ``solve_flows`` solves the flow fields a
sweep lacks (``worker.FlowJob``s) on the same kind of workers, each into the shared cache. A
pool's processes start by spawning (no fork of a parent that holds threads) and ignore SIGINT,
so Ctrl-C reaches only the parent, which stops them; numba gets cores / processes threads in
each. A sweep opens one pool for all its work (``local_pool``) before it prepares anything, so
that the workers start (import, and load the kernels where numba's cache holds them) while
the parent reads or solves the flow fields, and the flow solves and the trials share them.
"""

from __future__ import annotations

import contextlib
import os
from collections.abc import Callable, Iterable, Iterator
from dataclasses import dataclass, replace
from typing import Any

from swarmcli.errors import ParameterError, SwarmError
from swarmcli.sweep.worker import FlowJob, PointJob, run_job, solve_flow_job

OnRows = Callable[[list[dict]], None]
OnSolved = Callable[[FlowJob, dict], None]
CONNECT_TIMEOUT_S = 10  # to reach a Dask scheduler


def cores() -> int:
    """The cores this process may run on."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # not on Linux
        return os.cpu_count() or 1


@dataclass(frozen=True)
class Backend:
    """serial (in this process), processes (a local pool) or dask (a cluster)."""

    kind: str
    workers: int
    scheduler: str | None = None  # dask: "local" (a LocalCluster) or the scheduler's address

    def describe(self) -> str:
        if self.kind == "serial":
            return "1 worker (in this process)"
        if self.kind == "processes":
            return f"{self.workers} worker processes"
        if self.scheduler == "local":
            return f"a local Dask cluster of {self.workers} workers"
        return f"the Dask cluster at {self.scheduler}"


def choose(workers: int | None = None, scheduler: str | None = None,
           dask: str | None = None) -> Backend:
    """The backend of --workers, --scheduler and --dask."""
    if workers is not None and workers < 1:
        raise ParameterError(f"--workers {workers}; allowed: at least 1")
    if scheduler is not None and dask is not None:
        raise ParameterError("--scheduler and --dask exclude each other: --scheduler uses a "
                             "running cluster, --dask local starts one")
    if dask is not None and dask != "local":
        raise ParameterError(f"--dask {dask!r}; allowed: local (or --scheduler tcp://HOST:PORT "
                             "for a running cluster)")
    if scheduler is not None:
        if "://" not in scheduler:
            raise ParameterError(f"--scheduler {scheduler!r}; allowed: a Dask scheduler "
                                 "address such as tcp://HOST:8786")
        return Backend("dask", workers or 0, scheduler)
    n = workers or cores()
    if dask is not None:
        return Backend("dask", n, "local")
    return Backend("serial", 1) if n == 1 else Backend("processes", n)


@contextlib.contextmanager
def local_pool(backend: Backend) -> Iterator[Any]:
    """The process pool of a ``processes`` backend (None for the others), started now and
    shared by run_jobs and solve_flows within the block: its workers start meanwhile (each
    imports the engine and, where numba's cache holds them, loads the kernels: _start_worker).
    Closed when the block ends; stopped at once if it raises (Ctrl-C)."""
    if backend.kind != "processes":
        yield None
        return
    import multiprocessing as mp

    pool = mp.get_context("spawn").Pool(backend.workers, initializer=_start_worker)
    try:
        yield pool
        pool.close()
    except BaseException:
        pool.terminate()
        raise
    finally:
        pool.join()


def _start_worker() -> None:
    """A pool worker's start: SIGINT ignored; the kernels loaded if numba's cache holds them
    (a cold cache is being filled by the parent meanwhile: the first job loads them then)."""
    _ignore_sigint()
    from swarmcli.session.warm import load_cached_kernels

    load_cached_kernels()


def run_jobs(jobs: list[PointJob], backend: Backend, on_rows: OnRows,
             pool: Any = None) -> None:
    """Run every job; ``on_rows`` gets each job's rows in the parent as soon as it is done
    (trial by trial in this process). An exception in ``on_rows`` (Ctrl-C, a stop) ends the
    run: the jobs still running are stopped and their rows are not delivered. ``pool``: a
    ``local_pool`` to run them on (processes backend), else one is opened for them."""
    if not jobs:
        return
    if backend.kind == "serial":
        for job in jobs:
            if job.settings.backend == "cuda" and job.log_dir is None:
                on_rows(run_job(job))  # the point's trials as one batch on the GPU
                continue
            for trial in job.trials:  # one trial at a time: each row is kept as it finishes
                on_rows(run_job(replace(job, trials=(trial,))))
    elif backend.kind == "processes":
        _pool(jobs, min(backend.workers, len(jobs)), on_rows, pool)
    else:
        _dask(jobs, backend, on_rows)


def _ignore_sigint() -> None:
    import signal

    signal.signal(signal.SIGINT, signal.SIG_IGN)


def _pool(jobs: list[PointJob], workers: int, on_rows: OnRows, pool: Any = None) -> None:
    threads = max(1, cores() // workers)
    jobs = [replace(j, numba_threads=threads) for j in jobs]
    with contextlib.ExitStack() as stack:
        if pool is None:
            pool = stack.enter_context(local_pool(Backend("processes", workers)))
        for rows in pool.imap_unordered(run_job, jobs):
            on_rows(rows)


def _client(stack: contextlib.ExitStack, backend: Backend, workers: int):
    """A Dask client: of a LocalCluster of ``workers`` processes (started here, closed with
    ``stack``) or of the running cluster at ``backend.scheduler``."""
    try:
        import logging

        from dask.distributed import Client, LocalCluster
    except ImportError:
        raise ParameterError("--dask and --scheduler need dask.distributed, which is not "
                         "installed; install it with: pip install 'swarmcli[cluster]'") from None
    if backend.scheduler == "local":
        cluster = stack.enter_context(LocalCluster(
            n_workers=workers, threads_per_worker=1, processes=True,
            dashboard_address=None, silence_logs=logging.ERROR))
        return stack.enter_context(Client(cluster))
    try:
        return stack.enter_context(Client(backend.scheduler, timeout=f"{CONNECT_TIMEOUT_S}s"))
    except (OSError, TimeoutError) as e:
        raise SwarmError(f"--scheduler {backend.scheduler}: cannot connect "
                         f"({str(e).splitlines()[0] if str(e) else type(e).__name__})"
                         ) from None


def _dask(jobs: list[PointJob], backend: Backend, on_rows: OnRows) -> None:
    with contextlib.ExitStack() as stack:
        client = _client(stack, backend, backend.workers)
        if backend.scheduler == "local":
            threads = max(1, cores() // backend.workers)
            jobs = [replace(j, numba_threads=threads) for j in jobs]
        from dask.distributed import as_completed

        futures = client.map(run_job, jobs, pure=False)
        try:
            for future in as_completed(futures):
                on_rows(future.result())
        except BaseException:
            client.cancel(futures)
            raise


def solve_flows(jobs: list[FlowJob], backend: Backend, on_solved: OnSolved,
                pool: Any = None) -> None:
    """Solve the jobs' flow fields in parallel, each into the shared solve cache, on the
    backend's kind of workers: a local pool of min(workers, jobs) processes, or Dask workers
    (a LocalCluster as large, or the running cluster); serially here for the serial backend.
    ``on_solved(job, record)`` gets each job's record (``worker.solve_flow_job``) in the parent
    as soon as it is done. A job's error, or one in ``on_solved``, stops the others and is
    raised. The jobs go out in their order, so put first those to start first."""
    if not jobs:
        return
    if backend.kind == "serial":
        for job in jobs:
            on_solved(job, solve_flow_job(job))
        return
    n = min(backend.workers, len(jobs)) if backend.workers else len(jobs)
    if backend.kind == "processes" or backend.scheduler == "local":
        jobs = [replace(j, numba_threads=max(1, cores() // n)) for j in jobs]
    by_index = {j.index: j for j in jobs}
    if backend.kind == "processes":
        with contextlib.ExitStack() as stack:
            if pool is None:
                pool = stack.enter_context(local_pool(Backend("processes", n)))
            for record in pool.imap_unordered(solve_flow_job, jobs):
                on_solved(by_index[record["index"]], record)
        return
    with contextlib.ExitStack() as stack:
        client = _client(stack, backend, n)
        from dask.distributed import as_completed

        futures = client.map(solve_flow_job, jobs, pure=False)
        try:
            for future in as_completed(futures):
                record = future.result()
                on_solved(by_index[record["index"]], record)
        except BaseException:
            client.cancel(futures)
            raise


def count(jobs: Iterable[PointJob]) -> int:
    return sum(len(j.trials) for j in jobs)
