"""The kernels' on-disk cache: tied to every kernel source (core.kernels.stamp), and the CUDA
kernel cached like the CPU ones.

The compiles run in subprocesses on a copy of the package with a cache of their own, as in
test_compile.py: this process has loaded the kernels already.
"""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

import swarmcli
from swarmcli.core.compile import kernel_dispatchers
from swarmcli.core.kernels import stamp
from tests.core.test_compile import _env

pytestmark = pytest.mark.slow

# The minor loop compiled (or loaded) on empty tables; prints advance's cache hits and misses.
_MINOR_LOOP = """
import json
from swarmcli.core import compile as compile_
from swarmcli.core.kernels import minor_loop
compile_._minor_loop()
stats = minor_loop.advance.stats
print(json.dumps({"hits": sum(stats.cache_hits.values()),
                  "misses": sum(stats.cache_misses.values())}))
"""


def _copy_of_the_package(tmp_path: Path) -> Path:
    site = tmp_path / "site"
    shutil.copytree(Path(swarmcli.__file__).parent, site / "swarmcli",
                    ignore=shutil.ignore_patterns("__pycache__"))
    return site


def _run(code: str, site: Path, cache: Path) -> dict:
    env = _env(NUMBA_CACHE_DIR=str(cache), PYTHONPATH=str(site))
    run = subprocess.run([sys.executable, "-c", code], env=env, cwd=site, capture_output=True,
                         text=True)
    assert run.returncode == 0, run.stderr[-3000:]
    return json.loads(run.stdout.splitlines()[-1])


def test_every_cached_kernel_is_tied_to_all_kernel_sources():
    names = {p.name for p in stamp.KERNEL_SOURCES.glob("*.py")}
    assert {"region.py", "walls.py", "minor_loop.py", "raster.py", "cuda.py"} <= names
    assert [s[0] for s in stamp.sources_stamp()] == sorted(names)
    dispatchers = kernel_dispatchers()
    assert len(dispatchers) > 20
    for d in dispatchers:
        own, sources = d._cache._cache_file._source_stamp
        assert sources == stamp.sources_stamp(), d.py_func.__qualname__
        assert own  # numba's own stamp of the function's file, kept beside them


def test_an_edit_of_a_helper_alone_makes_the_minor_loop_compile_again(tmp_path):
    """numba alone would load minor_loop.advance from its cache after walls.py changed (the
    index checks minor_loop.py only), with the old wall handling compiled in."""
    site = _copy_of_the_package(tmp_path)
    cache = tmp_path / "numba"
    first = _run(_MINOR_LOOP, site, cache)
    again = _run(_MINOR_LOOP, site, cache)
    assert first["misses"] == 1 and again == {"hits": 1, "misses": 0}
    walls = site / "swarmcli" / "core" / "kernels" / "walls.py"
    walls.write_text(walls.read_text() + "\n# an edit\n")
    edited = _run(_MINOR_LOOP, site, cache)
    assert edited == {"hits": 0, "misses": 1}
    assert _run(_MINOR_LOOP, site, cache) == {"hits": 1, "misses": 0}


# The CUDA kernel compiled for an H100 (sm_90) without a GPU or driver: numba-cuda's lookups of
# the current device and of the CUDA runtime are answered for it, and the cubin step (which
# needs the driver's linker) is left out, so that the cache holds the PTX. Prints the kernel's
# cache hits and misses and where the cache went.
_CUDA_KERNEL = """
import json
import numba
import numpy as np
from numba import types
from numba.cuda import codegen, dispatcher

class Device:
    compute_capability = (9, 0)

dispatcher.get_current_device = Device
codegen.CUDACodeLibrary._ensure_cc = lambda self, cc: cc if cc is not None else (9, 0)
codegen.JITCUDACodegen.magic_tuple = lambda self: ((12, 0), (9, 0))
dispatcher._Kernel.bind = lambda self: self._codelibrary.get_asm_str(cc=(9, 0))

from swarmcli.core.kernels import cuda
from swarmcli.core.kernels.tables import empty_tables

def typed(a):
    return numba.typeof(np.ascontiguousarray(a).copy() if isinstance(a, np.ndarray) else a)

t = empty_tables()
head = (np.zeros((4, 2)), np.zeros(4, np.int16), np.zeros(4), np.zeros((1, 2)),
        np.zeros((0, 0, 2)), 4, np.zeros((1, 7), np.int64), 0.0, 0.002, 25, 0.3)
cuda.advance.compile(tuple(map(typed, (*head, *t.grid, t.flow, *t.walls, *t.region, *t.caps))))
stats = cuda.advance.stats
print(json.dumps({"hits": sum(stats.cache_hits.values()),
                  "misses": sum(stats.cache_misses.values()),
                  "cache_path": stats.cache_path}))
"""


def test_the_cuda_kernel_is_kept_in_the_disk_cache(tmp_path):
    from tests.core.kernels.test_kernels_cuda import _nvvm_here

    _nvvm_here()
    site = _copy_of_the_package(tmp_path)
    cache = tmp_path / "numba"
    first = _run(_CUDA_KERNEL, site, cache)
    assert first["misses"] == 1 and first["hits"] == 0
    assert Path(first["cache_path"]).is_relative_to(cache)
    assert any(Path(first["cache_path"]).glob("cuda.advance-*.nbi"))
    second = _run(_CUDA_KERNEL, site, cache)
    assert second["hits"] == 1 and second["misses"] == 0
    # compiled from the helpers' sources: an edit of one of them compiles it again
    region = site / "swarmcli" / "core" / "kernels" / "region.py"
    region.write_text(region.read_text() + "\n# an edit\n")
    assert _run(_CUDA_KERNEL, site, cache)["misses"] == 1
