"""One trial of chains in a 3-D network of tubes: state, time, major steps, outcomes.

The 3-D counterpart of ``simulation.Simulation`` for a ``network.tubes.TubeNetwork``, headless
and callable from Python (the steering loop, view and logs of 3-D come later)::

    net = load_any("tree5-3d")
    done = run_tube_trial(Params(particles=500, duration_s=10), net, (0.3, 0.2, 0.1))
    done.outcome.outlets, done.exit_outlet[:5]

The flow is the network's Poiseuille field (``flow.tube_field``), the lumen the union of the
vessels' capsules (``grid.tubes``), and each major step is one call of
``kernels.tube_loop.advance_tubes``. The chains' velocity is the flow plus a drift that sums
three forces over the mobility model's drag (quasi-static, as in 2-D, design.md 3): the
magnetic force of the (GX, GY, GZ) gradient (eq. 2, the same magnetisation law and magnetic
volume as 2-D), and gravity less buoyancy along -z, ``(rho_p - rho_f) g V``, V the model's
volume (the one the 2-D floor friction weighs): a chain sinks at its Stokes speed
``(rho_p - rho_f) g V / drag`` and the paper's "floor" is the lumen's lower wall, where the
wall's Coulomb friction (``friction``) holds it against its weight. So 2-D's
``floor-friction`` has no 3-D meaning and is refused. A rod's drag is anisotropic: along its
axis (--field-angle's direction in the x-y plane, or the gradient's) and across it; without
an axis (no gradient) its mobility is the orientation average (1/along + 2/across) / 3.
Brownian motion (--brownian) adds Gaussian kicks of variance 2 D dt on each of the three
axes (a rod: D along its axis, D_across on the two across it); a pulsatile inflow scales the
field's speeds (``simulation.Pulse``: the field is linear in the inlet speed). The cuda
backend (``backend="cuda"``) runs the same steps on a GPU (``kernels.tube_cuda``).

``field`` may instead be a CFD table's field on a regular grid (``flow.cfd_grid3d``): the
chains then move by its trilinear interpolation (``tube_grid.advance_tubes_grid``), with the
same walls, discs, drift and kicks; a pulse scales it by the step's mean inlet speed over the
table's. That path runs on the CPU only.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from swarmcli.core.engine.backend import check_backend
from swarmcli.core.engine.simulation import BROWNIAN_STREAM, Outcome, Pulse
from swarmcli.core.engine.swarm import SORT_MIN_PARTICLES
from swarmcli.core.flow.cfd_grid3d import TableField3D
from swarmcli.core.flow.tube_field import TubeField, tube_field
from swarmcli.core.grid.tubes import in_network, tube_tables
from swarmcli.core.kernels import tube_grid, tube_loop
from swarmcli.core.kernels.region import (
    ACTIVE,
    FIRST_OUTLET,
    INLET,
    in_parts,
    readonly,
    threads_for,
)
from swarmcli.core.kernels.tube_tables import Capsules, Discs, TubeCells, TubeTables
from swarmcli.core.model.params import GRAVITY_M_S2, Params
from swarmcli.core.network.geometry import MAX_STEP_FRACTION
from swarmcli.core.network.tubes import TubeNetwork
from swarmcli.errors import ParameterError

START_SIZE_M = 0.8e-3  # the clump: a cube this wide (design.md 4's square, in 3-D)
# A trial sorts its slots by cell every SORT_EVERY major steps (2-D: every 4). The 3-D
# kernel's lanes hardly care where their chains are (10^6 chains of tree5-3d, one thread:
# 11.2-11.9 ns a chain-step sorted, 11.4-12.8 in random order), and a sort of 10^6 costs
# 60 ms, a quarter of a major step's kernel on two threads: so seldom.
SORT_EVERY = 16
START_ALONG_M = 1.5e-3  # centred this far along the inlet vessel from the inlet


def submerged_weight_N(params: Params) -> float:
    """Gravity less buoyancy on a chain, (rho_p - rho_f) g V (N; negative: it floats)."""
    return ((params.particle_density_kg_m3 - params.fluid_density_kg_m3) * GRAVITY_M_S2
            * params.derived.volume_m3)


def drift_3d(params: Params, gradient_T_per_m: tuple[float, float, float] | np.ndarray
             ) -> np.ndarray:
    """The drift (m/s, (3,)) of a chain under a gradient (T/m), with gravity and buoyancy."""
    d = params.derived
    g = np.asarray(gradient_T_per_m, dtype=np.float64)
    force = d.force_per_gradient_N_per_T_per_m * g
    force[2] -= submerged_weight_N(params)
    along, across = d.drag_coefficient_N_s_per_m, d.drag_across_N_s_per_m
    if along == across:
        return force / along
    axis = rod_axis(params, g)
    if axis is None:
        return force * (1.0 / along + 2.0 / across) / 3.0
    part = (force @ axis) * axis
    return part / along + (force - part) / across


def rod_axis(params: Params, g: np.ndarray) -> np.ndarray | None:
    """A rod's axis: B's fixed direction in the x-y plane, or the gradient's; None: neither."""
    axis = params.derived.axis
    if axis is not None:
        return np.array([axis[0], axis[1], 0.0])
    size = float(np.linalg.norm(g))
    return None if size == 0.0 else g / size


