"""Benchmark of the minor loop at scale: particle-steps per second for 1e5 to 1e7 chains.

Runs the engine (``Simulation.major_step``) in tree5 with Poiseuille flow (0.005 m/s, Table 1)
and walls, particles spread over the network, a 500 mT/m gradient turning 90 degrees per
second, on every backend available here (cpu; cuda when numba finds a GPU). One major step is
run first and not timed (compilation, upload); then major steps of 25 minor steps are
timed, at least 3 and at least 5e7 particle-steps (``--steps`` sets the number). The ratio
column compares each run with the cpu run at the smallest N, measured in the same process.
``--baseline`` also runs, in the same process and on the same particles, the cpu kernel as it
was before issue 9's optimisation (tests/core/kernels/reference_kernels.py, particles in their own
order), as backend "cpu-before", and reports each cpu run's speed-up over it.
Issue 9's targets: cpu 2e8 particle-steps/s at 1e6 on the 2-core machine, cuda 5e9 at 1e7 on
one H100 or H200.

    python bench/scale.py                       # N = 1e5, 1e6, 1e7 on each backend
    python bench/scale.py --sizes 100000 --steps 40 --json
    python bench/scale.py --sizes 1000000 --backends cpu --baseline
"""

from __future__ import annotations

import argparse
import json
import math
import os
import time

import numpy as np

from swarmcli.core.engine.simulation import Simulation
from swarmcli.core.flow.field import analytic_flow
from swarmcli.core.grid.raster import rasterise
from swarmcli.core.model.params import Params
from swarmcli.core.network.vessels import load_network
from swarmcli.errors import SwarmError

SPEED = 0.005  # m/s, Table 1
WORK = 5e7  # particle-steps timed per run at least (unless --steps)


def spread(raster, n: int, seed: int = 0) -> np.ndarray:
    """n points drawn uniformly over the vessels."""
    rng = np.random.default_rng(seed)
    lo = np.array(raster.network.polygon.bounds[:2])
    hi = np.array(raster.network.polygon.bounds[2:])
    out, have = [], 0
    while have < n:
        pts = lo + (hi - lo) * rng.uniform(0, 1, (max(1024, 2 * (n - have)), 2))
        pts = pts[raster.contains(pts)]
        out.append(pts)
        have += len(pts)
    return np.concatenate(out)[:n]


def available_backends() -> dict[str, str]:
    """backend -> "" if it runs here, else why not."""
    from swarmcli.core.engine.backend import check_backend

    out = {"cpu": ""}
    try:
        check_backend("cuda")
        out["cuda"] = ""
    except SwarmError as e:
        out["cuda"] = str(e)
    return out


def measure(backend: str, raster, flow, positions: np.ndarray, steps: int) -> dict:
    if backend == "cpu-before":
        return _before(raster, flow, positions, steps)
    params = Params(particles=len(positions), flow_m_per_s=SPEED, friction=0.3,
                    gradient_limit_T_per_m=0.5, duration_s=1e4)
    sim = Simulation(params, raster, flow, positions=positions, backend=backend)

    def gradient(t):
        return (0.5 * math.cos(math.pi / 2 * t), 0.5 * math.sin(math.pi / 2 * t))

    sim.major_step(gradient(sim.time_s))  # compile, upload: not timed
    t0 = time.perf_counter()
    for _ in range(steps):
        sim.major_step(gradient(sim.time_s))
    _ = sim.active  # counts are on the host after every step on either backend
    wall = time.perf_counter() - t0
    rate = len(positions) * params.minor_steps * steps / wall
    return {"backend": backend, "particles": len(positions), "major_steps": steps,
            "wall_s": wall, "particle_steps_per_s": rate, "active": sim.active,
            "real_time_factor": steps * params.major_period_s / wall}


