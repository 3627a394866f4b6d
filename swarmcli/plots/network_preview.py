"""Preview of an imported network: its centre lines and nodes drawn over the source picture."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from swarmcli.plots import pyplot, save_figure


def plot_network_preview(path: str | Path, document: dict, image: np.ndarray | None = None,
                         extent_mm: tuple[float, float, float, float] | None = None,
                         title: str = "") -> None:
    """Write ``path`` (png, svg or pdf): ``image`` (grey or a vessel mask, row 0 at the top)
    spread over ``extent_mm`` (xmin, xmax, ymin, ymax), every vessel of the network document as
    a centre line whose thickness follows its width, the nodes as dots, the inlet and outlets
    labelled (the goal in green); written whole or not at all."""
    plt = pyplot()
    nodes = {k: np.asarray(v, dtype=float) for k, v in document["nodes"].items()}
    xy = np.array(list(nodes.values()))
    if extent_mm is None:
        pad = max(float(np.ptp(xy[:, 0])), float(np.ptp(xy[:, 1])), 1.0) * 0.05
        extent_mm = (xy[:, 0].min() - pad, xy[:, 0].max() + pad,
                     xy[:, 1].min() - pad, xy[:, 1].max() + pad)
    x0, x1, y0, y1 = extent_mm
    aspect = (y1 - y0) / max(x1 - x0, 1e-9)
    fig, ax = plt.subplots(figsize=(7, min(max(7 * aspect, 2.5), 12) + 0.6), dpi=130)
    if image is not None:
        ax.imshow(np.asarray(image, dtype=float), extent=extent_mm, origin="upper",
                  cmap="gray", interpolation="nearest", alpha=0.6)
    points_per_mm = 7 * 72 / max(x1 - x0, 1e-9)
    for v in document["vessels"]:
        (ax_, ay), (bx, by) = nodes[v["from"]], nodes[v["to"]]
        ax.plot([ax_, bx], [ay, by], color="tab:blue", alpha=0.35, solid_capstyle="butt",
                linewidth=max(v["width"] * points_per_mm, 0.5))
        ax.plot([ax_, bx], [ay, by], color="tab:red", linewidth=0.8)
    ax.plot(xy[:, 0], xy[:, 1], "o", color="black", markersize=2)
    goal = document.get("goal", document["outlets"][0])
    for name in [document["inlet"], *document["outlets"]]:
        colour = "green" if name == goal else "tab:orange" if name == document["inlet"] \
            else "black"
        ax.annotate(name, nodes[name], xytext=(4, 4), textcoords="offset points",
                    color=colour, fontsize=8, weight="bold")
        ax.plot(*nodes[name], "o", color=colour, markersize=4)
    ax.set_xlim(x0, x1)
    ax.set_ylim(y0, y1)
    ax.set_aspect("equal")
    ax.set_xlabel("x (mm)")
    ax.set_ylabel("y (mm)")
    ax.set_title(title or document.get("name", ""), fontsize=9)
    fig.tight_layout()
    save_figure(fig, path, f"preview {path}")
