"""The autopilots at the points the paper reports (Figs. 7 and 8), beside the paper's operator.

Runs headless trials of every autopilot (or those named) on tree5, 500 chains, B = 3 mT, the
default Navier-Stokes flow, seeds 100..100+S-1 per point (held out: the expert's knobs were
tuned on other seeds), and prints the success rate (% of chains
that leave through the goal outlet) as mean (SD over seeds) beside the paper's value. Flow
fields are solved once per speed (then cached). Also reports the controllers' cost per command
(mean wall time of one ``command`` call over the trials, at 500 chains, and at 1e5 chains on
positions spread over the network).

    python bench/autopilot.py                          # every autopilot, 10 seeds
    python bench/autopilot.py --controllers expert --seeds 5 --points fig7
    python bench/autopilot.py --controllers operator   # the simulated person (device/operator)
    python bench/autopilot.py --json
"""

from __future__ import annotations

import argparse
import json
import statistics
import time
from dataclasses import replace

import numpy as np

from swarmcli.core.control.autopilots import (
    ExpertController,
    ExpertTuning,
    controller_names,
    make_controller,
)
from swarmcli.core.engine.simulation import Simulation
from swarmcli.device.autopilot import parse_autopilot
from swarmcli.report.paper import PAPER_POINTS
from swarmcli.session.settings import resolve
from swarmcli.session.setup import prepare_flow

PAPER = tuple(tuple(p) for p in PAPER_POINTS)
# "split above clump beyond 0.025 m/s": both starts at these speeds, no paper number
SPLIT_VS_CLUMP = (0.03, 0.04, 0.05)


def points(which: str) -> list[tuple]:
    out = [p for p in PAPER if which in ("all", p[0])]
    if which in ("all", "fig7", "split"):
        out += [("fig7", s, v, 500, None, None) for v in SPLIT_VS_CLUMP
                for s in ("clump", "split")]
    return out


def run_trial(controller, raster, flow, params, start: str) -> tuple[float, float, int]:
    """Success %, total seconds spent in command(), and the number of commands."""
    sim = Simulation(params, raster, flow, start=start)
    controller.reset(raster, sim.goal, params.gradient_limit_T_per_m, seed=params.seed)
    spent, calls = 0.0, 0
    clock = time.perf_counter
    while not sim.finished:
        t0 = clock()
        g = controller.command(sim.time_s, sim.positions, sim.status)
        spent += clock() - t0
        calls += 1
        sim.major_step(g)
    if sim.clipped_steps:
        raise AssertionError(f"{controller.name} exceeded the gradient limit")
    return sim.outcome().success_percent, spent, calls


def pilot(name: str):
    """A controller by name, or the simulated operator (``operator[:KEY=VALUE,...]``)."""
    if name.startswith("operator"):
        return parse_autopilot(f"autopilot:{name}", 0.5).controller
    return make_controller(name)


def command_cost(name: str, raster, n: int, repeats: int = 50) -> float:
    """Mean seconds per command on n positions spread over the network."""
    rng = np.random.default_rng(1)
    minx, miny, maxx, maxy = raster.network.polygon.bounds
    pts = np.zeros((0, 2))
    while len(pts) < n:
        cand = np.column_stack([rng.uniform(minx, maxx, 2 * n), rng.uniform(miny, maxy, 2 * n)])
        pts = np.concatenate([pts, cand[raster.contains(cand)]])
    pts = np.ascontiguousarray(pts[:n])
    status = np.zeros(n, dtype=np.int16)
    c = pilot(name)
    c.reset(raster, raster.network.goal, 0.5)
    c.command(0.0, pts, status)  # warm-up (numba, caches)
    t0 = time.perf_counter()
    for k in range(repeats):
        c.command(0.05 * k, pts, status)
    return (time.perf_counter() - t0) / repeats


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--controllers", default=",".join(controller_names()))
    ap.add_argument("--seeds", type=int, default=10)
    ap.add_argument("--first-seed", type=int, default=100,
                    help="seeds first..first+seeds-1 (100 on: never used to tune the expert)")
    ap.add_argument("--points", default="all", choices=("all", "fig7", "fig8", "split"))
    ap.add_argument("--json", action="store_true")
    ap.add_argument("--tune", default="", help="expert knobs, e.g. target=0.4,harm=1")
    args = ap.parse_args()
    names = args.controllers.split(",")
    rows = []
    prepared: dict[float, tuple] = {}
    for fig, start, flow_m_s, limit, paper, paper_sd in points(args.points):
        if flow_m_s not in prepared:
            settings = resolve({"flow": flow_m_s, "network": "tree5", "particles": 500,
                                "field": 3.0})
            prepared[flow_m_s] = prepare_flow(settings)
        raster, flow, params = prepared[flow_m_s]
        for name in names:
            controller = pilot(name)
            if name == "expert" and args.tune:
                controller = ExpertController(ExpertTuning(**_knobs(args.tune)))
            rates, spent, calls = [], 0.0, 0
            t0 = time.perf_counter()
            for seed in range(args.first_seed, args.first_seed + args.seeds):
                p = replace(params, seed=seed, gradient_limit_T_per_m=limit * 1e-3)
                rate, s, c = run_trial(controller, raster, flow, p, start)
                rates.append(rate)
                spent += s
                calls += c
            rows.append({"figure": fig, "start": start, "flow_m_per_s": flow_m_s,
                         "limit_mT_per_m": limit, "controller": name,
                         "mean": statistics.fmean(rates),
                         "sd": statistics.stdev(rates) if len(rates) > 1 else 0.0,
                         "min": min(rates), "paper": paper, "paper_sd": paper_sd,
                         "seeds": args.seeds, "wall_s": time.perf_counter() - t0,
                         "command_us": 1e6 * spent / max(calls, 1)})
            if not args.json:
                print(_line(rows[-1]), flush=True)
    raster = next(iter(prepared.values()))[0]
    cost = {name: {n: command_cost(name, raster, n) * 1e6 for n in (500, 100_000)}
            for name in names}
    if args.json:
        print(json.dumps({"rows": rows, "command_us_spread": cost}, indent=1))
        return
    for name, by_n in cost.items():
        print(f"{name}: one command {by_n[500]:.0f} us at 500 chains, "
              f"{by_n[100_000]:.0f} us at 1e5 chains (positions spread over the network)")


def _knobs(text: str) -> dict:
    out = {}
    for part in text.split(","):
        key, _, value = part.partition("=")
        out[key.strip()] = int(value) if key.strip() == "angles" else float(value)
    return out


def _line(r: dict) -> str:
    paper = "" if r["paper"] is None else f"{r['paper']:5.1f}"
    if r["paper_sd"] is not None:
        paper += f" ({r['paper_sd']:.1f})"
    return (f"{r['figure']} {r['start']:5s} flow {r['flow_m_per_s']:<6g} limit "
            f"{r['limit_mT_per_m']:4d}  {r['controller']:7s} {r['mean']:5.1f} ({r['sd']:4.1f}) "
            f"min {r['min']:5.1f}  paper {paper:12s} [{r['wall_s']:.1f} s, "
            f"{r['command_us']:.0f} us/command]")


if __name__ == "__main__":
    main()
