"""A simulated human operator: an autopilot seen through a person's eyes and hands.

``OperatorController`` wraps another controller (``expert`` by default, or ``greedy``) behind
the limits of a person at the Falcon (README, Autopilots: the operator):

- perception: it sees the picture, not the chains: every ``1 / view_hz`` s the active chains
  are counted in square cells of ``cell`` (the view's dots), and the wrapped controller gets
  one chain at the centre of each cell for each chain counted there, in the cells' order, with
  no identities. The motion it needs (how fast chains move along and across each vessel) is
  estimated from how the picture moved since the last look, vessel by vessel: the shift of the
  density profile along the vessel (its cross-correlation) and of its mass centre across it.
  With ``attention`` above 0 it attends only to the cells within that distance of the
  swarm's main mass (the densest cell's neighbourhood).
- reaction: what it decides from a look takes effect ``reaction`` later (reaction time and
  command latency, drawn per trial from a normal distribution of SD ``reaction_sd``); only its
  first decision, on the start picture it saw while the view waited for space, acts at once.
- motor output: the decision is a grip position (the command's direction and size as a
  deflection of the Falcon's workspace); the hand moves toward it as a first-order lag of time
  constant ``hand_lag``, with physiological tremor (``tremor_hz``, ``tremor``, a random
  phase per trial) and a slow drift (an Ornstein-Uhlenbeck process of SD ``drift`` and time
  constant ``drift_tau``); the gradient is what ``--input falcon`` makes of that position
  (``GripMapping``: dead zone, saturation at the edge).
- anticipation: a person who knows the delay of their own reactions looks ahead (the lead of
  McRuer's crossover model of manual control): it decides on the picture moved on down the
  route to the goal, each chain by the distance its estimated speed covers in
  ``anticipation`` x (reaction time + hand lag).
- skill: the chosen direction gets a Gaussian error of SD ``direction_sd``, times
  ``1 + learning exp(-(k - 1) / learning_trials)`` at a participant's k-th trial (k counts the
  ``experience`` trials before the session's first) and
  ``1 + fatigue x minutes`` over a session.

Every random draw comes from the trial's seed (``reset(..., seed=)``), so the same trial gives
the same commands. The hand's position is known at any time (``hand_position``), as a real
grip's is between the major steps.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields
from typing import Any

import numpy as np

from swarmcli.core.control.autopilots import Controller, clip_to_limit, make_controller
from swarmcli.core.control.maps import goal_map
from swarmcli.core.grid.raster import Raster
from swarmcli.core.kernels.minor_loop import ACTIVE
from swarmcli.device.falcon.grip import GripMapping
from swarmcli.errors import ParameterError

OPERATOR_STREAM = 0x4F5045  # the operator's random stream, apart from the start's and Brownian's
BASES = ("expert", "greedy")
# Cells as one sortable key, x first (the cells' order): offset and span hold any network
# of up to 100 m at 1 um cells
CELL_OFFSET, CELL_SPAN = 1 << 27, 1 << 28


@dataclass(frozen=True)
class OperatorParams:
    """The operator's human limits; the defaults and their sources are in the README."""

    base: str = "expert"  # the controller it plays: expert | greedy
    view_hz: float = 10.0  # Hz: looks per second (the live view's refresh)
    cell: float = 0.1  # mm: the view's dot: positions are seen to this cell
    attention: float = 0.0  # mm; > 0: only the cells this close to the main mass are seen
    reaction: float = 0.1  # s: reaction time and command latency, mean ... (fitted)
    reaction_sd: float = 0.05  # s: ... and SD over trials
    hand_lag: float = 0.03  # s: the hand's lag toward the grip position it aims at (fitted)
    tremor_hz: float = 10.0  # Hz: physiological tremor
    tremor: float = 0.15  # mm: its amplitude at the grip
    drift: float = 1.0  # mm: slow drift of the hand: SD ...
    drift_tau: float = 2.0  # s: ... and time constant
    direction_sd: float = 15.0  # deg: error of the chosen direction (fitted)
    anticipation: float = 0.0  # share of its own delay (reaction + hand lag) it looks ahead
    #                           (fitted: 0, none)
    learning: float = 0.0  # extra direction error at a participant's first trial (x)
    learning_trials: float = 3.0  # ... fading over this many trials
    experience: float = 0.0  # trials this participant did before this session's first
    fatigue: float = 0.0  # 1/min: direction error grows by this share per minute of session
    deflection: float = 1.0  # how far it pushes the grip for a full command (workspace share)

    def __post_init__(self) -> None:
        if self.base not in BASES:
            raise ParameterError(f"operator.base = {self.base!r}; allowed: {', '.join(BASES)}")
        for f in fields(self):
            if f.name == "base":
                continue
            v = getattr(self, f.name)
            if not (isinstance(v, int | float) and math.isfinite(v) and v >= 0):
                raise ParameterError(f"operator.{_key(f.name)} = {v!r}; allowed: a number >= 0")
        for name in ("view_hz", "cell", "drift_tau", "learning_trials"):  # divisors
            if getattr(self, name) <= 0:
                raise ParameterError(f"operator.{_key(name)} = {getattr(self, name)!r}; "
                                     "allowed: above 0")
        if self.deflection > 1.0:
            raise ParameterError(f"operator.deflection = {self.deflection!r}; allowed: 0 to 1")


