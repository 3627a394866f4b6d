"""The simulation engine: particle state, simulated time, one major step, trial outcomes.

``Simulation`` owns positions, statuses and exit times of every particle chain and the simulated
time. ``major_step(gradient)`` runs one compiled call of ``minor_steps`` minor steps. The engine
never reads a clock: whoever drives it (headless loop, live loop, sweep) owns wall time.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numba
import numpy as np

from swarmcli.core import kernels, kernels_raster
from swarmcli.core.backend import check_backend
from swarmcli.core.flow import FlowField
from swarmcli.core.geometry import MAX_STEP_FRACTION, thin_walls
from swarmcli.core.grid import Raster
from swarmcli.core.network import StartRegion
from swarmcli.core.params import Params
from swarmcli.errors import FlowFieldError, ParameterError

# Below this many chains a major step runs on one thread: the work is too small to share, and
# waking a second thread costs more than it saves, badly so when another process holds a core
# or after the live loop has slept (500 chains: 0.5 ms on one thread, 6.8 ms on two, measured
# on the 2-core machine with a 45 ms sleep between steps and a busy core).
PARALLEL_MIN_PARTICLES = 16_384
# From this many chains on, the cpu state is kept sorted by grid cell, re-sorted every
# SORT_EVERY major steps (chains move a few cells per major step; neighbours in memory then
# read the same flow table rows). Smaller swarms fit in the caches in any order.
SORT_MIN_PARTICLES = 16_384
SORT_EVERY = 4


@dataclass(frozen=True)
class Outcome:
    """What happened to the particles of one trial."""

    network: str
    start: str
    goal: str
    seed: int
    particles: int
    duration_s: float  # simulated
    outlets: dict[str, int]
    inlet: int
    in_network: int
    exit_time_s: dict[str, dict[str, float] | None]  # outlet -> first, mean, last (s)

    @property
    def success_percent(self) -> float:
        return 100.0 * self.outlets[self.goal] / self.particles

    def to_dict(self) -> dict:
        return {
            "network": self.network,
            "start": self.start,
            "goal": self.goal,
            "seed": self.seed,
            "particles": self.particles,
            "duration_s": self.duration_s,
            "success_percent": self.success_percent,
            "outlets": dict(self.outlets),
            "inlet": self.inlet,
            "in_network": self.in_network,
            "exit_time_s": dict(self.exit_time_s),
        }


class Simulation:
    """One trial of N particle chains in a network with a flow field."""

    def __init__(self, params: Params, raster: Raster, flow: FlowField, start: str = "clump",
                 goal: str | None = None, positions: np.ndarray | None = None,
                 backend: str = "cpu", _swarm: tuple | None = None):
        if flow.grid != raster.grid:
            raise FlowFieldError("the flow field was built on another grid than the network's")
        self.params = params
        self.raster = raster
        self.flow = flow
        self.network = raster.network
        self.goal = self.network.check_goal(goal or self.network.goal)
        self.start = start
        _check_step_length(params, flow, self.network)
        self._derived = params.derived
        cap_ends, cap_out = self.network.cap_arrays()
        n_caps = len(self.network.caps)
        cap_status = np.arange(kernels.INLET, kernels.INLET + n_caps, dtype=np.int16)
        self._grid = raster.grid.scalars()
        self._walls = raster.wall_fields
        self._flow = flow.velocity.reshape(-1)  # C-contiguous: a view
        self._region = raster.region
        self._caps = (raster.cell_cap, cap_ends, cap_out, cap_status)
        if positions is None:
            rng = np.random.default_rng(params.seed)
            positions = sample_start(raster, self.network.start_plan(start), params.particles, rng)
        else:
            positions = np.array(positions, dtype=np.float64).reshape(-1, 2)
            if len(positions) != params.particles or not raster.contains(positions).all():
                raise ParameterError(
                    f"{len(positions)} given start positions; allowed: exactly particles = "
                    f"{params.particles} positions, all inside the vessels"
                )
        self.backend = check_backend(backend)
        # cuda: the state lives on the GPU in a DeviceSwarm, of which this trial is one of
        # a batch (_swarm = (swarm, trial), see batch) or the only one
        self._swarm = _swarm
        if self.backend == "cuda" and _swarm is None:
            from swarmcli.core.backend import DeviceSwarm, device_tables

            tables = device_tables(raster, flow, cap_ends, cap_out, cap_status)
            self._swarm = (DeviceSwarm(tables, positions), 0)
        if self._swarm is None:
            # cpu state, in the kernel's order: slot s holds particle _perm[s] (None: s)
            self._pos = np.ascontiguousarray(positions)
            self._stat = np.zeros(params.particles, dtype=np.int16)
            self._exit = np.full(params.particles, np.nan)
            self._perm: np.ndarray | None = None
            self._view: tuple | None = None  # (major_steps, positions, status, exit_time)
            self._free = _free_cells(raster)
        self.time_s = 0.0
        self.major_steps = 0
        # The trial runs whole major steps, at least one, until the time limit is reached.
        self._last_step = max(1, math.ceil(params.duration_s / params.major_period_s - 1e-9))
        self.clipped_steps = 0  # major steps whose commanded gradient exceeded the limit
        self._counts = np.zeros(1 + n_caps, dtype=np.int64)
        self._counts[kernels.ACTIVE] = params.particles

    @classmethod
    def batch(cls, params: Params, raster: Raster, flow: FlowField, seeds: list[int],
              start: str = "clump", goal: str | None = None) -> list[Simulation]:
        """Trials of these seeds (otherwise alike) held in one DeviceSwarm on the GPU, to be
        stepped together by ``step_batch``: one kernel launch per major step for all."""
        from dataclasses import replace

        from swarmcli.core.backend import DeviceSwarm, device_tables

        check_backend("cuda")
        starts = [Simulation(replace(params, seed=int(s)), raster, flow, start, goal)
                  for s in seeds]
        first = starts[0]
        tables = device_tables(raster, flow, *first._caps[1:])
        swarm = DeviceSwarm(tables, np.concatenate([s.positions for s in starts]), len(seeds))
        return [cls(s.params, raster, flow, start, goal, s.positions, "cuda", (swarm, t))
                for t, s in enumerate(starts)]

    @staticmethod
    def step_batch(sims: list[Simulation], gradients: list[tuple[float, float]]) -> None:
        """One major step of every unfinished trial of a batch, each under its gradient
        (T/m); finished trials stay as they are. Same results as ``major_step`` on each."""
        swarm = sims[0]._swarm[0]
        running = [s for s in sims if not s.finished]
        if not running:
            return
        whole = len(sims) == swarm.trials and all(s._swarm is not None and s._swarm[0] is swarm
                                                  for s in sims)
        if not whole or len({s.major_steps for s in running}) != 1:
            raise ParameterError("step_batch takes all the trials of one batch, in step")
        drift = np.zeros((swarm.trials, 2))
        for s, g in zip(sims, gradients, strict=True):
            if not s.finished:
                drift[s._swarm[1]] = s._drift(g)
        p = running[0].params
        swarm.advance(drift, running[0].time_s, p.dt_s, p.minor_steps, p.friction)
        for s in running:
            s._stepped()

    # -- stepping ---------------------------------------------------------------------------

    def major_step(self, gradient_T_per_m: tuple[float, float]) -> None:
        """Run one major step (minor_steps x dt) under a uniform gradient (T/m, 2-D).

        A gradient larger than the limit is scaled down to it: the engine never applies more.
        """
        vx, vy = self._drift(gradient_T_per_m)
        p = self.params
        if self._swarm is not None:
            swarm, trial = self._swarm
            if swarm.trials != 1:
                raise ParameterError("a trial of a batch steps with Simulation.step_batch")
            swarm.advance(np.array([[vx, vy]]), self.time_s, p.dt_s, p.minor_steps,
                          p.friction)
        else:
            threads = numba.get_num_threads()
            if p.particles < PARALLEL_MIN_PARTICLES:
                numba.set_num_threads(1)
            try:
                self._advance(vx, vy)
            finally:
                numba.set_num_threads(threads)
        self._stepped()

    def _drift(self, gradient_T_per_m: tuple[float, float]) -> tuple[float, float]:
        """The magnetic drift (m/s) under a gradient (T/m), clipped to the limit (counted)."""
        gx, gy = (float(g) for g in gradient_T_per_m)
        if not (math.isfinite(gx) and math.isfinite(gy)):
            raise ParameterError(f"gradient ({gx}, {gy}) T/m is not finite")
        limit = self.params.gradient_limit_T_per_m
        size = math.hypot(gx, gy)
        if size > limit * (1 + 1e-12):
            gx, gy = gx * limit / size, gy * limit / size
            self.clipped_steps += 1
        mobility = self._derived.drift_per_gradient_m_per_s_per_T_per_m
        return mobility * gx, mobility * gy

    def _stepped(self) -> None:
        self.major_steps += 1
        self.time_s = self.major_steps * self.params.major_period_s  # no repeated additions
        if self._swarm is None:
            self._counts = np.bincount(self._stat, minlength=len(self._counts))
        else:
            swarm, trial = self._swarm
            self._counts = swarm.counts[trial].copy()

    def _advance(self, vx: float, vy: float) -> None:
        p = self.params
        if p.particles >= SORT_MIN_PARTICLES and self.major_steps % SORT_EVERY == 0:
            self._sort()
        kernels.advance(
            self._pos, self._stat, self._exit, vx, vy, self.time_s, p.dt_s, p.minor_steps,
            p.friction, self._grid, self._flow, self._walls, self._region, self._caps,
            self._free,
        )

    def _sort(self) -> None:
        """Reorder the cpu state by grid cell (exited chains last); _perm keeps track."""
        g = self._grid
        n = len(self._stat)
        count = np.empty((g[3] - 1) * (g[4] - 1) + 2, dtype=np.int64)
        perm = np.arange(n) if self._perm is None else self._perm
        out = (np.empty_like(self._pos), np.empty_like(self._stat), np.empty_like(self._exit),
               np.empty_like(perm))
        kernels_raster.sort_state(self._pos, self._stat, self._exit, perm, g, count, *out)
        self._pos, self._stat, self._exit, self._perm = out

    def _in_particle_order(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The cpu state in particle order: the arrays themselves while unsorted, else
        read-only copies taken once per major step."""
        if self._perm is None:
            return self._pos, self._stat, self._exit
        if self._view is None or self._view[0] != self.major_steps:
            out = (np.empty_like(self._pos), np.empty_like(self._stat), np.empty_like(self._exit))
            kernels_raster.unsort_state(self._pos, self._stat, self._exit, self._perm, *out)
            for a in out:
                a.setflags(write=False)
            self._view = (self.major_steps, *out)
        return self._view[1:]

    # -- state: numpy arrays (cpu), or copies from the GPU taken on demand (cuda) ------------

    @property
    def positions(self) -> np.ndarray:
        """(N, 2) m. A read-only copy, taken once per major step, with the cuda backend and
        for cpu swarms of SORT_MIN_PARTICLES or more."""
        if self._swarm is None:
            return self._in_particle_order()[0]
        return self._slice(self._swarm[0].positions())

    @property
    def status(self) -> np.ndarray:
        """(N,) int16 status codes (kernels.ACTIVE, INLET, FIRST_OUTLET + j)."""
        if self._swarm is None:
            return self._in_particle_order()[1]
        return self._slice(self._swarm[0].status())

    @property
    def exit_time(self) -> np.ndarray:
        """(N,) s: when each particle left (NaN: not yet)."""
        if self._swarm is None:
            return self._in_particle_order()[2]
        return self._slice(self._swarm[0].exit_time())

    def _slice(self, a: np.ndarray) -> np.ndarray:
        swarm, trial = self._swarm
        return a[trial * swarm.per_trial:(trial + 1) * swarm.per_trial]

    @property
    def active(self) -> int:
        return int(self._counts[kernels.ACTIVE])

    @property
    def finished(self) -> bool:
        """No particle left in the network, or the trial time limit reached."""
        return self.active == 0 or self.major_steps >= self._last_step

    def run(self, gradient_at: Callable[[float], tuple[float, float]],
            on_step: Callable[[Simulation], None] | None = None) -> Outcome:
        """Run major steps until the trial ends; gradient_at(t) gives the gradient (T/m)."""
        while not self.finished:
            self.major_step(gradient_at(self.time_s))
            if on_step is not None:
                on_step(self)
        return self.outcome()

    # -- outcomes ---------------------------------------------------------------------------

    @property
    def outlet_counts(self) -> dict[str, int]:
        return {name: int(self._counts[kernels.FIRST_OUTLET + j])
                for j, name in enumerate(self.network.outlets)}

    @property
    def inlet_count(self) -> int:
        return int(self._counts[kernels.INLET])

    def outcome(self) -> Outcome:
        times: dict[str, dict[str, float] | None] = {}
        for j, name in enumerate(self.network.outlets):
            t = self.exit_time[self.status == kernels.FIRST_OUTLET + j]
            times[name] = (None if t.size == 0 else
                           {"first": float(t.min()), "mean": float(t.mean()),
                            "last": float(t.max())})
        return Outcome(self.network.name, self.start, self.goal, self.params.seed,
                       self.params.particles, self.time_s, self.outlet_counts, self.inlet_count,
                       self.active, times)


