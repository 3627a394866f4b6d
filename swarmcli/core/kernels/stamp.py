"""numba's cached kernels tied to every source they are compiled from, not to their own file.

numba checks a cached function against its own file alone (modification time and size), but a
kernel's cache file holds all that it calls (``region.HELPER``), and the CUDA kernel is compiled
from the CPU helpers' source (``cuda``): an edit of ``walls.py`` alone, or an upgrade of swarm
that changes only it, would leave the cached ``minor_loop.advance`` standing, and stale.
``tie_caches`` adds the stamps of every source of this folder to the stamp of each cached
function of a module, so that a change to any of them makes numba compile again (the old
index is then overwritten). Each kernel module calls it last, before anything is compiled
or loaded.
"""

from __future__ import annotations

import functools
from pathlib import Path
from typing import Any

KERNEL_SOURCES = Path(__file__).parent


@functools.cache
def sources_stamp() -> tuple[tuple[str, float, int], ...]:
    """(name, modification time, size) of every Python source of the kernels, by name."""
    stamps = []
    for path in sorted(KERNEL_SOURCES.glob("*.py")):
        st = path.stat()
        stamps.append((path.name, st.st_mtime, st.st_size))
    return tuple(stamps)


def tie_caches(namespace: dict[str, Any], module: str) -> int:
    """Tie the on-disk cache of every numba function defined in ``module`` (found in its
    ``namespace``) to ``sources_stamp()``; returns how many. Functions without a cache (the
    CUDA simulator's, NUMBA_DISABLE_JIT's plain functions, a numba without these internals)
    are left as they are."""
    tied = 0
    for value in namespace.values():
        cache_file: Any = getattr(getattr(value, "_cache", None), "_cache_file", None)
        own = getattr(cache_file, "_source_stamp", None)
        if getattr(getattr(value, "py_func", None), "__module__", None) != module or own is None:
            continue
        if not (isinstance(own, tuple) and len(own) == 2 and own[1] == sources_stamp()):
            cache_file._source_stamp = (own, sources_stamp())
        tied += 1
    return tied
