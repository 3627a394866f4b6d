"""The 3-D velocity field of a network of tubes: Poiseuille in each tube, blended at junctions.

Each centre-line segment of a vessel is a capsule of the vessel's radius r (``grid.tubes``)
carrying the vessel's Hagen-Poiseuille flow (``tube_network.solve_tubes``): along its axis a
at the mean speed U = Q / (pi r^2), with the parabolic profile ``u_k = 2 U (1 - d^2 / r^2) a``,
d the distance from the segment (the axis in the tube, the end point in its round ends).

Where capsules overlap (a junction, a bend between two segments of a centre line) the field is
their weighted mean, ``u = sum_k w_k u_k / sum_k w_k`` over the capsules that hold the point,
with ``w_k = (1 - d_k^2 / r_k^2)^2``: each weight falls to zero, with zero slope, at its own
capsule's surface, so the field is continuous (C1 in the weights) everywhere in the lumen and
zero on its walls, and where one capsule alone holds the point (everywhere but within a radius
or two of a junction or bend) it is that tube's Poiseuille profile exactly: mean
Q / (pi r^2) over any cross-section, peak 2 U on the axis. The blend turns the streamlines
from the parent into the branches where their capsules overlap; it is not divergence-free
there (mass is conserved exactly between vessels by the network solve, not point by point
in the blend).

The field is linear in the inlet speed, so a pulsatile inflow scales the mean speeds
(``engine.simulation.Pulse``, as the 2-D analytic fields). ``kernels.tube_loop`` evaluates
the same formula from ``speed`` (per capsule) and the tables of ``grid.tubes``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from swarmcli.core.flow.tube_network import TubeFlow, solve_tubes
from swarmcli.core.grid.tubes import capsules, distances
from swarmcli.core.kernels.tube_tables import SEG_LENGTH, SEG_RADIUS, Capsules
from swarmcli.core.network.tubes import TubeNetwork


@dataclass(frozen=True)
class TubeField:
    """A network's Poiseuille field: the solved flow and, per capsule (centre-line segment),
    its mean speed along its axis (m/s, signed: start to end)."""

    network: TubeNetwork
    flow: TubeFlow
    capsules: Capsules
    speed_m_per_s: np.ndarray  # (S,) the mean speed U of each capsule's vessel, along its axis

    @property
    def inlet_speed_m_per_s(self) -> float:
        return self.flow.inlet_speed_m_per_s

    @property
    def max_speed_m_per_s(self) -> float:
        """The fastest speed anywhere: the largest peak, 2 |U|, on a tube's axis (the blend
        of profiles is a weighted mean, never faster)."""
        return float(2.0 * np.abs(self.speed_m_per_s).max()) if len(self.speed_m_per_s) else 0.0

    def segments(self) -> tuple[np.ndarray, np.ndarray]:
        """Each capsule's axis as (start, end) points, (S, 3) m each."""
        rows = self.capsules.rows
        return rows[:, 0:3], rows[:, 0:3] + rows[:, 3:6] * rows[:, SEG_LENGTH, None]

    def velocity_at(self, points: np.ndarray, scale: float = 1.0,
                    chunk: int = 4096) -> np.ndarray:
        """(n, 3) m/s at points (n, 3) m; zero outside the lumen. ``scale``: a pulse's factor
        on the inlet speed (the field is linear in it)."""
        pts = np.asarray(points, dtype=np.float64).reshape(-1, 3)
        out = np.zeros_like(pts)
        rows = self.capsules.rows
        r2 = rows[:, SEG_RADIUS] ** 2
        for lo in range(0, len(pts), chunk):
            d, _ = distances(pts[lo:lo + chunk], self.capsules)
            f = np.clip(1.0 - d * d / r2, 0.0, None)  # 1 - d^2 / r^2 inside, 0 outside
            w = f * f
            along = 2.0 * scale * self.speed_m_per_s * f  # each capsule's Poiseuille speed
            total = w.sum(axis=1)
            mix = (w * along) @ rows[:, 3:6]
            held = total > 0.0
            out[lo:lo + chunk][held] = mix[held] / total[held, None]
        return out


def tube_field(net: TubeNetwork, inlet_speed_m_per_s: float, viscosity_Pa_s: float = 1e-3,
               density_kg_m3: float = 998.0) -> TubeField:
    """The Poiseuille field of a 3-D network under an inlet centre-line speed (m/s)."""
    flow = solve_tubes(net, inlet_speed_m_per_s, viscosity_Pa_s, density_kg_m3)
    caps = capsules(net)
    return TubeField(net, flow, caps, flow.mean_speed_m_per_s[caps.vessel].astype(np.float64))
