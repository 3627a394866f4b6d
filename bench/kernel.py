"""Benchmark of the minor-loop kernel against a MATLAB-style vectorised baseline.

Reports particle-steps per second in tree5 with flow (Table 1's 0.005 m/s unless --flow) and
walls for several swarm sizes, for
swarm's compiled kernel and, in the same process on the same particles, for the way the paper's
MATLAB simulator worked: vectorised array code that looks every particle's flow up among about
7000 scattered samples and tests every particle against the vessel polygon each step
(matplotlib's Path.contains_points, MATLAB's inpolygon), reflecting those outside. The lookup
is done two ways: linear interpolation over the samples' triangulation (scipy's
LinearNDInterpolator, like MATLAB's scatteredInterpolant with its default 'linear' method),
and the nearest sample (scipy's cKDTree, a quicker and cruder lookup): the first is the
baseline of the ratio, the second is reported as a harder one.

Two workloads: "steering" (particles spread over the network, a 500 mT/m gradient whose
direction turns 90 degrees per second) and "pinned" (the same after 2 s of a fixed gradient,
so that most particles press against a wall, the costly case).

Beside each 2-D measurement, the same workload in 3-D (issue 33): chains spread over the
lumen of tree5-3d (tree5 bent out of plane, core.engine.tubes), under the same gradient in
the x-y plane, with gravity and buoyancy along -z (so chains also sink onto the lower walls),
in the same process; ``cost_3d_over_2d`` is the 2-D rate over the 3-D one (the goal: at most
2). --no-matlab leaves the MATLAB-style baselines out (they take most of the run).

    python bench/kernel.py                 # N = 500, 1e4, 1e5, 1e6
    python bench/kernel.py --json --sizes 500,100000
    python bench/kernel.py --sizes 500,100000 --no-matlab
    python bench/kernel.py --sizes 1000000 --no-matlab --breakdown   # 3-D: where time goes
"""

from __future__ import annotations

import argparse
import json
import math
import os
import time

import numba
import numpy as np
from matplotlib.path import Path
from scipy.interpolate import LinearNDInterpolator
from scipy.spatial import cKDTree

from swarmcli.core.engine.simulation import Simulation
from swarmcli.core.engine.tubes import TubeTrial, drift_3d
from swarmcli.core.flow.field import analytic_flow, sample_bilinear
from swarmcli.core.grid.raster import rasterise
from swarmcli.core.grid.tubes import capsules, discs, distances, in_network
from swarmcli.core.kernels import minor_loop as kernels
from swarmcli.core.kernels.region import in_parts, readonly, threads_for
from swarmcli.core.kernels.tube_tables import SEG_LENGTH, SEG_RADIUS
from swarmcli.core.model.params import Params
from swarmcli.core.network.tubes import load_any
from swarmcli.core.network.vessels import load_network

FLOW = 0.005  # m/s: Table 1's default; --flow 0.02 for the paper's Figure 8 setting
LIMIT = 0.5  # T/m
LOOKUP_POINTS = 7000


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


def make_sim(raster, flow, positions):
    params = Params(particles=len(positions), flow_m_per_s=flow.inlet_speed_m_per_s,
                    gradient_limit_T_per_m=LIMIT,
                    duration_s=86_400)
    return Simulation(params, raster, flow, positions=positions)


def time_swarm(raster, flow, positions, seconds, pinned):
    """Particle-steps per second of Simulation.major_step (kernel plus bookkeeping)."""
    sim = make_sim(raster, flow, positions.copy())
    if pinned:
        for _ in range(40):
            sim.major_step((0.3, 0.4))
    steps, spent = 0, 0.0
    while spent < seconds:
        active = sim.active
        g = (0.3, 0.4) if pinned else gradient_at(sim.time_s)
        t0 = time.perf_counter()
        sim.major_step(g)
        spent += time.perf_counter() - t0
        steps += active * sim.params.minor_steps
        if sim.active < 0.5 * len(positions):  # refill: keep the swarm size near N
            sim = make_sim(raster, flow, positions.copy())
    return steps / spent, sim


