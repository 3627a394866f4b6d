"""Benchmark of the first minute: a fresh install's first trial and study, against warm caches.

Every run is a new process of the installed ``swarm`` command, timed from its start to its
exit, with its own numba cache (``NUMBA_CACHE_DIR``) and flow cache (``SWARM_CACHE_DIR``):

- (a) ``swarm steer --headless --duration 1 --no-log`` on fresh caches (the kernels compile
  and the flow field is solved), and (b) the same again on the caches (a) filled: the
  baseline, run in the same process of this script;
- (c) the compile alone: ``swarm warmup --json`` on a fresh numba cache (its kernels' seconds),
  and the time (a) reported for its kernels (``--json`` ``compile_s``);
- (d) the paper's study, ``swarm sweep --preset fig7`` then ``--preset fig8`` with
  ``--no-logs``, on fresh caches (cold) and again (warm). ``--no-study`` leaves it out (it
  takes minutes).

Targets on the 2-core machine (issue 15): compile at most 5 s (goal 2 s), cold study at most
60 s, warm study at most 25 s; issue 28: the cold study at most 60 s "even with another job
running". ``--busy N`` is that other job, made the same every time: N processes that spin on a
core each (at normal priority) from before the first run to after the last. The load average
is printed before and after.

    python bench/first_run.py
    python bench/first_run.py --no-study --json
    python bench/first_run.py --busy 1
"""

from __future__ import annotations

import argparse
import contextlib
import json
import multiprocessing as mp
import os
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path


def swarm(*args: str, env: dict, cwd: Path) -> tuple[float, str]:
    """Run ``swarm ARGS`` in a new process; (wall seconds from start to exit, stdout)."""
    exe = shutil.which("swarm")
    cmd = [exe, *args] if exe else [sys.executable, "-m", "swarmcli", *args]
    t0 = time.perf_counter()
    done = subprocess.run(cmd, env=env, cwd=cwd, capture_output=True, text=True)
    wall = time.perf_counter() - t0
    if done.returncode != 0:
        raise SystemExit(f"swarm {' '.join(args)} failed ({done.returncode}):\n{done.stderr}")
    return wall, done.stdout


def fresh_env(root: Path, name: str) -> dict:
    env = dict(os.environ)
    env["NUMBA_CACHE_DIR"] = str(root / name / "numba")
    env["SWARM_CACHE_DIR"] = str(root / name / "swarm")
    return env


def trial(env: dict, cwd: Path) -> dict:
    wall, out = swarm("steer", "--headless", "--duration", "1", "--no-log", "--json",
                      env=env, cwd=cwd)
    r = json.loads(out)
    return {"process_s": round(wall, 2), "compile_s": round(r["compile_s"], 2),
            "kernels_compiled": r["kernels_compiled"], "trial_wall_s": round(r["wall_s"], 3),
            "setup_s": round(r["setup_s"], 2), "flow_cached": r["flow_cached"]}


def study(env: dict, cwd: Path, run: str) -> float:
    """Both presets into new folders (a folder holding the sweep already would only resume)."""
    total = 0.0
    for preset in ("fig7", "fig8"):
        wall, _ = swarm("sweep", "--preset", preset, "--no-logs", "--out",
                        str(cwd / f"{run}-{preset}"), env=env, cwd=cwd)
        total += wall
    return round(total, 1)


def _spin() -> None:
    while True:
        pass


@contextlib.contextmanager
def busy(n: int):
    """n processes spinning on a core each while the block runs: another job on the machine."""
    spinners = [mp.get_context("spawn").Process(target=_spin, daemon=True) for _ in range(n)]
    for p in spinners:
        p.start()
    try:
        yield
    finally:
        for p in spinners:
            p.terminate()
            p.join()


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--no-study", action="store_true", help="leave out the paper's study")
    ap.add_argument("--json", action="store_true")
    ap.add_argument("--busy", type=int, default=0, metavar="N",
                    help="N processes spinning on a core each throughout (another job)")
    args = ap.parse_args()
    report: dict = {"load_before": os.getloadavg(), "busy_processes": args.busy}
    with tempfile.TemporaryDirectory() as tmp, busy(args.busy):
        root = Path(tmp)
        env = fresh_env(root, "trial")
        report["cold_trial"] = trial(env, root)
        report["warm_trial"] = trial(env, root)  # the baseline: the caches (a) filled
        wall, out = swarm("warmup", "--json", "--backend", "cpu",
                          env=fresh_env(root, "warmup"), cwd=root)
        kernels = json.loads(out)["kernels"][0]
        report["compile"] = {"warmup_process_s": round(wall, 2),
                             "kernels_s": round(kernels["seconds"], 2),
                             "compiled": kernels["compiled"]}
        if not args.no_study:
            env = fresh_env(root, "study")
            (root / "study").mkdir(exist_ok=True)
            report["study_cold_s"] = study(env, root / "study", "cold")
            report["study_warm_s"] = study(env, root / "study", "warm")
    report["load_after"] = os.getloadavg()
    cold, warm = report["cold_trial"], report["warm_trial"]
    report["cold_over_warm"] = round(cold["process_s"] / warm["process_s"], 1)
    if args.json:
        print(json.dumps(report))
        return
    print(f"load average before {report['load_before'][0]:.2f}, after "
          f"{report['load_after'][0]:.2f}; {args.busy} other processes spinning throughout")
    for name in ("cold_trial", "warm_trial"):
        r = report[name]
        print(f"{name:>10}: {r['process_s']:6.2f} s from start to exit (kernels "
              f"{r['compile_s']:.2f} s, {r['kernels_compiled']} compiled; setup "
              f"{r['setup_s']:.2f} s; trial {r['trial_wall_s']:.3f} s)")
    print(f"   compile: {report['compile']['kernels_s']:.2f} s for "
          f"{report['compile']['compiled']} kernels (swarm warmup, fresh numba cache)")
    print(f"cold / warm first trial: {report['cold_over_warm']}x")
    if "study_cold_s" in report:
        print(f"paper study (fig7 + fig8, --no-logs): cold {report['study_cold_s']:.1f} s, "
              f"warm {report['study_warm_s']:.1f} s")


if __name__ == "__main__":
    main()
