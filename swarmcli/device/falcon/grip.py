"""The Falcon grip as an operator input: position -> gradient, debounced buttons, homing, forces.

Pure and clock-free: the haptic loop (``haptics.py``) feeds these objects one reply at a time
with its own (injectable) time stamps, so every rule here is tested without a device.

- ``GripMapping``: grip x, y within ``half_range_m`` (5 cm) of the workspace centre map linearly
  to the gradient; full deflection (at or beyond the edge, any direction) is the gradient
  limit; z is ignored, as in the paper. A small dead zone around the centre keeps a grip that
  rests near the neutral point from steering; outside it the map is rescaled so that it stays
  continuous and still reaches the limit at the edge.
- ``Debouncer``: a button's new state counts once the raw bit has held it for ``stable_s``;
  press edges of the debounced state become commands (``BUTTON_COMMANDS``).
- ``Homing``: LEDs red until all three arms report homed, then green; the homing bit is sent
  until all arms are homed; ``ready`` (forces allowed) only while all are homed.
- ``spring_force`` / ``guide_force``: the Cartesian force to render, never larger than the
  configured maximum.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

from swarmcli.device.falcon.codec import LED_GREEN, LED_RED
from swarmcli.device.falcon.kinematics import WORKSPACE_CENTRE_M, WORKSPACE_HALF_M
from swarmcli.errors import ParameterError

# Buttons of the standard four-button grip (fact sheet section 5) and what a press does.
BUTTON_PLUS, BUTTON_FORWARD, BUTTON_CENTRE, BUTTON_MINUS = 0x01, 0x02, 0x04, 0x08
BUTTON_COMMANDS = {BUTTON_CENTRE: "toggle", BUTTON_FORWARD: "toggle", BUTTON_PLUS: "marker",
                   BUTTON_MINUS: "pause"}
BUTTON_MASK = 0x0F

MAX_FORCE_CAP_N = 9.0  # the Falcon's peak force (spec sheet: > 8.9 N); nothing above is allowed
DEFAULT_MAX_FORCE_N = 4.0  # the paper's spring: 3-4 N at the edge of the workspace
HOMING_HELP = "move the grip all the way out, then push it straight all the way in"


def check_max_force(max_force_N: float) -> float:
    """The configured force limit as a float; ParameterError (exit 2) unless 0..9 N."""
    try:
        value = float(max_force_N)
    except (TypeError, ValueError):
        raise ParameterError(f"max-force = {max_force_N!r}; allowed: a number from 0 to "
                             f"{MAX_FORCE_CAP_N:g} N") from None
    if not (math.isfinite(value) and 0.0 <= value <= MAX_FORCE_CAP_N):
        raise ParameterError(f"max-force = {max_force_N!r} N; allowed: 0 to "
                             f"{MAX_FORCE_CAP_N:g} N (the Falcon's peak force)")
    return value


@dataclass(frozen=True)
class GripMapping:
    """Grip position (m, device frame) -> gradient (T/m): x right -> gx, y up -> gy."""

    limit_T_per_m: float
    centre_m: tuple[float, float, float] = WORKSPACE_CENTRE_M
    half_range_m: float = WORKSPACE_HALF_M
    dead_zone: float = 0.05  # fraction of the half range around the centre that commands 0

    def __post_init__(self) -> None:
        if not (math.isfinite(self.limit_T_per_m) and self.limit_T_per_m >= 0):
            raise ParameterError(f"gradient limit = {self.limit_T_per_m!r} T/m; allowed: >= 0")
        if not (math.isfinite(self.half_range_m) and self.half_range_m > 0):
            raise ParameterError(f"half range = {self.half_range_m!r} m; allowed: > 0")
        if not 0.0 <= self.dead_zone < 1.0:
            raise ParameterError(f"dead zone = {self.dead_zone!r}; allowed: 0 to < 1")

    def deflection(self, position_m: Sequence[float]) -> tuple[float, float]:
        """(u, v): the grip's x, y offset as a fraction of the half range, in the unit disc,
        dead zone applied; (0, 0) for a position that is not finite."""
        x, y = float(position_m[0]), float(position_m[1])
        u = (x - self.centre_m[0]) / self.half_range_m
        v = (y - self.centre_m[1]) / self.half_range_m
        size = math.hypot(u, v)
        if not math.isfinite(size) or size <= self.dead_zone:
            return (0.0, 0.0)
        scaled = min(1.0, (size - self.dead_zone) / (1.0 - self.dead_zone))
        return (u / size * scaled, v / size * scaled)

    def gradient(self, position_m: Sequence[float]) -> tuple[float, float]:
        """The commanded gradient (gx, gy) in T/m, at most the limit in magnitude."""
        u, v = self.deflection(position_m)
        return (u * self.limit_T_per_m, v * self.limit_T_per_m)

    def position_of(self, deflection: Sequence[float], z_m: float | None = None
                    ) -> tuple[float, float, float]:
        """The grip position that commands a deflection (u, v) (inverse of ``deflection``)."""
        u, v = float(deflection[0]), float(deflection[1])
        size = math.hypot(u, v)
        if size > 1.0:
            u, v, size = u / size, v / size, 1.0
        r = 0.0 if size == 0 else (self.dead_zone + size * (1.0 - self.dead_zone)) / size
        c = self.centre_m
        return (c[0] + u * r * self.half_range_m, c[1] + v * r * self.half_range_m,
                c[2] if z_m is None else z_m)


class Debouncer:
    """Debounced button bits: a change counts once the raw bits have held it ``stable_s``."""

    def __init__(self, stable_s: float = 0.02, mask: int = BUTTON_MASK):
        if not (math.isfinite(stable_s) and stable_s >= 0):
            raise ParameterError(f"debounce time = {stable_s!r} s; allowed: >= 0")
        self.stable_s, self.mask = float(stable_s), int(mask)
        self.state = 0  # the debounced bits
        self._since: dict[int, float] = {}  # bit -> when the raw bit first differed

    def update(self, raw: int, t_s: float) -> int:
        """Feed one raw reading taken at ``t_s``; returns the bits newly pressed (0 -> 1)."""
        raw &= self.mask
        pressed = 0
        bit = 1
        while bit <= self.mask:
            if bit & self.mask:
                differs = bool(raw & bit) != bool(self.state & bit)
                if not differs:
                    self._since.pop(bit, None)
                else:
                    since = self._since.setdefault(bit, t_s)
                    if t_s - since >= self.stable_s:
                        self.state ^= bit
                        self._since.pop(bit)
                        if self.state & bit:
                            pressed |= bit
            bit <<= 1
        return pressed


def commands_of(pressed: int) -> list[str]:
    """The live-loop commands of newly pressed button bits, lowest bit first."""
    return [BUTTON_COMMANDS[b] for b in sorted(BUTTON_COMMANDS) if pressed & b]


class Homing:
    """The homing procedure's state: which LEDs and whether to send the homing bit."""

    def __init__(self) -> None:
        self.homed_bits = 0
        self.homed = False
        self.lost = 0  # times homing was lost after it had been complete

    def update(self, homed_bits: int) -> None:
        """Take the per-arm homed bits of one reply (arm 1 = 1, arm 2 = 2, arm 3 = 4)."""
        self.homed_bits = int(homed_bits) & 7
        now = self.homed_bits == 7
        if self.homed and not now:
            self.lost += 1
        self.homed = now

    @property
    def leds(self) -> int:
        return LED_GREEN if self.homed else LED_RED

    @property
    def homing_bit(self) -> bool:
        return not self.homed

    @property
    def ready(self) -> bool:
        """Forces allowed: every arm homed (encoders absolute, kinematics meaningful)."""
        return self.homed

    @property
    def message(self) -> str:
        if self.homed:
            return "homed: ready"
        arms = [str(k + 1) for k in range(3) if not self.homed_bits & (1 << k)]
        return f"not homed (arm{'s' * (len(arms) > 1)} {', '.join(arms)}): {HOMING_HELP}"


