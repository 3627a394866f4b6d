"""Flow fields on the simulation grid: the type the kernels read, FEM and analytic fields.

A FlowField holds the fluid velocity (m/s) at every node of a network's raster grid, zero
outside the vessels. The kernels interpolate it bilinearly. FEM fields (``navier-stokes``, the
default, and ``stokes``) are solved on a triangle mesh of the network (``fem``) and sampled
exactly (P2) at the grid nodes; a Navier-Stokes solve starts from the nearest solution already
at hand (``build_flow``: continuation), which gives the same field to the solver's tolerance.
Analytic fields: ``zero``, ``uniform`` (one speed along the inlet vessel everywhere inside) and
``poiseuille`` (each vessel carries the parabolic profile of a straight channel, joined at
junctions by a stream function; see ``analytic``).

The kernels that sample a solution onto the grid (numba) and the analytic fields (scipy) load
when a field is built: reading a cached field and summing its fluxes needs neither.
"""

from __future__ import annotations

import hashlib
import json
import time
from collections import OrderedDict
from collections.abc import Sequence
from dataclasses import dataclass, field, replace
from functools import cached_property
from typing import TYPE_CHECKING

import numpy as np

from swarmcli.core.flow.fem import (
    DEFAULT_MESH_SIZE_M,
    SOLVER_VERSION,
    FemSolution,
    Guess,
    Progress,
    forget_setup,
    inlet_width_m,
    reynolds_number,
    solve_flow,
    solver_reynolds_number,
)
from swarmcli.core.grid.raster import Grid, Raster
from swarmcli.errors import FlowFieldError

if TYPE_CHECKING:
    from swarmcli.core.network.vessels import Network

FEM_MODELS = ("navier-stokes", "stokes")
ANALYTIC_MODELS = ("poiseuille", "uniform", "zero")
FLOW_MODELS = FEM_MODELS + ANALYTIC_MODELS
KEEP_SOLUTIONS = 8  # Navier-Stokes solutions kept in memory to start from (0.6 MB each, tree5)
SECANT_SPAN = 3.0  # a second solution at most this many times the distance to the nearest


@dataclass(frozen=True, eq=False)
class FlowField:
    """Fluid velocity at the nodes of a grid: velocity[iy, ix] = (u, v) in m/s."""

    grid: Grid
    velocity: np.ndarray  # (ny, nx, 2) float64, C-contiguous, read-only (every builder sets it)
    model: str
    inlet_speed_m_per_s: float
    info: dict = field(default_factory=dict)
    # the same flow solved at other inlet speeds (a pulsatile Navier-Stokes inflow: engine.Pulse)
    at_speeds: tuple[FlowField, ...] = ()

    def __post_init__(self) -> None:
        v = self.velocity
        if v.shape != (*self.grid.shape, 2) or v.dtype != np.float64:
            raise FlowFieldError(
                f"flow field has shape {v.shape} and type {v.dtype}; the grid needs "
                f"{(*self.grid.shape, 2)} float64"
            )
        if not np.isfinite(v).all():
            raise FlowFieldError("flow field holds NaN or infinite velocities")

    @cached_property
    def max_speed_m_per_s(self) -> float:
        """The largest speed of the field (m/s), computed once per field: the velocity is
        read-only, and the scan costs about 20 ms for tree5 (every trial's setup asks)."""
        return float(np.sqrt((self.velocity ** 2).sum(axis=-1)).max(initial=0.0))


def pulse_speeds(inlet_m_per_s: float, amplitude: float) -> tuple[float, float]:
    """The inlet speeds besides v_f at which a pulsatile Navier-Stokes inflow of amplitude A
    needs the field (engine.Pulse interpolates between them): v_f (1 - A), v_f (1 + A)."""
    return (inlet_m_per_s * (1.0 - amplitude), inlet_m_per_s * (1.0 + amplitude))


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
        return self.key_of(raster.network, raster.grid)

    def key_of(self, network: Network, grid: Grid) -> str:
        """``key`` from the network and its grid (``grid.grid_of``) alone, without a raster."""
        doc = {
            "network_sha256": network.content_hash,
            "grid": [float(f"{v:.12g}") for v in (grid.x0, grid.y0, grid.spacing)]
            + [grid.nx, grid.ny],
            "model": self.model,
            "inlet_speed_m_per_s": self.inlet_speed_m_per_s,
            "solver": SOLVER_VERSION if self.model in FEM_MODELS else "analytic-1",
        }
        if network.width_steps:
            # the region got ramps where vessels of different widths meet: a field solved
            # (and cached) before, on the region without them, is not this one
            doc["geometry"] = "ramps-1"
        if self.model in FEM_MODELS:
            doc.update(mesh_size_m=self.mesh_size_m, viscosity_Pa_s=self.viscosity_Pa_s,
                       density_kg_m3=self.density_kg_m3)
        # 12 digits: 0.1 mm given by a user (0.1 * 1e-3) and the default 1e-4 are one key
        doc = {k: float(f"{v:.12g}") if isinstance(v, float) else v for k, v in doc.items()}
        text = json.dumps(doc, sort_keys=True, allow_nan=False)
        return hashlib.sha256(text.encode()).hexdigest()[:32]


