"""Compiling the kernels ahead of a trial (core.compile): what a warm-up compiles, loads and
leaves to do, and where numba's cache goes when the package is installed read-only.

Each compile runs in a subprocess with a cache of its own: this test process has compiled or
loaded the kernels already, which would hide what a fresh process does. A compile costs
6-40 s on the 2-core machine; there are four (a fresh cache with a helper process, one CPU,
a helper that fails, a read-only install).
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

import swarmcli
from swarmcli.core import compile as compile_
from swarmcli.core.compile import CompileReport, kernel_dispatchers

pytestmark = pytest.mark.slow  # each test compiles the kernels in subprocesses

# A warm-up in a background thread beside a trial's setup; after it, trials of every kind (an
# autopilot, a sorted swarm, a writable flow field, start positions given read-only, points
# in Fortran order) must compile and load nothing more, and no kernel holds a second signature.
# Options: warm_kernels's, and one_cpu (this process may run on one CPU only: no helper).
_WARM_THEN_TRIALS = """
import json, os, sys, threading
from dataclasses import replace
import numpy as np
from swarmcli.core.compile import kernel_dispatchers, warm_kernels
from swarmcli.core.control.autopilots import make_controller
from swarmcli.core.engine.simulation import Simulation
from swarmcli.core.flow.field import analytic_flow
from swarmcli.core.grid.raster import rasterise
from swarmcli.core.network.vessels import load_network
from swarmcli.core.model.params import Params
from swarmcli.core.engine.swarm import SORT_MIN_PARTICLES

options = json.loads(sys.argv[1])
if options.pop("one_cpu", False):
    os.sched_setaffinity(0, {min(os.sched_getaffinity(0))})
# in a background thread, as the live view runs it, while this thread sets a trial up
done = {}
warm = threading.Thread(target=lambda: done.update(report=warm_kernels(**options)))
warm.start()
raster = rasterise(load_network("tree5"))
flow = analytic_flow(raster, "poiseuille", 0.005)
sim = Simulation(Params(particles=500), raster, flow)
warm.join()
report = done["report"]
def counts():
    return {d.py_func.__qualname__: (sum(d.stats.cache_hits.values()),
                                     sum(d.stats.cache_misses.values()))
            for d in kernel_dispatchers()}
before = counts()
pilot = make_controller("expert")
pilot.reset(raster, sim.goal, sim.params.gradient_limit_T_per_m)
for _ in range(3):
    sim.major_step(pilot.command(sim.time_s, sim.positions, sim.status))
writable = replace(flow, velocity=flow.velocity.copy())
start = sim.positions[::2].copy()
start.setflags(write=False)
big = Simulation(Params(particles=SORT_MIN_PARTICLES + 8), raster, writable)
pilot.reset(raster, big.goal, big.params.gradient_limit_T_per_m)
for _ in range(2):
    big.major_step(pilot.command(big.time_s, big.positions, big.status))
raster.contains(np.asfortranarray(big.positions[:100]))
Simulation(Params(particles=len(start)), raster, flow, positions=start).major_step((0.3, 0.0))
after = counts()
print(json.dumps({"report": report.to_dict(),
                  "changed": sorted(k for k in after if after[k] != before.get(k)),
                  "signatures": {d.py_func.__qualname__: len(d.signatures)
                                 for d in kernel_dispatchers()}}))
