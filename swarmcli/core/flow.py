"""Flow fields on the simulation grid: the type the kernels read, and analytic fields.

A FlowField holds the fluid velocity (m/s) at every node of a network's raster grid, zero
outside the vessels. The kernels interpolate it bilinearly. Analytic fields: ``zero``,
``uniform`` (one speed along the inlet vessel everywhere inside) and ``poiseuille`` (each
vessel carries the parabolic profile of a straight channel, joined at junctions by a stream
function; see ``flow_analytic``).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from swarmcli.core.flow_analytic import poiseuille_velocity
from swarmcli.core.grid import Grid, Raster
from swarmcli.errors import FlowFieldError

ANALYTIC_MODELS = ("poiseuille", "uniform", "zero")


@dataclass(frozen=True, eq=False)
class FlowField:
    """Fluid velocity at the nodes of a grid: velocity[iy, ix] = (u, v) in m/s."""

    grid: Grid
    velocity: np.ndarray  # (ny, nx, 2) float64, C-contiguous
    model: str
    inlet_speed_m_per_s: float
    info: dict = field(default_factory=dict)

    def __post_init__(self) -> None:
        v = self.velocity
        if v.shape != (*self.grid.shape, 2) or v.dtype != np.float64:
            raise FlowFieldError(
                f"flow field has shape {v.shape} and type {v.dtype}; the grid needs "
                f"{(*self.grid.shape, 2)} float64"
            )
        if not np.isfinite(v).all():
            raise FlowFieldError("flow field holds NaN or infinite velocities")

    @property
    def max_speed_m_per_s(self) -> float:
        return float(np.sqrt((self.velocity ** 2).sum(axis=-1)).max(initial=0.0))


def analytic_flow(raster: Raster, model: str, inlet_speed_m_per_s: float) -> FlowField:
    """Build one of the analytic fields on a raster's grid."""
    if model not in ANALYTIC_MODELS:
        raise FlowFieldError(
            f"flow model {model!r} is not known; allowed: {', '.join(ANALYTIC_MODELS)}"
        )
    grid = raster.grid
    velocity = np.zeros((*grid.shape, 2))
    net = raster.network
    if model == "uniform":
        cap = net.caps[0]  # the inlet: its outward normal points upstream
        velocity[raster.inside] = -inlet_speed_m_per_s * np.asarray(cap.outward)
    elif model == "poiseuille":
        velocity = poiseuille_velocity(raster, inlet_speed_m_per_s)
    extend_through_caps(velocity, raster)
    velocity.setflags(write=False)
    return FlowField(grid, velocity, model, float(inlet_speed_m_per_s))


def extend_through_caps(velocity: np.ndarray, raster: Raster) -> None:
    """Continue the flow through each end cap into the strip beyond it, in place.

    Fluid leaves through the outlets (and enters at the inlet), so the velocity must not drop
    to zero at a cap: with zeros beyond it, bilinear interpolation would slow a particle to a
    halt just before the cap. Each node beyond cap c takes the velocity 1.5 cells inside the
    vessel at the same lateral position.
    """
    grid = raster.grid
    h = grid.spacing
    for c, cap in enumerate(raster.network.caps):
        iy, ix = np.nonzero(raster.cap_label == c)
        if iy.size == 0:
            continue
        a, b, u = np.asarray(cap.a), np.asarray(cap.b), np.asarray(cap.outward)
        e = (b - a) / np.hypot(*(b - a))
        pts = np.column_stack([grid.x0 + ix * h, grid.y0 + iy * h])
        lateral = np.clip((pts - a) @ e, 0.0, cap.width)
        src = a + lateral[:, None] * e - 1.5 * h * u
        velocity[iy, ix] = sample_bilinear(velocity, grid, src)


def sample_bilinear(values: np.ndarray, grid: Grid, points: np.ndarray) -> np.ndarray:
    """Bilinear interpolation of node values (ny, nx, ...) at (K, 2) points inside the grid."""
    fx = np.clip((points[:, 0] - grid.x0) / grid.spacing, 0, grid.nx - 1 - 1e-9)
    fy = np.clip((points[:, 1] - grid.y0) / grid.spacing, 0, grid.ny - 1 - 1e-9)
    ix, iy = fx.astype(np.int64), fy.astype(np.int64)
    tx, ty = fx - ix, fy - iy
    extra = (slice(None),) + (None,) * (values.ndim - 2)
    tx, ty = tx[extra], ty[extra]
    lo = values[iy, ix] * (1 - tx) + values[iy, ix + 1] * tx
    hi = values[iy + 1, ix] * (1 - tx) + values[iy + 1, ix + 1] * tx
    return lo * (1 - ty) + hi * ty