def spread_3d(net, n, rng):
    """n points uniformly over the lumen of a 3-D network: uniform points of capsules drawn
    by their volumes, each kept with probability one over the number of capsules that hold
    it (so that the union is covered evenly), and not beyond an end disc. (Drawing from the
    network's box instead kept 1 point in 30 and took 100 s for 10^6.)"""
    caps, ends = capsules(net), discs(net)
    rows = caps.rows
    r, length = rows[:, SEG_RADIUS], rows[:, SEG_LENGTH]
    volume = math.pi * r * r * length + 4.0 / 3.0 * math.pi * r ** 3
    out = np.zeros((0, 3))
    while len(out) < n:
        m = 2 * (n - len(out)) + 64
        s = rng.choice(len(rows), m, p=volume / volume.sum())
        local = rng.uniform(-1.0, 1.0, (m, 3)) * r[s, None]  # along, across, across
        local[:, 0] = rng.uniform(-r[s], length[s] + r[s])
        u = rows[s, 3:6]
        e1 = np.cross(u, np.where(np.abs(u[:, 2:3]) < 0.9, [0.0, 0.0, 1.0], [1.0, 0.0, 0.0]))
        e1 /= np.linalg.norm(e1, axis=1)[:, None]
        e2 = np.cross(u, e1)
        pts = (rows[s, 0:3] + local[:, 0:1] * u + local[:, 1:2] * e1 + local[:, 2:3] * e2)
        d, _ = distances(pts, caps)
        holds = d <= r
        mine = holds[np.arange(m), s]
        keep = mine & (rng.random(m) * holds.sum(axis=1) < 1.0) & in_network(pts, caps, ends)
        out = np.concatenate([out, pts[keep]])
    return out[:n]


def make_trial(net, flow_m_per_s, positions):
    params = Params(particles=len(positions), flow_m_per_s=flow_m_per_s,
                    gradient_limit_T_per_m=LIMIT, duration_s=86_400)
    return TubeTrial(params, net, positions=positions)


def time_tubes(net, flow_m_per_s, positions, seconds, pinned):
    """Particle-steps per second of TubeTrial.major_step in 3-D, the gradients of
    time_swarm with no vertical component."""
    trial = make_trial(net, flow_m_per_s, positions.copy())
    if pinned:
        for _ in range(40):
            trial.major_step((0.3, 0.4, 0.0))
    steps, spent = 0, 0.0
    while spent < seconds:
        active = trial.active
        g = (0.3, 0.4) if pinned else gradient_at(trial.time_s)
        t0 = time.perf_counter()
        trial.major_step((g[0], g[1], 0.0))
        spent += time.perf_counter() - t0
        steps += active * trial.params.minor_steps
        if trial.active < 0.5 * len(positions):
            trial = make_trial(net, flow_m_per_s, positions.copy())
    return steps / spent


def breakdown_3d(net, flow_m_per_s, positions, steps=8):
    """Where the 3-D steering step's time goes (--breakdown): after `steps` major steps, the
    share of the active chains by the path their next step starts on (tube_lanes: zone and
    cells' stretch in lanes; the cells' fast path one by one; junction lanes; the other
    general steps), and the milliseconds of one major step's kernel on one thread and on
    the trial's threads, and of one sort of the slots."""
    # here, so that the rest of the benchmark also runs against a checkout without lanes
    from swarmcli.core.kernels import tube_lanes, tube_loop
    from swarmcli.core.kernels.tube_tables import (
        SEG_CELLS_HI,
        SEG_CELLS_LO,
        SEG_ZONE_HI,
        SEG_ZONE_LO,
    )

    trial = make_trial(net, flow_m_per_s, positions.copy())
    for _ in range(steps):
        g = gradient_at(trial.time_s)
        trial.major_step((g[0], g[1], 0.0))
    tb, p = trial.tables, trial.params
    rows, cells = tb.capsules.rows, tb.cells
    on = trial._status == kernels.ACTIVE
    pos, home = trial._pos[on], trial._home[on]
    f = np.floor((pos - [cells.x0, cells.y0, cells.z0]) * cells.inv_h).astype(np.int64)
    c = (f[:, 2] * cells.ny + f[:, 1]) * cells.nx + f[:, 0]
    row = rows[np.maximum(home, 0)]
    rel = pos - row[:, 0:3]
    t = np.einsum("nk,nk->n", rel, row[:, 3:6])
    d2 = np.einsum("nk,nk->n", rel, rel) - t * t
    held = (home >= 0) & (d2 < row[:, SEG_RADIUS] ** 2)
    zone = held & (t >= row[:, SEG_ZONE_LO]) & (t <= row[:, SEG_ZONE_HI])
    stretch = held & ~zone & (t >= row[:, SEG_CELLS_LO]) & (t <= row[:, SEG_CELLS_HI])
    fast = ~zone & ~stretch & (cells.fast[c] >= 0)
    junction = ((cells.fast[c] < 0) & (cells.cap[c] == -1)
                & (np.diff(cells.ptr)[c] <= tube_lanes.JUNCTION_LIST))
    shares = {"zone (lanes)": zone, "cells' stretch (lanes)": stretch,
              "cells' fast path": fast, "junction lanes": junction,
              "other general steps": ~(zone | stretch | fast | junction)}
    out = {name: float(m.mean()) for name, m in shares.items()}
    kicks = readonly(np.zeros((0, 0, 3)))
    drift = readonly(drift_3d(p, np.array([0.3, 0.4, 0.0])).reshape(1, 3))
    for parts in (1, threads_for(len(trial._pos))):
        args = (trial._pos.copy(), trial._status.copy(), trial._exit_time.copy(),
                trial._home.copy(), drift, len(trial._pos), 0.0, p.dt_s, p.minor_steps,
                p.friction, cells, rows, tb.discs, trial._speed, kicks)
        t0 = time.perf_counter()
        in_parts(tube_loop.advance_tubes, args, parts)
        out[f"kernel on {parts} thread{'s' if parts > 1 else ''} (ms)"] = (
            (time.perf_counter() - t0) * 1e3)
    t0 = time.perf_counter()
    trial._sort()
    out["one sort (ms)"] = (time.perf_counter() - t0) * 1e3
    return out