"""


def _run(code: str, *args: str, env: dict, prefix: list[str] | None = None,
         cwd: Path | None = None) -> dict:
    run = subprocess.run([*(prefix or []), sys.executable, "-c", code, *args], env=env,
                         cwd=cwd, capture_output=True, text=True)
    assert run.returncode == 0, run.stderr[-3000:]
    return json.loads(run.stdout.splitlines()[-1])


def _env(**changes: str | None) -> dict:
    env = {k: v for k, v in os.environ.items() if k not in ("NUMBA_DISABLE_JIT",
                                                             "NUMBA_ENABLE_CUDASIM")}
    for k, v in changes.items():
        if v is None:
            env.pop(k, None)
        else:
            env[k] = v
    return env


def _cpus() -> int:
    return len(os.sched_getaffinity(0))


def test_a_warm_up_compiles_once_then_loads_and_leaves_trials_nothing_to_compile(tmp_path):
    env = _env(NUMBA_CACHE_DIR=str(tmp_path / "numba"))
    options = json.dumps({"autopilot": True, "sort": True})
    fresh = _run(_WARM_THEN_TRIALS, options, env=env)
    cached = _run(_WARM_THEN_TRIALS, options, env=env)
    first, second = fresh["report"], cached["report"]
    # a cold cache on two CPUs: a helper process compiled the autopilots' and sort kernels
    assert first["helper_process"] is (_cpus() >= 2)
    assert first["compiled"] > 0 and first["loaded"] == 0
    assert second["compiled"] == 0 and second["loaded"] > 0
    assert second["helper_process"] is False  # nothing to compile: no helper
    # loading takes a fraction of compiling (about 1/10 on the 2-core machine)
    assert second["seconds"] < first["seconds"] / 4
    assert first["cache_dir"] == second["cache_dir"]
    assert Path(first["cache_dir"]).is_relative_to(tmp_path / "numba")
    for run in (fresh, cached):
        assert run["changed"] == []  # the trials compiled nothing and loaded nothing
        assert max(run["signatures"].values()) == 1, run["signatures"]
    assert "advance" in fresh["signatures"] and "_expert_pass" in fresh["signatures"]
    # on one CPU, one process compiles the same kernels, counted alike
    alone = _run(_WARM_THEN_TRIALS, json.dumps({"autopilot": True, "sort": True,
                                                "one_cpu": True}),
                 env=_env(NUMBA_CACHE_DIR=str(tmp_path / "one-cpu")))
    assert alone["report"]["helper_process"] is False
    assert alone["report"]["compiled"] == first["compiled"] and alone["report"]["loaded"] == 0
    assert alone["changed"] == [] and max(alone["signatures"].values()) == 1
    # the cuda backend, on numba's CUDA simulator: its cpu kernels come from the same cache
    gpu = _run(_WARM_CUDA, env={**env, "NUMBA_ENABLE_CUDASIM": "1"})
    assert gpu["report"]["backend"] == "cuda" and gpu["report"]["compiled"] == 0
    assert gpu["report"]["loaded"] > 0 and gpu["changed"] == []


_WARM_CUDA = """
import json
from swarmcli.core.compile import kernel_dispatchers, warm_kernels
from swarmcli.core.engine.simulation import Simulation
from swarmcli.core.flow.field import analytic_flow
from swarmcli.core.grid.raster import rasterise
from swarmcli.core.network.vessels import load_network
from swarmcli.core.model.params import Params

report = warm_kernels("cuda", autopilot=True, sort=False)
def counts():
    return {d.py_func.__qualname__: (sum(d.stats.cache_hits.values()),
                                     sum(d.stats.cache_misses.values()))
            for d in kernel_dispatchers("cuda")}
before = counts()
raster = rasterise(load_network("y"), 50e-6)
sim = Simulation(Params(particles=8, grid_spacing_m=50e-6), raster,
                 analytic_flow(raster, "poiseuille", 0.005), backend="cuda")
sim.major_step((0.3, 0.0))
after = counts()
print(json.dumps({"report": report.to_dict(),
                  "changed": sorted(k for k in after if after[k] != before.get(k))}))
"""


_WARM = """
import json, sys
import swarmcli
from swarmcli.core.compile import warm_kernels
report = warm_kernels(autopilot=False, sort=True)
print(json.dumps({**report.to_dict(), "package": swarmcli.__file__,
                  "package_writable": __import__("os").access(swarmcli.__file__, 2)}))