_free: dict[int, tuple[Raster, np.ndarray]] = {}
KEEP_TABLES = 2  # rasters whose fast-path table is kept


def _free_cells(raster: Raster) -> np.ndarray:
    """kernels.fast_step's table of a raster, built on first use and kept for the next trials
    (a sweep's trials share it)."""
    hit = _free.get(id(raster))
    if hit is None:
        while len(_free) >= KEEP_TABLES:
            _free.pop(next(iter(_free)))
        # the raster stays alive with its table, so that its id is not reused
        hit = _free[id(raster)] = (raster, kernels_raster.free_cells(raster.cell_kind))
    return hit[1]


def _check_step_length(params: Params, flow: FlowField, network) -> None:
    """The longest minor step must stay short against the vessels and the walls between them."""
    drift = params.derived.drift_speed_m_per_s(params.gradient_limit_T_per_m)
    step = (flow.max_speed_m_per_s + drift) * params.dt_s
    allowed = MAX_STEP_FRACTION * network.min_width()
    if step > allowed:
        raise ParameterError(
            f"dt = {params.dt_s * 1e3:g} ms moves a particle up to {step * 1e3:.3g} mm per minor "
            f"step at this flow and gradient limit; allowed: at most {allowed * 1e3:g} mm "
            "(a quarter of the narrowest vessel): lower dt, flow or gradient-limit"
        )
    thin = thin_walls(network.polygon, step)
    if thin:
        x, y = thin[0]
        raise ParameterError(
            f"network {network.name!r} has a wall near ({x * 1e3:.3g}, {y * 1e3:.3g}) mm thinner "
            f"than the longest minor step ({step * 1e3:.3g} mm at dt = {params.dt_s * 1e3:g} ms): "
            "a particle could jump through it; lower dt, flow or gradient-limit"
        )