def clamp_force(force: Sequence[float], max_force_N: float) -> tuple[float, float, float]:
    """The force scaled down to at most ``max_force_N`` in magnitude; zero if not finite."""
    fx, fy, fz = (float(f) for f in force)
    size = math.hypot(fx, fy, fz)
    if not math.isfinite(size):
        return (0.0, 0.0, 0.0)
    if size > max_force_N:
        s = max_force_N / size
        return (fx * s, fy * s, fz * s)
    return (fx, fy, fz)


def spring_force(position_m: Sequence[float], max_force_N: float,
                 neutral_m: Sequence[float] = tuple(WORKSPACE_CENTRE_M),
                 half_range_m: float = WORKSPACE_HALF_M) -> tuple[float, float, float]:
    """A linear spring toward ``neutral_m``: ``max_force_N`` at ``half_range_m`` from it, and
    never more (farther out it stays at the maximum, still pointing to the neutral point)."""
    k = max_force_N / half_range_m
    return clamp_force([k * (n - p) for p, n in zip(position_m, neutral_m, strict=True)],
                       max_force_N)


def guide_force(position_m: Sequence[float], max_force_N: float, mapping: GripMapping,
                guide: Sequence[float], strength: float = 0.5) -> tuple[float, float, float]:
    """The spring with its neutral point moved toward the autopilot's choice.

    ``guide`` is the autopilot's gradient as a deflection (u, v) in the unit disc, or (u, v,
    w) in the unit ball for a 3-D mapping (``falcon3d.GripMapping3D``, which places w on the
    grip's z); the spring pulls toward the grip position that commands ``strength`` times it,
    so following the pull steers the way the autopilot would, more gently. The total stays
    within ``max_force_N``.
    """
    g = tuple(strength * float(c) for c in guide)
    if not all(math.isfinite(v) for v in g):
        g = (0.0,) * len(g)
    neutral = mapping.position_of(g)
    return spring_force(position_m, max_force_N, neutral, mapping.half_range_m)
