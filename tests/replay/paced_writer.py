"""A session written at real time (20 Hz) for the crash tests: run as a script, then killed.

    python paced_writer.py LOG PARTICLES SECONDS

Prints ``frame T`` (simulated time, s) on stdout after each frame is handed to the writer, so
the test knows what had been written when it killed the process.
"""

from __future__ import annotations

import sys
import time

import numpy as np

from swarmcli.replay.logfile import SessionWriter
from swarmcli.replay.meta import SessionMeta
from swarmcli.signals import terminate_on_signals


def meta(particles: int) -> SessionMeta:
    return SessionMeta(
        network_name="straight", network_source="builtin:straight", network="{}",
        outlets=("out",), goal="out", start="clump", seed=0,
        parameters={"particles": particles, "gradient-limit": 500.0},
        parameter_units={"particles": "", "gradient-limit": "mT/m"}, major_period_s=0.05,
        bounds_m=(-0.001, -0.001, 0.011, 0.001), input="constant:500,0",
        input_kind="constant")


def main() -> None:
    path, n, seconds = sys.argv[1], int(sys.argv[2]), float(sys.argv[3])
    rng = np.random.default_rng(1)
    pos = np.column_stack([rng.uniform(0, 0.002, n), rng.uniform(-4e-4, 4e-4, n)])
    status = np.zeros(n, dtype=np.int16)
    period = 0.05
    with terminate_on_signals(), SessionWriter(path, meta(n), n) as w:
        w.event(0.0, "trial-start", "paced writer")
        start = time.monotonic()
        k = 0
        while k * period <= seconds:
            t = k * period
            pos[:, 0] += 1e-5
            status[(pos[:, 0] > 0.01) & (status == 0)] = 2
            w.frame(t, (500.0, 0.0), pos, status)
            print(f"frame {t:.3f}", flush=True)
            k += 1
            time.sleep(max(0.0, start + k * period - time.monotonic()))
        w.event(k * period, "trial-stop", "time limit reached")


if __name__ == "__main__":
    main()