def brownian_kicks_3d(params: Params, major_step: int, n: int,
                      gradient: np.ndarray) -> np.ndarray:
    """Random velocities (m/s, (minor_steps, n, 3)) of Brownian motion in 3-D: variance
    2 D dt per axis over a minor step (simulation.brownian_kicks, in three axes), from the
    trial's seed and the major step's number."""
    d, dt = params.derived, params.dt_s
    rng = np.random.default_rng([int(params.seed), BROWNIAN_STREAM, int(major_step), 3])
    z = rng.standard_normal((params.minor_steps, n, 3))
    along = math.sqrt(2.0 * d.diffusivity_m2_per_s / dt)
    across = math.sqrt(2.0 * d.diffusivity_across_m2_per_s / dt)
    if along == across:
        return z * along
    axis = rod_axis(params, gradient)
    if axis is None:
        return z * math.sqrt((along * along + 2.0 * across * across) / 3.0)
    # an orthonormal frame (axis, e1, e2)
    helper = np.array([0.0, 0.0, 1.0]) if abs(axis[2]) < 0.9 else np.array([1.0, 0.0, 0.0])
    e1 = np.cross(axis, helper)
    e1 /= np.linalg.norm(e1)
    e2 = np.cross(axis, e1)
    return (z[..., 0:1] * along * axis + z[..., 1:2] * across * e1
            + z[..., 2:3] * across * e2)