def _key(name: str) -> str:
    return name.replace("_", "-")


OPERATOR_KEYS = tuple(_key(f.name) for f in fields(OperatorParams))


def operator_params(values: dict[str, Any] | None = None) -> OperatorParams:
    """OperatorParams from user keys (``reaction``, ``hand-lag`` or ``hand_lag``, ``base``);
    unknown keys and bad values are one-line errors."""
    kw: dict[str, Any] = {}
    for key, value in (values or {}).items():
        name = str(key).replace("-", "_")
        if _key(name) not in OPERATOR_KEYS:
            raise ParameterError(f"operator parameter {key!r} is unknown; allowed: "
                                 f"{', '.join(OPERATOR_KEYS)}")
        if name != "base":
            try:
                value = float(value)
            except (TypeError, ValueError):
                raise ParameterError(f"operator.{_key(name)} = {value!r}; allowed: a number "
                                     ">= 0") from None
        kw[name] = value
    return OperatorParams(**kw)


class OperatorController(Controller):
    """A person playing ``params.base`` (see the module's docstring)."""

    name = "operator"
    summary = ("the expert through a person's eyes and hands: a 10 Hz picture, reaction time, "
               "a grip with tremor and drift, direction errors")

    def __init__(self, params: OperatorParams | None = None):
        self.params = params or OperatorParams()
        self.trial = 0  # trials started (a participant's trials in order)
        self.session_s = 0.0  # time spent in earlier trials of the session
        self._t_last = 0.0  # trial time of the last command

    def reset(self, raster: Raster, goal: str, limit_T_per_m: float, seed: int = 0) -> None:
        if self.trial:
            self.session_s += self._t_last
        super().reset(raster, goal, limit_T_per_m)
        p = self.params
        self.trial += 1
        self.base = make_controller(p.base)
        self.base.reset(raster, goal, limit_T_per_m)
        self.mapping = GripMapping(limit_T_per_m)
        self.rng = np.random.default_rng([int(seed), OPERATOR_STREAM])
        self.reaction = max(0.0, p.reaction + p.reaction_sd * self.rng.standard_normal())
        self.phase = self.rng.uniform(0.0, 2.0 * math.pi)
        self.map = goal_map(raster, goal)
        net = raster.network
        nodes = {n: np.asarray(xy, dtype=float) for n, xy in net.nodes.items()}
        self.origin = np.array([nodes[a] for a, _, _ in net.vessels])
        axis = np.array([nodes[b] - nodes[a] for a, b, _ in net.vessels])
        self.axis = axis / np.hypot(axis[:, 0], axis[:, 1])[:, None]
        self.normal = np.column_stack([-self.axis[:, 1], self.axis[:, 0]])
        self._look_t = -math.inf  # the last look (trial time)
        self._seen: tuple[np.ndarray, np.ndarray] | None = None  # cells and counts seen then
        self._pending: list[tuple[float, tuple[float, float]]] = []  # (due time, deflection)
        self._aim = (0.0, 0.0)  # the grip deflection the hand moves toward
        self._lag = np.zeros(2)  # the lagged hand's deflection at _t_last
        self._drift = np.zeros(2)  # the drift's deflection at _t_last
        self._t_last = 0.0
        self._felt: list[tuple[float, float]] = []  # the gradients applied since the last look
        self._looks = 0

    # -- the hand ---------------------------------------------------------------------------

    def hand_position(self, t_s: float) -> tuple[float, float]:
        """The grip's deflection (u, v) (workspace half ranges, the unit disc at most) at trial
        time t_s, at or after the last command: lag, drift and tremor."""
        p = self.params
        lag = self._lagged(max(0.0, t_s - self._t_last))
        a = p.tremor * 1e-3 / self.mapping.half_range_m
        w = 2.0 * math.pi * p.tremor_hz * t_s + self.phase
        tremor = a * np.array([math.cos(w), math.sin(w)])  # a circle: both axes at once
        u, v = lag + self._drift + tremor
        return (float(u), float(v))

    def _lagged(self, dt: float) -> np.ndarray:
        """The lagged hand's deflection dt after the last command (first order, toward the
        aim)."""
        lag = self.params.hand_lag
        decay = math.exp(-dt / lag) if lag > 0 else 0.0
        aim = np.asarray(self._aim)
        return aim + (self._lag - aim) * decay

    def _move_hand(self, t_s: float) -> None:
        """Advance the hand's lag and drift to t_s."""
        p = self.params
        dt = t_s - self._t_last
        if dt <= 0:
            return
        self._lag = self._lagged(dt)
        sd = p.drift * 1e-3 / self.mapping.half_range_m
        keep = math.exp(-dt / p.drift_tau)
        self._drift = self._drift * keep + sd * math.sqrt(1.0 - keep * keep) * \
            self.rng.standard_normal(2)
        self._t_last = t_s

    # -- a command --------------------------------------------------------------------------

    def command(self, t_s: float, positions: np.ndarray, status: np.ndarray,
                previous=None) -> tuple[float, float]:
        p = self.params
        if t_s - self._look_t >= 1.0 / p.view_hz - 1e-9:
            self._look(t_s, positions, status)
        while self._pending and self._pending[0][0] <= t_s + 1e-9:
            self._aim = self._pending.pop(0)[1]
        self._move_hand(t_s)
        u, v = self.hand_position(t_s)
        grip = self.mapping.position_of((0.0, 0.0))
        half = self.mapping.half_range_m
        g = self.mapping.gradient((grip[0] + u * half, grip[1] + v * half, grip[2]))
        out = clip_to_limit(g[0], g[1], self.limit)
        self._felt.append(out)  # a person feels what the hand commands (the grip's spring)
        return out

    def _look(self, t_s: float, positions: np.ndarray, status: np.ndarray) -> None:
        """See the picture, decide, and queue the decision for after the reaction time."""
        p = self.params
        cells, counts = self._picture(positions, status)
        seen = self._chains_of(cells, counts)
        dt = t_s - self._look_t
        previous = None
        if self._seen is not None and math.isfinite(dt) and dt > 0 and len(seen):
            before = self._estimated_previous(seen, self._seen, dt)
            lead = p.anticipation * (self.reaction + p.hand_lag)
            ahead = self._ahead(seen, np.hypot(*(seen - before).T) * (lead / dt))
            felt = (tuple(np.mean(self._felt, axis=0)) if self._felt else (0.0, 0.0))
            seen, previous = ahead, (ahead - (seen - before), dt, felt)
        self._seen = (cells, counts)
        self._look_t = t_s
        self._felt = []
        stat = np.full(len(seen), ACTIVE, dtype=np.int16)
        gx, gy = self.base.command(t_s, seen, stat, previous=previous)
        size = math.hypot(gx, gy)
        if size == 0 or self.limit == 0:
            aim = (0.0, 0.0)
        else:
            sd = math.radians(p.direction_sd) * self._skill(t_s)
            angle = math.atan2(gy, gx) + sd * self.rng.standard_normal()
            r = min(1.0, size / self.limit) * p.deflection
            aim = (r * math.cos(angle), r * math.sin(angle))
        # The first look is at the start picture, which a person sees before the trial starts
        # (the view waits for space): that decision is ready at once.
        self._pending.append((t_s + (self.reaction if self._looks else 0.0), aim))
        self._looks += 1

    def _ahead(self, points: np.ndarray, distance: np.ndarray, steps: int = 4) -> np.ndarray:
        """The points moved on by ``distance`` (m, each) down the route to the goal (the
        geodesic map's direction): where a person expects the swarm to be."""
        out = points.copy()
        for _ in range(steps):
            out += self.map.directions_at(out) * (distance / steps)[:, None]
        return out

    def _skill(self, t_s: float) -> float:
        p = self.params
        done = p.experience + self.trial - 1  # the participant's trials before this one
        learning = 1.0 + p.learning * math.exp(-done / p.learning_trials)
        fatigue = 1.0 + p.fatigue * (self.session_s + t_s) / 60.0
        return learning * fatigue

    # -- perception -------------------------------------------------------------------------

    def _picture(self, positions: np.ndarray, status: np.ndarray
                 ) -> tuple[np.ndarray, np.ndarray]:
        """The cells (ix, iy) that hold active chains and how many each, in the cells' order;
        with attention, only those near the main mass."""
        p = self.params
        h = p.cell * 1e-3
        on = np.asarray(positions, dtype=np.float64)[np.asarray(status) == ACTIVE]
        if len(on) == 0:
            return np.zeros((0, 2), dtype=np.int64), np.zeros(0, dtype=np.int64)
        idx = np.floor(on / h).astype(np.int64) + CELL_OFFSET  # >= 0 in any network
        keys, counts = np.unique(idx[:, 0] * CELL_SPAN + idx[:, 1], return_counts=True)
        cells = np.column_stack([keys // CELL_SPAN, keys % CELL_SPAN]) - CELL_OFFSET
        if p.attention > 0:
            main = cells[int(np.argmax(counts))]
            near = np.hypot(*(cells - main).T) * h <= p.attention * 1e-3
            cells, counts = cells[near], counts[near]
        return cells, counts

    def _chains_of(self, cells: np.ndarray, counts: np.ndarray) -> np.ndarray:
        """One chain at each cell's centre per chain counted there."""
        h = self.params.cell * 1e-3
        return np.repeat((cells + 0.5) * h, counts, axis=0)

    def _estimated_previous(self, seen: np.ndarray, before: tuple[np.ndarray, np.ndarray],
                            dt: float) -> np.ndarray:
        """Where each seen chain was dt ago, by the picture's motion: per vessel, the shift of
        the density along it (cross-correlation of the two profiles) and of its mass centre
        across it."""
        prev_seen = self._chains_of(*before)
        h = self.params.cell * 1e-3
        now_v = self._vessel_of(seen)
        then_v = self._vessel_of(prev_seen)
        shift = np.zeros((len(seen), 2))
        for k in np.unique(now_v):
            mine, theirs = seen[now_v == k], prev_seen[then_v == k]
            if len(theirs) == 0:
                continue
            o, ax, nm = self.origin[k], self.axis[k], self.normal[k]
            s_now, s_then = (mine - o) @ ax, (theirs - o) @ ax
            c_now, c_then = (mine - o) @ nm, (theirs - o) @ nm
            lo = min(s_now.min(), s_then.min())
            bins = max(1, int(math.ceil((max(s_now.max(), s_then.max()) - lo) / h)) + 1)
            a = np.bincount(((s_now - lo) / h).astype(np.int64), minlength=bins)[:bins]
            b = np.bincount(((s_then - lo) / h).astype(np.int64), minlength=bins)[:bins]
            corr = np.correlate(a.astype(float), b.astype(float), mode="full")
            lag = (int(np.argmax(corr)) - (bins - 1)) * h  # a shifted by lag matches b best
            step = lag * ax + (c_now.mean() - c_then.mean()) * nm
            shift[now_v == k] = step
        return seen - shift

    def _vessel_of(self, points: np.ndarray) -> np.ndarray:
        if len(points) == 0:
            return np.zeros(0, dtype=np.int64)
        iy, ix = self.map.nodes_of(points)
        return self.map.vessel[iy, ix].astype(np.int64)


# A cohort of simulated participants (swarm sweep --participants K): each draws its own limits
# around the fitted defaults, the spread between people (README, Autopilots: cohorts), and
# learns over its trials.
COHORT_LEARNING = 1.0  # a participant's first trial: twice the skilled direction error


def participant_settings(seed: int, number: int) -> dict[str, str]:
    """The operator settings of simulated participant ``number`` (1, 2, ...) of a cohort drawn
    with ``seed``: reaction time normal (SD 0.02 s, at least 0.05 s), hand lag, tremor and
    direction error log-normal (sigma 0.3, 0.4 and 0.3) around the defaults; learning
    COHORT_LEARNING over learning_trials."""
    d = OperatorParams()
    rng = np.random.default_rng([int(seed), OPERATOR_STREAM, 0x434F48, int(number)])
    values = {"reaction": max(0.05, d.reaction + 0.02 * rng.standard_normal()),
              "hand-lag": d.hand_lag * math.exp(0.3 * rng.standard_normal()),
              "tremor": d.tremor * math.exp(0.4 * rng.standard_normal()),
              "direction-sd": d.direction_sd * math.exp(0.3 * rng.standard_normal()),
              "learning": COHORT_LEARNING}
    return {k: f"{v:.4g}" for k, v in values.items()}
