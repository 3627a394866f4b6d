"""Figures of experiment logs (``swarm report EXP.h5``): track, distance with its line fit,
area and spread over time, one colour per log.

``draw(report)`` takes the panels of ``report.experiment`` and returns the Figure (one axes per
panel, 2 x 2 for the overview); ``plots.report.save`` writes it. Each series is drawn with a
``gid`` naming its panel and log, so tests can read the plotted numbers back.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from swarmcli.plots import pyplot


def draw(report: Any) -> Any:
    plt = pyplot()
    panels = report.panels
    if len(panels) == 1:
        fig, ax = plt.subplots(figsize=(7.5, 5), dpi=120)
        axes = [ax]
    else:
        fig, grid = plt.subplots(2, 2, figsize=(13, 9.5), dpi=110)
        axes = list(grid.flat)
    for ax, panel in zip(axes, panels, strict=False):
        DRAW[panel.kind](ax, panel)
        ax.set_title(panel.title, fontsize=10)
        ax.set_xlabel(panel.x_label)
        ax.set_ylabel(panel.y_label)
        if len(panel.data["series"]) > 1 or panel.kind in ("track", "distance", "spread"):
            ax.legend(fontsize=8)
    fig.tight_layout()
    return fig


def _track(ax, panel) -> None:
    for k, s in enumerate(panel.data["series"]):
        c = f"C{k % 10}"
        ax.plot(s["x"], s["y"], ".-", ms=3, lw=0.8, color=c, label=s["label"],
                gid=f"track:{s['label']}")
        if s["start"] is not None:
            ax.plot(*s["start"], "o", color=c, mfc="white", ms=7,
                    label=f"start {s['start_s']:.2f} s")
        if s["end"] is not None:
            ax.plot(*s["end"], "s", color=c, ms=6, label=f"end {s['end_s']:.2f} s")
    ax.set_aspect("equal", adjustable="datalim")


def _distance(ax, panel) -> None:
    for k, s in enumerate(panel.data["series"]):
        c = f"C{k % 10}"
        ax.plot(s["time_s"], s["distance_mm"], ".", ms=4, color=c, label=s["label"],
                gid=f"distance:{s['label']}")
        if np.isfinite(s["slope"]):
            t = np.array([s["t0"], s["t1"]])
            r2 = f", r² {s['r2']:.4f}" if s["r2"] is not None else ""
            ax.plot(t, s["slope"] * t + s["intercept"], "-", lw=1.5, color=c, alpha=0.8,
                    label=f"fit {s['slope']:.4g} mm/s{r2}", gid=f"fit:{s['label']}")
        ax.axvspan(s["t0"], s["t1"], color=c, alpha=0.06)


def _area(ax, panel) -> None:
    for k, s in enumerate(panel.data["series"]):
        ax.plot(s["time_s"], s["area_mm2"], "-", lw=1.2, color=f"C{k % 10}",
                label=s["label"], gid=f"area:{s['label']}")


def _spread(ax, panel) -> None:
    for k, s in enumerate(panel.data["series"]):
        c = f"C{k % 10}"
        ax.plot(s["time_s"], s["major_mm"], "-", lw=1.2, color=c,
                label=f"{s['label']} major", gid=f"major:{s['label']}")
        ax.plot(s["time_s"], s["minor_mm"], "--", lw=1.2, color=c,
                label=f"{s['label']} minor", gid=f"minor:{s['label']}")


DRAW = {"track": _track, "distance": _distance, "area": _area, "spread": _spread}
