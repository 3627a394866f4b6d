"""Benchmark of steering through a rig's coils (``swarm steer --rig``) against the ideal rig.

Reports particle-steps per second of ``Simulation.major_step`` (the minor-loop kernel plus the
major step's bookkeeping: for the rig, the currents by bounded least squares, the coils' lag
and the drift table of the network's plane) in the ``y`` network (9.6 x 5.9 mm: inside the
real calibration's +-5 mm) with Table 1's flow, for the ideal rig (one drift for all) and for
the real 8-coil field maps (``minimag-maps``), in the same process on the same chains, in
turns (the best of each is reported). Workload: chains spread over the network, a 500 mT/m
gradient whose direction turns 90 degrees per second (so that every major step asks for new
currents), the swarm refilled when half of it has left. The goal (issue 31) is a rig no
slower than half the ideal rig; the load average is printed, since the machine may be shared.

    python bench/rig.py                       # N = 500 and 1e5, 3 s each
    python bench/rig.py --json --sizes 500 --seconds 1 --target swarm
"""

from __future__ import annotations

import argparse
import json
import math
import os
import time

import numba
import numpy as np

from swarmcli.core.engine.coils import CoilDrive, RigOptions
from swarmcli.core.engine.simulation import Simulation
from swarmcli.core.flow.field import analytic_flow
from swarmcli.core.grid.raster import rasterise
from swarmcli.core.model.params import Params
from swarmcli.core.network.vessels import load_network
from swarmcli.importers.rig import read_calibration

FLOW = 0.005  # m/s: Table 1
LIMIT = 0.5  # T/m
NETWORK = "y"


def spread(raster, n, rng):
    minx, miny, maxx, maxy = raster.network.polygon.bounds
    out = np.zeros((0, 2))
    while len(out) < n:
        pts = np.column_stack([rng.uniform(minx, maxx, 3 * n + 64),
                               rng.uniform(miny, maxy, 3 * n + 64)])
        out = np.concatenate([out, pts[raster.contains(pts)]])
    return out[:n]


def gradient_at(t):
    a = 0.3 + t * math.pi / 2
    return (LIMIT * math.cos(a), LIMIT * math.sin(a))


def timed(raster, flow, positions, seconds, drive):
    """Particle-steps per second of major_step with this drive (None: the ideal rig)."""
    params = Params(particles=len(positions), flow_m_per_s=FLOW, gradient_limit_T_per_m=LIMIT,
                    duration_s=86_400)

    def fresh():
        return Simulation(params, raster, flow, positions=positions.copy(), drive=drive)

    sim = fresh()
    sim.major_step(gradient_at(0.0))  # compiled, tables built
    steps, spent = 0, 0.0
    while spent < seconds:
        active = sim.active
        g = gradient_at(sim.time_s)
        t0 = time.perf_counter()
        sim.major_step(g)
        spent += time.perf_counter() - t0
        steps += active * params.minor_steps
        if sim.active < 0.5 * len(positions):
            sim = fresh()
    return steps / spent


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--sizes", default="500,100000")
    ap.add_argument("--seconds", type=float, default=3.0)
    ap.add_argument("--rounds", type=int, default=3,
                    help="alternate the two this many times; report the best of each")
    ap.add_argument("--rig", default="minimag-maps")
    ap.add_argument("--target", default="centre", choices=("centre", "swarm"))
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()
    raster = rasterise(load_network(NETWORK), 20e-6)
    flow = analytic_flow(raster, "poiseuille", FLOW)
    rig = read_calibration(args.rig).rig
    rows = []
    for n in (int(s) for s in args.sizes.split(",")):
        positions = spread(raster, n, np.random.default_rng(0))
        params = Params(particles=n, flow_m_per_s=FLOW, gradient_limit_T_per_m=LIMIT)
        drive = CoilDrive(rig, RigOptions(target=args.target), params, raster.network.polygon)
        ideal, coils = [], []
        for _ in range(args.rounds):  # in turn, so that a change of load hits both alike
            ideal.append(timed(raster, flow, positions, args.seconds / args.rounds, None))
            coils.append(timed(raster, flow, positions, args.seconds / args.rounds, drive))
        rows.append({"particles": n, "ideal_steps_per_s": max(ideal),
                     "rig_steps_per_s": max(coils), "ratio": max(coils) / max(ideal),
                     "rounds": {"ideal": ideal, "rig": coils}})
    out = {"network": NETWORK, "rig": args.rig, "target": args.target,
           "table_nodes": len(drive.tables.nodes), "threads": numba.get_num_threads(),
           "load_average": list(os.getloadavg()), "rows": rows}
    if args.json:
        print(json.dumps(out))
        return
    print(f"{NETWORK}, rig {args.rig} (target {args.target}), {out['threads']} threads, load "
          f"average {' '.join(f'{v:.2f}' for v in out['load_average'])}")
    print(f"{'chains':>8} {'ideal steps/s':>15} {'rig steps/s':>15} {'ratio':>7}")
    for r in rows:
        print(f"{r['particles']:>8} {r['ideal_steps_per_s']:>15.3g} {r['rig_steps_per_s']:>15.3g} "
              f"{r['ratio']:>7.2f}")


if __name__ == "__main__":
    main()
