"""Where a sweep's jobs run: in this process, in a local process pool, or on a Dask cluster.

This is the only module that imports dask, and it knows no kind of job: ``run_tasks`` runs any
picklable function over any picklable jobs on a backend, handing each result to a callback in
the parent as soon as it is done. A sweep (``study``) runs its flow solves
(``worker.solve_flow_job``) and then its trials (``worker.run_job``) through it, so that what
runs serially, in processes and on Dask is one code path for both, and the same seeds give the
same rows on every backend. A pool's processes start by spawning (no fork of a parent that
holds threads) and ignore SIGINT, so Ctrl-C reaches only the parent, which stops them; numba
gets cores / processes threads in each (``Threaded``). On the processes backend a sweep opens
one pool for all its work (``local_pool``) before it prepares anything, so that the workers
start (import, and load the kernels where numba's cache holds them) while the parent reads or
solves the flow fields, and the flow solves and the trials share them. A local Dask cluster is
started by each ``run_tasks`` call instead (one for the solves, one for the trials), with
min(workers, jobs) workers.
"""

from __future__ import annotations

import contextlib
import os
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass
from typing import Any, Generic, TypeVar

from swarmcli.errors import ParameterError, SwarmError

J = TypeVar("J")  # a job
R = TypeVar("R")  # its result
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


def capped(backend: Backend, jobs: int) -> Backend:
    """The backend with no more local worker processes than ``jobs`` (one or none: serially,
    in this process); Dask backends as they are (``run_tasks`` caps a local cluster)."""
    if backend.kind != "processes" or backend.workers <= jobs:
        return backend
    return Backend("processes", jobs) if jobs > 1 else Backend("serial", 1)


REACH_TIMEOUT_S = 3.0  # to open a TCP connection to a Dask scheduler before the sweep starts
_reached: set[str] = set()  # schedulers found there by this process


def reach(backend: Backend, timeout_s: float | None = None) -> None:
    """Refuse (ParameterError, exit 2) a --scheduler address where nothing listens: one TCP
    connection, at most ``timeout_s`` (REACH_TIMEOUT_S), opened and closed at once, so that a
    wrong address is one line before anything is prepared. Addresses of other protocols than
    tcp:// and tls:// are left to Dask; one reached once is not tried again."""
    address = backend.scheduler
    if backend.kind != "dask" or address in (None, "local") or address in _reached:
        return
    import socket
    from urllib.parse import urlsplit

    parts = urlsplit(address)
    if parts.scheme not in ("tcp", "tls"):
        return
    allowed = "allowed: the address of a running Dask scheduler (tcp://HOST:PORT), or --dask local"
    try:
        host, port = parts.hostname, parts.port
    except ValueError as e:
        raise ParameterError(f"--scheduler {address}: {e}; {allowed}") from None
    if not host or port is None:
        raise ParameterError(f"--scheduler {address}: no host and port; {allowed}")
    wait = REACH_TIMEOUT_S if timeout_s is None else timeout_s
    try:
        socket.create_connection((host, port), timeout=wait).close()
    except TimeoutError:
        raise ParameterError(f"--scheduler {address}: cannot connect (no answer in "
                             f"{wait:g} s); {allowed}") from None
    except OSError as e:
        raise ParameterError(f"--scheduler {address}: cannot connect ({e.strerror or e}); "
                             f"{allowed}") from None
    _reached.add(address)


