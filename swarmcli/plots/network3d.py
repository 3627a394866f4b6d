"""A 3-D network in three projections: top (x-y), front (x-z), side (y-z), each the exact
outline of its tubes seen along the third axis (``swarm network show --plot``)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from swarmcli.core.network.tubes import PLANE_TITLES, PLANES
from swarmcli.plots import pyplot, save_figure

VIEWS = tuple((p, title, tuple(f"{'xyz'[k]} (mm)" for k in PLANES[p]))
              for p, title in PLANE_TITLES.items())  # (plane, title, axis labels)


def _fill(ax, geometry, **style) -> None:
    polys = getattr(geometry, "geoms", [geometry])
    for p in polys:
        x, y = np.asarray(p.exterior.coords).T * 1e3
        ax.fill(x, y, **style)
        for hole in p.interiors:
            hx, hy = np.asarray(hole.coords).T * 1e3
            ax.fill(hx, hy, color="white")


def plot_projections(path: Path, network, info: dict) -> None:
    """``projections_figure`` written to ``path`` whole or not at all."""
    save_figure(projections_figure(network, info), path)


def projections_figure(network, info: dict):
    """A 3-D network's top, front and side projections: lumen, centre lines, the inlet,
    outlets and goal named (``info``: ``core.network.tubes.summary``)."""
    plt = pyplot()
    fig, axes = plt.subplots(1, 3, figsize=(13, 4.4), constrained_layout=True)
    for ax, (plane, title, (xl, yl)) in zip(axes, VIEWS, strict=True):
        a, b = PLANES[plane]
        _fill(ax, network.projection(plane), color="#cfe3f3", ec="#2b6c9e", lw=0.8)
        for t in network.tubes:
            ax.plot(t.line[:, a] * 1e3, t.line[:, b] * 1e3, color="#2b6c9e", lw=0.6)
        for name, p in network.nodes.items():
            role = ("inlet" if name == network.inlet else
                    "goal" if name == network.goal else
                    "outlet" if name in network.outlets else "")
            if role:
                ax.annotate(name, (p[a] * 1e3, p[b] * 1e3), fontsize=7,
                            color="#b03030" if role == "goal" else "k")
        ax.set_aspect("equal")
        ax.set_title(title)
        ax.set_xlabel(xl)
        ax.set_ylabel(yl)
    fig.suptitle(f"{info['network']}: {len(info['vessels'])} tubes, narrowest "
                 f"{info['narrowest_lumen']['diameter_mm']:g} mm across")
    return fig