def sample_start(raster: Raster, plan: tuple[tuple[StartRegion, float], ...], n: int,
                 rng: np.random.Generator) -> np.ndarray:
    """n positions drawn uniformly from the start regions (their parts inside the vessels)."""
    counts = _apportion([share for _, share in plan], n)
    parts = [_sample_region(raster, region, k, rng) for (region, _), k in zip(plan, counts,
                                                                                 strict=True)]
    return np.concatenate(parts) if parts else np.zeros((0, 2))


def _apportion(shares: list[float], n: int) -> list[int]:
    """Largest-remainder split of n into integers proportional to shares."""
    exact = [s * n for s in shares]
    counts = [math.floor(e) for e in exact]
    order = sorted(range(len(shares)), key=lambda i: exact[i] - counts[i], reverse=True)
    for i in order[: n - sum(counts)]:
        counts[i] += 1
    return counts


def _sample_region(raster: Raster, region: StartRegion, k: int,
                   rng: np.random.Generator) -> np.ndarray:
    c, s = math.cos(region.angle), math.sin(region.angle)
    rot = np.array([[c, s], [-s, c]])
    out = np.zeros((0, 2))
    for _ in range(1000):
        if len(out) >= k:
            break
        batch = max(64, 2 * (k - len(out)))
        local = rng.uniform(-region.size / 2, region.size / 2, size=(batch, 2))
        pts = local @ rot + np.asarray(region.center)
        out = np.concatenate([out, pts[raster.contains(pts)]])
    if len(out) < k:
        raise ParameterError(f"start region {region.name!r} holds too little of the vessels")
    return out[:k]
