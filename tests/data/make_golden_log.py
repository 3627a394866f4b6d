"""Write tests/data/golden-v1.h5: a small session log of format v1, kept to test that it reads.

    python tests/data/make_golden_log.py

The straight network, 16 chains from the clump (1.1-1.9 mm from the inlet), no flow, a
gradient of 1000 mT/m towards the inlet for 1 s (21 frames; at 1.822 mm/s every chain leaves
through the inlet), raw device input, labels and a marker event; written with a fixed creation
time and wall clock, so that the content does not depend on when it ran. Rerun it only to add
a new golden file for a new format version: the committed file is what readers are tested
against.
"""

from __future__ import annotations

import sys
from dataclasses import replace
from pathlib import Path

from swarmcli.headless import build_simulation
from swarmcli.replay.logfile import SessionWriter
from swarmcli.replay.session import RawInput, from_simulation
from swarmcli.settings import resolve

OUT = Path(__file__).with_name("golden-v1.h5")


def main(out: Path = OUT) -> None:
    settings = resolve({"network": "straight", "particles": 16, "flow": 0.0, "seed": 5,
                        "flow-model": "poiseuille", "gradient-limit": 1000, "duration": 1.0,
                        "input": "constant:-1000,0"})
    sim = build_simulation(settings)
    meta = replace(from_simulation(sim, "constant:-1000,0", participant="P01", trial="golden",
                                   note="golden file of format v1"),
                   created_utc="2026-01-01T00:00:00Z")
    out.unlink(missing_ok=True)
    clock = iter(0.05 * k for k in range(10_000))  # a fixed wall clock: 20 Hz exactly
    with SessionWriter(out, meta, 16, clock=lambda: next(clock)) as w:
        w.event(0.0, "trial-start", "golden")
        w.frame(0.0, (0.0, 0.0), sim.positions, sim.status)
        while not sim.finished:
            sim.major_step((-1.0, 0.0))
            device = RawInput((-0.01, 0.0, -0.002), buttons=1 if sim.major_steps == 10 else 0,
                              force_N=(-0.5, 0.0, 0.0))
            w.frame(sim.time_s, (-1000.0, 0.0), sim.positions, sim.status, device,
                    exit_time=sim.exit_time)
            if sim.major_steps == 10:
                w.event(sim.time_s, "marker", "button 0 pressed")
        w.event(sim.time_s, "trial-stop", "no particle left in the network")
    print(f"wrote {out} ({out.stat().st_size} bytes, {w.frames} frames)")


if __name__ == "__main__":
    main(Path(sys.argv[1]) if len(sys.argv) > 1 else OUT)