def _before(raster, flow, positions: np.ndarray, steps: int) -> dict:
    """measure() with the previous cpu kernel, particles unsorted (the engine as it was)."""
    import sys
    from pathlib import Path

    from swarmcli.core.engine import swarm

    sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
    import os

    os.environ["SWARM_REFERENCE_AS_BEFORE"] = "1"  # compiled as it was then (numba's inlining)
    from tests.core.kernels import reference_kernels

    real, sort_min = swarm.kernels.advance, swarm.SORT_MIN_PARTICLES

    def previous(*args):
        # The previous kernel takes no fast-path table and no parts (kernels_region.in_parts):
        # it runs over all the chains on numba's threads, called for part 0 alone.
        # A cpu swarm here is one trial: drift holds its one drift velocity.
        pos, status, exit_time, drift, _per_trial, *rest, _free, _kicks, part, _parts = args
        if part == 0:
            reference_kernels.advance(pos, status, exit_time, float(drift[0, 0]),
                                      float(drift[0, 1]), *rest)

    swarm.kernels.advance, swarm.SORT_MIN_PARTICLES = previous, len(positions) + 1
    try:
        row = measure("cpu", raster, flow, positions, steps)
    finally:
        swarm.kernels.advance, swarm.SORT_MIN_PARTICLES = real, sort_min
    return {**row, "backend": "cpu-before"}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sizes", default="100000,1000000,10000000")
    ap.add_argument("--steps", type=int, default=None,
                    help="timed major steps per run (default: at least 3, and enough for 5e7 "
                    "particle-steps: 20 at N = 1e5, so that a short run is not all noise)")
    ap.add_argument("--backends", default="cpu,cuda")
    ap.add_argument("--baseline", action="store_true",
                    help="also time the cpu kernel as it was before issue 9 (cpu-before)")
    ap.add_argument("--json", action="store_true")
    a = ap.parse_args()
    sizes = [int(float(s)) for s in a.sizes.split(",")]
    raster = rasterise(load_network("tree5"))
    flow = analytic_flow(raster, "poiseuille", SPEED)
    status = available_backends()
    status["cpu-before"] = ""
    backends = a.backends.split(",") + (["cpu-before"] if a.baseline else [])
    rows = []
    for backend in backends:
        if status.get(backend, f"unknown backend {backend!r}"):
            rows.append({"backend": backend, "not_available": status.get(backend, "unknown")})
            continue
        for n in sizes:
            steps = a.steps or max(3, round(WORK / (n * Params().minor_steps)))
            rows.append(measure(backend, raster, flow, spread(raster, n), steps))
    base = next((r for r in rows if r.get("backend") == "cpu" and "wall_s" in r), None)
    before = {r["particles"]: r for r in rows if r.get("backend") == "cpu-before"}
    for r in rows:
        if base and "wall_s" in r:
            r["ratio_to_cpu_smallest"] = r["particle_steps_per_s"] / base["particle_steps_per_s"]
        if r.get("backend") == "cpu" and r["particles"] in before:
            r["speedup_over_before"] = (r["particle_steps_per_s"]
                                        / before[r["particles"]]["particle_steps_per_s"])
    info = {"cpus": os.cpu_count(), "load_avg": os.getloadavg(), "rows": rows}
    if a.json:
        print(json.dumps(info))
        return
    print(f"tree5, Poiseuille {SPEED} m/s, {os.cpu_count()} CPUs, load average "
          f"{info['load_avg'][0]:.2f} at the end")
    for r in rows:
        if "not_available" in r:
            print(f"{r['backend']:>5}: not available ({r['not_available']})")
        else:
            gain = (f"  {r['speedup_over_before']:.2f}x cpu-before"
                    if "speedup_over_before" in r else "")
            print(f"{r['backend']:>10}  N = {r['particles']:>9,}  "
                  f"{r['particle_steps_per_s']:.3g} particle-steps/s  "
                  f"{r['real_time_factor']:.2f}x real time  ratio "
                  f"{r.get('ratio_to_cpu_smallest', float('nan')):.2f}{gain}")


if __name__ == "__main__":
    main()
