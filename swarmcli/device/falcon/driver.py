"""A session with one Novint Falcon: open, firmware probe and upload, strict request/response I/O.

Protocol as libnifalcon drives it (fact sheet sections 2 and 4), made tolerant where users report
trouble: the boot-loader handshake reply is searched for in everything that arrives for ~100 ms
(a leading 0x00 or a split reply is fine), any short auto-baud reply ending in 'A' is accepted,
every echoed upload byte is compared, and a whole load cycle is retried with the device reopened.
At run time one 16-byte command is outstanding at a time; the command is sent again after ~5 ms
without a complete reply, and frames are parsed with resynchronisation, so torn, merged or
corrupt packets never produce a bogus reply.

Waits are bounded both by the wall clock and by a number of reads: on the real chip an empty
read lasts one latency period (1 ms at run time, 16 ms in the loader), so the two agree there,
while against the fake backend (instant reads) the read count keeps every test deterministic.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass

from swarmcli.device.falcon.codec import Command, FrameParser, Reply, encode_command
from swarmcli.device.falcon.firmware import (
    FirmwareImage,
    firmware_path,
    load_image,
    where_to_get,
)
from swarmcli.device.falcon.transport import DeviceInfo, Link, backend_from_env
from swarmcli.errors import DeviceError, DeviceLostError, FirmwareError, FirmwareLoadError

HANDSHAKE_REQUEST = b"\nC\r"
HANDSHAKE_REPLY = b"\nD,\r"
AUTOBAUD = b"A"
BAUD_HANDSHAKE = 9600
BAUD_LOAD = 142_857  # divisor 21 exactly, as libnifalcon sets it
BAUD_RUN = 1_500_000
LATENCY_LOAD_MS = 16  # shorter timers make the boot-loader checks fail (libnifalcon's note)
LATENCY_RUN_MS = 1  # without it a reply waits 16 ms in the chip: 300 Hz instead of 1 kHz
UPLOAD_CHUNK = 62  # the echo plus 2 status bytes fits one 64-byte packet
HANDSHAKE_TRIES = 20
HANDSHAKE_WAIT_S = 0.1
AUTOBAUD_WAIT_S = 0.1
ECHO_WAIT_S = 1.0
RESEND_AFTER_S = 0.005
PROBE_TRIES = 10


@dataclass
class FalconStats:
    """Counters of one session: commands sent (resends included), replies parsed, and so on."""

    sent: int = 0
    received: int = 0
    malformed: int = 0
    resent: int = 0
    timeouts: int = 0


class _LoadFailure(Exception):
    """One load cycle failed (internal: the cycle is retried)."""


class Falcon:
    """An open Falcon. Use ``Falcon.open(...)`` as a context manager; ``close`` sends zero force."""

    def __init__(self, link: Link, backend=None, clock: Callable[[], float] = time.monotonic):
        self._link = link
        self._backend = backend
        self._clock = clock
        self.info: DeviceInfo = link.info
        self.stats = FalconStats()
        self._parser = FrameParser()
        self._leds = 0
        self._homing = False
        self._pending = 0
        self._mode = "normal"
        self._lost = False
        self._closed = False

    # --- opening and closing ---------------------------------------------------------------
    @classmethod
    def open(cls, index: int = 0, serial: str | None = None, backend=None,
             clock: Callable[[], float] = time.monotonic) -> Falcon:
        """Open the Falcon with this serial, else the index-th one, in run (normal) mode.

        ``clock`` bounds the waits besides the read counts (a frozen clock leaves only the
        counts: deterministic tests against the instant fake, whatever the machine's load)."""
        if backend is None:
            backend = backend_from_env()
        link = Link.open(index, serial, backend)
        falcon = cls(link, backend, clock)
        try:
            falcon._normal_mode()
        except BaseException:
            link.close()
            raise
        return falcon

    def __enter__(self) -> Falcon:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def close(self) -> None:
        """Send a zero-force command (LEDs kept), then release the device; idempotent."""
        if self._closed:
            return
        self._closed = True
        try:
            if self._mode == "normal" and not self._lost:
                self._send_zero_once()
        except DeviceError:
            pass  # the device is gone or mute: nothing more to tell it
        finally:
            self._link.close()

    def _send_zero_once(self) -> None:
        self._exchange(Command((0, 0, 0), leds=self._leds, homing=self._homing), 0.005)

    def _reopen(self) -> None:
        self._link.close()
        serial = self.info.serial or None
        self._link = Link.open(self.info.index, serial, self._backend)
        self.info = self._link.info

    # --- UART modes -------------------------------------------------------------------------
    def _normal_mode(self) -> None:
        link = self._link
        link.set_latency(LATENCY_RUN_MS)
        link.set_baudrate(BAUD_RUN)
        link.set_line_8n1()
        link.set_flow_none()
        link.purge()
        self._parser.reset()
        self._pending = 0
        self._mode = "normal"

    def _firmware_mode(self) -> None:
        link = self._link
        self._mode = "boot"
        link.purge()
        link.set_latency(LATENCY_LOAD_MS)
        link.set_baudrate(BAUD_HANDSHAKE)
        link.set_line_8n1()
        link.set_flow_none()
        link.set_rts(False)
        link.set_dtr(False)
        link.set_dtr(True)  # the rising edge resets the DSP into its boot ROM

    def _collect(self, done: Callable[[bytes], bool], wait_s: float, latency_ms: int) -> bytes:
        """Accumulate payload until ``done`` says so or ``wait_s`` is over (clock or reads)."""
        got = bytearray()
        deadline = self._clock() + wait_s
        for _ in range(max(1, math.ceil(wait_s * 1000 / latency_ms))):
            got += self._link.read()
            if done(bytes(got)) or self._clock() > deadline:
                break
        return bytes(got)

    # --- firmware ---------------------------------------------------------------------------
    def firmware_running(self) -> bool:
        """True when the firmware answers a zero-force command with a valid reply."""
        for _ in range(PROBE_TRIES):
            if self.exchange(Command((0, 0, 0), leds=self._leds, homing=self._homing)):
                return True
        return False

    def ensure_firmware(self, path: str | None, *, retries: int = 5,
                        progress: Callable[[int, int], None] | None = None,
                        on_warning: Callable[[str], None] | None = None) -> str:
        """'running' if the firmware already runs, else load the file at ``path`` (or
        $SWARM_FALCON_FIRMWARE) and return 'loaded'; FirmwareError when no file is given."""
        if self.firmware_running():
            return "running"
        p = firmware_path(path)
        if p is None:
            raise FirmwareError("the Falcon has no firmware running (it was power-cycled) and "
                                f"no firmware file was given; {where_to_get()}")
        image = load_image(p)
        if on_warning is not None:
            for w in image.warnings:
                on_warning(f"firmware {p}: {w}")
        self.load_firmware(image, retries=retries, progress=progress)
        return "loaded"

    def load_firmware(self, image: FirmwareImage, retries: int = 5,
                      progress: Callable[[int, int], None] | None = None) -> None:
        """Upload ``image``: up to ``retries`` full cycles, reopening the device between them."""
        if retries < 1:
            raise ValueError(f"retries={retries}: at least 1")
        failures = []
        for attempt in range(retries):
            if attempt:
                self._reopen()
            try:
                self._load_once(image, progress)
                return
            except (_LoadFailure, DeviceLostError) as e:
                failures.append(str(e))
        last = failures[-1]
        raise FirmwareLoadError(f"the Falcon did not take the firmware after {retries} attempts "
                                f"(last: {last}); power-cycle it, check its power supply, try a "
                                "direct USB port or a powered hub")

    def _load_once(self, image: FirmwareImage, progress) -> None:
        link = self._link
        self._firmware_mode()
        for _ in range(HANDSHAKE_TRIES):
            link.write(HANDSHAKE_REQUEST)
            got = self._collect(lambda b: HANDSHAKE_REPLY in b, HANDSHAKE_WAIT_S, LATENCY_LOAD_MS)
            if HANDSHAKE_REPLY in got:
                break
        else:
            raise _LoadFailure("no handshake reply (0A 44 2C 0D) from the boot loader after "
                               f"{HANDSHAKE_TRIES} tries")
        link.purge()  # late duplicates of the handshake reply must not look like an echo
        link.set_dtr(False)
        link.set_baudrate(BAUD_LOAD)
        link.write(AUTOBAUD)
        got = self._collect(lambda b: b.endswith(AUTOBAUD), AUTOBAUD_WAIT_S, LATENCY_LOAD_MS)
        if not (got.endswith(AUTOBAUD) and len(got) <= 4):
            raise _LoadFailure("no auto-baud reply from the boot loader (got "
                               f"{got.hex(' ') or 'nothing'})")
        self._upload(image.data, progress)
        self._normal_mode()
        if not self.firmware_running():
            raise _LoadFailure("the upload finished but the firmware did not start")

    def _upload(self, data: bytes, progress) -> None:
        total = len(data)
        for offset in range(0, total, UPLOAD_CHUNK):
            chunk = data[offset:offset + UPLOAD_CHUNK]
            self._link.write(chunk)
            echo = self._collect(_at_least(len(chunk)), ECHO_WAIT_S, LATENCY_LOAD_MS)
            if echo != chunk:
                raise _LoadFailure(_echo_problem(chunk, echo, offset, total))
            if progress is not None:
                progress(offset + len(chunk), total)

    # --- run-time I/O -----------------------------------------------------------------------
    def exchange(self, cmd: Command, timeout_s: float = 0.01) -> Reply | None:
        """Send ``cmd`` and return the reply, re-sending after ~5 ms; None after ``timeout_s``.

        Raises DeviceLostError on any USB error (the session is over then).
        """
        if self._closed:
            raise DeviceError("the Falcon session is closed")
        if self._lost:
            raise DeviceLostError(f"Falcon lost ({self.info.where})")
        try:
            return self._exchange(cmd, timeout_s)
        except DeviceLostError:
            self._lost = True
            raise

    def _exchange(self, cmd: Command, timeout_s: float) -> Reply | None:
        frame = encode_command(cmd)
        self._leds, self._homing = cmd.leds, cmd.homing
        link, stats, parser = self._link, self.stats, self._parser
        link.write(frame)
        stats.sent += 1
        self._pending += 1
        max_reads = max(1, round(timeout_s * 1000 / LATENCY_RUN_MS))
        resend_reads = max(1, round(RESEND_AFTER_S * 1000 / LATENCY_RUN_MS))
        start = sent_at = self._clock()
        since_send = 0
        latest = None
        for i in range(max_reads):
            data = link.read()
            frames = parser.feed(data) if data else []
            stats.malformed = parser.malformed
            if frames:
                stats.received += len(frames)
                latest = frames[-1]
                self._pending = max(0, self._pending - len(frames))
                if self._pending == 0:
                    return latest
                continue  # a re-sent command may still be answered: read on until quiet
            if latest is not None:
                self._pending = 0
                return latest
            since_send += 1
            now = self._clock()
            if i + 1 >= max_reads or now - start >= timeout_s:
                break
            if since_send >= resend_reads or now - sent_at >= RESEND_AFTER_S:
                link.write(frame)
                stats.sent += 1
                stats.resent += 1
                self._pending += 1
                since_send = 0
                sent_at = now
        if latest is not None:
            self._pending = 0
            return latest
        stats.timeouts += 1
        self._pending = 0  # forget what never came; a late reply resynchronises the next cycle
        return None

    def send_zero(self) -> Reply | None:
        """One zero-force command that keeps the current LEDs and homing request."""
        return self.exchange(Command((0, 0, 0), leds=self._leds, homing=self._homing))

    @property
    def leds(self) -> int:
        """LED bits of the last command sent."""
        return self._leds

    @property
    def lost(self) -> bool:
        """True once a USB error ended the session."""
        return self._lost


def _at_least(n: int) -> Callable[[bytes], bool]:
    """A ``done`` test for ``Falcon._collect``: at least n payload bytes arrived."""
    return lambda b: len(b) >= n


def _echo_problem(chunk: bytes, echo: bytes, offset: int, total: int) -> str:
    for i, (a, b) in enumerate(zip(chunk, echo, strict=False)):
        if a != b:
            return (f"upload echo mismatch at byte {offset + i} of {total} "
                    f"(sent {a:#04x}, got {b:#04x})")
    if len(echo) < len(chunk):
        return f"the boot loader echoed only {offset + len(echo)} of {total} bytes"
    return f"the boot loader echoed {len(echo) - len(chunk)} extra bytes after byte {offset}"
