"""Make the README figures: one headless trial in tree5 (particle tracks over the network), its
flow field (the Navier-Stokes solve of the default settings, as `swarm flow show --plot`), and
the live view of `swarm steer` 8 s into a real-time trial (rendered at 120 x 36 as SVG).

    python docs/make_figures.py   # writes docs/tree5-steer.png, tree5-flow.png, live-view.svg
"""

from __future__ import annotations

import sys
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from swarmcli.cli.flow import flow_report  # noqa: E402
from swarmcli.core.engine.simulation import Simulation  # noqa: E402
from swarmcli.core.flow.field import FlowSpec  # noqa: E402
from swarmcli.core.grid.raster import rasterise  # noqa: E402
from swarmcli.core.kernels import minor_loop as kernels  # noqa: E402
from swarmcli.core.model.params import Params  # noqa: E402
from swarmcli.core.network.vessels import load_network  # noqa: E402
from swarmcli.device.inputs import Input  # noqa: E402
from swarmcli.plots.flow import plot_flow  # noqa: E402
from swarmcli.session.flowstore import cached_flow  # noqa: E402
from swarmcli.view.state import NoView  # noqa: E402

GRADIENT_mT = (400.0, 300.0)
OUT = Path(__file__).with_name("tree5-steer.png")
FLOW_OUT = Path(__file__).with_name("tree5-flow.png")
VIEW_OUT = Path(__file__).with_name("live-view.svg")


class _Stop(Exception):
    pass


def live_view() -> None:
    """A real-time session (8 s of wall time) whose last view is saved as an SVG."""
    from rich.console import Console

    from swarmcli.session.realtime import LiveSession
    from swarmcli.session.settings import resolve
    from swarmcli.session.setup import prepare_flow
    from swarmcli.view.terminal import render

    settings = resolve(dict(input="constant:400,300"))
    raster, flow, params = prepare_flow(settings)
    states = []

    class Recorder(NoView):
        period_s = 0.1  # as the terminal view

        def update(self, state):
            states.append(state)

    def stop_at(sim):
        if sim.major_steps == 160:
            raise _Stop

    session = LiveSession(settings, _Constant(), raster=raster, flow=flow, params=params,
                          view=Recorder(), step_hook=stop_at)
    try:
        session.run()
    except _Stop:
        pass
    console = Console(record=True, width=120, height=36, force_terminal=True,
                      color_system="truecolor", file=open("/dev/null", "w"))  # noqa: SIM115
    console.print(render(states[-1], 120, 36))
    console.save_svg(str(VIEW_OUT), title="swarm steer")


class _Constant(Input):
    kind = "constant"

    def gradient_at(self, t):
        return (GRADIENT_mT[0] * 1e-3, GRADIENT_mT[1] * 1e-3)


def main() -> None:
    net = load_network("tree5")
    raster = rasterise(net)
    params = Params(particles=500, seed=0)
    flow = cached_flow(raster, FlowSpec("navier-stokes", params.flow_m_per_s))
    plot_flow(FLOW_OUT, flow, raster, flow_report(raster, flow))
    sim = Simulation(params, raster, flow)
    g = (GRADIENT_mT[0] * 1e-3, GRADIENT_mT[1] * 1e-3)
    track = [sim.positions.copy()]
    while not sim.finished:
        sim.major_step(g)
        track.append(sim.positions.copy())
    tracks = np.array(track) * 1e3  # (steps, N, 2) mm
    outcome = sim.outcome()

    fig, ax = plt.subplots(figsize=(6.4, 6.4), dpi=110)
    x, y = net.polygon.exterior.xy
    ax.fill(np.array(x) * 1e3, np.array(y) * 1e3, color="0.92", zorder=0)
    ax.plot(np.array(x) * 1e3, np.array(y) * 1e3, color="0.25", lw=1.0)
    for cap in net.caps[1:]:
        colour = "tab:green" if cap.label == outcome.goal else "0.45"
        ax.plot([cap.a[0] * 1e3, cap.b[0] * 1e3], [cap.a[1] * 1e3, cap.b[1] * 1e3],
                color=colour, lw=4 if cap.label == outcome.goal else 2, solid_capstyle="butt")
        mid = (np.add(cap.a, cap.b) / 2 + 0.6e-3 * np.asarray(cap.outward)) * 1e3
        ax.text(*mid, f"{cap.label}\n{outcome.outlets[cap.label]}", ha="center", va="center",
                fontsize=8, color=colour)
    corners = net.regions["clump"].corners() * 1e3
    ax.fill(corners[:, 0], corners[:, 1], fill=False, ec="magenta", lw=1.2)
    for i in range(0, params.particles, 8):
        ax.plot(tracks[:, i, 0], tracks[:, i, 1], lw=0.4, alpha=0.6,
                color="tab:blue" if sim.status[i] == kernels.FIRST_OUTLET + 3 else "tab:red")
    ax.annotate("", xy=(3.4, 8.4), xytext=(1.0, 6.6),
                arrowprops=dict(arrowstyle="->", color="magenta", lw=2))
    ax.text(0.6, 9.0, f"gradient {GRADIENT_mT[0]:g}, {GRADIENT_mT[1]:g} mT/m", color="magenta",
            fontsize=8)
    ax.set_aspect("equal")
    ax.set_xlabel("x (mm)")
    ax.set_ylabel("y (mm)")
    ax.set_title(f"tree5, {params.particles} chains, flow {params.flow_m_per_s:g} m/s: "
                 f"{outcome.success_percent:.1f}% reach {outcome.goal}", fontsize=10)
    fig.tight_layout()
    fig.savefig(OUT)
    live_view()
    print(f"wrote {OUT} ({outcome.success_percent:.1f}% to {outcome.goal}), {FLOW_OUT} and "
          f"{VIEW_OUT}", file=sys.stderr)


if __name__ == "__main__":
    main()