class MatlabStyle:
    """The paper's approach in vectorised numpy: scattered lookup table and inpolygon."""

    def __init__(self, raster, flow, params, rng, lookup):
        net = raster.network
        self.path = Path(np.asarray(net.polygon.exterior.coords))
        samples = spread(raster, LOOKUP_POINTS, rng)
        table = sample_bilinear(flow.velocity, raster.grid, samples)
        if lookup == "linear":
            self.lookup = LinearNDInterpolator(samples, table, fill_value=0.0)
        else:
            tree = cKDTree(samples)
            self.lookup = lambda p: table[tree.query(p)[1]]
        self.segs = net.boundary_segments()
        ends, self.cap_out = net.cap_arrays()
        self.cap_a, self.cap_b = ends[:, 0], ends[:, 1]
        self.mobility = params.derived.drift_per_gradient_m_per_s_per_T_per_m
        self.dt, self.friction = params.dt_s, params.friction

    def minor_step(self, pos, active, g):
        rows = np.flatnonzero(active)
        p = pos[rows]
        d = (self.lookup(p) + self.mobility * np.asarray(g)) * self.dt
        q = p + d
        out = ~self.path.contains_points(q)
        if out.any():
            q[out], left = self._leave_or_bounce(p[out], d[out], q[out])
            active[rows[np.flatnonzero(out)[left]]] = False
        pos[rows] = q

    def _leave_or_bounce(self, p, d, q):
        left = np.zeros(len(q), dtype=bool)
        for a, b, u in zip(self.cap_a, self.cap_b, self.cap_out, strict=True):
            s0, s1 = (p - a) @ u, (q - a) @ u
            e = b - a
            lam = ((p + (s0 / (s0 - s1 + 1e-300))[:, None] * d - a) @ e) / (e @ e)
            left |= (s0 <= 0) & (s1 > 0) & (lam >= 0) & (lam <= 1)
        # Reflect the rest at the nearest wall segment: mirror the normal component.
        a, b = self.segs[:, 0], self.segs[:, 1]
        e = b - a
        t = np.clip(((q[:, None, :] - a) * e).sum(-1) / (e * e).sum(-1), 0, 1)
        foot = a + t[..., None] * e
        dist = np.linalg.norm(q[:, None, :] - foot, axis=-1)
        k = dist.argmin(axis=1)
        n = np.column_stack([-e[k, 1], e[k, 0]]) / np.linalg.norm(e[k], axis=1)[:, None]
        dn = (d * n).sum(1)
        tang = d - dn[:, None] * n
        tl = np.linalg.norm(tang, axis=1)
        keep = np.clip(1 + self.friction * dn / np.maximum(tl, 1e-300), 0, 1)
        z0 = ((p - a[k]) * n).sum(1)
        r = p + keep[:, None] * tang + (-dn - 2 * z0)[:, None] * n
        bad = ~self.path.contains_points(r)
        r[bad] = p[bad]
        r[left] = q[left]
        return r, left


