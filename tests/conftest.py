"""Shared fixtures: shipped networks rasterised once per test session."""

from __future__ import annotations

import functools
import os
import subprocess
from pathlib import Path

import pytest

from swarmcli.core.flow.field import FlowSpec, analytic_flow, build_flow
from swarmcli.core.grid.raster import rasterise
from swarmcli.core.network.vessels import load_network

DATA = Path(__file__).parent / "data"


@functools.cache
def raster_of(name: str, spacing: float = 20e-6):
    return rasterise(load_network(name), spacing)


@functools.cache
def fem_of(name: str, model: str, speed: float):
    """A FEM flow field (no cache: built in this process once per test session)."""
    return build_flow(raster_of(name), FlowSpec(model, speed))


@functools.cache
def flow_of(name: str, model: str, speed: float):
    return analytic_flow(raster_of(name), model, speed)


@pytest.fixture(scope="session", autouse=True)
def flow_cache(tmp_path_factory):
    """Solved flow fields go to one cache folder per test run, not the user's: shared by the
    run's xdist workers (each would otherwise solve the same fields again; the cache writes
    each field whole or not at all, so a worker reads a field another has solved, or solves
    it too). Tests of the cache itself use folders of their own."""
    if os.environ.get("PYTEST_XDIST_WORKER"):
        folder = tmp_path_factory.getbasetemp().parent / "flow-cache"  # the run's, not gw0's
        folder.mkdir(exist_ok=True)
    else:
        folder = tmp_path_factory.mktemp("flow-cache")
    old = os.environ.get("SWARM_CACHE_DIR")
    os.environ["SWARM_CACHE_DIR"] = str(folder)
    yield folder
    if old is None:
        os.environ.pop("SWARM_CACHE_DIR", None)
    else:
        os.environ["SWARM_CACHE_DIR"] = old


@pytest.fixture(scope="session")
def rasters():
    return raster_of


@pytest.fixture(scope="session")
def flows():
    return flow_of


@pytest.fixture(scope="session")
def fems():
    return fem_of

@pytest.fixture
def small_disk(tmp_path):
    """A real small file system: a 4 MB tmpfs at ``tmp_path/disk``, as ``(disk, mount)`` where
    ``mount(size, again=True)`` resizes it (root may mount one; skipped elsewhere). The tests
    of a full disk fill it, then write."""
    disk = tmp_path / "disk"
    disk.mkdir()

    def mount(size: int, again: bool = False) -> subprocess.CompletedProcess:
        how = f"remount,size={size}" if again else f"size={size}"
        return subprocess.run(["mount", "-t", "tmpfs", "-o", how, "tmpfs", str(disk)],
                              capture_output=True, text=True, timeout=30)

    try:
        done = mount(4 << 20)
    except (OSError, subprocess.TimeoutExpired) as e:
        pytest.skip(f"cannot mount a tmpfs here: {e}")
    if done.returncode != 0:
        pytest.skip(f"cannot mount a tmpfs here: {done.stderr.strip()}")
    try:
        yield disk, mount
    finally:
        subprocess.run(["umount", str(disk)], capture_output=True, timeout=30)


def pytest_collection_modifyitems(config, items):
    """Modules holding slow tests first, each module kept whole (its fixtures set up once):
    under xdist's work stealing the long tests start at once and the run ends on short ones,
    so both cores finish together. The same order in every worker (xdist checks it)."""
    slow_modules = {_module(item) for item in items if item.get_closest_marker("slow")}
    items.sort(key=lambda item: _module(item) not in slow_modules)


def _module(item) -> str:
    """The test's module, or the file of a code block of the docs (pytest-markdown-docs)."""
    module = getattr(item, "module", None)
    return module.__name__ if module is not None else item.nodeid.split("::")[0]
