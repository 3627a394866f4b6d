"""The fake Falcon's device side: FTDI UART settings, the DSP boot ROM, loader and running firmware.

One :class:`FakeFalcon` is one emulated device. The USB backend (fake_ftdi.py) forwards vendor
requests and bulk bytes to it and reads its output queue. States, as in the fact sheet section 9:
``no_firmware`` (16-byte commands ignored) -> DTR low->high -> ``handshake`` (answers \\nC\\r at
~9600 baud with \\nD,\\r) -> DTR high->low -> ``await_autobaud`` (answers 'A' at ~140 kbaud) ->
``loading`` (echoes every byte, walks the boot table) -> ``running`` (answers each 16-byte command
at ~1.5 Mbaud from a simulated grip) or ``dead`` (upload done, program never starts). A DTR edge
returns to ``handshake`` from any state. Simulated time advances 1 ms per command received.
"""

from __future__ import annotations

import hashlib
import random
from collections import deque

from swarmcli.device.falcon import codec, kinematics
from swarmcli.device.falcon.transport import baud_of_divisor

HANDSHAKE_REQUEST = b"\nC\r"
HANDSHAKE_REPLY = b"\nD,\r"
STATUS_IDLE = 0x60  # line status: THRE | TEMT
MODEM_BASE, MODEM_CTS = 0x01, 0x10

_BAUD_WINDOWS = {"handshake": (9000, 10200), "boot": (130_000, 150_000),
                 "run": (1_400_000, 1_600_000)}


def boot_table_length(data: bytes | bytearray) -> int | None:
    """Bytes of the boot table at the start of ``data`` once its terminator arrived, else None."""
    if len(data) < 2 or (data[0] | data[1] << 8) != 0x08AA:
        return None
    i = 22  # key, 8 reserved words, entry point
    while i + 2 <= len(data):
        n = data[i] | data[i + 1] << 8
        if n == 0:
            return i + 2
        i += 2 * (3 + n)
    return None


