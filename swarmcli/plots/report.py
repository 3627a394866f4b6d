"""Report figures (swarm report): success curves, outlet shares, density, input, time to goal.

``draw(report)`` returns the matplotlib Figure (one axes per panel; the input panel of
``--kind input`` takes three), so tests can read the plotted numbers back from its artists;
``save`` writes it (PNG, SVG or PDF by the extension) and closes it.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from swarmcli.plots import pyplot, save_figure

FORMATS = (".png", ".svg", ".pdf")
# a frame's gradient was commanded for the major step that ended at its time
STEPS = {"drawstyle": "steps-pre"}


def draw(report: Any) -> Any:
    plt = pyplot()
    panels = report.panels
    if len(panels) == 1 and panels[0].kind == "input" and panels[0].data["stacked"]:
        rows = (3 + bool(panels[0].data.get("pulsed"))
                + any(t.get("gz") is not None for t in panels[0].data["traces"]))
        fig, axes = plt.subplots(rows, 1, figsize=(8, 7 + 2 * (rows - 3)), sharex=True,
                                 dpi=120)
        _input_stacked(axes, panels[0])
        return fig
    if len(panels) == 1 and panels[0].kind != "projections":
        fig, ax = plt.subplots(figsize=(7.5, 5), dpi=120)
        DRAW[panels[0].kind](ax, panels[0])
        return fig
    if panels[0].kind == "projections":  # a 3-D session: three planes, then the rest
        return _projections_figure(plt, panels)
    fig, axes = plt.subplots(2, 2, figsize=(13, 9.5), dpi=110)
    for ax, panel in zip(axes.flat, panels, strict=False):
        DRAW[panel.kind](ax, panel)
    fig.tight_layout()
    return fig


def save(fig, path: str | Path) -> None:
    """Write the figure whole or not at all (never half a file, nor a changed old one)."""
    save_figure(fig, path, bbox_inches="tight")


def _labels(ax, panel) -> None:
    ax.set_title(panel.title, fontsize=10)
    ax.set_xlabel(panel.x_label)
    ax.set_ylabel(panel.y_label)


def _success(ax, panel) -> None:
    d = panel.data
    colours = {}
    for k, s in enumerate(d["series"]):
        c = f"C{k % 10}"
        colours[s.group] = c
        ax.errorbar(s.x, s.mean, yerr=np.nan_to_num(s.sd), color=c, marker="o", ms=4,
                    capsize=3, linewidth=1.3, label=s.group, gid=f"series:{s.group}")
    for p in d["paper"]:
        c = colours.get(p["start"], "black")
        # no bar where the paper gives no SD (a NaN error draws nothing)
        ax.errorbar(p["x"], p["mean"], yerr=p["sd"], color=c, marker="s",
                    mfc="none", ms=7, capsize=4, linestyle="none", label=p["label"],
                    gid=f"paper:{p['start']}")
    _labels(ax, panel)
    ax.set_ylim(-2, 105)
    ax.grid(alpha=0.3)
    if len(d["series"]) > 1 or d["paper"]:
        ax.legend(title=d["legend"] or None, fontsize=8)


def _outlets(ax, panel) -> None:
    d = panel.data
    cats, shares = d["categories"], d["shares"]
    x = np.arange(len(cats))
    bottom = np.zeros(len(cats))
    for k, name in enumerate(d["outcomes"]):
        colour = "0.75" if name == "in network" else ("0.45" if name == "inlet" else None)
        hatch = "//" if name in d["goals"] else None
        ax.bar(x, shares[:, k], bottom=bottom, label=name, color=colour, hatch=hatch,
               edgecolor="white", linewidth=0.5, gid=f"outcome:{name}")
        bottom += shares[:, k]
    ax.set_xticks(x, cats, rotation=45 if len(cats) > 4 else 0,
                  ha="right" if len(cats) > 4 else "center", fontsize=8)
    _labels(ax, panel)
    ax.set_ylim(0, 100)
    ax.legend(fontsize=7, loc="upper left", bbox_to_anchor=(1.0, 1.0))


def _density(ax, panel) -> None:
    d = panel.data
    shown = np.ma.masked_where(~d["inside"], d["share"])
    ex, ey = d["edges_x_mm"], d["edges_y_mm"]
    mesh = ax.pcolormesh(ex, ey, shown, cmap="magma_r", shading="flat")
    poly = d["network"].polygon
    for ring in (poly.exterior, *poly.interiors):
        x, y = np.asarray(ring.coords).T * 1e3
        ax.plot(x, y, color="black", linewidth=0.8)
    net = d["network"]
    for label, cap in zip(net.cap_labels, net.caps, strict=True):
        mid = (np.add(cap.a, cap.b) / 2 + 0.4e-3 * np.asarray(cap.outward)) * 1e3
        ax.annotate(label, mid, ha="center", va="center", fontsize=8)
    ax.set_aspect("equal")
    _labels(ax, panel)
    ax.figure.colorbar(mesh, ax=ax, label="share of chain-frames (%)", shrink=0.8)


def _projections_figure(plt, panels):
    """A 3-D session's figure: the three projections on top, the other panels below."""
    rows = 1 if len(panels) == 1 else 2
    fig = plt.figure(figsize=(15, 4.6 * rows + 0.4), dpi=110)
    grid = fig.add_gridspec(rows, 3)
    _projections([fig.add_subplot(grid[0, k]) for k in range(3)], panels[0])
    for k, panel in enumerate(panels[1:4]):
        DRAW[panel.kind](fig.add_subplot(grid[1, k]), panel)
    fig.tight_layout()
    return fig


