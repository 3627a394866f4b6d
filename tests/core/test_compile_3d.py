"""The 3-D kernels' warm-up (core.compile ``tubes``): compiled once into numba's cache, then
loaded; after it, 3-D trials (the tubes' Poiseuille flow, a CFD table's grid, a sorted swarm,
Brownian kicks) compile nothing; and ``swarm steer --network tree5-3d`` says when its first
run waits for the compile, and not when the cache held the kernels. Each compile runs in a
subprocess with a cache of its own."""

from __future__ import annotations

import json
import os
import subprocess
import sys

import pytest

pytestmark = pytest.mark.slow  # each test compiles the 3-D kernels in subprocesses

_WARM_THEN_TUBES = """
import json, sys
from dataclasses import replace
from swarmcli.core.compile import kernel_dispatchers, warm_kernels
from swarmcli.core.engine.swarm import SORT_MIN_PARTICLES
from swarmcli.core.engine.tubes import TubeTrial
from swarmcli.core.model.params import Params
from swarmcli.core.network.tubes import load_any
from swarmcli.session.warm import cache_looks_cold

cold = cache_looks_cold(plane=False, tubes=True)
report = warm_kernels(plane=False, tubes=True, autopilot=False, sort=False)
def counts():
    return {f"{d.py_func.__module__}.{d.py_func.__qualname__}":
            (sum(d.stats.cache_hits.values()), sum(d.stats.cache_misses.values()))
            for d in kernel_dispatchers()}
before = counts()
net = load_any("tree5-3d")
trial = TubeTrial(Params(particles=200, seed=2, brownian="on"), net)
for _ in range(3):
    trial.major_step((0.3, 0.2, 0.1))
big = TubeTrial(Params(particles=SORT_MIN_PARTICLES + 8), net)
for _ in range(2):
    big.major_step((0.0, 0.4, 0.0))
after = counts()
print(json.dumps({"cold": cold, "report": report.to_dict(),
                  "cold_after": cache_looks_cold(plane=False, tubes=True),
                  "changed": sorted(k for k in after if after[k] != before.get(k)),
                  "tubes": sorted(k for k, (h, m) in after.items() if ".tube_" in k and h + m)}))
"""


def _env(tmp_path) -> dict:
    env = {k: v for k, v in os.environ.items() if k not in ("NUMBA_DISABLE_JIT",
                                                             "NUMBA_ENABLE_CUDASIM")}
    env["NUMBA_CACHE_DIR"] = str(tmp_path / "numba")
    env["SWARM_CACHE_DIR"] = str(tmp_path / "swarm")
    return env


def _run(code: str, env: dict) -> dict:
    run = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True)
    assert run.returncode == 0, run.stderr[-3000:]
    return json.loads(run.stdout.splitlines()[-1])


def test_the_3d_warm_up_compiles_once_then_loads_and_leaves_trials_nothing(tmp_path):
    env = _env(tmp_path)
    fresh = _run(_WARM_THEN_TUBES, env)
    cached = _run(_WARM_THEN_TUBES, env)
    assert fresh["cold"] is True and fresh["cold_after"] is False
    assert cached["cold"] is False
    assert fresh["report"]["compiled"] > 0
    assert cached["report"]["compiled"] == 0 and cached["report"]["loaded"] > 0
    for run in (fresh, cached):
        assert run["changed"] == [], run["changed"]  # the trials compiled and loaded nothing
    # the Poiseuille loop and the CFD table's grid loop were both warmed
    assert any("tube_loop.advance_tubes" in k for k in fresh["tubes"])
    assert any(".tube_grid." in k for k in fresh["tubes"])


def test_steer_3d_announces_its_first_compile_only(tmp_path):
    env = _env(tmp_path)
    argv = [sys.executable, "-m", "swarmcli", "steer", "--network", "tree5-3d", "--headless",
            "--particles", "20", "--duration", "0.5", "--no-log", "--json"]
    first = subprocess.run(argv, env=env, capture_output=True, text=True, cwd=tmp_path)
    second = subprocess.run(argv, env=env, capture_output=True, text=True, cwd=tmp_path)
    assert first.returncode == 0 and second.returncode == 0, first.stderr + second.stderr
    assert "compiling the simulation kernels (first run only)" in first.stderr
    assert json.loads(first.stdout)["kernels_compiled"] > 0
    assert "compiling" not in second.stderr, second.stderr
    assert json.loads(second.stdout)["kernels_compiled"] == 0
    # and the 2-D kernels were not compiled for it: a 2-D run still has them to compile
    plain = subprocess.run([sys.executable, "-m", "swarmcli", "steer", "--headless",
                            "--network", "straight", "--particles", "10", "--duration",
                            "0.2", "--no-log"], env=env, capture_output=True, text=True,
                           cwd=tmp_path)
    assert plain.returncode == 0 and "compiling the simulation kernels" in plain.stderr
