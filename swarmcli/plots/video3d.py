"""The frames of a 3-D session's video (``swarm export LOG --video FILE`` of a version-4 log).

Three projections side by side, as ``swarm steer --network tree5-3d`` and ``swarm replay``
show a 3-D session: top (x-y), front (x-z) and side (y-z), each with the projected lumen's
outline, the chains still in the network, the gradient's projection as a magenta arrow from
the swarm's centre (length in proportion to the gradient limit, as in 2-D) and the goal's
outlet in green; the time, trial, |grad B| and counts above. ``plots.video`` writes the
frames (MP4 or GIF) as it does a 2-D session's.
"""

from __future__ import annotations

import numpy as np

from swarmcli.core.network.tubes import PLANE_TITLES
from swarmcli.plots import pyplot

VIEWS = tuple(PLANE_TITLES.items())  # (plane, title): top, front, side
ARROW_MM = 3.0  # arrow length at the gradient limit (plots.video's)
MAX_DRAWN = 20_000
PAD_MM = 1.0
TITLE_PX = 40  # the line of text above the planes


class Renderer3D:
    """One matplotlib figure of three axes, redrawn per frame into an RGB array."""

    def __init__(self, log, width: int):
        from matplotlib.patches import FancyArrowPatch

        from swarmcli.core.network.tubes import PLANES, parse_tubes

        self.plt = plt = pyplot()
        net = parse_tubes(str(log.attrs["network"]), str(log.attrs.get("network_source", "")))
        self.goal, self.outlets, self.particles = log.goal, log.outlets, log.particles
        self.limit = float(log.parameters.get("gradient-limit", 500.0)) or 500.0
        lo, hi = (net.bounds_m() * 1e3).T
        lo, hi = lo - PAD_MM, hi + PAD_MM
        spans = [(hi[PLANES[p][0]] - lo[PLANES[p][0]], hi[PLANES[p][1]] - lo[PLANES[p][1]])
                 for p, _ in VIEWS]
        w = width - width % 2
        # the three panels share one height; each as wide as its aspect asks
        scale = w / sum(a / b for a, b in spans)  # px per unit of height
        h = max(2, round(scale) + TITLE_PX)
        h -= h % 2  # even sizes for yuv420p
        self.size = (w, h)
        self.fig = fig = plt.figure(figsize=(w / 100, h / 100), dpi=100)
        top = 1.0 - TITLE_PX / h
        x = 0.0
        self.planes = []
        goal_node = net.nodes.get(self.goal)
        for (plane, title), (sa, sb) in zip(VIEWS, spans, strict=True):
            a, b = PLANES[plane]
            frac = (sa / sb) * scale / w
            ax = fig.add_axes((x, 0.0, frac, top))
            x += frac
            ax.set_xlim(lo[a], hi[a])
            ax.set_ylim(lo[b], hi[b])
            ax.set_aspect("auto")
            ax.set_axis_off()
            shape = net.projection(plane)
            for poly in getattr(shape, "geoms", [shape]):
                for ring in (poly.exterior, *poly.interiors):
                    px, py = np.asarray(ring.coords).T * 1e3
                    ax.plot(px, py, color="black", linewidth=0.8)
            if goal_node is not None:
                ax.plot(goal_node[a] * 1e3, goal_node[b] * 1e3, "o", color="tab:green", ms=6)
            ax.text(lo[a] + 0.2, hi[b] - 0.2, title, ha="left", va="top", fontsize=7,
                    color="0.35")
            dots = ax.scatter([], [], s=3, color="tab:blue", linewidths=0)
            arrow = FancyArrowPatch((0, 0), (1, 0), arrowstyle="-|>", mutation_scale=12,
                                    color="magenta", linewidth=1.8)
            ax.add_patch(arrow)
            self.planes.append((a, b, dots, arrow))
        inlet = net.nodes[net.inlet] * 1e3
        self.inlet = inlet
        self.text = fig.text(0.01, 1.0 - 6 / h, "", ha="left", va="top", fontsize=8,
                             family="monospace")

    def draw(self, time_s: float, gradient: np.ndarray, xyz_mm: np.ndarray,
             status: np.ndarray, trial: int) -> np.ndarray:
        active = status == 0
        shown = xyz_mm[active][:MAX_DRAWN]
        g = np.asarray(gradient, dtype=float).reshape(3)
        size = float(np.linalg.norm(g))
        start = shown.mean(axis=0) if len(shown) else self.inlet
        for a, b, dots, arrow in self.planes:
            dots.set_offsets(shown[:, [a, b]] if len(shown) else np.zeros((0, 2)))
            flat = np.array([g[a], g[b]]) / self.limit * ARROW_MM
            visible = bool(np.hypot(*flat) > 1e-9)
            if visible:
                arrow.set_positions((start[a], start[b]), (start[a] + flat[0], start[b] + flat[1]))
            arrow.set_visible(visible)
        goal = int(np.count_nonzero(status == 2 + self.outlets.index(self.goal))) \
            if self.goal in self.outlets else 0
        self.text.set_text(f"t = {time_s:7.2f} s   trial {trial}   |grad B| = {size:5.0f} mT/m"
                           f"   in network {int(active.sum())}   {self.goal}: {goal}/"
                           f"{self.particles}")
        self.fig.canvas.draw()
        rgb = np.asarray(self.fig.canvas.buffer_rgba())[..., :3]
        w, h = self.size
        out = np.full((h, w, 3), 255, dtype=np.uint8)
        hh, ww = min(h, rgb.shape[0]), min(w, rgb.shape[1])
        out[:hh, :ww] = rgb[:hh, :ww]
        return out

    def close(self) -> None:
        self.plt.close(self.fig)
