"""The paper's Fig. 8 at 1000 mT/m is its Fig. 7 at 0.01 m/s run twice as fast: what that says
about calibrating one simulated person to both.

The drift a gradient gives a chain is proportional to the gradient (design.md 3), and the flow
field at a given inlet speed is, to the small inertia the vessels allow, the field of another
speed scaled. So a trial at flow 2v and gradient limit 2G is the trial at (v, G) with every
velocity doubled: the same paths in half the time, the same share of chains through each
outlet for the same commands played twice as fast. Fig. 8 at 1000 mT/m (flow 0.02 m/s) is in
this sense Fig. 7's clump at 0.01 m/s (500 mT/m) at double speed; 800 and 900 mT/m are the
same for 0.0125 and 0.0111 m/s. A person with the same eyes and hands at both has half the
time per decision at Fig. 8.

Runs, with --trials seeds each (the seeds of ``bench/operator_fit.py``'s final run):
``none`` and ``expert`` at both points (the scaling: the same outcomes, half the duration),
the operator at its defaults at both, and the operator at 1000 mT/m with every time constant
halved (reaction time and its SD, hand lag, drift time; look rate and tremor frequency
doubled): the person of Fig. 7 at 0.01 m/s, moved to Fig. 8's time scale. The paper's person
scored 95.2 (SD 6.8) at 0.01 m/s and 100 (0) at 1000 mT/m.

    python bench/operator_timescale.py
    python bench/operator_timescale.py --trials 5 --json out.json
"""

from __future__ import annotations

import argparse
import json
import os
import tempfile
import time
from pathlib import Path

from operator_fit import run_points  # bench/ is this script's folder, first on sys.path

SLOW = ("fig7", "clump", 0.01, 500)
FAST = ("fig8", "clump", 0.02, 1000)
TIMES = ("reaction", "reaction-sd", "hand-lag", "drift-tau")  # seconds
RATES = ("view-hz", "tremor-hz")  # per second


def scaled(factor: float) -> dict[str, str]:
    """The operator's defaults with every time constant times ``factor`` (rates divided)."""
    from swarmcli.device.operator import OperatorParams

    p = OperatorParams()
    out = {k: f"{getattr(p, k.replace('-', '_')) * factor:g}" for k in TIMES}
    out.update({k: f"{getattr(p, k.replace('-', '_')) / factor:g}" for k in RATES})
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--trials", type=int, default=10)
    ap.add_argument("--seed", type=int, default=2, help="the sweep seed (trial seeds from it)")
    ap.add_argument("--workers", type=int, default=None)
    ap.add_argument("--json", type=Path, default=None)
    args = ap.parse_args()

    from swarmcli.device.autopilot import operator_spec
    from swarmcli.report.paper import PAPER_POINTS
    from swarmcli.sweep.executor import choose

    paper = {(p.figure, p.start, p.flow_m_per_s, p.gradient_limit_mT_per_m): p
             for p in PAPER_POINTS}
    runs = [("none", "none", SLOW), ("none", "none", FAST),
            ("expert", "expert", SLOW), ("expert", "expert", FAST),
            ("operator", "operator", SLOW), ("operator", "operator", FAST),
            ("operator, time constants x 0.5", operator_spec(scaled(0.5)), FAST)]
    backend = choose(args.workers)
    load = os.getloadavg()[0]
    t0 = time.perf_counter()
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for label, controller, point in runs:
            r = run_points({point: paper[point]}, controller, args.trials, args.seed,
                           Path(tmp), backend)[0]
            rows.append({**r, "controller": label, "spec": controller})
            print(f"{label:32} {point[0]} {point[2]:5.3f} m/s {point[3]:5d} mT/m: "
                  f"{r['mean']:5.1f} (SD {r['sd'] or 0:4.1f}), trials of "
                  f"{r['duration_mean_s']:5.2f} s; paper {r['paper']:5.1f} "
                  f"(SD {r['paper_sd']})", flush=True)
    report = {"trials": args.trials, "seed": args.seed, "rows": rows,
              "seconds": time.perf_counter() - t0, "load_average": [load, os.getloadavg()[0]]}
    print(f"{report['seconds']:.0f} s, load {load:.2f} -> {os.getloadavg()[0]:.2f}")
    if args.json:
        args.json.write_text(json.dumps(report, indent=1))


if __name__ == "__main__":
    main()