"""
_MOUNT_READ_ONLY = 'mount --bind "$0" "$0" && mount -o remount,bind,ro "$0" && '


def _read_only(folder: Path) -> list[str]:
    """A command prefix under which ``folder`` is read-only for real. Root ignores file modes,
    so then the folder is bound read-only in a mount namespace of its own (unshare), which
    root cannot write through either; without unshare the test cannot be honest: skipped."""
    if os.geteuid() != 0:
        for path in (folder, *folder.rglob("*")):
            path.chmod(path.stat().st_mode & ~0o222)
        return []
    prefix = ["unshare", "--map-root-user", "--mount", "sh", "-c", _MOUNT_READ_ONLY + 'exec "$@"',
              str(folder)]
    probe = subprocess.run([*prefix, "sh", "-c", 'test ! -w "$0"', str(folder)],
                           capture_output=True)
    if probe.returncode != 0:
        pytest.skip("running as root without a usable unshare: no read-only install to test")
    return prefix


def test_a_read_only_install_caches_in_the_user_cache_folder(tmp_path):
    site = tmp_path / "site"
    shutil.copytree(Path(swarmcli.__file__).parent, site / "swarmcli",
                    ignore=shutil.ignore_patterns("__pycache__"))
    user_cache = tmp_path / "user-cache"
    env = _env(NUMBA_CACHE_DIR=None, PYTHONPATH=str(site), XDG_CACHE_HOME=str(user_cache))
    prefix = _read_only(site)
    try:
        # run elsewhere than in the checkout: python -c puts the working folder first
        first = _run(_WARM, env=env, prefix=prefix, cwd=tmp_path)
        second = _run(_WARM, env=env, prefix=prefix, cwd=tmp_path)
    finally:
        for path in (site, *site.rglob("*")):  # writable again, for pytest to remove
            path.chmod(path.stat().st_mode | 0o200)
    assert Path(first["package"]).is_relative_to(site) and not first["package_writable"]
    assert Path(first["cache_dir"]).is_relative_to(user_cache / "numba")
    assert any(Path(first["cache_dir"]).glob("minor_loop.advance-*.nbi"))
    assert not list(site.rglob("*.nbi"))  # nothing written beside the sources
    assert first["compiled"] > 0 and first["loaded"] == 0
    # the helper process (sorting kernels) cached in the same user-wide folder: all loaded
    assert first["helper_process"] is (_cpus() >= 2)
    assert second["compiled"] == 0 and second["loaded"] > 0
    assert second["cache_dir"] == first["cache_dir"]


# The helper process fails at once (its entry point replaced): this process compiles it all.
_FAILING_HELPER = """
import json, sys
import swarmcli.core.compile as compile_
compile_._HELPER_CODE = "raise SystemExit(3)"
print(json.dumps(compile_.warm_kernels(autopilot=True, sort=True).to_dict()))
"""


def test_a_failed_helper_leaves_the_whole_compile_to_this_process(tmp_path):
    if _cpus() < 2:
        pytest.skip("one CPU: no helper process to fail")
    env = _env(NUMBA_CACHE_DIR=str(tmp_path / "numba"))
    first = _run(_FAILING_HELPER, env=env)
    assert first["helper_process"] is False
    assert first["compiled"] > 0 and first["loaded"] == 0
    # everything is cached: the next warm-up (no helper: the cache is warm) loads it all
    second = _run(_FAILING_HELPER, env=env)
    assert second["compiled"] == 0 and second["loaded"] > 0
    assert second["helper_process"] is False and second["cache_dir"] == first["cache_dir"]


def _helper(code: str) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.PIPE,
                            stderr=subprocess.DEVNULL, text=True)


def test_a_helper_that_hangs_is_stopped_and_one_that_says_nonsense_is_ignored():
    hung = _helper("import time; time.sleep(60)")
    assert compile_._helper_result(hung, 0.2) is None
    assert hung.returncode is not None  # stopped, not left behind
    for out in ("", "not json", '{"compiled": {}}', '{"compiled": 3, "cache_dir": ""}',
                json.dumps({"compiled": {}, "cache_dir": "/elsewhere"})):
        assert compile_._helper_result(_helper(f"print({out!r})"), 30.0) is None, out
    ok = json.dumps({"compiled": {"m.f": 1}, "cache_dir": compile_.cache_dir()})
    assert compile_._helper_result(_helper(f"print({ok!r})"), 30.0) == {"m.f": 1}
    assert compile_._helper_result(_helper(f"print({ok!r}); raise SystemExit(1)"),
                                   30.0) is None


def test_no_helper_where_it_cannot_help(monkeypatch):
    assert not compile_._helper_pays("cuda", True, True)
    monkeypatch.setattr(compile_, "_usable_cpus", lambda: 1)
    assert not compile_._helper_pays("cpu", True, True)


def test_the_minor_loop_alone_compiles_the_signature_a_trial_runs():
    from swarmcli.core.engine.simulation import Simulation
    from swarmcli.core.flow.field import analytic_flow
    from swarmcli.core.grid.raster import rasterise
    from swarmcli.core.kernels import minor_loop as kernels
    from swarmcli.core.model.params import Params
    from swarmcli.core.network.vessels import load_network

    compile_._minor_loop()  # raises where the engine's calls have drifted from it
    raster = rasterise(load_network("straight"))
    Simulation(Params(particles=4), raster, analytic_flow(raster, "poiseuille", 0.005)
               ).major_step((0.3, 0.0))
    if hasattr(kernels.advance, "signatures"):  # not under NUMBA_DISABLE_JIT
        assert len(kernels.advance.signatures) == 1


@pytest.mark.parametrize("network", ["straight", "tree5"])
def test_the_empty_tables_have_the_types_of_every_real_table_set(network):
    """The minor loop is compiled on tables.empty_tables before any raster exists: their
    numba types must be those of a real network's tables, or a trial would compile again."""
    numba = pytest.importorskip("numba")
    from swarmcli.core.engine.swarm import kernel_tables, one_signature
    from swarmcli.core.flow.field import analytic_flow
    from swarmcli.core.grid.raster import rasterise
    from swarmcli.core.kernels.tables import empty_tables
    from swarmcli.core.network.vessels import load_network

    raster = rasterise(load_network(network))
    real = one_signature(kernel_tables(raster, analytic_flow(raster, "poiseuille", 0.005)))
    assert numba.typeof(one_signature(empty_tables())) == numba.typeof(real)


