"""Benchmark of ``swarm sweep``: the paper's Fig. 7 (both starts) and Fig. 8 studies, 340 trials.

fig7 (24 points) and fig8 (10 points), 10 trials each of 500 chains in tree5 with the default
autopilot and the default Navier-Stokes flow, run as ``swarm sweep --preset ...`` runs them
(local process pool over every core, a session log per trial unless --no-logs). The flow
fields are solved (or read from the cache) first and timed apart. Reported: the wall time of
the trials, their simulated time and the ratio of the two (the baseline is real time: a
trial run live takes its simulated time). Targets: the 340 trials within 60 s, at least 100x
faster than real time. The machine's load average is printed before and after, since a
shared machine's other work slows the run.

    python bench/sweep.py
    python bench/sweep.py --workers 2 --no-logs --json
    python bench/sweep.py --fresh-cache      # time the 13 flow solves too (minutes)
    python bench/sweep.py --no-logs --baseline  # batched trials against one by one

Without logs the trials of a job run as one batch (one kernel call per major step for all of
them, sweep/worker.run_batch); ``--baseline`` runs both presets again with each job's trials
one after the other, in the same process, and checks that every trial's row is the same.
"""

from __future__ import annotations

import argparse
import json
import os
import tempfile
import time
from pathlib import Path


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--workers", type=int, default=None, help="default: one per core")
    ap.add_argument("--trials", type=int, default=None, help="default: the presets' 10")
    ap.add_argument("--controller", default=None, help="default: the default autopilot")
    ap.add_argument("--no-logs", action="store_true", help="write no session logs")
    ap.add_argument("--fresh-cache", action="store_true",
                    help="solve every flow field into an empty cache (times the solves)")
    ap.add_argument("--baseline", action="store_true",
                    help="also run both presets with each job's trials one after the other "
                    "(the sweep path before batching) in this process, and compare the rows")
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        if args.fresh_cache:
            os.environ["SWARM_CACHE_DIR"] = str(Path(tmp) / "cache")
        report = run(Path(tmp), args)
    if args.json:
        print(json.dumps(report))
        return
    print(f"swarm sweep benchmark: {report['trials']} trials of {report['particles']} chains, "
          f"autopilot {report['controller']}, {report['backend']}, logs "
          f"{'on' if report['logs'] else 'off'}")
    print(f"  load average before {report['load_before']}, after {report['load_after']}")
    print(f"  flow fields: {report['flow_fields']} in {report['prepare_s']:.1f} s "
          "(solve or cache, and the check of every point)")
    for name, r in report["sweeps"].items():
        print(f"  {name}: {r['trials']} trials in {r['wall_s']:.1f} s, {r['simulated_s']:.0f} s "
              f"simulated ({r['simulated_s'] / r['wall_s']:.0f}x real time), mean success "
              f"{r['mean_success']:.1f}%")
    print(f"  all: {report['trials']} trials in {report['wall_s']:.1f} s (target 60 s), "
          f"{report['simulated_s']:.0f} s simulated: {report['ratio']:.0f}x real time "
          "(target 100x)")
    if "baseline" in report:
        print(f"  baseline (each job's trials one after the other, same process): "
              f"{report['baseline_wall_s']:.1f} s; batched {report['speedup']:.2f}x faster; "
              f"per-trial rows {'identical' if report['rows_identical'] else 'DIFFERENT'}")


def run(folder: Path, args) -> dict:
    from swarmcli.core.model.params import Params
    from swarmcli.sweep.executor import choose
    from swarmcli.sweep.plan import make_plan
    from swarmcli.sweep.study import prepare, run_sweep

    backend = choose(args.workers)
    plans = {name: make_plan({}, presets=[name], trials=args.trials,
                             controller=args.controller, logs=not args.no_logs)
             for name in ("fig7", "fig8")}
    load_before = _load()
    t0 = time.perf_counter()
    for plan in plans.values():
        prepare(plan, backend=backend)
    prepare_s = time.perf_counter() - t0
    fields = len({(p.settings.flow_model, p.settings.params.flow_m_per_s)
                  for plan in plans.values() for p in plan.points})
    sweeps, baseline, same = {}, {}, None
    runs = [(name, True) for name in plans]
    if args.baseline:
        runs += [(name, False) for name in plans]
    for name, batch in runs:
        out = folder / (name if batch else f"{name}-baseline")
        r = run_sweep(plans[name], out, backend=backend, batch=batch)
        means = [p["success_percent"]["mean"] for p in r.summary["points"]]
        (sweeps if batch else baseline)[name] = {
            "trials": r.ran, "wall_s": r.elapsed_s, "simulated_s": r.simulated_s,
            "mean_success": sum(means) / len(means)}
        if not batch:
            same = (same is not False) and _rows(out) == _rows(folder / name)
    wall = sum(s["wall_s"] for s in sweeps.values())
    simulated = sum(s["simulated_s"] for s in sweeps.values())
    plan = plans["fig7"]
    extra = {}
    if baseline:
        base_wall = sum(s["wall_s"] for s in baseline.values())
        extra = {"baseline": baseline, "baseline_wall_s": base_wall,
                 "speedup": base_wall / wall, "rows_identical": same}
    return {**extra, "trials": sum(s["trials"] for s in sweeps.values()),
            "particles": plan.points[0].settings.params.particles,
            "controller": plan.controller, "backend": backend.describe(),
            "logs": not args.no_logs, "flow_fields": fields, "prepare_s": prepare_s,
            "sweeps": sweeps, "wall_s": wall, "simulated_s": simulated,
            "ratio": simulated / wall, "load_before": load_before, "load_after": _load(),
            "default_particles": Params().particles}


def _rows(folder: Path) -> list[tuple]:
    """Every trial's outcome in a sweep folder's summary.csv (not its wall time), in order."""
    import csv

    with open(folder / "summary.csv", newline="") as f:
        rows = [{k: v for k, v in r.items() if k != "wall_s"} for r in csv.DictReader(f)]
    return sorted(tuple(sorted(r.items())) for r in rows)


def _load() -> str:
    try:
        return " ".join(f"{x:.2f}" for x in os.getloadavg())
    except OSError:
        return "?"


if __name__ == "__main__":
    main()