def build_flow(raster: Raster, spec: FlowSpec, progress: Progress | None = None, *,
               nearby: Sequence[FlowField] = (), continuation: bool = True) -> FlowField:
    """The field a spec describes: a FEM solve or an analytic field.

    A Navier-Stokes solve starts (``continuation``) from the solution at the nearest Reynolds
    number among those this process solved on the same mesh and ``nearby`` (solved fields of
    the same network and grid, e.g. from the cache), when that is nearer than Stokes (Re 0);
    Newton then converges to the same field as from Stokes, to its tolerance (fem.NEWTON_TOL),
    in fewer steps. The field and its key do not depend on where the solve started.
    """
    if spec.model in FEM_MODELS:
        return fem_flow(raster, spec, progress, nearby=nearby, continuation=continuation)
    flow = analytic_flow(raster, spec.model, spec.inlet_speed_m_per_s)
    flow.info.update(key=spec.key(raster), **flux_summary(flow, raster))
    return flow


def fem_flow(raster: Raster, spec: FlowSpec, progress: Progress | None = None, *,
             nearby: Sequence[FlowField] = (), continuation: bool = True) -> FlowField:
    """Solve the flow with finite elements and sample it at the nodes inside the vessels."""
    from swarmcli.core.kernels import raster as kernels_raster

    grid, network = raster.grid, raster.network
    say = progress or (lambda _: None)
    t0 = time.perf_counter()
    velocity = np.zeros((*grid.shape, 2))
    info: dict = {"key": spec.key(raster), "solver": SOLVER_VERSION,
                  "mesh_size_m": spec.mesh_size_m, "viscosity_Pa_s": spec.viscosity_Pa_s,
                  "density_kg_m3": spec.density_kg_m3}
    if spec.inlet_speed_m_per_s > 0:
        guess = (_guess(raster, spec, nearby)
                 if continuation and spec.model == "navier-stokes" else None)
        sol = solve_flow(network, spec.inlet_speed_m_per_s, spec.model, spec.mesh_size_m,
                         spec.viscosity_Pa_s, spec.density_kg_m3, say, guess=guess)
        if spec.model == "navier-stokes":
            _remember(raster, spec, sol)
        say(f"sampling onto the grid: {grid.nx} x {grid.ny} nodes")
        tind = np.full(grid.shape, -1, dtype=np.int64)
        ref = np.zeros((*grid.shape, 2))
        kernels_raster.locate_nodes(sol.points, sol.triangles, grid.x0, grid.y0, grid.spacing,
                                    raster.inside, tind, ref)
        found = tind >= 0
        velocity[found] = sol.sample(tind[found], ref[found])
        info.update(triangles=len(sol.triangles), vertices=len(sol.points),
                    newton_steps=sol.newton_steps, newton_start=sol.started_from,
                    unlocated_nodes=int((raster.inside & ~found).sum()),
                    fem_inlet_flux_m2_per_s=sol.inlet_flux_m2_per_s,
                    fem_outlet_flux_m2_per_s=dict(zip(network.outlets,
                                                      sol.cap_flux_m2_per_s[1:], strict=True)))
    extend_through_caps(velocity, raster)
    velocity.setflags(write=False)
    flow = FlowField(grid, velocity, spec.model, float(spec.inlet_speed_m_per_s), info)
    info.update(flux_summary(flow, raster),
                reynolds=reynolds_number(spec.inlet_speed_m_per_s, spec.viscosity_Pa_s,
                                         spec.density_kg_m3, inlet_width_m(network)),
                solve_s=time.perf_counter() - t0)
    return flow


# -- continuation: Navier-Stokes solutions this process has solved, per network and mesh -------

# (network, mesh size) -> [(Re without dimensions, inlet speed, dofs, mesh digest)], oldest first
_solutions: OrderedDict[tuple, list[tuple[float, float, np.ndarray, str]]] = OrderedDict()


def _mesh_key(raster: Raster, spec: FlowSpec) -> tuple:
    return raster.network.content_hash, float(f"{spec.mesh_size_m:.12g}")


def _remember(raster: Raster, spec: FlowSpec, sol: FemSolution) -> None:
    if sol.dofs is None:
        return
    key = _mesh_key(raster, spec)
    kept = _solutions.setdefault(key, [])
    kept[:] = [k for k in kept if k[0] != sol.re_mm][-(KEEP_SOLUTIONS - 1):]
    kept.append((sol.re_mm, spec.inlet_speed_m_per_s, sol.dofs, sol.mesh_digest))
    _solutions.move_to_end(key)
    while sum(len(v) for v in _solutions.values()) > KEEP_SOLUTIONS:
        oldest = next(iter(_solutions))
        _solutions[oldest].pop(0)
        if not _solutions[oldest]:
            del _solutions[oldest]


