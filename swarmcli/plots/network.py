"""Network figures: the vessel outline with its nodes, inlet, outlets (the goal in green) and
start regions, for ``swarm network show --plot``."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from swarmcli.plots import pyplot, save_figure

GOAL_COLOUR = "tab:green"
INLET_COLOUR = "tab:blue"
OUTLET_COLOUR = "tab:orange"
REGION_COLOUR = "tab:purple"


def plot_network(path: str | Path, network, info: dict) -> None:
    """``network_figure`` written to ``path`` whole or not at all."""
    path = Path(path)
    save_figure(network_figure(network, info), path, f"--plot {path}", bbox_inches="tight")


def network_figure(network, info: dict):
    """The region (the network polygon) in mm, centre lines, node names, the caps marked
    (inlet blue, outlets orange, the goal green), start regions as their rotated squares and
    dead ends as crosses (``info``: ``core.network.info.summary`` of the network)."""
    plt = pyplot()
    poly = network.polygon
    x0, y0, x1, y1 = (b * 1e3 for b in poly.bounds)
    span_x, span_y = max(x1 - x0, 1e-3), max(y1 - y0, 1e-3)
    fig, ax = plt.subplots(figsize=(7, min(12.0, 7 * span_y / span_x + 0.8)), dpi=130)
    ax.fill(*(np.asarray(poly.exterior.coords).T * 1e3), color="0.9", zorder=0)
    for ring in poly.interiors:
        ax.fill(*(np.asarray(ring.coords).T * 1e3), color="white", zorder=0)
    for ring in (poly.exterior, *poly.interiors):
        ax.plot(*(np.asarray(ring.coords).T * 1e3), color="black", linewidth=0.8)
    nodes = network.nodes
    for a, b, _ in network.vessels:
        xy = np.array([nodes[a], nodes[b]]) * 1e3
        ax.plot(xy[:, 0], xy[:, 1], color="0.6", linewidth=0.5, linestyle="--")
    pad = 0.05 * max(span_x, span_y)
    for cap in network.caps:
        colour = (INLET_COLOUR if cap.label == "inlet" else
                  GOAL_COLOUR if cap.node == network.goal else OUTLET_COLOUR)
        ends = np.array([cap.a, cap.b]) * 1e3
        ax.plot(ends[:, 0], ends[:, 1], color=colour, linewidth=3, solid_capstyle="butt")
        mid = ends.mean(axis=0) + pad * np.asarray(cap.outward)
        text = "inlet" if cap.label == "inlet" else (
            f"{cap.node} (goal)" if cap.node == network.goal else cap.node)
        ax.annotate(text, mid, ha="center", va="center", fontsize=8, color=colour,
                    fontweight="bold")
    capped = {c.node for c in network.caps}
    for name, (x, y) in nodes.items():
        if name not in capped:
            ax.annotate(name, (x * 1e3, y * 1e3), xytext=(3, 3), textcoords="offset points",
                        fontsize=7, color="0.25")
    for name in info["dead_ends"]:
        x, y = nodes[name]
        ax.plot(x * 1e3, y * 1e3, "x", color="tab:red", markersize=6)
    for name, region in network.regions.items():
        square = np.vstack([region.corners(), region.corners()[:1]]) * 1e3
        ax.plot(square[:, 0], square[:, 1], color=REGION_COLOUR, linewidth=1.0)
        ax.annotate(name, square[2], fontsize=7, color=REGION_COLOUR, ha="left", va="bottom")
    ax.set_xlim(x0 - 2 * pad, x1 + 2 * pad)
    ax.set_ylim(y0 - 2 * pad, y1 + 2 * pad)
    ax.set_aspect("equal")
    ax.set_xlabel("x (mm)")
    ax.set_ylabel("y (mm)")
    n = info["narrowest_vessel"]
    ax.set_title(f"{network.name}: {len(network.vessels)} vessels, {len(network.outlets)} "
                 f"outlets, goal {network.goal}; narrowest {n['width_mm']:g} mm, "
                 f"{info['loop_count']} loops, {len(info['dead_ends'])} dead ends", fontsize=9)
    return fig
