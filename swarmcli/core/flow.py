"""Flow fields on the simulation grid: the type the kernels read, FEM and analytic fields.

A FlowField holds the fluid velocity (m/s) at every node of a network's raster grid, zero
outside the vessels. The kernels interpolate it bilinearly. FEM fields (``navier-stokes``, the
default, and ``stokes``) are solved on a triangle mesh of the network (``fem``) and sampled
exactly (P2) at the grid nodes. Analytic fields: ``zero``, ``uniform`` (one speed along the
inlet vessel everywhere inside) and ``poiseuille`` (each vessel carries the parabolic profile of
a straight channel, joined at junctions by a stream function; see ``flow_analytic``).
"""

from __future__ import annotations

import hashlib
import json
import time
from dataclasses import dataclass, field

import numpy as np

from swarmcli.core import kernels_raster
from swarmcli.core.fem import (
    DEFAULT_MESH_SIZE_M,
    SOLVER_VERSION,
    Progress,
    reynolds_number,
    solve_flow,
)
from swarmcli.core.flow_analytic import poiseuille_velocity
from swarmcli.core.grid import Grid, Raster
from swarmcli.errors import FlowFieldError

FEM_MODELS = ("navier-stokes", "stokes")
ANALYTIC_MODELS = ("poiseuille", "uniform", "zero")
FLOW_MODELS = FEM_MODELS + ANALYTIC_MODELS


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


@dataclass(frozen=True)
class FlowSpec:
    """What defines a flow field: the key of the solve cache is made from it."""

    model: str
    inlet_speed_m_per_s: float
    mesh_size_m: float = DEFAULT_MESH_SIZE_M
    viscosity_Pa_s: float = 1e-3
    density_kg_m3: float = 998.0

    def __post_init__(self) -> None:
        if self.model not in FLOW_MODELS:
            raise FlowFieldError(
                f"flow model {self.model!r} is not known; allowed: {', '.join(FLOW_MODELS)}"
            )

    def key(self, raster: Raster) -> str:
        """A digest of everything the sampled field depends on (network text, grid, solver)."""
        doc = {
            "network_sha256": raster.network.content_hash,
            "grid": [float(f"{v:.12g}") for v in (raster.grid.x0, raster.grid.y0,
                                                   raster.grid.spacing)]
            + [raster.grid.nx, raster.grid.ny],
            "model": self.model,
            "inlet_speed_m_per_s": self.inlet_speed_m_per_s,
            "solver": SOLVER_VERSION if self.model in FEM_MODELS else "analytic-1",
        }
        if self.model in FEM_MODELS:
            doc.update(mesh_size_m=self.mesh_size_m, viscosity_Pa_s=self.viscosity_Pa_s,
                       density_kg_m3=self.density_kg_m3)
        # 12 digits: 0.1 mm given by a user (0.1 * 1e-3) and the default 1e-4 are one key
        doc = {k: float(f"{v:.12g}") if isinstance(v, float) else v for k, v in doc.items()}
        text = json.dumps(doc, sort_keys=True, allow_nan=False)
        return hashlib.sha256(text.encode()).hexdigest()[:32]


def build_flow(raster: Raster, spec: FlowSpec, progress: Progress | None = None) -> FlowField:
    """The field a spec describes: a FEM solve or an analytic field."""
    if spec.model in FEM_MODELS:
        return fem_flow(raster, spec, progress)
    flow = analytic_flow(raster, spec.model, spec.inlet_speed_m_per_s)
    flow.info.update(key=spec.key(raster), **flux_summary(flow, raster))
    return flow


