"""Where the CPU minor loop's time goes: the kernel against its own fast-path floor.

For each N (chains spread over tree5) and each thread count, in one process:

- ``steering``: the kernel as ``bench/scale.py`` runs it (Poiseuille flow 0.005 m/s, walls,
  friction 0.3, a 500 mT/m gradient turning 90 degrees per second);
- ``floor``: the same chains with no flow and no gradient, so that every chain stays in its
  cell and every step of a chain away from the walls is the fast path on data already in the
  cache: what the kernel costs when nothing but its fast step runs (walls, gathers from
  memory, sorting and exits add to it);

and the share of the floor the kernel reaches. The floor is the scalar kernel's roofline on
the machine at hand: the kernel's speed is bounded by its fast step's instructions (about 60
scalar instructions, a third of them loads), not by memory (tree5's flow table, 14 MB, sits
in L3, and a chunk of 16 neighbouring chains keeps its rows in L1 for its 25 steps).

    python bench/roofline.py
    python bench/roofline.py --sizes 1000000 --threads 1,2 --json
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
import time
from pathlib import Path

import numba

sys.path.insert(0, str(Path(__file__).resolve().parent))
from scale import spread  # noqa: E402

from swarmcli.core.engine.simulation import Simulation  # noqa: E402
from swarmcli.core.flow.field import analytic_flow  # noqa: E402
from swarmcli.core.grid.raster import rasterise  # noqa: E402
from swarmcli.core.model.params import Params  # noqa: E402
from swarmcli.core.network.vessels import load_network  # noqa: E402

SPEED = 0.005  # m/s, Table 1
WORK = 5e7  # particle-steps timed per run


def rate(raster, positions, still: bool) -> float:
    """Particle-steps per second of the kernel on these chains (one untimed step first)."""
    n = len(positions)
    speed = 1e-12 if still else SPEED  # a field of (almost) no flow: every chain stays put
    flow = analytic_flow(raster, "poiseuille", speed)
    params = Params(particles=n, flow_m_per_s=speed, friction=0.3,
                    gradient_limit_T_per_m=0.5, duration_s=1e4)
    sim = Simulation(params, raster, flow, positions=positions)
    limit = 0.0 if still else 0.5

    def gradient(t: float) -> tuple[float, float]:
        return (limit * math.cos(math.pi / 2 * t), limit * math.sin(math.pi / 2 * t))

    sim.major_step(gradient(0.0))
    steps = max(2, round(WORK / (n * params.minor_steps)))
    t0 = time.perf_counter()
    for _ in range(steps):
        sim.major_step(gradient(sim.time_s))
    return n * params.minor_steps * steps / (time.perf_counter() - t0)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sizes", default="100000,1000000")
    ap.add_argument("--threads", default="1,2")
    ap.add_argument("--json", action="store_true")
    a = ap.parse_args()
    raster = rasterise(load_network("tree5"), 20e-6)
    rows = []
    load = os.getloadavg()[0]
    for n in (int(s) for s in a.sizes.split(",")):
        positions = spread(raster, n)
        for threads in (int(s) for s in a.threads.split(",")):
            numba.set_num_threads(min(threads, numba.config.NUMBA_NUM_THREADS))
            steering = rate(raster, positions, still=False)
            floor = rate(raster, positions, still=True)
            rows.append({"particles": n, "threads": threads, "steering": steering,
                         "floor": floor, "share_of_floor": steering / floor})
    load = max(load, os.getloadavg()[0])
    if a.json:
        print(json.dumps({"load_average": load, "rows": rows}))
        return
    print(f"tree5, {os.cpu_count()} CPUs, load average up to {load:.2f}")
    for r in rows:
        print(f"N = {r['particles']:>9,}  threads {r['threads']}  steering "
              f"{r['steering']:.3g}  floor {r['floor']:.3g} particle-steps/s  "
              f"kernel at {100 * r['share_of_floor']:.0f}% of the floor")


if __name__ == "__main__":
    main()