def _projections(axes, panel) -> None:
    """Top, front and side: the share of chain-frames over each projected lumen, its
    outline, and each trial's centroid track (report/projections.py)."""
    from swarmcli.plots.network3d import _fill

    d = panel.data
    top = max((float(p["share"].max()) for p in d["planes"].values()), default=0.0) or 1.0
    for ax, (plane, p) in zip(axes, d["planes"].items(), strict=True):
        shown = np.ma.masked_where(~p["inside"], p["share"])
        mesh = ax.pcolormesh(p["edges_u_mm"], p["edges_v_mm"], shown, cmap="magma_r",
                             shading="flat", vmin=0.0, vmax=top, gid=f"density:{plane}")
        _fill(ax, d["network"].projection(plane), facecolor="none", edgecolor="black",
              linewidth=0.8, zorder=3)
        a, b = p["axes"]
        for k, t in enumerate(d["tracks"]):
            c = t["centroid_mm"]
            ax.plot(c[:, a], c[:, b], color=f"C{k % 10}", linewidth=1.0, label=t["label"],
                    gid=f"track:{plane}:{t['label']}")
        ax.set_aspect("equal")
        ax.set_title(f"{p['title']}", fontsize=10)
        ax.set_xlabel(p["labels"][0])
        ax.set_ylabel(p["labels"][1])
    axes[0].figure.colorbar(mesh, ax=axes[-1], label="share of chain-frames (%)", shrink=0.8)
    if 1 < len(d["tracks"]) <= 10:
        axes[0].legend(fontsize=7)
    axes[0].figure.suptitle(panel.title, fontsize=11)


def _input(ax, panel) -> None:
    traces = panel.data["traces"]
    for k, t in enumerate(traces):
        if len(traces) == 1:
            ax.plot(t["t"], t["gx"], color="C0", linewidth=0.8, label="gx", **STEPS)
            ax.plot(t["t"], t["gy"], color="C1", linewidth=0.8, label="gy", **STEPS)
            if t.get("gz") is not None:
                ax.plot(t["t"], t["gz"], color="C2", linewidth=0.8, label="gz", **STEPS)
            ax.plot(t["t"], t["g"], color="black", linewidth=1.2, label="|g|", **STEPS)
        else:
            ax.plot(t["t"], t["g"], color=f"C{k % 10}", linewidth=1.0, label=t["label"],
                    **STEPS)
    _labels(ax, panel)
    if len(traces) > 1:
        ax.set_ylabel("|g| (mT/m)")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)


def _input_stacked(axes, panel) -> None:
    names: tuple[tuple[str, str], ...] = (("gx", "gx (mT/m)"), ("gy", "gy (mT/m)"),
                                          ("g", "|g| (mT/m)"))
    if any(t.get("gz") is not None for t in panel.data["traces"]):  # a 3-D session
        names = (*names[:2], ("gz", "gz (mT/m)"), names[2])
    for ax, (key, label) in zip(axes, names, strict=False):
        for k, t in enumerate(panel.data["traces"]):
            ax.plot(t["t"], t[key], color=f"C{k % 10}", linewidth=0.9, label=t["label"],
                    **STEPS)
        ax.set_ylabel(label)
        ax.grid(alpha=0.3)
    if len(axes) > len(names):  # a pulsatile inflow: the inlet speed at each frame's time
        ax = axes[len(names)]
        for k, t in enumerate(panel.data["traces"]):
            if t["inlet"] is not None:
                ax.plot(t["t"], t["inlet"] * 1e3, color=f"C{k % 10}", linewidth=0.9,
                        label=t["label"], gid=f"inlet:{t['label']}")
        ax.set_ylabel("inlet speed (mm/s)")
        ax.grid(alpha=0.3)
    axes[0].set_title(panel.title, fontsize=10)
    axes[-1].set_xlabel(panel.x_label)
    if len(panel.data["traces"]) > 1:
        axes[0].legend(fontsize=8)


