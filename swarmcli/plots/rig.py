"""The field of a rig over a plane: |B| and the pulling gradient |(b . grad) B| (``swarm rig
show --plot``)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from swarmcli.plots import pyplot, save_figure


def plot_rig(path: Path, rig, currents_A, z_m: float, title: str, nodes: int = 61) -> None:
    """Two maps over the workspace's x-y extent at height ``z_m``, under ``currents_A``."""
    (x0, x1), (y0, y1) = rig.workspace[0], rig.workspace[1]
    xs, ys = np.linspace(x0, x1, nodes), np.linspace(y0, y1, nodes)
    gx, gy = np.meshgrid(xs, ys)
    points = np.column_stack([gx.ravel(), gy.ravel(), np.full(gx.size, z_m)])
    b, g = rig.field(points, np.asarray(currents_A, dtype=np.float64))
    size = np.linalg.norm(b, axis=1)
    unit = b / np.where(size > 0, size, 1.0)[:, None]
    pull = np.linalg.norm(np.einsum("nij,nj->ni", g, unit), axis=1)
    plt = pyplot()
    fig, axes = plt.subplots(1, 2, figsize=(9.6, 4.2), constrained_layout=True)
    extent = (x0 * 1e3, x1 * 1e3, y0 * 1e3, y1 * 1e3)
    for ax, values, label in ((axes[0], size * 1e3, "|B| (mT)"),
                              (axes[1], pull * 1e3, "|(b·∇)B| (mT/m)")):
        im = ax.imshow(values.reshape(gx.shape), origin="lower", extent=extent, cmap="viridis")
        ax.quiver(gx[::6, ::6] * 1e3, gy[::6, ::6] * 1e3,
                  b[:, 0].reshape(gx.shape)[::6, ::6], b[:, 1].reshape(gx.shape)[::6, ::6],
                  color="white", alpha=0.7, width=0.004)
        ax.set_xlabel("x (mm)")
        ax.set_ylabel("y (mm)")
        ax.set_title(label)
        fig.colorbar(im, ax=ax, shrink=0.85)
    fig.suptitle(f"{title}; plane z = {z_m * 1e3:g} mm; arrows: the field's direction")
    save_figure(fig, path)
