"""The real-time major loop of live steering: trials one after another, the view and the log.

Every 50 ms of wall time (the major period) the loop reads the input, runs one major step of
the engine (25 minor steps in one compiled call) and writes a log frame; about ten times a
second (the view's ``period_s``) it hands a snapshot to the view. Ticks are scheduled against
absolute deadlines, t0 + k periods, so there is no drift however long the session. A tick that
ends after the next deadline is an overrun: it is counted, shown and logged, and the loop goes
on at the next deadline still ahead; the simulation is never run faster to catch up, so
simulated time stays exactly one major period per major step. The clock and sleep are injected:
tests run the loop in zero wall time.

A session holds trials numbered 1, 2, ...; each starts from new start positions (seed + trial
number - 1) on the same raster and flow field. With an interactive input (the keyboard), space
starts and stops a trial, r starts a new one, p pauses, q quits; other inputs start each trial
at once and run them back to back.

The input, the log and the view are protocols (``device.inputs.LiveInput``,
``replay.recording.TrialLog``, ``view.state.View``) whose members the loop calls
unconditionally; a session without a log or a view gets ``NoLog`` and ``NoView``.
"""

from __future__ import annotations

import math
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from swarmcli.core.engine.simulation import Outcome, Simulation
from swarmcli.core.network.route import route_to
from swarmcli.device.inputs import LiveInput
from swarmcli.errors import DeviceLostError
from swarmcli.replay.recording import TrialLog, recording
from swarmcli.session.camera import CameraLink
from swarmcli.session.settings import TrialSettings
from swarmcli.session.setup import trial_simulation
from swarmcli.session.warm import COMPILING_AFTER_S, KernelWarmup
from swarmcli.view.state import NoView, View, ViewState, coil_line

STATS_WINDOW = 200  # ticks (10 s) over which rate and jitter are measured
KEEP_ERRORS = 72_000  # ticks (an hour) whose timing errors the stats keep for benchmarks
LARGE_VIEW = 20_000  # above this many chains the view draws a density grid (cheaper)


@dataclass
class LoopStats:
    """Timing of the major loop: tick start errors against the deadlines, kernel times."""

    period_s: float
    ticks: int = 0
    overruns: int = 0
    errors: deque = field(default_factory=lambda: deque(maxlen=STATS_WINDOW))
    starts: deque = field(default_factory=lambda: deque(maxlen=STATS_WINDOW))
    kernel: deque = field(default_factory=lambda: deque(maxlen=20))
    # every tick's error (s), for benchmarks: the last hour's (a week-long session would
    # otherwise keep 12 million, 0.04 MB a minute: bench/soak.py)
    all_errors: deque = field(default_factory=lambda: deque(maxlen=KEEP_ERRORS))

    @property
    def rate_hz(self) -> float:
        if len(self.starts) < 2 or self.starts[-1] <= self.starts[0]:
            return 0.0
        return (len(self.starts) - 1) / (self.starts[-1] - self.starts[0])

    @property
    def jitter_ms(self) -> float:
        """99th percentile of |tick start - deadline| over the window, ms."""
        if not self.errors:
            return 0.0
        return float(np.percentile(np.abs(np.asarray(self.errors)), 99) * 1e3)

    @property
    def kernel_ms(self) -> float:
        return float(np.mean(self.kernel) * 1e3) if self.kernel else 0.0


@dataclass
class SessionResult:
    outcomes: list[Outcome]
    stats: LoopStats
    log_path: object = None
    quit: bool = False
    camera: dict | None = None  # a camera beside the session (session.camera.CameraLink)