def test_the_report_is_plain_data():
    report = CompileReport("cpu", 1.5, 3, 4, "/tmp/numba", True)
    assert report.to_dict() == {"backend": "cpu", "seconds": 1.5, "compiled": 3, "loaded": 4,
                                "cache_dir": "/tmp/numba", "helper_process": True}
    assert json.loads(json.dumps(report.to_dict())) == report.to_dict()


def test_every_kernel_and_helper_is_counted_and_cached():
    found = {d.py_func.__qualname__: d for d in kernel_dispatchers()}
    assert {"advance", "minor_step", "fast_step", "reflect", "_points_inside",
            "_raster_inside", "sort_state", "unsort_state", "_expert_pass",
            "_gather_at_nodes"} <= set(found)
    assert all(d.stats.cache_path for d in found.values())  # cache=True: a cache folder


def test_a_new_worker_loads_the_kernels_only_from_a_warm_cache(tmp_path):
    """A sweep's pool worker (executor.load_worker) loads the kernels as it starts if
    numba's cache holds them, and compiles nothing while the cache is cold (the parent is
    compiling them then)."""
    if os.environ.get("NUMBA_DISABLE_JIT") == "1":
        pytest.skip("no compiled kernels to load")
    code = ("import json; from swarmcli.session.warm import load_cached_kernels, _warmed; "
            "from swarmcli.core.compile import warm_kernels; "
            "loaded = load_cached_kernels(); print(json.dumps({'loaded': loaded, "
            "'warmed': [r.to_dict() for r in _warmed.values()]}))")
    env = {**os.environ, "NUMBA_CACHE_DIR": str(tmp_path / "numba")}

    def worker() -> dict:
        done = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True,
                              text=True, check=True)
        return json.loads(done.stdout.splitlines()[-1])

    cold = worker()
    assert cold == {"loaded": False, "warmed": []}
    subprocess.run([sys.executable, "-c", "from swarmcli.core.compile import warm_kernels; "
                    "warm_kernels(autopilot=True, sort=False)"], env=env, check=True)
    warm = worker()
    assert warm["loaded"] is True
    assert [r["compiled"] for r in warm["warmed"]] == [0] and warm["warmed"][0]["loaded"] > 0


def test_a_warm_up_that_only_fills_the_cache_leaves_nothing_to_compile(tmp_path):
    """load=False (swarm warmup): with a helper process, the two parts are compiled and
    cached and not loaded again here; a later process then compiles nothing at all."""
    if os.environ.get("NUMBA_DISABLE_JIT") == "1" or len(os.sched_getaffinity(0)) < 2:
        pytest.skip("needs compiled kernels and two CPUs (the helper process)")
    env = _env(NUMBA_CACHE_DIR=str(tmp_path / "numba"))
    code = ("import json, sys; from swarmcli.core.compile import warm_kernels; "
            "r = warm_kernels(autopilot=True, sort=True, load=json.loads(sys.argv[1])); "
            "print(json.dumps(r.to_dict()))")
    first = _run(code, "false", env=env)
    assert first["helper_process"] is True and first["compiled"] > 0 and first["loaded"] == 0
    second = _run(code, "true", env=env)
    assert second["compiled"] == 0 and second["loaded"] > 0
    assert second["helper_process"] is False
