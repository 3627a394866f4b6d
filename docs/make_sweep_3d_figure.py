"""Make the figure of docs/incoming/sweep-3d.md: a sweep in the 3-D network tree5-3d (success
against the gradient limit at two flows, the 3-D autopilot steering every trial), drawn by
``swarm report`` from the sweep's folder as it draws a 2-D sweep.

    python docs/make_sweep_3d_figure.py   # writes docs/sweep-3d.png (about 20 s on 2 cores)
"""

from __future__ import annotations

import sys
import tempfile
from pathlib import Path

from typer.testing import CliRunner

from swarmcli.cli.app import app

DOCS = Path(__file__).resolve().parent
FIGURE = DOCS / "sweep-3d.png"
SWEEP = ["sweep", "--network", "tree5-3d", "--vary", "gradient-limit=100,250,500,1000",
         "--vary", "flow=0.01,0.03", "--trials", "4", "--particles", "100", "--duration", "30",
         "--no-logs", "--seed", "1"]


def main() -> int:
    runner = CliRunner()
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp) / "sweep"
        r = runner.invoke(app, [*SWEEP, "--out", str(folder)])
        if r.exit_code != 0:
            print(r.output, file=sys.stderr)
            return 1
        print(r.stdout)
        r = runner.invoke(app, ["report", str(folder), "--x", "gradient-limit", "--group",
                                "flow", "-o", str(FIGURE), "--force"])
        if r.exit_code != 0:
            print(r.output, file=sys.stderr)
            return 1
    print(f"wrote {FIGURE}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