class LiveSession:
    """One operator session in real time (see the module docstring)."""

    def __init__(self, settings: TrialSettings, source: LiveInput, *, raster, flow, params,
                 trials: int | None = 1, interactive: bool | None = None, writer=None,
                 view: View | None = None, clock: Callable[[], float] = time.perf_counter,
                 sleep: Callable[[float], None] = time.sleep,
                 step_hook: Callable[[Simulation], None] | None = None,
                 kernels: KernelWarmup | None = None, first: Simulation | None = None,
                 camera: CameraLink | None = None):
        """``writer``: an open ``logfile.SessionWriter`` (None: not logged); ``interactive``
        overrides the input's own (trials wait for the operator's start); ``kernels``: their
        compile, still running in the background (None: ready); ``first``: trial 1's
        simulation, built already (``trial_simulation``: the log was described from it), which the
        session then runs rather than building it again; ``camera``: a camera beside the
        trials (``session.camera``: its frames logged and drawn, the chains re-seeded)."""
        self.settings, self.source = settings, source
        self.raster, self.flow, self.params = raster, flow, params
        self.trials_planned = trials
        self.interactive = source.interactive if interactive is None else interactive
        self.log: TrialLog = recording(writer)
        self.view: View = NoView() if view is None else view
        self.clock, self.sleep, self.step_hook = clock, sleep, step_hook
        self.stats = LoopStats(params.major_period_s)
        self.outcomes: list[Outcome] = []
        self.sim: Simulation | None = None
        self.trial = 0
        self.state = "waiting"
        self.session_time = 0.0  # simulated session time of the log (strictly increasing)
        self.message = ""
        self._gradient = (0.0, 0.0)
        self._trial_t0 = 0.0
        self._route = route_to(raster.network, settings.goal or raster.network.goal)
        self._last_view = -math.inf
        self._grid = None  # the density grid of a large swarm's view, made once
        self.kernels = kernels
        self._start_pending = False  # asked to start while the kernels compile
        self._first = first
        self.camera = camera

    # -- trials -----------------------------------------------------------------------------

    def _new_trial(self) -> None:
        self.trial += 1
        if self.trial == 1 and self._first is not None:
            self.sim, self._first = self._first, None
        else:
            self.sim = trial_simulation(self.settings, self.raster, self.flow, self.params,
                                        self.trial)
        params = self.sim.params
        if self.trial > 1:
            self.session_time += self.params.major_period_s
        self._trial_t0 = self.session_time
        self._gradient = (0.0, 0.0)
        self.state = "running"
        self.message = f"trial {self.trial} started"
        if self.camera is not None:
            self.camera.trial_started(self.sim)
        self.log.start_trial(self.trial, self.sim, self.session_time,
                             f"trial {self.trial}: {params.particles} particles, seed "
                             f"{params.seed}, input {self.settings.input}")

    def _end_trial(self, reason: str) -> None:
        outcome = self.sim.outcome()
        self.outcomes.append(outcome)
        self.state = "stopped"
        self.message = (f"trial {self.trial} {reason}: {outcome.success_percent:.1f}% through "
                        f"{outcome.goal}")
        self.log.end_trial(self.session_time, reason)
        self.log.flush()  # no frames come while stopped: nothing waits in memory

    def _more_trials(self) -> bool:
        return self.trials_planned is None or self.trial < self.trials_planned

    # -- one tick ---------------------------------------------------------------------------

    def _event(self, kind: str, text: str) -> None:
        self.log.event(self.session_time, kind, text)

    def _commands(self, commands: list[str]) -> bool:
        """Apply the operator's commands; False once the session should end."""
        for command in commands:
            if command == "quit":
                if self.state in ("running", "paused"):
                    self._end_trial("stopped: quit")
                self.state = "quitting"
                return False
            if command == "marker":
                self._event("marker", f"operator marker in trial {self.trial}")
                self.message = "marker"
            elif command == "pause" and self.state in ("running", "paused"):
                paused = self.state == "running"
                self.state = "paused" if paused else "running"
                self._event("pause" if paused else "resume", f"trial {self.trial}")
                self.message = "paused" if paused else "resumed"
                if paused:
                    self.log.flush()  # no frames come while paused
            elif command == "toggle":
                if self.state in ("running", "paused"):
                    self._end_trial("stopped by the operator")
                elif self._more_trials():
                    self._new_trial()
                else:
                    return False
            elif command == "reset":
                if self.state in ("running", "paused"):
                    self._end_trial("reset by the operator")
                if not self._more_trials():
                    return False
                self._new_trial()
        return True

    def _poll(self) -> tuple[tuple[float, float], list[str]]:
        if self.sim is not None:  # an autopilot, the haptic guide see the particles
            self.source.observe(self.sim)
        try:
            return self.source.poll(self.session_time - self._trial_t0)
        except DeviceLostError as e:  # unplugged: the trial ends, the log says why
            if self.state in ("running", "paused"):
                self._end_trial("device lost")
            self._event("device-lost", str(e))
            self.state = "device lost"
            raise

    # -- the kernels ------------------------------------------------------------------------

    def _kernels_ready(self) -> bool:
        """Whether the kernels are compiled. Until then no trial starts and the view says why;
        once they are, a trial the operator asked for (or the first of a non-interactive
        session) starts at once."""
        job = self.kernels
        if job is None:
            return True
        if not job.done():
            if job.compiling:
                then = (f"; trial {self.trial + 1} starts when they are ready"
                        if self._start_pending else "")
                self.message = (f"compiling the simulation kernels, first run only: "
                                f"{job.elapsed_s:.0f} s{then}")
            return False
        job.wait()  # what the compile raised, raised here
        self.kernels = None
        if self._start_pending or not self.interactive:
            self._new_trial()
        elif job.elapsed_s >= COMPILING_AFTER_S:
            self.message = (f"kernels compiled in {job.elapsed_s:.1f} s; "
                            f"{self.source.start_hint}")
        return True

    def _commands_while_compiling(self, commands: list[str]) -> bool:
        """Quit at once; a start (space, r, the grip's button) waits for the kernels."""
        for command in commands:
            if command == "quit":
                self.state = "quitting"
                return False
            if command in ("toggle", "reset") and self._more_trials():
                self._start_pending = True
        return True

    # -- one tick ---------------------------------------------------------------------------

    def _tick(self) -> bool:
        """One major period: input, a major step when a trial runs, the log frame; False once
        the session is over."""
        gradient, commands = self._poll()
        if not self._kernels_ready():
            return self._commands_while_compiling(commands)
        if not self._commands(commands):
            return False
        if self.state != "running":
            return True
        sim = self.sim
        t = self.clock()
        sim.major_step(gradient)
        if self.step_hook is not None:
            try:
                self.step_hook(sim)
            except DeviceLostError as e:  # the rig took no currents: the trial ends there
                self._end_trial("rig lost")
                self._event("device-lost", str(e))
                self.state = "device lost"
                raise
        self.stats.kernel.append(self.clock() - t)
        self.session_time = self._trial_t0 + sim.time_s
        limit = self.params.gradient_limit_T_per_m
        size = math.hypot(*gradient)
        scale = min(1.0, limit / size) if size > 0 else 1.0
        self._gradient = (gradient[0] * scale, gradient[1] * scale)
        if self.camera is not None:  # what the camera saw, and its assimilation, if due
            self.camera.stepped(sim, self.session_time, self.log.event)
        self.log.frame_of(sim, self._trial_t0, (gradient[0] * 1e3, gradient[1] * 1e3),
                          self.source.raw_input())
        if sim.finished:
            why = "no particle left" if sim.active == 0 else "time limit reached"
            self._end_trial(why)
            if not self._more_trials():
                return False
            if not self.interactive:
                self._new_trial()
        return True

    # -- the loop ---------------------------------------------------------------------------

    def run(self) -> SessionResult:
        period = self.params.major_period_s
        if self.interactive:
            self.message = self.source.start_hint
        elif self.kernels is None:
            self._new_trial()
        t0 = self.clock()
        k = 0
        going = True
        while going:
            deadline = t0 + k * period
            start = self.clock()
            # the compile holds the interpreter for long stretches: its ticks are no measure
            timed = self.kernels is None
            if timed:
                self.stats.ticks += 1
                self.stats.errors.append(start - deadline)
                self.stats.all_errors.append(start - deadline)
                self.stats.starts.append(start)
            going = self._tick()
            self._update_view(force=not going)
            now = self.clock()
            k += 1
            if going and now > t0 + k * period:  # this tick ran past the next deadline
                late = now - (t0 + k * period)
                if timed:
                    self.stats.overruns += 1
                    self._event("overrun",
                                f"major step ended {late * 1e3:.1f} ms after its deadline")
                k = math.floor((now - t0) / period) + 1  # the next deadline still ahead
            if going:
                self.sleep(max(0.0, t0 + k * period - self.clock()))
        return SessionResult(self.outcomes, self.stats, self.log.path,
                             quit=self.state == "quitting",
                             camera=None if self.camera is None else self.camera.summary())

    def _update_view(self, force: bool = False) -> None:
        now = self.clock()
        if not force and now - self._last_view < self.view.period_s:
            return
        self._last_view = now
        self.view.update(self.view_state())

    def view_state(self) -> ViewState:
        sim = self.sim
        net = self.raster.network
        if sim is None:
            n = self.params.particles
            positions, status = np.zeros((0, 2)), np.zeros(0, dtype=np.int16)
            counts, inlet, inside, trial_t = {o: 0 for o in net.outlets}, 0, n, 0.0
        else:
            positions, status = sim.positions, sim.status
            counts, inlet, inside = sim.outlet_counts, sim.inlet_count, sim.active
            trial_t = sim.time_s
        density = None
        if len(status) > LARGE_VIEW:  # a large swarm: draw a density grid of every chain
            from swarmcli.replay.scale import DensityGrid

            if self._grid is None:
                self._grid = DensityGrid.over(net.polygon.bounds)
                self._centres = self._grid.centres_m()
            density = (self._grid.histogram(positions, status), *self._centres)
            thin = max(1, len(status) // 20_000)
            positions, status = positions[::thin], status[::thin]
        active = positions[status == 0] if len(status) else positions
        step = max(1, len(active) // 2000)  # the median of a sample is enough for the marker
        return ViewState(density=density,
            network=net, positions=positions, status=status,
            goal=self.settings.goal or net.goal,
            next_junction=self._route.next_junction(active[::step]),
            gradient_mT_per_m=(self._gradient[0] * 1e3, self._gradient[1] * 1e3),
            limit_mT_per_m=self.params.gradient_limit_T_per_m * 1e3,
            outlet_counts=counts, inlet=inlet, in_network=inside,
            particles=self.params.particles, trial_time_s=trial_t,
            duration_s=self.params.duration_s, trial_number=max(1, self.trial),
            trials_planned=self.trials_planned, state=self.state,
            loop_rate_hz=self.stats.rate_hz, jitter_ms=self.stats.jitter_ms,
            overruns=self.stats.overruns, kernel_ms=self.stats.kernel_ms,
            input_name=self.settings.input,
            log_path=None if self.log.path is None else str(self.log.path),
            message=self.message, keys_help=self.source.keys_help if self.interactive else "",
            coils=self._coil_line(),
            camera=None if self.camera is None else self.camera.view(),
        )

    def _coil_line(self) -> str:
        """The view's line of the rig's coils ("" without a rig, or before a step)."""
        drive = None if self.sim is None else self.sim.drive
        if drive is None or drive.last is None:
            return ""
        last = drive.last
        return coil_line(last.currents_A, last.saturated, last.feasible,
                         drive.options.max_current_A)
