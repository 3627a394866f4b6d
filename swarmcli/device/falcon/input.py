"""The Falcon as a live-loop input (``--input falcon``) and its twin without hardware (mock).

Entering the input opens the device (through ``SWARM_USB_BACKEND`` when set), makes sure its
firmware runs (loading ``--firmware`` / ``$SWARM_FALCON_FIRMWARE`` only if it does not) and
starts the haptic I/O loop; leaving it stops the loop and closes the device, each of which sends
a zero-force packet. The live loop calls ``poll`` once per major step: that is the loop's
heartbeat (forces stop 100 ms after the last one), the grip's x, y become the gradient (zero
until the device is homed), and debounced button presses become commands (the centre or
forward button starts and stops a trial, plus drops a marker, minus pauses). ``observe(sim)``
feeds the ``guide`` force with the default autopilot's choice for the running trial.

The mock is the same input on the fake USB Falcon of ``fake.py``: firmware not running, so the
driver loads a synthetic image; homing completes after 0.3 s of simulated time; the grip rests
at the centre, the centre button is held from 0.6 to 0.9 s (starting the trial), then the
grip moves up and to the right and circles there, as an operator steering upward would.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from contextlib import ExitStack
from dataclasses import dataclass
from typing import TYPE_CHECKING

from swarmcli.device.falcon.grip import (
    BUTTON_CENTRE,
    DEFAULT_MAX_FORCE_N,
    GripMapping,
    check_max_force,
)
from swarmcli.device.falcon.haptics import GripState, HapticLoop, check_mode
from swarmcli.device.inputs import Input, RawInput
from swarmcli.errors import DeviceError

if TYPE_CHECKING:
    from swarmcli.core.control.autopilots import Controller
    from swarmcli.device.falcon.driver import Falcon

MOCK_HOMING_COMMANDS = 300  # commands with the homing bit before the fake reports homed
MOCK_PRESS_S = (0.6, 0.9)  # when the mock's centre button is held (simulated seconds)


@dataclass(frozen=True)
class HapticSettings:
    """The options of ``swarm steer`` for a Falcon: force model, force limit, firmware, which."""

    mode: str = "spring"
    max_force_N: float = DEFAULT_MAX_FORCE_N
    firmware: str | None = None  # a firmware image to load if none runs ($SWARM_FALCON_FIRMWARE)
    falcon: str | None = None  # INDEX (0, 1, ...) or SERIAL; None: the first found

    def __post_init__(self) -> None:
        check_mode(self.mode)
        object.__setattr__(self, "max_force_N", check_max_force(self.max_force_N))

    def selector(self) -> tuple[int, str | None]:
        """(index, serial) for ``Falcon.open``."""
        if self.falcon is None or self.falcon == "":
            return 0, None
        if self.falcon.isdigit():
            return int(self.falcon), None
        return 0, self.falcon


def open_falcon(settings: HapticSettings, backend=None) -> Falcon:
    """Open the Falcon the settings select (``backend`` None: SWARM_USB_BACKEND or pyusb)."""
    from swarmcli.device.falcon.driver import Falcon

    index, serial = settings.selector()
    return Falcon.open(index=index, serial=serial, backend=backend)


def ensure_firmware(falcon, settings: HapticSettings) -> str:
    """'running' if the firmware runs already, else what was loaded (the driver's answer)."""
    return falcon.ensure_firmware(settings.firmware)


class FalconInput(Input):
    """A Falcon driving the live loop (see the module docstring); a context manager."""

    kind = "falcon"
    interactive = True
    default_trials: int | None = None  # trials until the operator quits
    start_hint = "press the grip's centre button to start trial 1"
    keys_help = "grip: centre/forward start/stop  plus mark  minus pause  Ctrl-C quit"

    def __init__(self, limit_T_per_m: float, settings: HapticSettings = HapticSettings(), *,
                 backend=None, prepare: Callable | None = None, **loop_options):
        self.limit = float(limit_T_per_m)
        self.settings = settings
        self.mapping = GripMapping(self.limit)
        self._backend = backend
        self._prepare = prepare or (lambda falcon: ensure_firmware(falcon, settings))
        self._loop_options = loop_options
        self.loop: HapticLoop | None = None
        self.falcon: Falcon | None = None
        self.firmware = ""
        self._stack: ExitStack | None = None
        self._polled: GripState | None = None
        self._controller: Controller | None = None
        self._sim = None
        self._sim_t = -math.inf

    @property
    def peak_T_per_m(self) -> float:
        return self.limit

    # -- device -------------------------------------------------------------------------------

    def preflight(self, find: Callable[[], list] | None = None) -> None:
        """Raise now (before a session is set up) if the selected Falcon is not connected or
        not accessible; opening it would fail the same way."""
        from swarmcli.device.falcon import transport
        from swarmcli.errors import DeviceNotFoundError, DevicePermissionError

        found = (find or (lambda: transport.find_falcons(self._backend)))()
        index, serial = self.settings.selector()
        chosen = [f for f in found if f.serial == serial] if serial else found[index:index + 1]
        if not chosen:
            what = (f"with serial {serial!r}" if serial else
                    f"with index {index}" if found else "")
            raise DeviceNotFoundError(
                f"no Novint Falcon {what + ' ' if what else ''}found (USB "
                f"{transport.VID:04x}:{transport.PID:04x}; {len(found)} connected); check the "
                "cable and the power supply")
        if not getattr(chosen[0], "accessible", True):
            raise DevicePermissionError(transport.permission_message(chosen[0].where))

    def __enter__(self) -> FalconInput:
        with ExitStack() as stack:
            self.falcon = open_falcon(self.settings, self._backend)
            stack.callback(self.falcon.close)  # last: a zero-force packet, then release
            self.firmware = self._prepare(self.falcon)
            self.loop = HapticLoop(self.falcon, mode=self.settings.mode,
                                   max_force_N=self.settings.max_force_N, mapping=self.mapping,
                                   **self._loop_options)
            stack.callback(self.loop.stop)  # first: the thread ends with a zero-force packet
            self.loop.start()
            self._stack = stack.pop_all()
        return self

    def __exit__(self, *exc: object) -> None:
        stack, self._stack = self._stack, None
        if stack is not None:
            stack.close()

    def describe(self) -> str:
        """One line for the operator: which device, firmware, force model."""
        info = getattr(self.falcon, "info", None)
        serial = f" {info.serial}" if info is not None and info.serial else ""
        force = ("forces off" if self.settings.mode == "off" else
                 f"haptics {self.settings.mode}, at most {self.settings.max_force_N:g} N")
        return f"{self.kind}{serial}: firmware {self.firmware}; {force}"

    # -- the live loop's side -----------------------------------------------------------------

    def _running_loop(self) -> HapticLoop:
        if self.loop is None:
            raise DeviceError("the Falcon input is used before it was opened")
        return self.loop

    def poll(self, trial_t_s: float = 0.0) -> tuple[tuple[float, float], list[str]]:
        """The gradient (T/m) of the grip's x, y and the button commands since the last poll
        (the grip keeps its own time); raises DeviceError (DeviceLostError on unplug) if the
        I/O loop stopped."""
        loop = self._running_loop()
        loop.heartbeat()
        loop.check()
        state = loop.state()
        self._polled = state
        commands = loop.take_commands()
        if not (state.homed and state.kinematics_ok):
            return (0.0, 0.0), commands
        return self.mapping.gradient(state.position_m), commands

    def raw_input(self) -> RawInput:
        """The grip as polled for this frame: position (m), debounced buttons, force sent (N)."""
        state = self._polled if self._polled is not None else self._running_loop().state()
        p, f = state.position_m, state.force_N
        return RawInput((p[0], p[1], p[2]), int(state.buttons), (f[0], f[1], f[2]))

    def observe(self, sim) -> None:
        """Guide mode: pull toward the default autopilot's command for the running trial."""
        if self.settings.mode != "guide" or self.loop is None:
            return
        from swarmcli.core.control.autopilots import DEFAULT_AUTOPILOT, make_controller

        if sim is not self._sim:
            self._controller = make_controller(DEFAULT_AUTOPILOT)
            self._controller.reset(sim.raster, sim.goal, sim.params.gradient_limit_T_per_m)
            self._sim, self._sim_t = sim, -math.inf
        advancing = sim.time_s > self._sim_t  # the first look at a new trial counts
        self._sim_t = sim.time_s
        if sim.finished or not advancing:  # stopped or paused: only the spring
            self.loop.set_guide((0.0, 0.0))
            return
        assert self._controller is not None  # made above for a new sim, kept with self._sim
        gx, gy = self._controller.command(sim.time_s, sim.positions, sim.status)
        limit = sim.params.gradient_limit_T_per_m
        self.loop.set_guide((gx / limit, gy / limit) if limit > 0 else (0.0, 0.0))


# -- the mock -------------------------------------------------------------------------------


def mock_trajectory(t_s: float) -> tuple[float, float, float]:
    """The mock grip (m): at the centre until the trial starts, then up-right and circling."""
    from swarmcli.device.falcon.kinematics import WORKSPACE_CENTRE_M

    cx, cy, cz = WORKSPACE_CENTRE_M
    t = t_s - MOCK_PRESS_S[1]
    if t <= 0:
        return (cx, cy, cz)
    s = min(1.0, t / 0.8)
    ease = s * s * (3 - 2 * s)  # smoothstep: no jump at the start
    a = 2 * math.pi * 0.5 * t
    x = cx + ease * (0.012 + 0.006 * math.cos(a))
    y = cy + ease * (0.032 + 0.006 * math.sin(a))
    return (x, y, cz + 0.004 * math.sin(0.7 * a))


def mock_buttons(t_s: float) -> int:
    return BUTTON_CENTRE if MOCK_PRESS_S[0] <= t_s < MOCK_PRESS_S[1] else 0


def mock_backend(**options):
    """A fake USB Falcon playing the mock operator (options go to ``fake.get_backend``)."""
    from swarmcli.device.falcon import fake

    kw = dict(devices=1, firmware_running=False, trajectory=mock_trajectory,
              buttons=mock_buttons, homing_after=MOCK_HOMING_COMMANDS)
    kw.update(options)
    return fake.get_backend(**kw)


def load_mock_firmware(falcon, settings: HapticSettings) -> str:
    """The fake starts without firmware: load --firmware if given, else a synthetic image."""
    from swarmcli.device.falcon import firmware

    if falcon.firmware_running():
        return "running"
    path = firmware.firmware_path(settings.firmware)
    image = (firmware.load_image(path) if path is not None else
             firmware.validate_image(firmware.synthetic_image(), "<synthetic image>"))
    falcon.load_firmware(image)
    return f"loaded {image.name or 'synthetic image'} ({len(image.data)} bytes)"


class MockFalconInput(FalconInput):
    """``--input mock``: the Falcon input on the fake backend; one trial unless --trials."""

    kind = "mock"
    default_trials = 1

    def __init__(self, limit_T_per_m: float, settings: HapticSettings = HapticSettings(),
                 **loop_options):
        super().__init__(limit_T_per_m, settings, backend=mock_backend(),
                         prepare=lambda falcon: load_mock_firmware(falcon, settings),
                         **loop_options)

    def preflight(self, find: Callable[[], list] | None = None) -> None:
        """The fake Falcon is always there."""