def time_baseline(raster, flow, positions, seconds, rng, pinned, start_sim, lookup):
    params = start_sim.params
    base = MatlabStyle(raster, flow, params, rng, lookup)
    pos = start_sim.positions.copy() if pinned else positions.copy()
    active = start_sim.status == kernels.ACTIVE if pinned else np.ones(len(pos), dtype=bool)
    steps, spent, t = 0, 0.0, 0.0
    while spent < seconds:
        g = (0.3, 0.4) if pinned else gradient_at(t)
        n_active = int(active.sum())
        t0 = time.perf_counter()
        base.minor_step(pos, active, g)
        spent += time.perf_counter() - t0
        steps += n_active
        t += params.dt_s
    return steps / spent


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--sizes", default="500,10000,100000,1000000")
    ap.add_argument("--seconds", type=float, default=2.0, help="timed seconds per measurement")
    ap.add_argument("--flow", type=float, default=FLOW, help="inlet centre-line speed, m/s")
    ap.add_argument("--json", action="store_true")
    ap.add_argument("--no-matlab", action="store_true",
                    help="leave out the MATLAB-style baselines (2-D against 3-D only)")
    ap.add_argument("--breakdown", action="store_true",
                    help="also: where the 3-D steering step's time goes, at each size")
    args = ap.parse_args()
    sizes = [int(float(s)) for s in args.sizes.split(",")]
    raster = rasterise(load_network("tree5"))
    flow = analytic_flow(raster, "poiseuille", args.flow)
    net3 = load_any("tree5-3d")
    rng = np.random.default_rng(0)
    make_sim(raster, flow, spread(raster, 10, rng)).major_step((0.1, 0.1))  # compile / load
    make_trial(net3, args.flow, spread_3d(net3, 10, rng)).major_step((0.1, 0.1, 0.0))
    load_before = os.getloadavg()
    rows = []
    for n in sizes:
        positions = spread(raster, n, rng)
        positions_3d = spread_3d(net3, n, rng)
        for workload in ("steering", "pinned"):
            pinned = workload == "pinned"
            ours, sim = time_swarm(raster, flow, positions, args.seconds, pinned)
            ours_3d = time_tubes(net3, args.flow, positions_3d, args.seconds, pinned)
            row = {"particles": n, "workload": workload, "swarm_steps_per_s": ours,
                   "swarm_3d_steps_per_s": ours_3d, "cost_3d_over_2d": ours / ours_3d}
            line = (f"N={n:>8} {workload:>8}: swarm {ours:9.3g} particle-steps/s | 3-D "
                    f"{ours_3d:9.3g} (a 3-D step costs {ours / ours_3d:4.2f} 2-D ones)")
            if not args.no_matlab:
                linear = time_baseline(raster, flow, positions, args.seconds, rng, pinned, sim,
                                       "linear")
                nearest = time_baseline(raster, flow, positions, args.seconds, rng, pinned,
                                        sim, "nearest")
                row.update({"matlab_style_steps_per_s": linear, "ratio": ours / linear,
                            "nearest_lookup_steps_per_s": nearest,
                            "ratio_to_nearest_lookup": ours / nearest})
                line += (f" | MATLAB-style {linear:9.3g} (ratio {ours / linear:6.0f}) | "
                         f"nearest-sample variant {nearest:9.3g} (ratio "
                         f"{ours / nearest:5.0f})")
            rows.append(row)
            if not args.json:
                print(line, flush=True)
        if args.breakdown:
            parts = breakdown_3d(net3, args.flow, positions_3d)
            rows.append({"particles": n, "breakdown_3d": parts})
            if not args.json:
                print(f"N={n:>8} 3-D steering breakdown: " + ", ".join(
                    f"{k} {v:.0f}" if k.endswith("(ms)") else f"{k} {v:.1%}"
                    for k, v in parts.items()), flush=True)
    load = {"before": load_before, "after": os.getloadavg()}
    if args.json:
        print(json.dumps({"network": "tree5", "network_3d": "tree5-3d",
                          "flow_m_per_s": args.flow, "gradient_mT_per_m": LIMIT * 1e3,
                          "threads": numba.get_num_threads(), "lookup_points": LOOKUP_POINTS,
                          "load_average_1_5_15_min": load, "results": rows}, indent=2))
    else:
        print(f"load average (1, 5, 15 min): before {load_before}, after {load['after']}")


if __name__ == "__main__":
    main()
