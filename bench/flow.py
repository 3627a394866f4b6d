"""Benchmark of the flow-field solve, the cache and the lookup grid.

Reports, for tree5: the time to solve Navier-Stokes (and Stokes) at 0.005 and 0.06 m/s, without
the cache; the time to load the same field from the cache; the mesh (triangles, unknowns) and
the lookup grid (nodes inside the vessels) against the paper's table of about 7000 points. The
baseline of the ratios, run in the same process, is the analytic Poiseuille field of the core
issue (a stream-function construction with a sparse biharmonic solve near the junctions).
With --convergence, the outlet shares at mesh sizes 0.2, 0.1 and 0.05 mm (slow: about a minute).

    python bench/flow.py
    python bench/flow.py --json --convergence
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import statistics
import tempfile
import time

PAPER_TABLE_POINTS = 7000


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    parser.add_argument("--convergence", action="store_true",
                        help="also the outlet shares at three mesh sizes")
    args = parser.parse_args()
    cache = tempfile.mkdtemp(prefix="swarm-bench-flow-")
    os.environ["SWARM_CACHE_DIR"] = cache
    try:
        measure(args)
    finally:
        shutil.rmtree(cache, ignore_errors=True)


def measure(args) -> None:

    from swarmcli.core.flow.field import FlowSpec, analytic_flow
    from swarmcli.core.grid.raster import rasterise
    from swarmcli.core.network.vessels import load_network
    from swarmcli.session import flowstore

    raster = rasterise(load_network("tree5"), 20e-6)
    analytic_flow(raster, "poiseuille", 0.005)  # warm up (numba, scipy)
    t = time.perf_counter()
    analytic_flow(raster, "poiseuille", 0.005)
    baseline = time.perf_counter() - t
    rows = []
    for model in ("navier-stokes", "stokes"):
        for speed in (0.005, 0.06):
            spec = FlowSpec(model, speed)
            t = time.perf_counter()
            flow = flowstore.cached_flow(raster, spec)  # empty cache: solves, then stores
            solve = time.perf_counter() - t
            loads = []
            for _ in range(5):
                t = time.perf_counter()
                again = flowstore.cached_flow(raster, spec)
                loads.append(time.perf_counter() - t)
            assert again.info["cached"]
            info = flow.info
            rows.append({
                "model": model, "inlet_speed_m_per_s": speed,
                "reynolds": round(info["reynolds"], 2), "solve_s": round(solve, 2),
                "cache_load_s": round(statistics.median(loads), 4),
                "solve_over_baseline": round(solve / baseline, 1),
                "load_over_baseline": round(statistics.median(loads) / baseline, 3),
                "newton_steps": info["newton_steps"], "triangles": info["triangles"],
                "shares_percent": {k: round(v, 3)
                                   for k, v in info["outlet_share_percent"].items()},
            })
    cache_file = next((flowstore.cache_dir() / "flow").glob("*.npz"))
    report = {
        "network": "tree5", "baseline": "analytic poiseuille field",
        "baseline_s": round(baseline, 3), "runs": rows,
        "grid_nodes": raster.grid.nx * raster.grid.ny,
        "grid_points_inside": int(raster.inside.sum()),
        "paper_table_points": PAPER_TABLE_POINTS,
        "cache_file_bytes": cache_file.stat().st_size,
    }
    if args.convergence:
        report["convergence"] = []
        for h in (2e-4, 1e-4, 5e-5):
            flow = flowstore.cached_flow(raster, FlowSpec("navier-stokes", 0.06, h))
            report["convergence"].append({
                "mesh_size_mm": h * 1e3, "triangles": flow.info["triangles"],
                "solve_s": round(flow.info["solve_s"], 1),
                "shares_percent": {k: round(v, 4)
                                   for k, v in flow.info["outlet_share_percent"].items()}})
    if args.json:
        print(json.dumps(report))
        return
    print(f"tree5, lookup grid {raster.grid.nx} x {raster.grid.ny} at 20 um: "
          f"{report['grid_points_inside']:,} nodes inside the vessels (the paper's table: about "
          f"{PAPER_TABLE_POINTS:,} points); cache file {report['cache_file_bytes'] / 1e6:.1f} MB")
    print(f"baseline (analytic Poiseuille field, same process): {baseline:.3f} s")
    print(f"{'model':>14} {'v_f m/s':>8} {'Re':>6} {'triangles':>10} {'Newton':>6} "
          f"{'solve s':>8} {'x base':>7} {'cache s':>8} {'x base':>7}")
    for r in rows:
        print(f"{r['model']:>14} {r['inlet_speed_m_per_s']:>8g} {r['reynolds']:>6.1f} "
              f"{r['triangles']:>10,} {r['newton_steps']:>6} {r['solve_s']:>8.2f} "
              f"{r['solve_over_baseline']:>7.1f} {r['cache_load_s']:>8.3f} "
              f"{r['load_over_baseline']:>7.3f}")
    for r in report.get("convergence", []):
        shares = ", ".join(f"{k} {v:.3f}" for k, v in r["shares_percent"].items())
        print(f"mesh {r['mesh_size_mm']:g} mm: {r['triangles']:,} triangles, "
              f"{r['solve_s']} s; shares % {shares}")


if __name__ == "__main__":
    main()
