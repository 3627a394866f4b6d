"""Flow-field figures: speed, streamlines and the vessel outline."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from swarmcli.errors import FlowFieldError
from swarmcli.plots import pyplot, save_figure


def plot_flow(path: str | Path, flow, raster, report: dict) -> None:
    """``flow_figure`` written to ``path`` whole or not at all."""
    save_figure(flow_figure(flow, raster, report), path, error=FlowFieldError,
                bbox_inches="tight")


def flow_figure(flow, raster, report: dict | None = None):
    """Speed as colour, streamlines and the vessel outline, in mm; caps labelled; the
    title has the Reynolds number of ``report`` (``swarm flow show``'s), if given."""
    plt = pyplot()
    g, net = raster.grid, raster.network
    speed = np.hypot(flow.velocity[..., 0], flow.velocity[..., 1])
    shown = np.ma.masked_where(~raster.inside, speed * 1e3)
    xs, ys = g.xs() * 1e3, g.ys() * 1e3
    extent = (xs[0] - g.spacing * 5e2, xs[-1] + g.spacing * 5e2,
              ys[0] - g.spacing * 5e2, ys[-1] + g.spacing * 5e2)
    fig, ax = plt.subplots(figsize=(7, 7 * (extent[3] - extent[2]) / (extent[1] - extent[0])
                                    + 0.6), dpi=130)
    image = ax.imshow(shown, origin="lower", extent=extent, cmap="viridis",
                      interpolation="nearest")
    step = max(1, int(round(50e-6 / g.spacing)))  # streamlines from a 50 um subgrid
    u = np.where(raster.inside, flow.velocity[..., 0], np.nan)[::step, ::step]
    v = np.where(raster.inside, flow.velocity[..., 1], np.nan)[::step, ::step]
    if np.nanmax(np.hypot(u, v), initial=0.0) > 0:
        ax.streamplot(xs[::step], ys[::step], u, v, color="white", linewidth=0.5,
                      density=2.0, arrowsize=0.6)
    poly = net.polygon
    for ring in (poly.exterior, *poly.interiors):
        x, y = np.asarray(ring.coords).T * 1e3
        ax.plot(x, y, color="black", linewidth=0.8)
    for label, cap in zip(net.cap_labels, net.caps, strict=True):
        mid = (np.add(cap.a, cap.b) / 2 + 0.4e-3 * np.asarray(cap.outward)) * 1e3
        ax.annotate(label, mid, ha="center", va="center", fontsize=8)
    x0, y0, x1, y1 = (b * 1e3 for b in poly.bounds)
    ax.set_xlim(x0 - 1.0, x1 + 1.0)
    ax.set_ylim(y0 - 1.0, y1 + 1.0)
    ax.set_xlabel("x (mm)")
    ax.set_ylabel("y (mm)")
    ax.set_aspect("equal")
    reynolds = "" if report is None else f", Re = {report['reynolds']:.3g}"
    ax.set_title(f"{net.name}: {flow.model}, inlet {flow.inlet_speed_m_per_s:g} m/s"
                 f"{reynolds}", fontsize=10)
    fig.colorbar(image, ax=ax, label="speed (mm/s)", shrink=0.8)
    return fig
