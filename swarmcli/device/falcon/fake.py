"""A fake Novint Falcon for tests, CI and ``--input mock``: a pyusb backend emulating FTDI + DSP.

Use it like any pyusb backend (``usb.core.find(backend=get_backend())``), or from outside the
process with ``SWARM_USB_BACKEND=swarmcli.device.falcon.fake:get_backend`` (firmware not loaded,
so a load with a synthetic image runs) or ``...fake:running_backend`` (firmware already running,
homed, grip circling slowly). The real driver code runs unchanged against it.

Everything is deterministic: no sleeps, no threads, simulated time advances 1 ms per command the
running firmware receives, and fault options fire on exact counts. ``backend.devices[i]`` is the
i-th emulated Falcon (fake_dsp.FakeFalcon) with what it saw: ``commands`` (decoded Command list),
``replies`` (Reply list), ``uploads`` (firmware images received), ``state``, ``resets``,
``handshake_requests``, ``baud``, ``latency_ms``, ``dtr``.
"""

from __future__ import annotations

import math
import sys
from collections.abc import Callable
from dataclasses import dataclass

from swarmcli.device.falcon.fake_ftdi import FakeBackend

ALWAYS = sys.maxsize  # a count option that never runs out
HANDSHAKE_MODES = ("normal", "leading_zero", "split", "never")
BUSY_MODES = (False, "process", "kernel")


@dataclass(frozen=True)
class FakeOptions:
    """Every option of the fake Falcon (see get_backend for their meaning)."""

    devices: int = 1
    serials: tuple[str, ...] | None = None
    firmware_running: bool = False
    homed: bool = False
    trajectory: Callable[[float], tuple[float, float, float]] | None = None
    buttons: Callable[[float], int] | None = None
    homing_after: int = 0
    # USB faults
    permission_denied: bool = False
    busy: bool | str = False
    unplug_after: int | None = None
    # runtime faults
    silent_after: int | None = None
    drop_every: int = 0
    corrupt_every: int = 0
    garbage_every: int = 0
    split_every: int = 0
    merge_every: int = 0
    # boot loader behaviour and faults
    handshake: str = "normal"
    handshake_after: int = 0
    autobaud_reply: bytes = b"A"
    cts_after_autobaud: bool = True
    echo_mismatch: int = 0
    echo_mismatch_at: int = 40
    never_start: int = 0
    require_sha256: str | None = None
    seed: int = 0

    def __post_init__(self):
        if not isinstance(self.devices, int) or not 0 <= self.devices <= 16:
            raise ValueError(f"devices={self.devices!r}: 0..16 emulated Falcons")
        serials = self.serials
        if serials is None:
            serials = tuple(f"FAKE{i + 1:04d}" for i in range(self.devices))
        serials = tuple(str(s) for s in serials)
        if len(serials) != self.devices or len(set(serials)) != len(serials):
            raise ValueError(f"serials={serials!r}: {self.devices} distinct serial numbers needed")
        object.__setattr__(self, "serials", serials)
        busy = "process" if self.busy is True else self.busy
        if busy not in BUSY_MODES:
            raise ValueError(f"busy={self.busy!r}: one of False, True/'process', 'kernel'")
        object.__setattr__(self, "busy", busy)
        if self.handshake not in HANDSHAKE_MODES:
            raise ValueError(f"handshake={self.handshake!r}: one of {', '.join(HANDSHAKE_MODES)}")
        for name in ("echo_mismatch", "never_start"):  # True = every upload, False = none
            value = getattr(self, name)
            if isinstance(value, bool):
                object.__setattr__(self, name, ALWAYS if value else 0)
        counts = ("homing_after", "drop_every", "corrupt_every", "garbage_every", "split_every",
                  "merge_every", "handshake_after", "echo_mismatch", "echo_mismatch_at",
                  "never_start")
        for name in counts + ("unplug_after", "silent_after"):
            value = getattr(self, name)
            if value is None and name in ("unplug_after", "silent_after"):
                continue
            if isinstance(value, bool) or not isinstance(value, int) or value < 0:
                raise ValueError(f"{name}={value!r}: a count >= 0")
        if not isinstance(self.autobaud_reply, bytes) or not self.autobaud_reply.endswith(b"A"):
            raise ValueError(f"autobaud_reply={self.autobaud_reply!r}: bytes ending in b'A'")


def get_backend(**options) -> FakeBackend:
    """A fresh fake backend; keyword options are the fields of FakeOptions.

    devices, serials: how many Falcons and their serial numbers (default FAKE0001, ...).
    firmware_running: start with the firmware already running (no load needed).
    homed: start homed; otherwise homing_after commands with the homing bit are answered
        unhomed, then all three arms report homed. Until homed, encoders count from the
        power-on position, as on the real device.
    trajectory(t_s) -> (x, y, z) m: the grip path (default: still at the workspace centre);
        buttons(t_s) -> int: the grip buttons (low 4 bits).
    permission_denied: open fails with EACCES. busy: claim fails with EBUSY; 'kernel' means a
        kernel driver is bound (detaching it frees the interface), True/'process' means another
        program holds it.
    unplug_after=N: after N commands answered, the device disappears (ENODEV on every call).
    silent_after=N: after N commands the firmware stops answering.
    drop_every, corrupt_every, garbage_every, split_every, merge_every = k: every k-th reply is
        dropped, has an invalid byte, is preceded by junk, arrives in two reads, or is held back
        and sent together with the next reply.
    handshake: 'normal', 'leading_zero' (00 0A 44 2C 0D), 'split' (two reads) or 'never';
        handshake_after=k: the first k handshake requests get no answer.
    autobaud_reply: the loader's answer to 'A' (b'A', or b'\\x13A' as some loaders send).
    cts_after_autobaud: raise CTS in the modem status after the auto-baud byte.
    echo_mismatch=k: the first k uploads echo one wrong byte (at offset echo_mismatch_at);
        True = every upload. never_start=k: the first k uploads finish but the program never
        answers; True = never. require_sha256: start only an image with this SHA-256.
    seed: seed of the junk and split positions.
    """
    return FakeBackend(FakeOptions(**options))


def circle_trajectory(radius_m: float = 0.02, period_s: float = 4.0):
    """A grip path around the workspace centre in the x-y plane (for demos and --input mock)."""

    def position(t: float) -> tuple[float, float, float]:
        a = 2 * math.pi * t / period_s
        return (radius_m * math.cos(a), radius_m * math.sin(a), 0.125)

    return position


def running_backend() -> FakeBackend:
    """A fake Falcon with firmware running, already homed, the grip circling round the centre."""
    return get_backend(firmware_running=True, homed=True, trajectory=circle_trajectory())