def forget_solutions() -> None:
    """Drop the solutions kept to start from (the next solve starts from Stokes), and the
    last mesh's matrices (``fem.forget_setup``)."""
    _solutions.clear()
    forget_setup()


def _guess(raster: Raster, spec: FlowSpec, nearby: Sequence[FlowField]) -> Guess | None:
    """Where to start: the nearest solution, if it is nearer than Stokes (Re 0), one this
    process solved on the same mesh (exact dofs) or a ``nearby`` field (sampled); with the
    next nearest as ``previous`` when the two are close enough for a secant (SECANT_SPAN)."""
    target = solver_reynolds_number(spec.inlet_speed_m_per_s, spec.viscosity_Pa_s,
                                    spec.density_kg_m3)
    found: list[tuple[float, int, Guess]] = []
    for re, speed, dofs, digest in _solutions.get(_mesh_key(raster, spec), []):
        found.append((abs(re - target), 0, Guess(f"{speed:g} m/s (in memory)", re, dofs=dofs,
                                                 mesh_digest=digest)))
    for other in nearby:
        i = other.info
        same = (other.model == "navier-stokes" and other.grid == raster.grid
                and i.get("solver") == SOLVER_VERSION and other.inlet_speed_m_per_s > 0
                and float(f"{i.get('mesh_size_m', -1):.12g}") == _mesh_key(raster, spec)[1])
        if same:
            re = solver_reynolds_number(other.inlet_speed_m_per_s, float(i["viscosity_Pa_s"]),
                                        float(i["density_kg_m3"]))
            found.append((abs(re - target), 1, Guess(
                f"{other.inlet_speed_m_per_s:g} m/s (from the cache)", re,
                velocity=_sampler(other))))
    found.sort(key=lambda c: c[:2])
    if not found or found[0][0] >= target:
        return None
    best = found[0][2]
    for _, _, g in found[1:]:
        if g.re_mm != best.re_mm and abs(g.re_mm - best.re_mm) <= SECANT_SPAN * found[0][0]:
            return replace(best, previous=g)
    return best


def _sampler(flow: FlowField):
    """The velocity of a field in units of its inlet speed at (K, 2) points, bilinearly."""
    def velocity(points: np.ndarray) -> np.ndarray:
        return sample_bilinear(flow.velocity, flow.grid, points) / flow.inlet_speed_m_per_s
    return velocity


def imported_flow(raster: Raster, xy: np.ndarray, uv: np.ndarray, source: str,
                  info: dict | None = None) -> FlowField:
    """A field from point velocities (m, m/s; see ``flow_import``) on the raster's grid."""
    from swarmcli.core.flow.imported import resample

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
    """Fluxes of the grid field through the inlet and each outlet, shares, largest speed, and
    the number of grid nodes inside the vessels."""
    return flux_summary_of(flow, raster.network, raster.grid, int(raster.inside.sum()))


def flux_summary_of(flow: FlowField, network: Network, grid: Grid, grid_points: int) -> dict:
    """``flux_summary`` without a raster: of the network's caps on its grid, with the count of
    nodes inside the vessels given (a field file's ``info`` holds it)."""
    fluxes = cap_fluxes_of(flow, network, grid)
    inlet = -fluxes[0]
    outlets = dict(zip(network.outlets, fluxes[1:], strict=True))
    share = {k: (100.0 * v / inlet if inlet > 0 else 0.0) for k, v in outlets.items()}
    return {"inlet_flux_m2_per_s": inlet, "outlet_flux_m2_per_s": outlets,
            "outlet_share_percent": share, "max_speed_m_per_s": flow.max_speed_m_per_s,
            "grid_points": grid_points}


def cap_fluxes(flow: FlowField, raster: Raster, samples: int = 512) -> list[float]:
    """Outward flux (m^2/s, per unit depth) of the grid field through every cap, inlet first.

    The velocity is interpolated as the kernels do (bilinearly) on a line across the vessel two
    cells inside the cap, and integrated with the midpoint rule.
    """
    return cap_fluxes_of(flow, raster.network, raster.grid, samples)


def cap_fluxes_of(flow: FlowField, network: Network, grid: Grid,
                  samples: int = 512) -> list[float]:
    """``cap_fluxes`` of the network's caps on its grid, without a raster."""
    out = []
    h = grid.spacing
    for cap in network.caps:
        a, b, u = np.asarray(cap.a), np.asarray(cap.b), np.asarray(cap.outward)
        s = (np.arange(samples) + 0.5) / samples
        pts = a + s[:, None] * (b - a) - 2 * h * u
        vel = sample_bilinear(flow.velocity, grid, pts)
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
        from swarmcli.core.flow.analytic import poiseuille_velocity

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
