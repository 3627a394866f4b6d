"""Make the README's 3-D figures: a small vessel tree as an SWC centre-line file, imported with
``swarm network from-swc`` (its three projections), a trial in it steered by the 3-D autopilot
with its report, and the three-plane view of ``swarm steer --network tree5-3d`` 6 s into a
trial (rendered at 120 x 34 as SVG).

    python docs/make_3d_figures.py   # writes docs/vessels.swc, vessels-3d.png,
                                     # vessels-3d-report.png, steer-3d-view.svg
"""

from __future__ import annotations

import math
import sys
import tempfile
from pathlib import Path

import numpy as np
from typer.testing import CliRunner

from swarmcli.cli.app import app

DOCS = Path(__file__).resolve().parent
SWC = DOCS / "vessels.swc"
NETWORK_PNG = DOCS / "vessels-3d.png"
REPORT_PNG = DOCS / "vessels-3d-report.png"
VIEW_SVG = DOCS / "steer-3d-view.svg"
STEP_UM = 500.0  # centre-line points every 0.5 mm, as a tracing tool samples them


def _branch(start: np.ndarray, heading: np.ndarray, length_um: float, bend: np.ndarray,
            radius_um: float) -> list[tuple[np.ndarray, float]]:
    """Points of one curved vessel: from ``start`` along ``heading``, turning by ``bend``
    (a vector added to the heading over the vessel's length), one every STEP_UM."""
    out, p = [], start.astype(float)
    n = max(2, round(length_um / STEP_UM))
    for k in range(1, n + 1):
        d = heading + bend * (k / n)
        p = p + d / np.linalg.norm(d) * (length_um / n)
        out.append((p.copy(), radius_um))
    return out


def swc_text() -> str:
    """A trunk that curves upward, two daughters of unequal radii, each forked again: the
    kind of tree a tracing tool exports (id type x y z radius parent, micrometres)."""
    rows: list[tuple[int, np.ndarray, float, int]] = [(1, np.zeros(3), 450.0, -1)]

    def add(parent: int, points: list[tuple[np.ndarray, float]]) -> int:
        for p, r in points:
            rows.append((len(rows) + 1, p, r, parent))
            parent = len(rows)
        return parent

    x, z = np.array([1.0, 0, 0]), np.array([0, 0, 1.0])
    y = np.array([0, 1.0, 0])
    fork = add(1, _branch(rows[0][1], x, 5000, 0.5 * z, 450.0))
    here = rows[fork - 1][1]
    up = add(fork, _branch(here, x + 0.6 * y + 0.4 * z, 4000, -0.3 * z, 380.0))
    down = add(fork, _branch(here, x - 0.7 * y - 0.2 * z, 4000, 0.2 * y, 300.0))
    for end, (a, b) in ((up, (0.5, -0.5)), (down, (0.6, -0.4))):
        p = rows[end - 1][1]
        r = rows[end - 1][2] * 0.8
        add(end, _branch(p, x + a * y, 3500, 0.3 * z, r))
        add(end, _branch(p, x + b * y - 0.3 * z, 3500, -0.2 * y, r))
    lines = ["# a small vessel tree: id type x y z radius parent (um), docs/make_3d_figures.py"]
    lines += [f"{i} 3 {p[0]:.1f} {p[1]:.1f} {p[2]:.1f} {r:.1f} {parent}"
              for i, p, r, parent in rows]
    return "\n".join(lines) + "\n"


def swarm(*args: str) -> str:
    r = CliRunner().invoke(app, list(args))
    if r.exit_code != 0:
        sys.exit(f"swarm {' '.join(args)}: exit {r.exit_code}\n{r.output}")
    return r.output


def view_svg() -> None:
    """The three-plane view of a tree5-3d trial, 6 s into it under the autopilot."""
    from rich.console import Console
    from rich.text import Text

    from swarmcli.core.engine.tubes import TubeTrial
    from swarmcli.core.model.params import Params
    from swarmcli.core.network.tubes import load_any
    from swarmcli.device.autopilot3d import parse_autopilot_3d
    from swarmcli.view import planes

    net = load_any("tree5-3d")
    params = Params(particles=500, seed=0)
    trial = TubeTrial(params, net)
    pilot = parse_autopilot_3d("autopilot", params.gradient_limit_T_per_m)
    g: tuple[float, float, float] = (0.0, 0.0, 0.0)
    while trial.time_s < 6.0 - 1e-9:  # as session.tubes3d.tube_trial_loop steps it
        pilot.observe(trial)
        g = pilot.gradient_at(trial.time_s)
        trial.major_step(g)
    cols, rows = 120, 34
    statics = planes.PlaneStatics(net, planes.layout(cols, rows))
    o = trial.outcome()
    head = [f"{net.name} trial 1  t {trial.time_s:6.2f} s  goal {trial.goal} "
            f"{o.outlets[trial.goal]}  inside {o.in_network}",
            f"g ({g[0] * 1e3:+.0f}, {g[1] * 1e3:+.0f}, {g[2] * 1e3:+.0f}) mT/m  "
            f"{getattr(pilot, 'keys_help', '')}"]
    lines = planes.render(statics, trial.positions, trial.status, g,
                          params.gradient_limit_T_per_m, head, cols)
    console = Console(record=True, width=cols, height=len(lines), force_terminal=True,
                      color_system="truecolor", file=open("/dev/null", "w"))  # noqa: SIM115
    for line in lines:
        console.print(Text(line), no_wrap=True, overflow="crop")
    console.save_svg(str(VIEW_SVG), title="swarm steer --network tree5-3d")


def main() -> None:
    SWC.write_text(swc_text())
    with tempfile.TemporaryDirectory() as tmp:
        net = Path(tmp) / "vessels.json"
        log = Path(tmp) / "vessels.h5"
        swarm("network", "from-swc", str(SWC), "-o", str(net))
        swarm("network", "show", str(net), "--plot", str(NETWORK_PNG), "--force")
        swarm("steer", "--network", str(net), "--headless", "--input", "autopilot",
              "--duration", "30", "--seed", "1", "--log", str(log))
        swarm("report", str(log), "-o", str(REPORT_PNG), "--force")
    view_svg()
    print(f"wrote {SWC.name}, {NETWORK_PNG.name}, {REPORT_PNG.name}, {VIEW_SVG.name} "
          f"({math.ceil(VIEW_SVG.stat().st_size / 1024)} KiB)")


if __name__ == "__main__":
    main()