class FakeFalcon:
    """One emulated Falcon: FTDI line state, DSP state machine, recorded traffic."""

    def __init__(self, index: int, serial: str, options):
        self.index = index
        self.serial = serial
        self.opt = options
        self.rng = random.Random(options.seed * 1000 + index)
        # USB-level state
        self.unplugged = False
        self.kernel_driver = options.busy == "kernel"
        # the USB handle (fake_ftdi's) that claimed the interface; the device side never looks
        # inside it, so it knows no backend type
        self.claimed_by: object | None = None
        # FTDI state
        self.baud = 9600.0
        self.latency_ms = 16
        self.dtr = False
        self.rts = False
        self.cts = False
        self.line = 0x0008
        self.flow = 0
        self.out: deque[tuple[bytes, bool]] = deque()  # (payload, read ends after it)
        # DSP state
        self.state = "running" if options.firmware_running else "no_firmware"
        self.rx = bytearray()
        self.image = bytearray()
        self.handshake_requests = 0
        self.handshake_answered = False
        self.upload_attempts = 0
        self.uploads: list[bytes] = []
        self.resets = 0  # DTR low->high edges
        # running firmware
        self.commands: list[codec.Command] = []
        self.replies: list[codec.Reply] = []
        self.malformed = 0
        self.homed = bool(options.homed)
        self.homing_seen = 0
        self._held: bytes | None = None
        self._origin = self._true_encoders(0.0)
        self._last_encoders = self._origin

    # --- simulated grip -------------------------------------------------------------------
    @property
    def time_s(self) -> float:
        return 0.001 * len(self.commands)

    def _true_encoders(self, t: float) -> tuple[int, int, int]:
        pos = self.opt.trajectory(t) if self.opt.trajectory else kinematics.WORKSPACE_CENTRE_M
        try:
            return kinematics.encoders_of(pos)
        except kinematics.KinematicsError:
            return getattr(self, "_last_encoders", (0, 0, 0))  # the arm stops at its limit

    # --- FTDI side --------------------------------------------------------------------------
    def status_bytes(self) -> bytes:
        return bytes([MODEM_BASE | (MODEM_CTS if self.cts else 0), STATUS_IDLE])

    def purge(self) -> None:
        self.out.clear()

    def set_baud(self, w_value: int, w_index: int) -> None:
        self.baud = baud_of_divisor(w_value, w_index)

    def set_modem(self, w_value: int) -> None:
        mask = w_value >> 8
        if mask & 0x02:
            self.rts = bool(w_value & 0x02)
        if mask & 0x01:
            high = bool(w_value & 0x01)
            if high and not self.dtr:
                self._reset_dsp()
            elif not high and self.dtr and self.state == "handshake" and self.handshake_answered:
                self.state = "await_autobaud"
            self.dtr = high

    def _baud_ok(self, kind: str) -> bool:
        lo, hi = _BAUD_WINDOWS[kind]
        return lo <= self.baud <= hi

    def queue(self, payload: bytes, boundary: bool = False) -> None:
        if payload:
            self.out.append((bytes(payload), boundary))

    def read_payload(self, room: int) -> bytes:
        """Up to ``room`` queued bytes; stops after a segment that ends a read (split packets)."""
        got = bytearray()
        while self.out and len(got) < room:
            seg, boundary = self.out[0]
            space = room - len(got)
            if len(seg) > space:
                got += seg[:space]
                self.out[0] = (seg[space:], boundary)
                break
            got += seg
            self.out.popleft()
            if boundary:
                break
        return bytes(got)

    # --- DSP ----------------------------------------------------------------------------------
    def _reset_dsp(self) -> None:
        self.resets += 1
        self.state = "handshake"
        self.handshake_answered = False
        self.cts = False
        self.rx.clear()
        self.image.clear()
        self._held = None

    def receive(self, data: bytes) -> None:
        """Bytes the host wrote, as they reach the DSP over the UART."""
        handler = getattr(self, f"_rx_{self.state}")
        handler(bytes(data))

    def _rx_no_firmware(self, data: bytes) -> None:
        pass  # the boot ROM ignores commands until it is reset into its loader

    _rx_dead = _rx_no_firmware

    def _rx_handshake(self, data: bytes) -> None:
        if not self._baud_ok("handshake"):
            return
        self.rx += data
        while (k := self.rx.find(HANDSHAKE_REQUEST)) >= 0:
            del self.rx[:k + len(HANDSHAKE_REQUEST)]
            self.handshake_requests += 1
            mode = self.opt.handshake
            if mode == "never" or self.handshake_requests <= self.opt.handshake_after:
                continue
            self.handshake_answered = True
            if mode == "leading_zero":
                self.queue(b"\x00" + HANDSHAKE_REPLY, boundary=True)
            elif mode == "split":
                self.queue(HANDSHAKE_REPLY[:2], boundary=True)
                self.queue(HANDSHAKE_REPLY[2:], boundary=True)
            else:
                self.queue(HANDSHAKE_REPLY, boundary=True)
        del self.rx[:-len(HANDSHAKE_REQUEST)]

    def _rx_await_autobaud(self, data: bytes) -> None:
        if not self._baud_ok("boot") or b"A" not in data:
            return
        self.queue(self.opt.autobaud_reply, boundary=True)
        self.cts = self.opt.cts_after_autobaud
        self.state = "loading"
        self.upload_attempts += 1
        self.image.clear()
        rest = data[data.index(b"A") + 1:]
        if rest:
            self._rx_loading(rest)

    def _rx_loading(self, data: bytes) -> None:
        if not self._baud_ok("boot"):
            return
        start = len(self.image)
        self.image += data
        end = boot_table_length(self.image)
        taken = data if end is None else data[:max(0, end - start)]
        echo = bytearray(taken)
        at = self.opt.echo_mismatch_at - start
        if self.upload_attempts <= self.opt.echo_mismatch and 0 <= at < len(echo):
            echo[at] ^= 0x5A
        self.queue(bytes(echo))
        if end is None:
            return
        image = bytes(self.image[:end])
        self.uploads.append(image)
        self.image.clear()
        starts = len(self.uploads) > self.opt.never_start
        if self.opt.require_sha256 is not None:
            starts = starts and hashlib.sha256(image).hexdigest() == self.opt.require_sha256
        self.state = "running" if starts else "dead"
        self.rx.clear()

    def _rx_running(self, data: bytes) -> None:
        if not self._baud_ok("run"):
            return  # at the wrong baud rate the firmware sees only framing errors
        self.rx += data
        while True:
            j = self.rx.find(codec.START)
            if j < 0:
                self.malformed += bool(self.rx)
                self.rx.clear()
                return
            if j:
                self.malformed += 1
                del self.rx[:j]
            if len(self.rx) < codec.FRAME_LEN:
                return
            try:
                cmd = codec.decode_command(bytes(self.rx[:codec.FRAME_LEN]))
            except ValueError:
                self.malformed += 1
                del self.rx[:1]
                continue
            del self.rx[:codec.FRAME_LEN]
            self._answer(cmd)

    def _answer(self, cmd: codec.Command) -> None:
        self.commands.append(cmd)
        n = len(self.commands)
        if cmd.homing:
            self.homing_seen += 1
            if self.homing_seen > self.opt.homing_after:
                self.homed = True
        if self.opt.silent_after is not None and n > self.opt.silent_after:
            return
        t = self.time_s
        true = self._true_encoders(t)
        self._last_encoders = true
        origin = self._origin
        enc = true if self.homed else (true[0] - origin[0], true[1] - origin[1],
                                       true[2] - origin[2])
        buttons = (self.opt.buttons(t) if self.opt.buttons else 0) & 0x0F
        reply = codec.Reply(enc, buttons=buttons, homed=7 if self.homed else 0)
        self.replies.append(reply)
        self._emit(codec.encode_reply(reply), len(self.replies))

    def _emit(self, frame: bytes, r: int) -> None:
        o = self.opt

        def every(k: int) -> bool:
            return k > 0 and r % k == 0

        if every(o.drop_every):
            return
        if every(o.corrupt_every):
            frame = frame[:13] + b"?" + frame[14:]  # '?' is below 'A': the frame is invalid
        if every(o.garbage_every):
            size = self.rng.randint(1, 20)
            junk = bytes(self.rng.choice(b"<>?AP\x00\xffxyz") for _ in range(size))
            frame = junk + frame
        if self._held is not None:
            frame, self._held = self._held + frame, None
        elif every(o.merge_every):
            self._held = frame  # goes out together with the next reply
            return
        if every(o.split_every):
            cut = self.rng.randint(1, len(frame) - 1)
            self.queue(frame[:cut], boundary=True)  # the chip flushed mid-frame
            self.queue(frame[cut:])
        else:
            self.queue(frame)