def fem_flow(raster: Raster, spec: FlowSpec, progress: Progress | None = None) -> FlowField:
    """Solve the flow with finite elements and sample it at the nodes inside the vessels."""
    grid, network = raster.grid, raster.network
    say = progress or (lambda _: None)
    t0 = time.perf_counter()
    velocity = np.zeros((*grid.shape, 2))
    info: dict = {"key": spec.key(raster), "solver": SOLVER_VERSION,
                  "mesh_size_m": spec.mesh_size_m, "viscosity_Pa_s": spec.viscosity_Pa_s,
                  "density_kg_m3": spec.density_kg_m3}
    if spec.inlet_speed_m_per_s > 0:
        sol = solve_flow(network, spec.inlet_speed_m_per_s, spec.model, spec.mesh_size_m,
                         spec.viscosity_Pa_s, spec.density_kg_m3, say)
        say(f"sampling onto the grid: {grid.nx} x {grid.ny} nodes")
        tind = np.full(grid.shape, -1, dtype=np.int64)
        ref = np.zeros((*grid.shape, 2))
        kernels_raster.locate_nodes(sol.points, sol.triangles, grid.x0, grid.y0, grid.spacing,
                                    raster.inside, tind, ref)
        found = tind >= 0
        velocity[found] = sol.sample(tind[found], ref[found])
        info.update(triangles=len(sol.triangles), vertices=len(sol.points),
                    newton_steps=sol.newton_steps, unlocated_nodes=int((raster.inside
                                                                        & ~found).sum()),
                    fem_inlet_flux_m2_per_s=sol.inlet_flux_m2_per_s,
                    fem_outlet_flux_m2_per_s=dict(zip(network.outlets,
                                                      sol.cap_flux_m2_per_s[1:], strict=True)))
    extend_through_caps(velocity, raster)
    velocity.setflags(write=False)
    flow = FlowField(grid, velocity, spec.model, float(spec.inlet_speed_m_per_s), info)
    info.update(flux_summary(flow, raster),
                reynolds=reynolds_number(network, spec.inlet_speed_m_per_s,
                                         spec.viscosity_Pa_s, spec.density_kg_m3),
                solve_s=time.perf_counter() - t0)
    return flow


def imported_flow(raster: Raster, xy: np.ndarray, uv: np.ndarray, source: str,
                  info: dict | None = None) -> FlowField:
    """A field from point velocities (m, m/s; see ``flow_import``) on the raster's grid."""
    from swarmcli.core.flow_import import resample

    velocity, extra = resample(raster, xy, uv, source)
    extend_through_caps(velocity, raster)
    velocity.setflags(write=False)
    cap = raster.network.caps[0]
    pts = np.asarray(cap.a) + np.linspace(0, 1, 201)[:, None] * np.subtract(cap.b, cap.a)
    inlet = sample_bilinear(velocity, raster.grid, pts - 2 * raster.grid.spacing
                            * np.asarray(cap.outward))
    speed = float(np.hypot(inlet[:, 0], inlet[:, 1]).max())
    digest = hashlib.sha256(velocity.tobytes()).hexdigest()[:32]
    meta = {"key": f"imported-{digest}", "source": source, **extra, **(info or {})}
    flow = FlowField(raster.grid, velocity, "imported", speed, meta)
    meta.update(flux_summary(flow, raster))
    return flow


def flux_summary(flow: FlowField, raster: Raster) -> dict:
    """Fluxes of the grid field through the inlet and each outlet, shares, largest speed."""
    fluxes = cap_fluxes(flow, raster)
    inlet = -fluxes[0]
    outlets = dict(zip(raster.network.outlets, fluxes[1:], strict=True))
    share = {k: (100.0 * v / inlet if inlet > 0 else 0.0) for k, v in outlets.items()}
    return {"inlet_flux_m2_per_s": inlet, "outlet_flux_m2_per_s": outlets,
            "outlet_share_percent": share, "max_speed_m_per_s": flow.max_speed_m_per_s,
            "grid_points": int(raster.inside.sum())}


def cap_fluxes(flow: FlowField, raster: Raster, samples: int = 512) -> list[float]:
    """Outward flux (m^2/s, per unit depth) of the grid field through every cap, inlet first.

    The velocity is interpolated as the kernels do (bilinearly) on a line across the vessel two
    cells inside the cap, and integrated with the midpoint rule.
    """
    out = []
    h = raster.grid.spacing
    for cap in raster.network.caps:
        a, b, u = np.asarray(cap.a), np.asarray(cap.b), np.asarray(cap.outward)
        s = (np.arange(samples) + 0.5) / samples
        pts = a + s[:, None] * (b - a) - 2 * h * u
        vel = sample_bilinear(flow.velocity, raster.grid, pts)
        out.append(float((vel @ u).sum() * cap.width / samples))
    return out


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
