"""Calibrate the simulated operator (autopilot:operator) to the paper's person.

Runs the operator at the paper's Fig. 7 and Fig. 8 points (report/paper.py) with --trials
seeds per point, for every combination of the free parameters' candidate values (--grid), on
the fit points only; picks the combination whose points best meet the targets (the mean
within the paper's SD of the paper's mean where it gives one, within 5 points where it does
not; the SD within a factor 2 of a non-zero paper SD), then runs it on every point, held-out
ones included, with seeds the fit did not use. The paper's points split into fit and held-out
ones as FIT below. Prints (or --json writes) the table the README shows.

    python bench/operator_fit.py                          # the README's fit (about 15 min)
    python bench/operator_fit.py --grid reaction=0.15,0.2 --grid direction-sd=10,20 --trials 5
"""

from __future__ import annotations

import argparse
import itertools
import json
import math
import os
import tempfile
import time
from pathlib import Path

# (figure, start, flow m/s, gradient mT/m): the points the fit sees; the others are held out
FIT = {("fig7", "clump", 0.01, 500), ("fig7", "clump", 0.06, 500), ("fig8", "clump", 0.02, 100),
       ("fig8", "clump", 0.02, 600)}
DEFAULT_GRID = {"reaction": (0.1, 0.15, 0.2), "hand-lag": (0.03, 0.06, 0.1),
                "direction-sd": (5.0, 15.0), "anticipation": (0.0, 0.5)}


def score(rows: list[dict]) -> float:
    """How far the points are from the targets: 0 when every one is met."""
    total = 0.0
    for r in rows:
        tol = r["paper_sd"] if r["paper_sd"] else 5.0
        total += max(0.0, abs(r["mean"] - r["paper"]) - tol) / max(tol, 1.0)
        if r["paper_sd"]:
            ratio = (r["sd"] or 0.0) / r["paper_sd"]
            total += max(0.0, math.log(max(ratio, 1e-3)) ** 2 - math.log(2.0) ** 2)
    return total


def run_points(points, controller: str, trials: int, seed: int, folder: Path, backend) -> list:
    """Each point's mean and SD of success over ``trials`` seeds, and the mean simulated
    seconds of a trial."""
    from swarmcli.sweep.plan import make_plan
    from swarmcli.sweep.study import run_sweep

    rows = []
    for (figure, start, flow, grad), paper in points.items():
        plan = make_plan({"start": start, "flow": flow, "gradient-limit": grad},
                         trials=trials, controller=controller, seed=seed, logs=False)
        out = folder / f"{abs(hash((figure, start, flow, grad, controller, seed)))}"
        result = run_sweep(plan, out, backend=backend)
        summary = result.summary["points"][0]
        s = summary["success_percent"]
        rows.append({"figure": figure, "start": start, "flow": flow, "gradient": grad,
                     "paper": paper.success_percent, "paper_sd": paper.sd_percent,
                     "mean": s["mean"], "sd": s["sd"],
                     "duration_mean_s": summary["simulated_s"] / summary["trials"],
                     "fit": (figure, start, flow, grad) in FIT})
    return rows


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--grid", action="append", default=None, metavar="KEY=a,b",
                    help="candidate values of an operator parameter (repeatable) [default: "
                    "DEFAULT_GRID]")
    ap.add_argument("--trials", type=int, default=10, help="trials per point (the final run)")
    ap.add_argument("--fit-trials", type=int, default=5, help="trials per point in the fit")
    ap.add_argument("--workers", type=int, default=None)
    ap.add_argument("--json", type=Path, default=None, help="write the result here")
    args = ap.parse_args()

    from swarmcli.device.autopilot import operator_spec
    from swarmcli.report.paper import PAPER_POINTS
    from swarmcli.sweep.executor import choose

    grid = DEFAULT_GRID if not args.grid else {
        k: tuple(float(x) for x in v.split(",")) for k, v in (g.split("=", 1) for g in args.grid)}
    points = {(p.figure, p.start, p.flow_m_per_s, p.gradient_limit_mT_per_m): p
              for p in PAPER_POINTS}
    fit_points = {k: v for k, v in points.items() if k in FIT}
    backend = choose(args.workers)
    load_before = os.getloadavg()[0]
    t0 = time.perf_counter()
    tried = []
    with tempfile.TemporaryDirectory() as tmp:
        for combo in itertools.product(*grid.values()):
            settings = dict(zip(grid, combo, strict=True))
            controller = operator_spec({k: f"{v:g}" for k, v in settings.items()})
            rows = run_points(fit_points, controller, args.fit_trials, 1, Path(tmp), backend)
            tried.append({"settings": settings, "score": score(rows), "rows": rows})
            print(f"  {controller}: score {tried[-1]['score']:.2f}  " + "  ".join(
                f"{r['mean']:.1f}+-{(r['sd'] or 0):.1f}" for r in rows), flush=True)
        best = min(tried, key=lambda t: t["score"])
        controller = operator_spec({k: f"{v:g}" for k, v in best["settings"].items()})
        final = run_points(points, controller, args.trials, 2, Path(tmp), backend)
        expert = run_points(points, "expert", args.trials, 2, Path(tmp), backend)
    for r, e in zip(final, expert, strict=True):
        r["expert_mean"], r["expert_sd"] = e["mean"], e["sd"]
    report = {"grid": {k: list(v) for k, v in grid.items()}, "trials": args.trials,
              "fit_trials": args.fit_trials,
              "best": best["settings"], "fit_score": best["score"],
              "held_out_score": score([r for r in final if not r["fit"]]),
              "points": final, "tried": tried, "seconds": time.perf_counter() - t0,
              "load_average": [load_before, os.getloadavg()[0]]}
    if args.json:
        args.json.write_text(json.dumps(report, indent=1))
    print(f"best: {controller} (fit score {best['score']:.2f}), {report['seconds']:.0f} s, "
          f"load {load_before:.2f} -> {os.getloadavg()[0]:.2f}")
    print("figure start  flow  grad  paper        operator     expert       set")
    for r in final:
        def cell(m, sd):
            return f"{m:5.1f}" + ("" if sd is None else f" +-{sd:4.1f}")
        print(f"{r['figure']}  {r['start']:6} {r['flow']:5.3f} {r['gradient']:5.0f}  "
              f"{cell(r['paper'], r['paper_sd']):12} {cell(r['mean'], r['sd']):12} "
              f"{cell(r['expert_mean'], r['expert_sd']):12} {'fit' if r['fit'] else 'held out'}")
    met = [abs(r["mean"] - r["paper"]) <= (r["paper_sd"] or 5.0) for r in final]
    print(f"means within the target: {sum(met)}/{len(met)}; "
          f"SD within 2x where the paper's is non-zero: "
          f"{sum(1 for r in final if _sd_ok(r))}/{sum(1 for r in final if r['paper_sd'])}")


def _sd_ok(r: dict) -> bool:
    return bool(r["paper_sd"] and r["sd"] and 0.5 <= r["sd"] / r["paper_sd"] <= 2.0)


if __name__ == "__main__":
    main()
