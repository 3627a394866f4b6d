"""The figure of ``swarm compare``: an experiment and a session side by side over time."""

from __future__ import annotations

from pathlib import Path

import numpy as np


def _arr(values) -> np.ndarray:
    return np.array([np.nan if v is None else v for v in values], float)


def _pairs(values) -> np.ndarray:
    return np.array([[np.nan if x is None else x for x in v] for v in values], float
                    ).reshape(-1, 2)


def compare_figure(d: dict, out: Path) -> Path:
    """Four panels from ``experiment.compare.compare``'s result: the centroid's distance
    travelled, the spread ellipse's axes, the distance between the two centroids (against
    time from the common start) and the two centroids' paths (mm). Written atomically."""
    from swarmcli.plots import pyplot, save_figure

    plt = pyplot()
    se, ss = d["series"]["experiment"], d["series"]["session"]
    te, ts = np.asarray(se["time_s"]), np.asarray(ss["time_s"])
    fig, axes = plt.subplots(2, 2, figsize=(10, 7), constrained_layout=True)
    ex, sim = "tab:blue", "tab:orange"
    e, s = d["experiment"], d["session"]
    a = axes[0, 0]
    a.plot(te, _arr(se["distance_mm"]), "o", ms=3, color=ex, label=f"experiment {e['file']}")
    a.plot(ts, _arr(ss["distance_mm"]), "-", color=sim, label=f"session {s['file']}")
    a.set(xlabel="time from the common start (s)", ylabel="centroid distance travelled (mm)",
          title="distance (time per mm: experiment "
          + _tpm(e) + ", session " + _tpm(s) + ")")
    a.legend(fontsize=8)
    a = axes[0, 1]
    pe, ps = _pairs(se["spread_mm"]), _pairs(ss["spread_mm"])
    a.plot(te, pe[:, 0], "o", ms=3, color=ex, label="experiment, major")
    a.plot(te, pe[:, 1], "s", ms=3, mfc="none", color=ex, label="experiment, minor")
    a.plot(ts, ps[:, 0], "-", color=sim, label="session, major")
    a.plot(ts, ps[:, 1], "--", color=sim, label="session, minor")
    a.set(xlabel="time from the common start (s)", ylabel="spread ellipse axis, SD (mm)",
          title="spread")
    a.legend(fontsize=8)
    a = axes[1, 0]
    a.plot(te, _arr(d["series"]["gap_mm"]), "-", color="tab:green")
    a.set(xlabel="time from the common start (s)", ylabel="distance between centroids (mm)",
          title="centroids apart")
    a = axes[1, 1]
    ce, cs = _pairs(se["centroid_mm"]), _pairs(ss["centroid_mm"])
    a.plot(ce[:, 0], ce[:, 1], "o-", ms=3, color=ex, label="experiment")
    a.plot(cs[:, 0], cs[:, 1], "-", color=sim, label="session")
    a.set(xlabel="x (mm)", ylabel="y (mm)", title="centroid paths", aspect="equal",
          adjustable="datalim")
    a.legend(fontsize=8)
    return save_figure(fig, out, f"the figure {out}", dpi=110)


def _tpm(side: dict) -> str:
    v = side["time_per_mm_s"]
    return "-" if v is None else f"{v:.2f} s"
