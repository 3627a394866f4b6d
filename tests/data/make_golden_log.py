"""Write tests/data/golden-v1.h5: a small session log of format v1, kept to test that it reads.

    python tests/data/make_golden_log.py

The straight network, 16 chains from the clump (1.1-1.9 mm from the inlet), no flow, raw
device input, labels and a marker event, in two trials: trial 1, 1000 mT/m towards the inlet
until every chain has left through it (21 frames, 0-1 s; at 1.822 mm/s); trial 2, the same
start and gradient again, stopped by the operator after 0.75 s (16 frames, 1.05-1.80 s), when
the chains that started nearest the inlet have left (so they leave in both trials). Each
trial-start event names its seed, as the live loop's do: ``swarm replay --verify`` re-runs a
trial without one with seed + trial - 1, which is not trial 2's (the same start again). Written
with a fixed creation time and wall clock, so that the content does not depend on when it ran.
Rerun it only when the format changes (and for a new version, to add its golden file): the
committed file is what readers are tested against.
"""

from __future__ import annotations

import sys
from dataclasses import replace
from pathlib import Path

from swarmcli.device.inputs import RawInput
from swarmcli.replay.logfile import SessionWriter
from swarmcli.replay.meta import from_simulation
from swarmcli.session.settings import resolve
from swarmcli.session.setup import build_simulation

OUT = Path(__file__).with_name("golden-v1.h5")
TRIAL_2_STEPS = 15  # the operator stops trial 2 after 0.75 s
SEED = 5  # both trials: the same start


def main(out: Path = OUT) -> None:
    settings = resolve({"network": "straight", "particles": 16, "flow": 0.0, "seed": SEED,
                        "flow-model": "poiseuille", "gradient-limit": 1000, "duration": 1.0,
                        "input": "constant:-1000,0"})
    sim = build_simulation(settings)
    meta = replace(from_simulation(sim, "constant:-1000,0", participant="P01", trial="golden",
                                   note="golden file of format v1"),
                   created_utc="2026-01-01T00:00:00Z")
    out.unlink(missing_ok=True)
    clock = iter(0.05 * k for k in range(10_000))  # a fixed wall clock: 20 Hz exactly
    with SessionWriter(out, meta, 16, clock=lambda: next(clock)) as w:
        for number in (1, 2):
            if number == 2:
                sim = build_simulation(settings)  # a new trial: the same start again
            t0 = w.next_trial_start_s
            w.begin_trial(number, t0, f"16 particles, seed {SEED}, input constant:-1000,0")
            w.frame(t0, (0.0, 0.0), sim.positions, sim.status)
            while not sim.finished and not (number == 2 and sim.major_steps == TRIAL_2_STEPS):
                sim.major_step((-1.0, 0.0))
                pressed = number == 1 and sim.major_steps == 10
                device = RawInput((-0.01, 0.0, -0.002), buttons=1 if pressed else 0,
                                  force_N=(-0.5, 0.0, 0.0))
                w.frame(t0 + sim.time_s, (-1000.0, 0.0), sim.positions, sim.status, device,
                        exit_time=sim.exit_time + t0)
                if pressed:
                    w.event(t0 + sim.time_s, "marker", "button 0 pressed")
            w.end_trial(t0 + sim.time_s, "no particle left in the network" if sim.active == 0
                        else "stopped by the operator")
    print(f"wrote {out} ({out.stat().st_size} bytes, {w.frames} frames)")


if __name__ == "__main__":
    main(Path(sys.argv[1]) if len(sys.argv) > 1 else OUT)