@contextlib.contextmanager
def local_pool(backend: Backend) -> Iterator[Any]:
    """The process pool of a ``processes`` backend (None for the others), started now and
    shared by every ``run_tasks`` within the block: its workers start meanwhile (each
    imports the engine and, where numba's cache holds them, loads the kernels: load_worker).
    Closed when the block ends; stopped at once if it raises (Ctrl-C)."""
    if backend.kind != "processes":
        yield None
        return
    import multiprocessing as mp

    with _blas_threads(max(1, cores() // max(1, backend.workers))):
        pool = mp.get_context("spawn").Pool(backend.workers, initializer=load_worker)
    try:
        yield pool
        pool.close()
    except BaseException:
        pool.terminate()
        raise
    finally:
        pool.join()


BLAS_THREADS = ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS")


@contextlib.contextmanager
def _blas_threads(n: int) -> Iterator[None]:
    """The BLAS of the processes started within the block on ``n`` threads (their
    environment; a variable the user set is left as it is): each pool worker's share of the
    cores, as numba's (``Threaded``) and as Dask's workers have it. Without it, each of the
    pool's processes would run OpenBLAS on every core, and the FEM solves of a sweep's flow
    fields, two at a time on two cores, oversubscribe them."""
    added = [k for k in BLAS_THREADS if k not in os.environ]
    os.environ.update({k: str(n) for k in added})
    try:
        yield
    finally:
        for k in added:
            os.environ.pop(k, None)


def load_worker() -> None:
    """A pool worker's start: SIGINT ignored; the kernels loaded if numba's cache holds them
    (a cold cache is being filled by the parent meanwhile: the first job loads them then)."""
    _ignore_sigint()
    from swarmcli.session.warm import load_cached_kernels

    load_cached_kernels()


def run_tasks(jobs: Sequence[J], fn: Callable[[J], R], backend: Backend,
              on_result: Callable[[R], None], pool: Any = None) -> None:
    """Run ``fn`` over every job on the backend; ``on_result`` gets each result in the parent
    as soon as it is done (serially: in the jobs' order; else in the order they finish).
    ``fn`` and the jobs must pickle (a module-level function and dataclasses).

    An exception in ``fn`` or ``on_result`` (Ctrl-C, a stop, a failed job) ends the run and
    is raised: the jobs not started are not run, a pool opened here is terminated (one passed
    in is the caller's to stop: ``local_pool`` does when its block raises), Dask futures are
    cancelled, and no later result is delivered. Where: serially in this process; on
    ``pool`` (an open ``local_pool``) or else a pool of min(workers, jobs) processes opened
    here; or on Dask workers (a LocalCluster as large, or the running cluster at the
    scheduler). The jobs go out in their order, so put first those to start first. Local
    workers get cores / min(workers, jobs) numba threads each."""
    if not jobs:
        return
    if backend.kind == "serial":
        for job in jobs:
            on_result(fn(job))
        return
    n = min(backend.workers, len(jobs)) if backend.workers else len(jobs)
    if backend.kind == "processes" or backend.scheduler == "local":
        fn = Threaded(fn, max(1, cores() // n))
    with contextlib.ExitStack() as stack:
        if backend.kind == "processes":
            if pool is None:
                pool = stack.enter_context(local_pool(Backend("processes", n)))
            for result in pool.imap_unordered(fn, jobs):
                on_result(result)
            return
        client = _client(stack, backend, n)
        from dask.distributed import as_completed

        futures = client.map(fn, list(jobs), pure=False)
        try:
            for future in as_completed(futures):
                on_result(future.result())
        except BaseException:
            client.cancel(futures)
            raise


@dataclass(frozen=True)
class Threaded(Generic[J, R]):
    """``fn`` with numba's threads set first (in the worker, before the job): the cores
    shared out between the processes of one machine. Picklable where ``fn`` is."""

    fn: Callable[[J], R]
    threads: int

    def __call__(self, job: J) -> R:
        import numba

        most = numba.config.NUMBA_NUM_THREADS  # type: ignore[attr-defined]
        numba.set_num_threads(max(1, min(self.threads, most)))
        return self.fn(job)


def _ignore_sigint() -> None:
    import signal

    signal.signal(signal.SIGINT, signal.SIG_IGN)


def _restore_environ(before: dict[str, str]) -> None:
    """This process's environment as it was before a LocalCluster started: each of its nannies
    writes the environment it gives its worker (distributed.nanny.pre-spawn-environ:
    OMP_NUM_THREADS=1, MALLOC_TRIM_THRESHOLD_ and the like) into the parent's own, where it
    would stay after the sweep for every process the parent starts later."""
    for key in set(os.environ) - set(before):
        del os.environ[key]
    for key, value in before.items():
        if os.environ.get(key) != value:
            os.environ[key] = value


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
        # no dashboard; the scheduler's own HTTP routes (health, metrics) still listen, on a
        # free port rather than 8787, where a user's dashboard or a second sweep may already be
        before = dict(os.environ)
        stack.callback(_restore_environ, before)  # at the close too: a nanny may restart one
        cluster = stack.enter_context(LocalCluster(
            n_workers=workers, threads_per_worker=1, processes=True,
            dashboard_address=None, scheduler_kwargs={"dashboard_address": ":0"},
            silence_logs=logging.ERROR))
        _restore_environ(before)
        return stack.enter_context(Client(cluster))
    try:
        return stack.enter_context(Client(backend.scheduler, timeout=f"{CONNECT_TIMEOUT_S}s"))
    except (OSError, TimeoutError) as e:
        raise SwarmError(f"--scheduler {backend.scheduler}: cannot connect "
                         f"({str(e).splitlines()[0] if str(e) else type(e).__name__})"
                         ) from None
