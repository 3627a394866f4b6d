"""Benchmark of ``swarm network check`` and ``show`` on large networks: time against size.

A comb of N outlets (``comb``): a trunk along x from the inlet, one side branch per trunk
node, up and down in turn, each ending in an outlet, and the trunk's far end an outlet too.
For each size the network file is written to a temporary folder and checked as the command
checks it (``check_network`` and ``summary``), in this process; the time of each size is
reported (wall clock, and the process's CPU time, which other jobs on the machine disturb less)
with the CPU time's ratio to the smallest size's. A near-linear check gives a ratio near the
ratio of the sizes (16 for 4000 against 250 outlets); a quadratic one gives its square (256).

    python bench/network_check.py                       # 250, 1000, 4000 outlets
    python bench/network_check.py --sizes 250,1000,10000 --json
    python bench/network_check.py --profile 1000        # cProfile of one check, top 25
"""

from __future__ import annotations

import argparse
import json
import time

from swarmcli.core.network.info import check_network, summary


def comb(outlets: int, pitch_mm: float = 0.5, branch_mm: float = 1.0,
         width_mm: float = 0.1) -> str:
    """A network file (JSON) with ``outlets`` outlets: ``outlets - 1`` side branches off a
    trunk, and the trunk's end."""
    branches = outlets - 1
    nodes = {"in": [0.0, 0.0]}
    vessels = []
    previous = "in"
    for k in range(branches):
        x = (k + 1) * pitch_mm
        nodes[f"j{k}"] = [x, 0.0]
        nodes[f"o{k}"] = [x, branch_mm if k % 2 == 0 else -branch_mm]
        vessels.append({"from": previous, "to": f"j{k}", "width": width_mm})
        vessels.append({"from": f"j{k}", "to": f"o{k}", "width": width_mm})
        previous = f"j{k}"
    nodes["end"] = [(branches + 1) * pitch_mm, 0.0]
    vessels.append({"from": previous, "to": "end", "width": width_mm})
    doc = {"format": "swarm-network", "version": 1, "name": f"comb{outlets}",
           "nodes": nodes, "vessels": vessels, "inlet": "in",
           "outlets": [f"o{k}" for k in range(branches)] + ["end"]}
    return json.dumps(doc)


def time_check(outlets: int) -> dict:
    text = comb(outlets)
    c0, t0 = time.process_time(), time.perf_counter()
    result = check_network(text, f"comb{outlets}.json")
    t1 = time.perf_counter()
    if result.problems or result.network is None:
        raise SystemExit(f"comb{outlets}: {result.problems}")
    summary(result.network)
    c2, t2 = time.process_time(), time.perf_counter()
    return {"outlets": outlets, "vessels": 2 * outlets - 1, "check_s": t1 - t0,
            "summary_s": t2 - t1, "total_s": t2 - t0, "cpu_s": c2 - c0}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sizes", default="250,1000,4000", help="outlet counts, comma separated")
    ap.add_argument("--json", action="store_true", help="print one JSON object")
    ap.add_argument("--profile", type=int, default=None, metavar="N",
                    help="profile one check of N outlets instead")
    args = ap.parse_args()
    if args.profile is not None:
        import cProfile
        import pstats

        cProfile.runctx("time_check(n)", globals(), {"n": args.profile}, "/tmp/netcheck.prof")
        pstats.Stats("/tmp/netcheck.prof").sort_stats("cumulative").print_stats(25)
        return
    sizes = [int(s) for s in args.sizes.split(",")]
    rows = [time_check(n) for n in sizes]
    base = rows[0]["cpu_s"]
    for r in rows:
        r["ratio"] = r["cpu_s"] / base
    if args.json:
        print(json.dumps({"rows": rows}))
        return
    print(f"{'outlets':>8} {'vessels':>8} {'check s':>9} {'summary s':>10} {'total s':>9} "
          f"{'CPU s':>7} {'ratio':>7} {'size ratio':>10}")
    for r in rows:
        print(f"{r['outlets']:>8} {r['vessels']:>8} {r['check_s']:>9.3f} {r['summary_s']:>10.3f} "
              f"{r['total_s']:>9.3f} {r['cpu_s']:>7.3f} {r['ratio']:>7.2f} "
              f"{r['outlets'] / sizes[0]:>10.2f}")


if __name__ == "__main__":
    main()
