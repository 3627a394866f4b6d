"""The CUDA backend against the CPU kernel, on numba's CUDA simulator (no GPU needed).

The comparisons run in a subprocess with NUMBA_ENABLE_CUDASIM=1: numba reads that setting
once, when it is first imported, and this test process has imported it for the CPU tests.
"""

from __future__ import annotations

import json
import math
import os
import re
import subprocess
import sys

import numpy as np
import pytest
from typer.testing import CliRunner

from swarmcli.cli.app import app


def sim_env() -> dict:
    """This process's environment (its flow cache folder included) with the simulator on."""
    return {**os.environ, "NUMBA_ENABLE_CUDASIM": "1"}


_COMPARE = """
import json, sys
import numpy as np
import shapely
from swarmcli.core.engine.simulation import Simulation
from swarmcli.core.flow.field import analytic_flow
from swarmcli.core.grid.raster import rasterise
from swarmcli.core.network.vessels import load_network
from swarmcli.core.model.params import Params
network, n, steps = sys.argv[1], int(sys.argv[2]), int(sys.argv[3])
r = rasterise(load_network(network), 50e-6)
f = analytic_flow(r, "poiseuille", 0.01)
rng = np.random.default_rng(0)
lo, hi = np.array(r.network.polygon.bounds[:2]), np.array(r.network.polygon.bounds[2:])
pts = lo + (hi - lo) * rng.uniform(0, 1, (4000, 2))
pts = pts[r.contains(pts)][:n]
p = Params(particles=len(pts), flow_m_per_s=0.01, friction=0.3, grid_spacing_m=50e-6)
out = {}
for backend in ("cpu", "cuda"):
    s = Simulation(p, r, f, positions=pts, backend=backend)
    on_wall = 0
    for k in range(steps):  # a gradient turning between major steps presses chains on walls
        s.major_step((0.5 * np.cos(0.3 * k), 0.5 * np.sin(0.3 * k)))
        free = s.positions[s.status == 0]
        near = shapely.distance(r.network.polygon.boundary, shapely.points(free)) < 1e-6
        on_wall = max(on_wall, int(near.sum()))
    out[backend] = {"pos": s.positions.tolist(), "status": s.status.tolist(),
                    "t": [None if t != t else t for t in s.exit_time.tolist()],
                    "outcome": s.outcome().to_dict(), "on_wall": on_wall,
                    "counts": [s.active, s.inlet_count, s.outlet_counts]}
print(json.dumps(out))
"""


def _in_simulator(code: str, *args) -> dict:
    run = subprocess.run([sys.executable, "-c", code, *map(str, args)], env=sim_env(),
                         capture_output=True, text=True)
    assert run.returncode == 0, run.stderr[-2000:]
    return json.loads(run.stdout)


def _times(values):
    return np.array([np.nan if t is None else t for t in values])


@pytest.mark.parametrize(("network", "particles"), [("straight", 24), ("y", 32), ("tree5", 40)])
def test_cuda_kernel_agrees_with_the_cpu_kernel(network, particles):
    """1000 minor steps (40 major steps) with Poiseuille flow, friction and a turning gradient:
    same statuses and outlets, positions within 1e-9 m, same exit times and Outcome."""
    out = _in_simulator(_COMPARE, network, particles, 40)
    cpu, gpu = out["cpu"], out["cuda"]
    assert gpu["status"] == cpu["status"]
    assert np.abs(np.array(gpu["pos"]) - np.array(cpu["pos"])).max() <= 1e-9
    assert np.allclose(_times(gpu["t"]), _times(cpu["t"]), rtol=0, atol=1e-12, equal_nan=True)
    assert gpu["outcome"] == cpu["outcome"] and gpu["counts"] == cpu["counts"]
    assert cpu["on_wall"] >= 2  # some chains were pressed on a wall
    if network != "straight":  # chains ran out through outlets and some stayed in
        assert 0 < cpu["counts"][0] < particles
        assert sum(cpu["counts"][2].values()) >= 3


