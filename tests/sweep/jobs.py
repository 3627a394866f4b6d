"""Job functions for the executor's tests, importable by pool and Dask workers (picklable)."""

from __future__ import annotations

import time
from pathlib import Path


def numba_threads(_job) -> int:
    """The numba threads the executor gave this worker."""
    import numba

    return numba.get_num_threads()


def blas_threads(_job) -> list[int]:
    """The threads of every BLAS this worker has loaded (numpy's, and scipy's own once
    scipy.linalg is imported, as a FEM solve imports it)."""
    import scipy.linalg  # noqa: F401  (scipy's OpenBLAS loaded, as a job would load it)
    from threadpoolctl import threadpool_info

    return sorted({p["num_threads"] for p in threadpool_info() if p["user_api"] == "blas"})


def marked(job: tuple[str, float]) -> str:
    """Wait ``job[1]`` seconds, then leave a file at ``job[0]``: which jobs ran to the end."""
    path, seconds = job
    time.sleep(seconds)
    Path(path).write_text("done")
    return path
