"""The preview of a tracked video: its first and last frames with what was found, the track."""

from __future__ import annotations

from pathlib import Path

import numpy as np


def track_preview(tr, info: dict, out: Path) -> Path:
    """Three panels: the first (start) and last (end) frames with the threshold's particles
    outlined and the centroid marked, and the centroid's track in mm with the start and end
    of the measure. Written atomically (``save_figure``)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from swarmcli.plots import save_figure

    fig, axes = plt.subplots(1, 3, figsize=(13, 4.2))
    x0, y0, x1, y1 = tr.region
    for ax, image, row, title in ((axes[0], tr.first_image, 0, "first frame"),
                                  (axes[1], tr.last_image, len(tr.time_s) - 1, "last frame")):
        ax.imshow(image, cmap="gray", vmin=0, vmax=255)
        bg = tr.background  # grey levels, like the frames
        f = np.asarray(image[y0:y1, x0:x1], np.float32)
        c = (bg - f) if tr.options.dark else (f - bg)
        c = c - np.median(c)
        ax.contour(np.arange(x0, x1), np.arange(y0, y1), c > tr.threshold[row] * 255,
                   levels=[0.5],
                   colors="tab:orange", linewidths=0.8)
        if tr.detected[row]:
            cx, cy = tr.centroid_px[row]
            ax.plot(cx - 0.5, cy - 0.5, "+", color="tab:red", ms=14, mew=2)
        ax.set_title(f"{title} ({tr.time_s[row]:.2f} s): threshold "
                     f"{tr.threshold[row] * 255:.0f} grey levels")
        ax.set_axis_off()
    ax = axes[2]
    c = tr.centroid_mm
    ax.plot(c[:, 0], c[:, 1], ".-", ms=3, lw=0.8, color="tab:blue", label="centroid")
    s, e = tr.start_frame, tr.end_frame
    ax.plot(*c[s], "o", color="tab:green", label=f"start {info['start_s']:.2f} s")
    ax.plot(*c[e], "s", color="tab:red", label=f"end {info['end_s']:.2f} s")
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_xlabel("x (mm)")
    ax.set_ylabel("y (mm)")
    tpm = info.get("time_per_mm_s")
    fit = info.get("fit_time_per_mm_s")
    ax.set_title(f"{info['distance_mm']:.2f} mm in {info['duration_s']:.2f} s: "
                 + (f"{tpm:.2f} s/mm" if tpm else "no motion")
                 + (f" (fit {fit:.2f})" if fit else ""))
    ax.legend(fontsize=8)
    fig.suptitle(f"{info['video']}: {info['frames']} frames at {info['fps']:g} fps")
    fig.tight_layout()
    return save_figure(fig, out, dpi=90)
