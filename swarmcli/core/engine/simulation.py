"""The simulation engine: one trial's particle state, simulated time, major steps, outcomes.

``Simulation`` holds one swarm (``swarm.Swarm``: positions, statuses and exit times of every
particle chain, on the host or on a GPU, alike to the engine) and the simulated time.
``major_step(gradient)`` runs one compiled call of ``minor_steps`` minor steps. The engine
never reads a clock: whoever drives it (headless loop, live loop, sweep) owns wall time.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, replace

import numpy as np

from swarmcli.core.engine.backend import check_backend, make_swarm
from swarmcli.core.engine.coils import CoilDrive
from swarmcli.core.engine.swarm import HostSwarm, Swarm
from swarmcli.core.flow.field import FlowField, pulse_speeds
from swarmcli.core.grid.raster import Raster
from swarmcli.core.kernels import minor_loop as kernels
from swarmcli.core.model.params import Params
from swarmcli.core.network.geometry import MAX_STEP_FRACTION, thin_walls
from swarmcli.core.network.vessels import Network, StartRegion
from swarmcli.errors import FlowFieldError, ParameterError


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
                 backend: str = "cpu", _swarm: tuple[Swarm, int] | None = None,
                 drive: CoilDrive | None = None):
        if flow.grid != raster.grid:
            raise FlowFieldError("the flow field was built on another grid than the network's")
        self.params = params
        self.raster = raster
        self.flow = flow
        self.network = raster.network
        self.goal = self.network.check_goal(goal or self.network.goal)
        self.start = start
        _check_step_length(params, flow, self.network)  # at the pulse's peak speed too
        self._derived = params.derived
        if _swarm is None:
            chains = start_positions(params, raster, start, positions)
            _swarm = (make_swarm(check_backend(backend), raster, flow, chains), 0)
        self.backend = backend
        # this trial is trial _trial of the swarm's batch (0 of 1 unless made by batch)
        self._swarm, self._trial = _swarm
        self.time_s = 0.0
        self.major_steps = 0
        # The trial runs whole major steps, at least one, until the time limit is reached.
        self._last_step = max(1, math.ceil(params.duration_s / params.major_period_s - 1e-9))
        self.clipped_steps = 0  # major steps whose commanded gradient exceeded the limit
        self._counts = self._swarm.counts[self._trial].copy()
        self._pulse = Pulse.of(params, flow)
        self._gradient = (0.0, 0.0)  # the last major step's gradient (T/m), after clipping
        # steering through a rig's coils (engine.coils; None: the ideal rig, one drift)
        self.drive = drive
        if drive is not None:
            if self._swarm.trials != 1:
                raise ParameterError("a trial steered through a rig's coils is a batch of one")
            drive.reset()

    @property
    def inlet_speed_m_per_s(self) -> float:
        """The inlet's centre-line speed now (m/s): v_f, or v_f (1 + A sin 2 pi f t) with a
        pulsatile inflow."""
        if self._pulse is None:
            return self.flow.inlet_speed_m_per_s
        return self._pulse.speed_at(self.time_s)

    @classmethod
    def batch(cls, params: Params, raster: Raster, flow: FlowField, seeds: list[int],
              start: str = "clump", goal: str | None = None,
              backend: str = "cpu") -> list[Simulation]:
        """Trials of these seeds (otherwise alike) held in one swarm, to be stepped together
        by ``step_batch``: one kernel call (cpu) or launch (cuda) per major step for all of
        them."""
        check_backend(backend)
        trials = [replace(params, seed=int(s)) for s in seeds]
        chains = np.concatenate([start_positions(p, raster, start) for p in trials])
        swarm = make_swarm(backend, raster, flow, chains, len(trials))
        return [cls(p, raster, flow, start, goal, backend=backend, _swarm=(swarm, t))
                for t, p in enumerate(trials)]

    @staticmethod
    def step_batch(sims: list[Simulation], gradients: list[tuple[float, float]]) -> None:
        """One major step of every unfinished trial of a batch, each under its gradient
        (T/m); finished trials stay as they are. Same results as ``major_step`` on each."""
        swarm = sims[0]._swarm
        running = [s for s in sims if not s.finished]
        if not running:
            return
        whole = (all(s._swarm is swarm for s in sims)
                 and sorted(s._trial for s in sims) == list(range(swarm.trials)))
        if not whole or len({s.major_steps for s in running}) != 1:
            raise ParameterError("step_batch takes all the trials of one batch, in step")
        drift = np.zeros((swarm.trials, 2))
        for s, g in zip(sims, gradients, strict=True):
            if not s.finished:
                drift[s._trial] = s._drift(g)
        first = running[0]
        p = first.params
        kicks = None
        if p.brownian == "on":
            kicks = np.zeros((p.minor_steps, swarm.trials * swarm.per_trial, 2))
            for s in running:
                n = swarm.per_trial
                kicks[:, s._trial * n:(s._trial + 1) * n] = s._kicks()
        first._set_flow()
        swarm.advance(drift, first.time_s, p.dt_s, p.minor_steps, p.friction, kicks)
        for s in running:
            s._stepped()

    # -- stepping ---------------------------------------------------------------------------

    def major_step(self, gradient_T_per_m: tuple[float, float]) -> None:
        """Run one major step (minor_steps x dt) under a uniform gradient (T/m, 2-D).

        A gradient larger than the limit is scaled down to it: the engine never applies more.
        With a ``drive`` (steering through a rig's coils, engine.coils) the gradient is the
        operator's command: the drive turns it into currents, and each chain moves under the
        drift those currents make where it is (kernels.rig_loop).
        """
        if self._swarm.trials != 1:
            raise ParameterError("a trial of a batch steps with Simulation.step_batch")
        p = self.params
        drift = np.array([self._drift(gradient_T_per_m)])
        kicks = self._kicks() if p.brownian == "on" else None
        self._set_flow()
        if self.drive is None:
            self._swarm.advance(drift, self.time_s, p.dt_s, p.minor_steps, p.friction, kicks)
        else:  # the currents of the (clipped) command, and the drift where each chain is
            centroid = self.centroid_m if self.drive.options.target == "swarm" else None
            table = self.drive.step(self._gradient, centroid)
            self._swarm.advance_rig(table, self.time_s, p.dt_s, p.minor_steps, p.friction,
                                    kicks)
        self._stepped()

    @property
    def centroid_m(self) -> tuple[float, float] | None:
        """The mean position (m) of the chains still in the network; None: none is."""
        pos = self.positions[self.status == kernels.ACTIVE]
        if len(pos) == 0:
            return None
        x, y = pos.mean(axis=0)
        return float(x), float(y)

    def _kicks(self) -> np.ndarray:
        """This major step's Brownian velocities of the trial's chains (brownian_kicks)."""
        p = self.params
        return brownian_kicks(self._derived, p.seed, self.major_steps, p.minor_steps,
                              p.particles, p.dt_s, self._gradient)

    def _set_flow(self) -> None:
        """With a pulsatile inflow, the flow of the coming major step (Pulse.velocity)."""
        if self._pulse is not None:
            p = self.params
            self._swarm.set_flow(self._pulse.velocity(self.time_s, p.major_period_s))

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
        self._gradient = (gx, gy)
        return self._derived.drift(gx, gy)

    def _stepped(self) -> None:
        self.major_steps += 1
        self.time_s = self.major_steps * self.params.major_period_s  # no repeated additions
        self._counts = self._swarm.counts[self._trial].copy()

    # -- state: the swarm's arrays, or read-only copies (see swarm.HostSwarm, DeviceSwarm) ---

    @property
    def positions(self) -> np.ndarray:
        """(N, 2) m. A read-only copy, taken once per major step, with the cuda backend and
        for cpu swarms of swarm.SORT_MIN_PARTICLES or more."""
        return self._swarm.positions(self._trial)

    @property
    def status(self) -> np.ndarray:
        """(N,) int16 status codes (kernels.ACTIVE, INLET, FIRST_OUTLET + j)."""
        return self._swarm.status(self._trial)

    @property
    def exit_time(self) -> np.ndarray:
        """(N,) s: when each particle left (NaN: not yet)."""
        return self._swarm.exit_time(self._trial)

    def set_positions(self, positions: np.ndarray) -> int:
        """Place the chains still in the network (status kernels.ACTIVE, in the chains' order)
        at ``positions`` ((k, 2) m, one per such chain, all inside the vessels); returns k.
        Chains that have left stay counted where they left. The cpu backend only (a swarm on
        the GPU is refused in one line)."""
        if not isinstance(self._swarm, HostSwarm):
            raise ParameterError(f"placing chains needs the cpu backend (backend "
                                 f"{self.backend} keeps them on the GPU); allowed: cpu")
        active = np.flatnonzero(np.asarray(self.status) == kernels.ACTIVE)
        new = np.asarray(positions, dtype=np.float64)
        if new.shape != (len(active), 2):
            raise ParameterError(f"positions of shape {new.shape}; allowed: "
                                 f"({len(active)}, 2), one per chain still in the network")
        inside = np.asarray(np.isfinite(new).all(axis=1), dtype=bool).reshape(-1)
        inside[inside] = self.raster.contains(new[inside])
        if not inside.all():
            raise ParameterError(f"{int((~inside).sum())} of {len(new)} positions outside the "
                                 "vessels; allowed: positions inside them")
        self._swarm.set_positions(self._trial, active, new)
        return len(active)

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


BROWNIAN_STREAM = 0x42726F776E  # the random stream of Brownian motion, apart from the start's


def brownian_kicks(derived, seed: int, major_step: int, n_steps: int, n: int, dt: float,
                   gradient: tuple[float, float]) -> np.ndarray:
    """Random velocities (m/s, (n_steps, n, 2)) whose displacement over a minor step dt is the
    Brownian one of a chain: Gaussian, of variance 2 D dt per axis (Euler-Maruyama), D the
    Stokes-Einstein diffusivity k T / drag of the mobility model (params.DerivedQuantities).
    A rod diffuses along its axis with D and across it with D_across; its axis is B's fixed
    direction (--field-angle) or the gradient's, and without either (no gradient) it takes
    the mean of the two in every direction.

    Drawn from the trial's seed and the major step's number (a stream of its own, apart from
    the start positions'), the same in every run, whatever the batch or the backend.
    """
    rng = np.random.default_rng([int(seed), BROWNIAN_STREAM, int(major_step)])
    z = rng.standard_normal((n_steps, n, 2))
    along = math.sqrt(2.0 * derived.diffusivity_m2_per_s / dt)
    across = math.sqrt(2.0 * derived.diffusivity_across_m2_per_s / dt)
    if along == across:
        return z * along
    axis = derived.axis
    if axis is None:
        gx, gy = gradient
        size = math.hypot(gx, gy)
        if size == 0.0:
            return z * math.sqrt(0.5 * (along * along + across * across))
        axis = (gx / size, gy / size)
    tx, ty = axis
    a = z[..., 0] * along
    b = z[..., 1] * across
    return np.stack([a * tx - b * ty, a * ty + b * tx], axis=-1)


@dataclass(frozen=True)
class Pulse:
    """A pulsatile inflow: the inlet speed v_f (1 + A sin 2 pi f t), t the trial's time.

    The flow follows quasi-steadily. Over a major step [t, t + T] it is the steady field at
    the step's mean inlet speed, v_f (1 + A (cos 2 pi f t - cos 2 pi f (t + T)) / (2 pi f T)),
    so that a uniform flow moves a chain by the exact integral of the pulsed speed. A field
    that is linear in the inlet speed (Stokes, the analytic ones) is scaled to that speed; a
    Navier-Stokes field is interpolated, linearly in the speed, between fields solved at
    v_f (1 - A), v_f and v_f (1 + A) (``FlowField.at_speeds``, which the trial's setup
    attaches: session.flowstore.with_pulse_fields). A field without them (a field file) is
    scaled.
    """

    frequency_Hz: float
    amplitude: float
    base_m_per_s: float  # v_f
    speeds: tuple[float, ...]  # m/s, ascending: the inlet speeds of `fields`; (v_f,): linear
    fields: tuple[np.ndarray, ...]  # (ny, nx, 2) m/s

    @classmethod
    def of(cls, params: Params, flow: FlowField) -> Pulse | None:
        a, f = params.pulse_amplitude, params.pulse_frequency_Hz
        if a == 0.0:
            return None
        v = flow.inlet_speed_m_per_s
        if not flow.at_speeds:  # scaled: exact for a field linear in the speed
            return cls(f, a, v, (v,), (flow.velocity,))
        others = {round(s.inlet_speed_m_per_s, 12): s for s in flow.at_speeds}
        pairs = [(v, flow.velocity)]
        lo, hi = pulse_speeds(v, a)
        for speed in (lo, hi):
            if speed == 0.0:
                pairs.append((0.0, np.zeros_like(flow.velocity)))
            elif round(speed, 12) in others:
                pairs.append((speed, others[round(speed, 12)].velocity))
            else:
                raise FlowFieldError(f"a pulsatile inflow of A = {a:g} needs the fields at "
                                     f"{lo:g} and {hi:g} m/s; this field has others")
        pairs.sort(key=lambda sv: sv[0])
        return cls(f, a, v, tuple(s for s, _ in pairs), tuple(u for _, u in pairs))

    def speed_at(self, t: float) -> float:
        """The inlet speed at time t (m/s)."""
        w = 2.0 * math.pi * self.frequency_Hz
        return self.base_m_per_s * (1.0 + self.amplitude * math.sin(w * t))

    def mean_speed(self, t: float, period: float) -> float:
        """The mean inlet speed over [t, t + period] (m/s)."""
        w = 2.0 * math.pi * self.frequency_Hz
        swing = (math.cos(w * t) - math.cos(w * (t + period))) / (w * period)
        return self.base_m_per_s * (1.0 + self.amplitude * swing)

    def velocity(self, t: float, period: float) -> np.ndarray:
        """The field of the major step [t, t + period] (see the class)."""
        v = self.mean_speed(t, period)
        speeds = self.speeds
        if len(speeds) == 1:
            return self.fields[0] * (v / speeds[0])
        j = 0
        while j < len(speeds) - 2 and v > speeds[j + 1]:
            j += 1
        w = (v - speeds[j]) / (speeds[j + 1] - speeds[j])
        return (1.0 - w) * self.fields[j] + w * self.fields[j + 1]


def start_positions(params: Params, raster: Raster, start: str,
                    positions: np.ndarray | None = None) -> np.ndarray:
    """A trial's start positions (particles, 2), m: drawn from the start configuration with
    the trial's seed, or the given ones, checked."""
    if positions is None:
        rng = np.random.default_rng(params.seed)
        return sample_start(raster, raster.network.start_plan(start), params.particles, rng)
    chains = np.array(positions, dtype=np.float64).reshape(-1, 2)
    if len(chains) != params.particles or not raster.contains(chains).all():
        raise ParameterError(
            f"{len(chains)} given start positions; allowed: exactly particles = "
            f"{params.particles} positions, all inside the vessels"
        )
    return chains


def _check_step_length(params: Params, flow: FlowField, network: Network) -> None:
    """The longest minor step must stay short against the vessels and the walls between them."""
    drift = params.derived.drift_speed_m_per_s(params.gradient_limit_T_per_m)
    fastest = max([flow.max_speed_m_per_s * (1.0 + params.pulse_amplitude),
                   *(f.max_speed_m_per_s for f in flow.at_speeds)])
    step = (fastest + drift) * params.dt_s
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