class TubeTrial:
    """One trial of N chains in a 3-D network under a gradient the caller gives each major
    step (T/m, (GX, GY, GZ))."""

    def __init__(self, params: Params, network: TubeNetwork, start: str = "clump",
                 goal: str | None = None, positions: np.ndarray | None = None,
                 field: TubeField | TableField3D | None = None, backend: str = "cpu"):
        if params.floor_friction > 0.0:
            raise ParameterError(f"floor-friction = {params.floor_friction:g} in a 3-D network; "
                                 "allowed: 0 (chains rest on the lumen's lower wall, held by "
                                 "--friction against their weight)")
        self.params, self.network, self.start = params, network, start
        self._grid = field.grid if isinstance(field, TableField3D) else None
        if self._grid is not None and backend != "cpu":
            raise ParameterError(f"backend {backend} with a CFD table's flow field; allowed: "
                                 "cpu (the grid path has no CUDA kernel)")
        self.backend = check_backend(backend)
        self.goal = goal or network.goal
        if self.goal not in network.outlets:
            raise ParameterError(f"goal {self.goal!r} is not an outlet; allowed: "
                                 f"{', '.join(network.outlets)}")
        self.field = field or tube_field(network, params.flow_m_per_s, params.viscosity_Pa_s,
                                         params.fluid_density_kg_m3)
        allowed = MAX_STEP_FRACTION * 2.0 * min(t.radius_m for t in network.tubes)
        step = longest_step_m(params, self.field)
        if step > allowed:
            raise ParameterError(
                f"dt = {params.dt_s * 1e3:g} ms moves a chain up to {step * 1e3:.3g} mm per "
                f"minor step at this flow and gradient limit; allowed: at most "
                f"{allowed * 1e3:g} mm (a quarter of the narrowest lumen's diameter): lower "
                "dt, flow or gradient-limit")
        # The cells list what a step of up to twice the longest drift-and-flow step can
        # reach: tight lists, wide fast zones; a longer step (a Brownian kick) takes the
        # general path over every capsule.
        t = tube_tables(network, min(allowed, max(2.0 * step, 1e-9)))
        self.tables = TubeTables(Capsules(readonly(t.capsules.rows), readonly(t.capsules.vessel)),
                                 _canonical_cells(t.cells),
                                 Discs(*(readonly(a) for a in t.discs)))
        self._pos = np.require(self._start(positions), np.float64, ["C", "W"])
        n = len(self._pos)
        self._status = np.zeros(n, dtype=np.int16)
        self._exit_time = np.full(n, np.nan)
        self._home = np.full(n, -1, dtype=np.int32)  # the kernel's hint (advance_tubes)
        a, f, v = params.pulse_amplitude, params.pulse_frequency_Hz, params.flow_m_per_s
        if isinstance(self.field, TableField3D):  # the pulse scales the grid by a factor
            v = self.field.inlet_speed_m_per_s
            self._speed = readonly(np.full(1, v))  # Pulse.velocity: [the step's speed]
        else:
            self._speed = readonly(self.field.speed_m_per_s)
        self._pulse = (Pulse(f, a, v, (v,), (self._speed,)) if a > 0.0 and v > 0.0 else None)
        self.time_s = 0.0
        self.major_steps = 0
        self._last_step = max(1, math.ceil(params.duration_s / params.major_period_s - 1e-9))
        self.clipped_steps = 0
        self._no_kicks = np.zeros((0, 0, 3))
        self._perm: np.ndarray | None = None  # slot s holds chain _perm[s] (None: chain s)
        self._gpu = _OnDevice(self) if backend == "cuda" else None

    def _start(self, positions: np.ndarray | None) -> np.ndarray:
        p, caps, ends = self.params, self.tables.capsules, self.tables.discs
        if positions is not None:
            chains = np.array(positions, dtype=np.float64).reshape(-1, 3)
            if len(chains) != p.particles or not in_network(chains, caps, ends).all():
                raise ParameterError(f"{len(chains)} given start positions; allowed: exactly "
                                     f"particles = {p.particles} positions, all in the lumen")
            return chains
        if self.start != "clump":
            raise ParameterError(f"start {self.start!r} in a 3-D network; allowed: clump")
        inlet = next(t for t in self.network.tubes if self.network.inlet in (t.start, t.end))
        line = inlet.line if inlet.start == self.network.inlet else inlet.line[::-1]
        u = (line[1] - line[0]) / np.linalg.norm(line[1] - line[0])
        centre = line[0] + min(START_ALONG_M, 0.3 * inlet.length_m) * u
        rng = np.random.default_rng(p.seed)
        out = np.zeros((0, 3))
        for _ in range(1000):
            if len(out) >= p.particles:
                break
            batch = max(64, 2 * (p.particles - len(out)))
            pts = centre + rng.uniform(-START_SIZE_M / 2, START_SIZE_M / 2, (batch, 3))
            out = np.concatenate([out, pts[in_network(pts, caps, ends)]])
        if len(out) < p.particles:
            raise ParameterError("the start cube holds too little of the inlet vessel")
        return out[:p.particles]

    def major_step(self, gradient_T_per_m: tuple[float, float, float]) -> None:
        """One major step (minor_steps x dt) under a uniform gradient (T/m, 3-D), clipped to
        the limit as in 2-D."""
        p = self.params
        g = np.array([float(c) for c in gradient_T_per_m], dtype=np.float64)
        if g.shape != (3,) or not np.isfinite(g).all():
            raise ParameterError(f"gradient {tuple(gradient_T_per_m)} T/m; allowed: three "
                                 "finite components (GX, GY, GZ)")
        size = float(np.linalg.norm(g))
        limit = p.gradient_limit_T_per_m
        if size > limit * (1 + 1e-12):
            g *= limit / size
            self.clipped_steps += 1
        drift = readonly(drift_3d(p, g).reshape(1, 3))
        if (self._gpu is None and len(self._pos) >= SORT_MIN_PARTICLES
                and self.major_steps % SORT_EVERY == 0):
            self._sort()
        kicks = (brownian_kicks_3d(p, self.major_steps, len(self._pos), g)
                 if p.brownian == "on" else self._no_kicks)
        if self._perm is not None and p.brownian == "on":
            kicks = kicks[:, self._perm]  # each chain its own kicks, wherever its slot
        speed = self._speed
        if self._pulse is not None:
            speed = readonly(self._pulse.velocity(self.time_s, p.major_period_s))
        tb = self.tables
        if self._grid is not None:
            scale = 1.0 if self._pulse is None else float(speed[0]) / self._pulse.base_m_per_s
            on_grid = (self._pos, self._status, self._exit_time, drift, len(self._pos),
                       float(self.time_s), float(p.dt_s), int(p.minor_steps),
                       float(p.friction), tb.cells, tb.capsules.rows, tb.discs, self._grid,
                       scale, readonly(kicks))
            in_parts(tube_grid.advance_tubes_grid, on_grid, threads_for(len(self._pos)))
        elif self._gpu is not None:
            self._gpu.advance(drift, kicks, speed)
        else:
            args = (self._pos, self._status, self._exit_time, self._home, drift,
                    len(self._pos), float(self.time_s), float(p.dt_s), int(p.minor_steps),
                    float(p.friction), tb.cells, tb.capsules.rows, tb.discs, speed,
                    readonly(kicks))
            in_parts(tube_loop.advance_tubes, args, threads_for(len(self._pos)))
        self.major_steps += 1
        self.time_s = self.major_steps * p.major_period_s

    @property
    def finished(self) -> bool:
        return self.active == 0 or self.major_steps >= self._last_step

    @property
    def active(self) -> int:
        return int((self._status == ACTIVE).sum())

    def run(self, gradient_at: Callable[[float], tuple[float, float, float]],
            on_step: Callable[[TubeTrial], None] | None = None) -> Outcome:
        """Major steps until the trial ends; gradient_at(t) gives the gradient (T/m)."""
        while not self.finished:
            self.major_step(gradient_at(self.time_s))
            if on_step is not None:
                on_step(self)
        return self.outcome()

    def _sort(self) -> None:
        """Reorder the slots by cell (exited chains last), so that neighbouring slots read
        the same table rows (as the 2-D swarm does, engine.swarm.HostSwarm.sort)."""
        c = self.tables.cells
        f = self._pos - [c.x0, c.y0, c.z0]
        f *= c.inv_h
        idx = np.floor(f, out=f).astype(np.int64)
        key = (idx[:, 2] * c.ny + idx[:, 1]) * c.nx + idx[:, 0]
        key[self._status != ACTIVE] = c.nx * c.ny * c.nz
        order = np.argsort(key, kind="stable")  # gathered by np.take: faster than a[order]
        self._pos = np.take(self._pos, order, axis=0)
        self._status = np.take(self._status, order)
        self._exit_time = np.take(self._exit_time, order)
        self._home = np.take(self._home, order)
        self._perm = order if self._perm is None else self._perm[order]

    def _chain_order(self, a: np.ndarray) -> np.ndarray:
        if self._perm is None:
            return a
        out = np.empty_like(a)
        out[self._perm] = a
        out.flags.writeable = False
        return out

    @property
    def positions(self) -> np.ndarray:
        """(N, 3) m: the chains' positions (exited ones where they crossed their disc); a
        read-only copy once the trial sorts its slots (SORT_MIN_PARTICLES chains or more)."""
        return self._chain_order(self._pos)

    @property
    def status(self) -> np.ndarray:
        """(N,) int16 status codes (kernels ACTIVE, INLET, FIRST_OUTLET + j), as in 2-D."""
        return self._chain_order(self._status)

    @property
    def exit_time(self) -> np.ndarray:
        return self._chain_order(self._exit_time)

    @property
    def exit_outlet(self) -> list[str | None]:
        """Per chain: the outlet it left through, "inlet", or None (still in the network)."""
        names: list[str | None] = [None, "inlet", *self.network.outlets]
        return [names[int(s)] for s in self.status]

    def outcome(self) -> Outcome:
        outs = self.network.outlets
        counts = np.bincount(self._status, minlength=FIRST_OUTLET + len(outs))
        times: dict[str, dict[str, float] | None] = {}
        for j, name in enumerate(outs):
            t = self._exit_time[self._status == FIRST_OUTLET + j]  # any order will do
            times[name] = (None if t.size == 0 else {"first": float(t.min()),
                                                     "mean": float(t.mean()),
                                                     "last": float(t.max())})
        return Outcome(self.network.name, self.start, self.goal, self.params.seed,
                       self.params.particles, self.time_s,
                       {o: int(counts[FIRST_OUTLET + j]) for j, o in enumerate(outs)},
                       int(counts[INLET]), int(counts[ACTIVE]), times)


