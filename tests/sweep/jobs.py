"""Job functions for the executor's tests, importable by pool and Dask workers (picklable)."""

from __future__ import annotations

import time
from pathlib import Path


def numba_threads(_job) -> int:
    """The numba threads the executor gave this worker."""
    import numba

    return numba.get_num_threads()


def marked(job: tuple[str, float]) -> str:
    """Wait ``job[1]`` seconds, then leave a file at ``job[0]``: which jobs ran to the end."""
    path, seconds = job
    time.sleep(seconds)
    Path(path).write_text("done")
    return path
