"""Vessels on video: the share of the tracked particle mass in each vessel and at each outlet.

With a video registered to a network (``--register``: pixels to the network's mm), every
pixel of the tracked region is given, once, the vessel it lies in and the outlet end region
it lies in (either may be none); each frame's shares are then two weighted counts of its kept
pixels, with the tracker's own weights (darkness for dark particles), divided by the frame's
whole weight.

- **Vessel**: the vessel strip (``Network.pieces``, one per vessel) that holds the pixel; where
  strips overlap at a junction, or in a mitre fill between them, the vessel whose centre line
  is nearest.
- **Outlet end region**: where a particle counts as arrived at the outlet. A simulated chain
  is counted for an outlet when it crosses the outlet's end cap and leaves (design.md 3); a
  filmed one is seen either just before the end, where a swarm piles up against a closed or
  narrowing end, or just past it. So the region is the last ``END_WIDTHS`` vessel widths of
  the outlet's vessel before its cap (at most half the vessel's length), together with the
  strip beyond the cap (as wide as the cap, ``BEYOND_WIDTHS`` widths deep, outside the
  network: the cap's outside strip, ``geometry.cap_extension``, as the raster has it).
- **Outside**: what lies in no vessel and no end region (outside the network, e.g. a speck the
  background did not remove, or a swarm that went past the registered vessels).

The success figure is that of a simulated trial: the share (%) of the mass in the goal's end
region, at the measure's end frame. Mass that leaves the frame is no longer weighed, so the
shares are of what the camera still sees.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from swarmcli.core.network.geometry import cap_extension
from swarmcli.core.network.vessels import Network
from swarmcli.errors import TrackError
from swarmcli.experiment.scale import PixelScale

END_WIDTHS = 1.0  # the end region inside the outlet vessel: this many widths before the cap
BEYOND_WIDTHS = 5.0  # ... and beyond the cap, this many widths deep
MM = 1e-3


def vessel_names(network: Network) -> list[str]:
    """Each vessel as ``FROM-TO`` (its two nodes), in the file's order."""
    return [f"{a}-{b}" for a, b, _ in network.vessels]