_BATCH = """
import json
from dataclasses import replace
import numpy as np
from swarmcli.core.engine.simulation import Simulation
from swarmcli.core.flow.field import analytic_flow
from swarmcli.core.grid.raster import rasterise
from swarmcli.core.network.vessels import load_network
from swarmcli.core.model.params import Params
r = rasterise(load_network("y"), 50e-6)
f = analytic_flow(r, "poiseuille", 0.02)
p = Params(particles=16, flow_m_per_s=0.02, duration_s=1.5, friction=0.3, grid_spacing_m=50e-6)
seeds = [3, 4, 5]
def gradient(seed, t):  # each trial its own gradient, changing every major step
    return (0.3 * np.cos(seed + 7 * t), 0.8 * np.sin(seed * t))
alone = []
for seed in seeds:
    s = Simulation(replace(p, seed=seed), r, f)
    alone.append(s.run(lambda t, seed=seed: gradient(seed, t)).to_dict())
batch = Simulation.batch(p, r, f, seeds, backend="cuda")
while not all(s.finished for s in batch):
    Simulation.step_batch(batch, [gradient(seed, s.time_s) for seed, s in zip(seeds, batch)])
together = [s.outcome().to_dict() for s in batch]
print(json.dumps({"alone": alone, "together": together,
                  "positions": [np.abs(a.positions).sum() for a in batch]}))
"""


def test_a_batch_of_trials_in_one_launch_gives_each_trial_its_own_outcome():
    out = _in_simulator(_BATCH)
    assert out["together"] == out["alone"]
    assert len({json.dumps(o["outlets"]) for o in out["alone"]}) >= 2  # the trials differ


_STRUCTURE = """
import ast, inspect, json, textwrap
from swarmcli.core.kernels import minor_loop as kernels
from swarmcli.core.kernels import cuda as kernels_cuda
from swarmcli.core.kernels import region as kernels_region
from swarmcli.core.kernels import walls as kernels_walls
cpu = {name: getattr(m, name) for m in (kernels_region, kernels_walls, kernels)
       for name in dir(m) if name in kernels_cuda.DEVICE and hasattr(getattr(m, name), "py_func")}
bound = {}
for name, dev in kernels_cuda.DEVICE.items():
    g = dev.fn.__globals__  # the simulator keeps the Python function as .fn
    bound[name] = all(g[other] is kernels_cuda.DEVICE[other] for other in kernels_cuda.DEVICE)
    code, source = dev.fn.__code__, cpu[name].py_func.__code__
    # compiled again from the CPU function's own source, with each product rounded alone
    lines, first = inspect.getsourcelines(cpu[name].py_func)  # from its decorator on
    def_line = first + next(i for i, line in enumerate(lines) if line.lstrip().startswith("def "))
    same = (code.co_filename, code.co_firstlineno) == (source.co_filename, def_line)
    names = set(code.co_names) - {"mul_rn"} == set(source.co_names)
    tree = ast.parse(textwrap.dedent(inspect.getsource(cpu[name].py_func)))
    multiplies = any(isinstance(n, (ast.BinOp, ast.AugAssign)) and isinstance(n.op, ast.Mult)
                     for n in ast.walk(tree))
    rounded = ("mul_rn" in code.co_names) == multiplies
    bound[name] = bound[name] and same and names and rounded
print(json.dumps(bound))
"""


def test_device_functions_share_the_cpu_source_and_call_only_device_functions():
    """Each device copy is compiled from its CPU function's source (same file and line, same
    names, each product through mul_rn) and calls only device copies."""
    bound = _in_simulator(_STRUCTURE)
    assert set(bound) >= {"locate", "reflect", "round_corner", "bounce_exact", "minor_step"}
    assert all(bound.values())


