"""The Falcon's haptic I/O loop: a thread near 1 kHz that reads the grip and renders the force.

Each cycle exchanges one command and one reply with the driver (``Falcon.exchange``), runs the
forward kinematics on the reply's encoders, debounces the buttons, follows the homing state and
computes the force for the next command; the latest grip state is published under a lock for
the major loop (``state``, ``take_commands``). The cycle is paced against absolute deadlines
(t0 + k ms); a cycle that runs late is followed at once by the next one (a short catch-up keeps
the average rate), but a lag of more than ``MAX_LAG_PERIODS`` is dropped rather than burst.

Safety, all checked where a command is built (``_gate``), so that no path skips them:
the force is zero with ``--haptics off``, before homing (and whenever homing is lost), when the
kinematics did not converge, when no reply has come for ``io_timeout_s`` (20 ms: the loop itself
stalled or the device went silent), and when the major loop has not called ``heartbeat`` for
``major_timeout_s`` (100 ms). Its magnitude never exceeds ``max_force_N`` (at most 9 N) and the
motor commands never leave +-MOTOR_LIMIT. The thread sends a zero-force packet when it stops,
for whatever reason; an exception in the loop ends it and is raised by ``check`` in the major
loop (a USB error as ``DeviceLostError``). The clock and sleep are injected, and ``step`` runs
one cycle without the thread, so every rule is tested in zero wall time.
"""

from __future__ import annotations

import math
import sys
import threading
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass

from swarmcli.device.falcon import kinematics
from swarmcli.device.falcon.codec import MOTOR_LIMIT, Command
from swarmcli.device.falcon.grip import (
    Debouncer,
    GripMapping,
    Homing,
    check_max_force,
    clamp_force,
    commands_of,
    guide_force,
    spring_force,
)
from swarmcli.device.falcon.motors import motor_commands
from swarmcli.errors import DeviceError, ParameterError, SwarmError

MODES = ("spring", "guide", "off")
ZERO3 = (0.0, 0.0, 0.0)
MAX_LAG_PERIODS = 5  # a loop further behind its deadlines than this restarts them from now
SWITCH_INTERVAL_S = 0.0005  # the GIL hand-over interval while the loop runs (default 5 ms)
RATE_WINDOW = 1000  # replies over which the loop rate is measured (about 1 s)


@dataclass(frozen=True)
class GripState:
    """What the I/O loop knows after its latest cycle (SI units, device frame)."""

    position_m: tuple[float, float, float]  # NaN until a reply's kinematics converged
    buttons: int  # debounced button bits
    force_N: tuple[float, float, float]  # the force of the last command sent
    homed: bool
    homed_bits: int  # arm 1 = 1, arm 2 = 2, arm 3 = 4
    loop_hz: float  # replies per second over the last ~1 s
    cycles: int  # commands sent
    replies: int
    no_reply: int  # cycles whose reply did not come within the exchange timeout
    watchdog: int  # commands sent with zero force because a watchdog had fired
    kinematics_ok: bool
    why_zero: str  # why the force is zero ("" while a force is rendered)
    homing_message: str

    def to_dict(self) -> dict:
        return {"homed": self.homed, "homed_bits": self.homed_bits,
                "position_m": [_finite(v) for v in self.position_m], "buttons": self.buttons,
                "force_N": list(self.force_N), "loop_hz": round(self.loop_hz, 1),
                "cycles": self.cycles, "replies": self.replies, "no_reply": self.no_reply,
                "watchdog": self.watchdog, "kinematics_ok": self.kinematics_ok,
                "why_zero": self.why_zero, "homing": self.homing_message}


def _finite(v: float) -> float | None:
    return float(v) if math.isfinite(v) else None


def check_mode(mode: str) -> str:
    if mode not in MODES:
        raise ParameterError(f"--haptics {mode!r}; allowed: {', '.join(MODES)}")
    return mode