class _OnDevice:
    """A trial's chains and tables on the GPU (the cuda backend): kernels.tube_cuda steps
    them, and each major step's positions, statuses and exit times come back to the host
    arrays, so that the trial reads them as on the cpu backend."""

    def __init__(self, trial: TubeTrial):
        from numba import cuda

        from swarmcli.core.kernels import tube_cuda

        self.trial, self.kernel, self.cuda = trial, tube_cuda, cuda
        n = len(trial._pos)
        self.pos = cuda.to_device(trial._pos)
        self.xyz = self.pos.reshape(3 * n)
        self.status = cuda.to_device(trial._status)
        self.exit_time = cuda.to_device(trial._exit_time)
        self.home = cuda.to_device(trial._home)
        c, d = trial.tables.cells, trial.tables.discs
        dev = cuda.to_device
        self.tables = (c.x0, c.y0, c.z0, c.inv_h, c.nx, c.ny, c.nz, c.margin,
                       *(dev(np.ascontiguousarray(a)) for a in (c.ptr, c.ids, c.cap, c.fast,
                                                                c.lone)),
                       dev(np.ascontiguousarray(trial.tables.capsules.rows)),
                       *(dev(np.ascontiguousarray(a)) for a in d))

    def advance(self, drift: np.ndarray, kicks: np.ndarray, speed: np.ndarray) -> None:
        t, p, dev = self.trial, self.trial.params, self.cuda.to_device
        self.kernel.launch(len(t._pos), self.pos, self.xyz, self.status, self.exit_time,
                           self.home, dev(np.array(drift)), dev(np.array(kicks)),
                           len(t._pos), float(t.time_s), float(p.dt_s), int(p.minor_steps),
                           float(p.friction), *self.tables, dev(np.array(speed)))
        self.pos.copy_to_host(t._pos)
        self.status.copy_to_host(t._status)
        self.exit_time.copy_to_host(t._exit_time)