def _sensitivity(ax, panel) -> None:
    """A tornado chart: one row per assumption (largest change on top), one bar per value
    from 0 to its change in success (with one site: +- its standard error over the paired
    trials; with several: the range over the sites)."""
    d = panel.data
    order = d["order"]
    height = 0.8
    for row, name in enumerate(order):
        values = d["bars"][name]
        k = len(values)
        for j, (value, (lo, hi)) in enumerate(values.items()):
            y = len(order) - 1 - row + (j - (k - 1) / 2) * height / k
            color = f"C{j % 10}"
            if d["one_site"]:
                se = d["se"].get((name, value))
                ax.barh(y, hi, height=height / k * 0.9, color=color, alpha=0.8,
                        xerr=None if se is None else se, capsize=2,
                        gid=f"bar:{name}:{value}")
            else:
                ax.barh(y, hi - lo, left=lo, height=height / k * 0.9, color=color, alpha=0.8,
                        gid=f"bar:{name}:{value}")
            end = hi if abs(hi) >= abs(lo) else lo
            se = d["se"].get((name, value)) if d["one_site"] else None
            end += 0.0 if se is None else (se if end >= 0 else -se)  # past the error bar
            ax.annotate(value, (end, y), xytext=(4 if end >= 0 else -4, 0),
                        textcoords="offset points", va="center",
                        ha="left" if end >= 0 else "right", fontsize=7)
    ax.set_yticks(range(len(order)))
    ax.set_yticklabels(list(reversed(order)), fontsize=8)
    ax.axvline(0.0, color="black", linewidth=0.8)
    span = max([abs(x) for n in order for lh in d["bars"][n].values() for x in lh] or [1.0])
    ax.set_xlim(-1.25 * span - 1, 1.25 * span + 1)
    base = d["baseline"]
    if len(base) == 1 and base[0][1] is not None:
        ax.text(0.01, 0.01, f"baseline {base[0][1]:.1f}%", transform=ax.transAxes,
                fontsize=8, va="bottom")
    _labels(ax, panel)
    ax.grid(alpha=0.3, axis="x")


def _time_to_goal(ax, panel) -> None:
    d = panel.data
    edges = d["edges"]
    for k, (group, counts) in enumerate(d["counts"].items()):
        ax.stairs(counts, edges, color=f"C{k % 10}", linewidth=1.3, label=group,
                  gid=f"series:{group}")
    if not any(c.sum() for c in d["counts"].values()):
        ax.text(0.5, 0.5, "no chain reached the goal", ha="center", va="center",
                transform=ax.transAxes)
        ax.set_ylim(0, 1)
    _labels(ax, panel)
    ax.grid(alpha=0.3)
    if len(d["counts"]) > 1:
        ax.legend(title=d["legend"] or None, fontsize=8)


def _learning(ax, panel) -> None:
    d = panel.data
    for k, c in enumerate(d["curves"]):
        ax.plot(c["trial"], c["success"], marker="o", ms=4, linewidth=1.0,
                color=f"C{k % 10}", label=c["participant"], gid=f"participant:{c['participant']}")
    s = d["cohort"]
    if s is not None:
        ax.errorbar(s.x, s.mean, yerr=np.nan_to_num(s.sd), color="black", linewidth=2.0,
                    capsize=4, marker="D", ms=5, label="mean +- SD", gid="cohort")
    _labels(ax, panel)
    ax.set_ylim(-2, 105)
    top = max((len(c["trial"]) for c in d["curves"]), default=1)
    ax.set_xticks(np.arange(1, top + 1))
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8, title="participant")


def _currents(ax, panel) -> None:
    """Each coil's current of one session (the limit dashed, saturated steps shaded), or of
    several sessions the largest |current| of any coil."""
    traces = panel.data["traces"]
    for k, t in enumerate(traces):
        if len(traces) == 1:
            for j, coil in enumerate(t["coils"]):
                ax.plot(t["t"], t["currents"][:, j], color=f"C{j % 10}", linewidth=0.9,
                        label=coil, gid=f"coil:{coil}", **STEPS)
        else:
            ax.plot(t["t"], abs(t["currents"]).max(axis=1), color=f"C{k % 10}", linewidth=1.0,
                    label=t["label"], gid=f"peak:{t['label']}", **STEPS)
        limit = t["limit"]
        if k == 0 and limit == limit:  # not NaN
            for sign in (1, -1):
                ax.axhline(sign * limit, color="black", linestyle="--", linewidth=0.8)
        if t["saturated"].any() and len(t["t"]) > 1:
            ax.fill_between(t["t"], 0, 1, where=t["saturated"], step="pre", color="red",
                            alpha=0.15, transform=ax.get_xaxis_transform(),
                            label="saturated" if k == 0 else None)
    _labels(ax, panel)
    if len(traces) > 1:
        ax.set_ylabel("largest |current| (A)")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7, ncol=3)


DRAW = {"success": _success, "outlets": _outlets, "density": _density, "input": _input,
        "time-to-goal": _time_to_goal, "learning": _learning, "sensitivity": _sensitivity,
        "currents": _currents}