def _nvvm_here() -> None:
    """Skip unless numba-cuda's NVVM can compile PTX here (swarmcli[gpu]; no GPU needed)."""
    if os.environ.get("NUMBA_ENABLE_CUDASIM") == "1":
        pytest.skip("the CUDA simulator compiles no PTX")
    try:
        from numba.cuda.cudadrv import nvvm

        nvvm.NVVM()  # loads libNVVM
        from numba.cuda import dispatcher

        dispatcher.get_current_device  # noqa: B018  # numba-cuda's, patched below
    except Exception as e:  # numba's own CUDA target without the CUDA toolkit, or none
        pytest.skip(f"no NVVM here to compile PTX ({type(e).__name__}): pip install "
                    "'swarmcli[gpu]'")


def _fmas(ptx: str) -> int:
    return len(re.findall(r"\bfma\.rn\.f64\b", ptx))


def test_the_cuda_kernel_has_no_fused_multiply_add(monkeypatch):
    """The PTX of kernels_cuda.advance, compiled for an H100 (sm_90) without a GPU: every
    product of floats rounded on its own (mul.rn.f64), as the CPU kernel computes it, and no
    fused multiply-add but those inside libdevice's hypot; the same helper compiled from its
    plain source does fuse (NVVM's default), so the count is a real check. Runs where
    numba-cuda and NVVM are installed."""
    _nvvm_here()
    import numba
    from numba import cuda, types

    from swarmcli.core.kernels import cuda as kernels_cuda
    from swarmcli.core.kernels import region as kernels_region
    from swarmcli.core.kernels.tables import empty_tables

    class Device:  # numba-cuda asks the current device for its compute capability
        compute_capability = (9, 0)

    from numba.cuda import dispatcher

    monkeypatch.setattr(dispatcher, "get_current_device", Device)

    def typed(a):
        return numba.typeof(np.ascontiguousarray(a).copy() if isinstance(a, np.ndarray) else a)

    t = empty_tables()
    head = (np.zeros((4, 2)), np.zeros(4, np.int16), np.zeros(4), np.zeros((1, 2)),
            np.zeros((0, 0, 2)), 4, np.zeros((1, 7), np.int64), 0.0, 0.002, 25, 0.3)
    sig = types.void(*map(typed, (*head, *t.grid, t.flow, *t.walls, *t.region, *t.caps)))
    ptx, _ = cuda.compile_ptx(kernels_cuda.advance.py_func, sig, cc=(9, 0))
    assert len(re.findall(r"\bmul\.rn\.f64\b", ptx)) >= 50
    # The only fused multiply-adds left are inside libdevice's hypot (the grid-normal fallback
    # of bounce_exact, kernels_walls._grid_normal): as many as its copies hold, counted by the
    # approximate reciprocal square root that only it uses.
    hypot, _ = cuda.compile_ptx(lambda x, y: math.hypot(x, y), types.float64(types.float64,
                                                                             types.float64),
                                device=True, cc=(9, 0))

    def rsqrts(text: str) -> int:
        return len(re.findall(r"\brsqrt\.approx", text))

    assert rsqrts(hypot) >= 1 and rsqrts(ptx) % rsqrts(hypot) == 0
    assert _fmas(ptx) == _fmas(hypot) * (rsqrts(ptx) // rsqrts(hypot))
    flow_sig = types.UniTuple(types.float64, 2)(types.float64[::1], types.uint64, types.uint64,
                                                 types.float64, types.float64)
    plain, _ = cuda.compile_ptx(kernels_region.flow_at.py_func, flow_sig, device=True,
                                cc=(9, 0))
    rounded, _ = cuda.compile_ptx(kernels_cuda.DEVICE["flow_at"].py_func, flow_sig,
                                  device=True, cc=(9, 0))
    assert _fmas(plain) >= 4 and _fmas(rounded) == 0


def _swarm(args: list[str], env=None) -> subprocess.CompletedProcess:
    run = subprocess.run([sys.executable, "-m", "swarmcli", *args], env=env,
                         capture_output=True, text=True)
    assert run.returncode == 0, run.stderr[-2000:]
    return run


@pytest.mark.slow
def test_steer_headless_on_cuda_gives_the_cpu_outcome(tmp_path):
    args = ["steer", "--headless", "--json", "--no-log", "--input", "autopilot", "--network",
            "y", "--particles", "16", "--flow", "0.02", "--duration", "1.5", "--seed", "7"]
    cpu = json.loads(_swarm(args).stdout)
    gpu = json.loads(_swarm([*args, "--backend", "cuda"], sim_env()).stdout)
    for timing in ("wall_s", "setup_s", "compile_s", "flow_cached"):  # and the 2nd finds the cache
        cpu.pop(timing), gpu.pop(timing)
    assert gpu == cpu
    assert 0 < sum(cpu["outlets"].values()) < 16 and cpu["major_steps"] == 30


def _rows(folder) -> list[list[str]]:
    lines = (folder / "summary.csv").read_text().splitlines()
    keep = [i for i, name in enumerate(lines[0].split(",")) if name != "wall_s"]
    return [[line.split(",")[i] for i in keep] for line in lines]


@pytest.mark.slow
def test_sweep_on_cuda_batches_each_point_and_gives_the_cpu_rows(tmp_path):
    args = ["sweep", "--vary", "flow=0.005,0.02", "--trials", "3", "--particles", "16",
            "--duration", "1.5", "--network", "y", "--no-logs", "--json"]
    _swarm([*args, "--workers", "1", "--out", str(tmp_path / "cpu")])
    _swarm([*args, "--backend", "cuda", "--out", str(tmp_path / "cuda")], sim_env())
    cpu, gpu = _rows(tmp_path / "cpu"), _rows(tmp_path / "cuda")
    assert gpu == cpu and len(cpu) == 7
    assert len({tuple(r[5:9]) for r in cpu[1:]}) >= 3  # the trials differ
    # one batch per point: its trials share the batch's wall time
    lines = (tmp_path / "cuda" / "summary.csv").read_text().splitlines()
    wall = lines[0].split(",").index("wall_s")
    assert len({line.split(",")[wall] for line in lines[1:4]}) == 1


@pytest.mark.parametrize("command", [
    ["steer", "--headless", "--no-log", "--particles", "10", "--duration", "0.1"],
    ["steer", "--input", "none", "--no-log"],
    ["sweep", "--trials", "2", "--particles", "10", "--duration", "0.1", "--no-logs"],
])
def test_backend_cuda_without_a_gpu_fails_with_one_line(tmp_path, monkeypatch, command):
    monkeypatch.chdir(tmp_path)
    result = CliRunner().invoke(app, [*command, "--backend", "cuda"])
    assert result.exit_code == 2
    lines = result.output.strip().splitlines()
    assert len(lines) == 1 and "cuda" in lines[0] and "swarmcli[gpu]" in lines[0]


def test_an_unknown_backend_is_refused(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    result = CliRunner().invoke(app, ["steer", "--headless", "--backend", "opencl", "--no-log"])
    assert result.exit_code == 2
    assert "opencl" in result.output


def test_a_rounded_copy_computes_what_its_source_does_and_falls_back_without_source(
        monkeypatch):
    """rounded_copy in plain Python (mul_rn is a * b there): the same results as the CPU
    helper's source; without a source (an install of compiled files only), the function's own
    code, with a warning that the GPU may then fuse multiply-adds."""
    from swarmcli.core.kernels import cuda as kernels_cuda
    from swarmcli.core.kernels import region as kernels_region

    f = kernels_region.flow_at.py_func
    namespace = {**vars(kernels_region), "mul_rn": kernels_cuda.mul_rn}
    copy = kernels_cuda.rounded_copy(f, namespace)
    flow = np.random.default_rng(1).uniform(-1, 1, 40)
    args = (flow, np.uint64(2), np.uint64(20), 0.3, 0.7)
    assert copy(*args) == f(*args) and copy.__code__ is not f.__code__
    assert "mul_rn" in copy.__code__.co_names

    def no_source(_):
        raise OSError("could not get source code")

    monkeypatch.setattr(kernels_cuda.inspect, "getsource", no_source)
    with pytest.warns(RuntimeWarning, match="may fuse multiply-adds"):
        plain = kernels_cuda.rounded_copy(f, namespace)
    assert plain.__code__ is f.__code__ and plain(*args) == f(*args)