@dataclass(frozen=True)
class TubeResult:
    """A headless 3-D trial: its outcome and every chain's end state."""

    outcome: Outcome
    positions: np.ndarray  # (N, 3) m
    status: np.ndarray  # (N,) int16
    exit_time: np.ndarray  # (N,) s, NaN: still in the network
    exit_outlet: list[str | None]


def run_tube_trial(params: Params, network: TubeNetwork,
                   gradient_T_per_m: tuple[float, float, float], start: str = "clump",
                   positions: np.ndarray | None = None, backend: str = "cpu") -> TubeResult:
    """N = params.particles chains for params.duration_s under a constant gradient (T/m),
    on the cpu or the cuda backend (the same steps)."""
    trial = TubeTrial(params, network, start, positions=positions, backend=backend)
    outcome = trial.run(lambda t: gradient_T_per_m)
    return TubeResult(outcome, trial.positions.copy(), trial.status.copy(),
                      trial.exit_time.copy(), trial.exit_outlet)


def _canonical_cells(c: TubeCells) -> TubeCells:
    return TubeCells(float(c.x0), float(c.y0), float(c.z0), float(c.inv_h), int(c.nx),
                     int(c.ny), int(c.nz), float(c.margin), readonly(c.ptr), readonly(c.ids),
                     readonly(c.cap), readonly(c.fast), readonly(c.lone))


def longest_step_m(params: Params, field: TubeField | TableField3D) -> float:
    """The longest minor step without Brownian kicks (m): the flow at the pulse's peak plus
    the drift at the gradient limit in any direction, sinking included."""
    d = params.derived
    force = d.force_per_gradient_N_per_T_per_m * params.gradient_limit_T_per_m
    drift = (force + abs(submerged_weight_N(params))) / min(d.drag_coefficient_N_s_per_m,
                                                          d.drag_across_N_s_per_m)
    return (field.max_speed_m_per_s * (1.0 + params.pulse_amplitude) + drift) * params.dt_s