@dataclass(frozen=True)
class VesselMap:
    """Per pixel of the tracked region (row-major, as the tracker's flat indices): the index
    of its vessel and of its outlet end region, -1 where none."""

    network: Network
    goal: str
    vessel: np.ndarray  # (h * w,) int16
    outlet: np.ndarray  # (h * w,) int16

    @property
    def vessels(self) -> list[str]:
        return vessel_names(self.network)

    @property
    def outlets(self) -> list[str]:
        return list(self.network.outlets)

    def shares(self, idx: np.ndarray, weights: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(vessel shares (V,), outlet shares (O,)) of the kept pixels ``idx`` (flat indices
        into the region) with their ``weights``: each a fraction of the weights' sum; NaN
        where nothing weighs."""
        nv, no = len(self.network.vessels), len(self.network.outlets)
        total = float(weights.sum()) if len(weights) else 0.0
        if total <= 0:
            return np.full(nv, math.nan), np.full(no, math.nan)
        v = np.bincount(self.vessel[idx] + 1, weights=weights, minlength=nv + 1)[1:]
        o = np.bincount(self.outlet[idx] + 1, weights=weights, minlength=no + 1)[1:]
        return v / total, o / total

    def describe(self) -> dict:
        """The network and the regions' definition, as the experiment log keeps them."""
        n = self.network
        return {"name": n.name, "source": n.source, "sha256": n.content_hash,
                "goal": self.goal, "vessels": self.vessels, "outlets": self.outlets,
                "end_region": {"inside_widths": END_WIDTHS, "beyond_widths": BEYOND_WIDTHS},
                "pixels_in_vessels": int(np.count_nonzero(self.vessel >= 0)),
                "pixels_in_outlet_ends": int(np.count_nonzero(self.outlet >= 0))}


def end_regions(network: Network) -> list:
    """Per outlet, its end region (module text) as shapely geometry, in metres."""
    from shapely.geometry import Polygon

    out = []
    for cap in network.caps[1:]:
        k = next(i for i, (a, b, _) in enumerate(network.vessels) if cap.node in (a, b))
        a_node, b_node, _ = network.vessels[k]
        length = math.dist(network.nodes[a_node], network.nodes[b_node])
        depth = min(END_WIDTHS * cap.width, 0.5 * length)
        a, b, u = np.asarray(cap.a), np.asarray(cap.b), np.asarray(cap.outward)
        inside = Polygon([a, b, b - depth * u, a - depth * u])
        beyond = cap_extension(cap, BEYOND_WIDTHS * cap.width).difference(network.polygon)
        out.append(inside.union(beyond))
    return out


def vessel_map(network: Network, scale: PixelScale, region: tuple[int, int, int, int],
               goal: str | None = None) -> VesselMap:
    """Label every pixel centre of ``region`` (x0, y0, x1, y1 of the frame) with its vessel
    and outlet end region, through the registration ``scale`` (pixels to network mm)."""
    import shapely
    from shapely.geometry import Polygon

    goal = network.check_goal(goal) if goal is not None else network.goal
    x0, y0, x1, y1 = region
    rows, cols = np.mgrid[y0:y1, x0:x1]
    xs, ys = scale.to_mm(cols.ravel() + 0.5, rows.ravel() + 0.5)
    xs, ys = xs * MM, ys * MM  # the network is in metres
    n = xs.size
    vessel = np.full(n, -1, np.int16)
    inside = shapely.contains_xy(network.polygon, xs, ys)
    if inside.any():
        px, py = xs[inside], ys[inside]
        score = np.empty((len(network.vessels), px.size))
        for k, (a, b, _) in enumerate(network.vessels):
            score[k] = _to_segment(px, py, network.nodes[a], network.nodes[b])
            piece = Polygon(network.pieces[k])
            score[k] += np.where(shapely.contains_xy(piece, px, py), 0.0, 1.0)  # 1 m: last
        vessel[inside] = np.argmin(score, axis=0).astype(np.int16)
    outlet = np.full(n, -1, np.int16)
    for k, geom in enumerate(end_regions(network)):
        lo_x, lo_y, hi_x, hi_y = geom.bounds
        near = np.flatnonzero((xs >= lo_x) & (xs <= hi_x) & (ys >= lo_y) & (ys <= hi_y))
        hit = near[shapely.contains_xy(geom, xs[near], ys[near])]
        outlet[hit[outlet[hit] < 0]] = k  # where two overlap (close outlets), the first
    if not (vessel >= 0).any():
        raise TrackError(f"--network {network.name}: none of its vessels is in the tracked "
                         f"region of the frame through --register; allowed: points that "
                         "place the network on the video (pixels to the network's mm)")
    return VesselMap(network, goal, vessel, outlet)


def _to_segment(px: np.ndarray, py: np.ndarray, p, q) -> np.ndarray:
    """Distances (m) of the points to the segment p-q."""
    p, q = np.asarray(p, float), np.asarray(q, float)
    d = q - p
    t = np.clip(((px - p[0]) * d[0] + (py - p[1]) * d[1]) / float(d @ d), 0.0, 1.0)
    return np.hypot(px - (p[0] + t * d[0]), py - (p[1] + t * d[1]))


def share_summary(vmap: VesselMap, vessel_share: np.ndarray, outlet_share: np.ndarray,
                  row: int, time_s: float) -> dict:
    """The shares at one row (the measure's end) in percent, and the success figure."""
    def pct(v: float) -> float | None:
        return None if not math.isfinite(v) else round(100.0 * float(v), 4)

    o, v = outlet_share[row], vessel_share[row]
    in_network = float(np.nansum(v)) if np.isfinite(v).any() else math.nan
    return {"network": vmap.network.name, "goal": vmap.goal, "at_s": float(time_s),
            "success_percent": pct(o[vmap.outlets.index(vmap.goal)]),
            "outlets_percent": {name: pct(o[k]) for k, name in enumerate(vmap.outlets)},
            "vessels_percent": {name: pct(v[k]) for k, name in enumerate(vmap.vessels)},
            "in_network_percent": pct(in_network)}