class HapticLoop:
    """The I/O loop of one open ``Falcon`` (see the module docstring)."""

    def __init__(self, falcon, *, mode: str = "spring", max_force_N: float = 4.0,
                 mapping: GripMapping | None = None, rate_hz: float = 1000.0,
                 major_timeout_s: float | None = 0.1, io_timeout_s: float = 0.02,
                 debounce_s: float = 0.02, exchange_timeout_s: float = 0.01,
                 guide_strength: float = 0.5, record: bool = False,
                 clock: Callable[[], float] = time.perf_counter,
                 sleep: Callable[[float], None] = time.sleep):
        if not (math.isfinite(rate_hz) and 10.0 <= rate_hz <= 5000.0):
            raise ParameterError(f"I/O loop rate = {rate_hz!r} Hz; allowed: 10 to 5000 Hz")
        self.falcon = falcon
        self.mode = check_mode(mode)
        self.max_force_N = check_max_force(max_force_N)
        self.mapping = mapping or GripMapping(1.0)
        self.period_s = 1.0 / rate_hz
        self.major_timeout_s, self.io_timeout_s = major_timeout_s, io_timeout_s
        self.exchange_timeout_s, self.guide_strength = exchange_timeout_s, guide_strength
        self.clock, self.sleep = clock, sleep
        self._lock = threading.Lock()
        self._homing = Homing()
        self._debounce = Debouncer(debounce_s)
        self._commands: list[str] = []
        self._guide: tuple[float, ...] = (0.0, 0.0)
        self._major_seen: float | None = None
        self._last_reply: float | None = None
        self._position = (math.nan,) * 3
        self._kin_ok = False
        self._encoders: tuple[int, int, int] | None = None
        self._fk_ok = False  # whether the forward kinematics of ``_encoders`` converged
        self._next: tuple[tuple[float, float, float], tuple[int, int, int]] | None = None
        self._sent = ZERO3
        self._why = "no reply yet"
        self._times: deque = deque(maxlen=RATE_WINDOW)
        self.cycle_starts: list[float] | None = [] if record else None
        self.cycles = self.replies = self.no_reply = self.watchdog = 0
        self.max_motor = 0  # the largest |motor command| sent (for tests and the probe)
        self._error: BaseException | None = None
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._switch: float | None = None

    # -- called from the major loop -----------------------------------------------------------

    def heartbeat(self) -> None:
        """The major loop is alive: forces may be rendered for the next ``major_timeout_s``."""
        with self._lock:
            self._major_seen = self.clock()

    def set_guide(self, deflection: tuple[float, ...]) -> None:
        """Where ``guide`` pulls: the autopilot's gradient as a deflection in the unit disc
        (u, v), or in the unit ball (u, v, w) in a 3-D network (``falcon3d``)."""
        d = tuple(float(c) for c in deflection)
        size = math.hypot(*d)
        if not math.isfinite(size):
            d = (0.0,) * len(d)
        elif size > 1.0:
            d = tuple(c / size for c in d)
        with self._lock:
            self._guide = d

    def state(self) -> GripState:
        with self._lock:
            return self._state()

    def take_commands(self) -> list[str]:
        """The commands of button presses since the last call."""
        with self._lock:
            out, self._commands = self._commands, []
            return out

    def check(self) -> None:
        """Raise what stopped the loop: DeviceLostError as it is, anything else as a
        DeviceError (the session ends with exit code 3)."""
        e = self._error
        if e is None:
            return
        if isinstance(e, SwarmError):
            raise e
        raise DeviceError(f"the Falcon's haptic loop failed ({type(e).__name__}: {e}); forces "
                          "are off") from e

    @property
    def running(self) -> bool:
        return self._thread is not None and self._thread.is_alive()

    # -- one cycle ----------------------------------------------------------------------------

    def _gate(self, now: float) -> tuple[tuple[float, float, float], tuple[int, int, int]]:
        """The force and motor commands to send now: zero unless every condition holds."""
        why = ""
        if self.mode == "off":
            why = "haptics off"
        elif self._last_reply is None:
            why = "no reply yet"
        elif not self._homing.ready:
            why = "not homed"
        elif not self._kin_ok or self._next is None:
            why = "kinematics did not converge"
        elif now - self._last_reply > self.io_timeout_s:
            why = f"no reply for {(now - self._last_reply) * 1e3:.0f} ms"
        elif self.major_timeout_s is not None and (
                self._major_seen is None or now - self._major_seen > self.major_timeout_s):
            why = "major loop stalled" if self._major_seen is not None else "major loop idle"
        if why.startswith(("no reply for", "major loop stalled")):
            self.watchdog += 1
        self._why = why
        if why:
            return ZERO3, (0, 0, 0)
        assert self._next is not None  # the chain above sets why when it is None
        force, motors = self._next
        if max(abs(m) for m in motors) > MOTOR_LIMIT or math.fsum(f * f for f in force) > (
                self.max_force_N ** 2) * (1 + 1e-9):  # cannot happen; never send it if it does
            self._why = "force out of range"
            return ZERO3, (0, 0, 0)
        return force, motors

    def step(self) -> bool:
        """One cycle: send a command, read the reply, prepare the next force. False when no
        reply came within the exchange timeout. Raises what the driver raises."""
        now = self.clock()
        with self._lock:
            force, motors = self._gate(now)
            command = Command(motors, self._homing.leds, self._homing.homing_bit)
            self._sent = force
            self.cycles += 1
            self.max_motor = max(self.max_motor, *(abs(m) for m in motors))
        if self.cycle_starts is not None:
            self.cycle_starts.append(now)
        reply = self.falcon.exchange(command, timeout_s=self.exchange_timeout_s)
        t = self.clock()
        if reply is None:
            with self._lock:
                self.no_reply += 1
            return False
        if reply.encoders == self._encoders:
            position, ok = self._position, self._fk_ok  # the grip did not move: the same answer
        else:
            position, ok = self._position, False  # on failure the last position stays published
            # from the last good position (the one published), whatever failed since; before
            # the first one, from the solver's seeds
            guess = None if math.isnan(self._position[0]) else self._position
            try:
                position = kinematics.forward_xyz(reply.encoders, guess=guess)
                ok = True
            except kinematics.KinematicsError:
                pass  # encoders no pose produces: zero force until a reply that one does
        self._encoders, self._fk_ok = reply.encoders, ok
        with self._lock:
            self._last_reply = t
            self.replies += 1
            self._times.append(t)
            self._homing.update(reply.homed)
            pressed = self._debounce.update(reply.buttons, t)
            if pressed:
                self._commands.extend(commands_of(pressed))
            self._position = position
            guide = self._guide
        nxt = self._render(position, guide) if ok else None
        with self._lock:
            self._kin_ok, self._next = ok and nxt is not None, nxt
        return True

    def _render(self, p: tuple[float, float, float], guide: tuple[float, ...]):
        """The force of the current mode at p, clamped, and its motor commands."""
        if self.mode == "off":
            return ZERO3, (0, 0, 0)
        if self.mode == "guide":
            force = guide_force(p, self.max_force_N, self.mapping, guide, self.guide_strength)
        else:
            force = spring_force(p, self.max_force_N, self.mapping.centre_m,
                                 self.mapping.half_range_m)
        force = clamp_force(force, self.max_force_N)
        try:
            motors = motor_commands(p, force)
        except kinematics.KinematicsError:
            return None
        return force, motors  # ints already (motors.motor_commands)

    def _state(self) -> GripState:
        times = self._times
        hz = 0.0
        if len(times) >= 2 and times[-1] > times[0]:
            hz = (len(times) - 1) / (times[-1] - times[0])
        return GripState(self._position, self._debounce.state, self._sent, self._homing.homed,
                         self._homing.homed_bits, hz, self.cycles, self.replies, self.no_reply,
                         self.watchdog, self._kin_ok, self._why, self._homing.message)

    # -- the thread ---------------------------------------------------------------------------

    def run(self) -> None:
        """Cycles at the loop rate until ``stop``; always ends with a zero-force packet."""
        period = self.period_s
        deadline = self.clock()
        try:
            while not self._stop.is_set():
                self.step()
                deadline += period
                now = self.clock()
                if now - deadline > MAX_LAG_PERIODS * period:
                    deadline = now  # far behind (a stall): start again, do not burst
                elif deadline > now:
                    self.sleep(deadline - now)
        except BaseException as e:  # reported to the major loop by check()
            self._error = e
        finally:
            self._send_zero()

    def _send_zero(self) -> None:
        with self._lock:
            self._sent, self._next = ZERO3, None
            self._why = "stopped"
        try:
            self.falcon.send_zero()
        except Exception:  # noqa: S110 - the device is gone: nothing can be sent any more
            pass

    def start(self) -> HapticLoop:
        if self._thread is not None:
            return self
        self._stop.clear()
        self._switch = sys.getswitchinterval()
        # The loop needs the GIL every millisecond; the default 5 ms hand-over would let the
        # major loop's Python code hold it for several periods.
        sys.setswitchinterval(min(self._switch, SWITCH_INTERVAL_S))
        self._thread = threading.Thread(target=self.run, name="swarm-falcon-io", daemon=True)
        self._thread.start()
        return self

    def stop(self, timeout_s: float = 1.0) -> None:
        """Stop the thread (it sends zero force as it ends); idempotent."""
        self._stop.set()
        thread, self._thread = self._thread, None
        if thread is not None:
            thread.join(timeout_s)
            if thread.is_alive():  # stuck in the driver: at least try to zero the motors
                self._send_zero()
        if self._switch is not None:
            sys.setswitchinterval(self._switch)
            self._switch = None

    def __enter__(self) -> HapticLoop:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()
