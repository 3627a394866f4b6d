"""Flow in a network of tubes: Hagen-Poiseuille per vessel, a resistance network for the graph.

Each vessel of a 3-D network (``core.network.tubes``) is a tube of radius r and centre-line
length L; laminar flow through it is Hagen-Poiseuille's, ``Q = G (p_from - p_to)`` with the
conductance ``G = pi r^4 / (8 mu L)``, a parabolic profile ``u(s) = 2 U (1 - s^2 / r^2)`` of
mean speed ``U = Q / (pi r^2)`` (peak 2 U on the axis). The node pressures follow from mass
conservation at every node that is not an outlet (the sum of the flows out is zero; at the
inlet it is the inflow), the outlets held at one pressure (zero): a sparse linear system,
so loops are allowed. The inflow is set by the inlet vessel's centre-line speed, as the 2-D
models' ``--flow`` is: ``Q_in = pi r_in^2 v / 2``.

This module gives the flows, speeds, shares and Reynolds numbers; ``tube_field`` makes the
3-D velocity field of them (the profiles blended through junctions) that the 3-D kernels
read.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.sparse import coo_matrix
from scipy.sparse.linalg import spsolve

from swarmcli.core.network.tubes import TubeNetwork


@dataclass(frozen=True)
class TubeFlow:
    """The solved flow: per vessel (in the network's order) the flow rate from its ``from`` to
    its ``to`` node (m^3/s, signed), the mean and peak speed (m/s) and the Reynolds number;
    per node the pressure (Pa, outlets 0); per outlet its flow (m^3/s) and share (%)."""

    network: str
    inlet_speed_m_per_s: float
    viscosity_Pa_s: float
    density_kg_m3: float
    flow_m3_per_s: np.ndarray
    mean_speed_m_per_s: np.ndarray
    peak_speed_m_per_s: np.ndarray
    reynolds: np.ndarray
    pressure_Pa: dict[str, float]
    outlet_flow_m3_per_s: dict[str, float]
    inflow_m3_per_s: float
    imbalance_m3_per_s: float  # the largest |sum of flows| at a node that is not an end
    radius_m: np.ndarray

    @property
    def outlet_share_percent(self) -> dict[str, float]:
        return {k: 100.0 * q / self.inflow_m3_per_s for k, q in self.outlet_flow_m3_per_s.items()}

    def profile(self, vessel: int, s: np.ndarray) -> np.ndarray:
        """The axial speed (m/s) at distances ``s`` (m) from the axis of a vessel."""
        r = self.radius_m[vessel]
        return 2.0 * self.mean_speed_m_per_s[vessel] * np.clip(1.0 - (s / r) ** 2, 0.0, None)


def conductance(radius_m: float, length_m: float, viscosity_Pa_s: float) -> float:
    """Hagen-Poiseuille's conductance of a tube: Q / delta p = pi r^4 / (8 mu L)."""
    return math.pi * radius_m ** 4 / (8.0 * viscosity_Pa_s * length_m)


def solve_tubes(net: TubeNetwork, inlet_speed_m_per_s: float, viscosity_Pa_s: float = 1e-3,
                density_kg_m3: float = 998.0) -> TubeFlow:
    """The resistance-network flow of a 3-D network under an inlet centre-line speed."""
    names = list(net.nodes)
    index = {n: i for i, n in enumerate(names)}
    g = np.array([conductance(t.radius_m, t.length_m, viscosity_Pa_s) for t in net.tubes])
    a = np.array([index[t.start] for t in net.tubes])
    b = np.array([index[t.end] for t in net.tubes])
    n = len(names)
    # the Laplacian of the conductances: row i sums G (p_i - p_j) over i's vessels
    rows = np.concatenate([a, b, a, b])
    cols = np.concatenate([a, b, b, a])
    vals = np.concatenate([g, g, -g, -g])
    lap = coo_matrix((vals, (rows, cols)), shape=(n, n)).tocsr()
    fixed = np.zeros(n, dtype=bool)
    fixed[[index[o] for o in net.outlets]] = True
    free = ~fixed
    inlet_tube = next(t for t in net.tubes if net.inlet in (t.start, t.end))
    q_in = math.pi * inlet_tube.radius_m ** 2 * inlet_speed_m_per_s / 2.0
    rhs = np.zeros(n)
    rhs[index[net.inlet]] = q_in
    p = np.zeros(n)
    if q_in > 0:
        p[free] = spsolve(lap[free][:, free].tocsc(), rhs[free])
    q = g * (p[a] - p[b])
    area = np.array([math.pi * t.radius_m ** 2 for t in net.tubes])
    radius = np.array([t.radius_m for t in net.tubes])
    mean = q / area
    net_out = np.zeros(n)
    np.add.at(net_out, a, q)
    np.add.at(net_out, b, -q)
    ends = fixed.copy()
    ends[index[net.inlet]] = True
    imbalance = float(np.abs(net_out[~ends]).max()) if (~ends).any() else 0.0
    outlet_q = {o: float(-net_out[index[o]]) for o in net.outlets}
    return TubeFlow(net.name, inlet_speed_m_per_s, viscosity_Pa_s, density_kg_m3, q, mean,
                    2.0 * mean, density_kg_m3 * np.abs(mean) * 2.0 * radius / viscosity_Pa_s,
                    {k: float(p[i]) for k, i in index.items()}, outlet_q, q_in, imbalance,
                    radius)
