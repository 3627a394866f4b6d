"""Codec of the Falcon's 16-byte runtime packets (Novint firmware protocol); pure, no I/O.

Both directions use the same framing: byte 0 is ``<``, byte 15 is ``>``, and bytes 1-14 each carry
one small value v as the character ``0x41 + v``. A 16-bit quantity takes four of those bytes,
least significant nibble first, and is read as a two's-complement int16. A command carries the
three motor values, the LED bits and the homing request; a reply carries the three encoder counts,
the grip buttons (low nibble of byte 13) and the per-arm homed flags (bits 4-6 of byte 13).

Packing never wraps: a motor value outside +-MOTOR_LIMIT is refused, because a silent 16-bit wrap
would reverse the force on the user's hand. Since ``<`` and ``>`` are below 0x41, a valid frame
never contains a delimiter inside it, which is what lets :class:`FrameParser` resynchronise on
``<`` after garbage or a torn packet.
"""

from __future__ import annotations

import operator
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

FRAME_LEN = 16
START = 0x3C  # '<'
END = 0x3E  # '>'
BASE = 0x41  # 'A' encodes the value 0

MOTOR_LIMIT = 4095  # firmware's useful range (a captured Novint packet saturates at 0x0FFF)
HOMING = 0x01
LED_GREEN = 0x02
LED_BLUE = 0x04
LED_RED = 0x08
LED_MASK = LED_GREEN | LED_BLUE | LED_RED

_INT16_MIN, _INT16_MAX = -0x8000, 0x7FFF
_EXTRA_MAX = 0xFF - BASE  # byte 14 of a reply is 0x41 + an undocumented value


def _as_int(value: Any, what: str) -> int:
    try:
        return operator.index(value)
    except TypeError:
        raise ValueError(f"{what} must be an integer, got {value!r}") from None


@dataclass(frozen=True)
class Command:
    """One host -> device packet: motor commands (firmware units), LED bits, homing request."""

    motors: tuple[int, int, int]
    leds: int = 0
    homing: bool = False

    def __post_init__(self):
        motors = tuple(_as_int(m, "motor command") for m in self.motors)
        if len(motors) != 3:
            raise ValueError(f"a command needs 3 motor values, got {len(motors)}")
        for m in motors:
            if not -MOTOR_LIMIT <= m <= MOTOR_LIMIT:
                raise ValueError(f"motor command {m} is outside +-{MOTOR_LIMIT}")
        leds = _as_int(self.leds, "LED bits")
        if leds & ~LED_MASK:
            raise ValueError(f"LED bits {leds:#x} are not a combination of green 0x2, blue 0x4, "
                             "red 0x8")
        object.__setattr__(self, "motors", motors)
        object.__setattr__(self, "leds", leds)
        object.__setattr__(self, "homing", bool(self.homing))


@dataclass(frozen=True)
class Reply:
    """One device -> host packet: encoders, grip buttons, homed flags (arm 1 = 1, 2 = 2, 3 = 4)."""

    encoders: tuple[int, int, int]
    buttons: int
    homed: int
    extra: int = 0

    def __post_init__(self):
        encoders = tuple(_as_int(e, "encoder count") for e in self.encoders)
        if len(encoders) != 3:
            raise ValueError(f"a reply needs 3 encoder values, got {len(encoders)}")
        for e in encoders:
            if not _INT16_MIN <= e <= _INT16_MAX:
                raise ValueError(f"encoder count {e} does not fit int16")
        checks = (("buttons", self.buttons, 0x0F), ("homed", self.homed, 0x07),
                  ("extra", self.extra, _EXTRA_MAX))
        for name, value, top in checks:
            v = _as_int(value, name)
            if not 0 <= v <= top:
                raise ValueError(f"reply {name} {v} is outside 0..{top}")
            object.__setattr__(self, name, v)
        object.__setattr__(self, "encoders", encoders)

    @property
    def all_homed(self) -> bool:
        return self.homed == 0x07


def _pack16(value: int) -> bytes:
    q = value & 0xFFFF
    return bytes(BASE + ((q >> (4 * k)) & 0xF) for k in range(4))


def _unpack16(frame: bytes, start: int) -> int:
    q = 0
    for k in range(4):
        q |= ((frame[start + k] - BASE) & 0xF) << (4 * k)
    return q - 0x10000 if q & 0x8000 else q


def _check_frame(frame: bytes, byte13_max: int, byte14_max: int) -> bytes:
    frame = bytes(frame)
    if len(frame) != FRAME_LEN:
        raise ValueError(f"a frame is {FRAME_LEN} bytes, got {len(frame)}")
    if frame[0] != START or frame[15] != END:
        raise ValueError("a frame starts with '<' and ends with '>'")
    for i in range(1, 13):
        if not BASE <= frame[i] <= BASE + 0x0F:
            raise ValueError(f"frame byte {i} ({frame[i]:#04x}) is not a nibble 'A'..'P'")
    if not BASE <= frame[13] <= BASE + byte13_max:
        raise ValueError(f"frame byte 13 ({frame[13]:#04x}) is out of range")
    if not BASE <= frame[14] <= BASE + byte14_max:
        raise ValueError(f"frame byte 14 ({frame[14]:#04x}) is out of range")
    return frame


def encode_command(cmd: Command) -> bytes:
    """The 16 wire bytes of a command (the range check already happened in Command)."""
    flags = cmd.leds | (HOMING if cmd.homing else 0)
    body = b"".join(_pack16(m) for m in cmd.motors)
    return bytes([START]) + body + bytes([BASE + flags, BASE, END])


def decode_command(frame: bytes) -> Command:
    """Parse a 16-byte command; ValueError when it is not a well-formed command frame."""
    frame = _check_frame(frame, 0x0F, 0x0F)
    flags = frame[13] - BASE
    motors = (_unpack16(frame, 1), _unpack16(frame, 5), _unpack16(frame, 9))
    return Command(motors, leds=flags & LED_MASK, homing=bool(flags & HOMING))


def encode_reply(reply: Reply) -> bytes:
    """The 16 wire bytes of a reply (what the firmware sends; the fake device uses it)."""
    status = reply.buttons | (reply.homed << 4)
    body = b"".join(_pack16(e) for e in reply.encoders)
    return bytes([START]) + body + bytes([BASE + status, BASE + reply.extra, END])


def decode_reply(frame: bytes) -> Reply:
    """Parse a 16-byte reply; ValueError when it is not a well-formed reply frame."""
    frame = _check_frame(frame, 0x7F, _EXTRA_MAX)
    status = frame[13] - BASE
    encoders = (_unpack16(frame, 1), _unpack16(frame, 5), _unpack16(frame, 9))
    return Reply(encoders, buttons=status & 0x0F, homed=(status >> 4) & 0x07,
                 extra=frame[14] - BASE)


class FrameParser:
    """Incremental framer: feed raw payload bytes, get decoded frames back; never raises.

    Only a candidate with ``<`` at 0, ``>`` at 15 and every inner byte in range is accepted, so
    a torn packet can never produce bogus buttons or homing flags. After a rejected candidate the
    parser rescans from the next ``<``. ``malformed`` counts discarded runs of bytes (garbage
    between frames or a rejected candidate); an incomplete tail is kept for the next feed.
    """

    def __init__(self, decode: Callable[[bytes], Any] = decode_reply):
        self._decode = decode
        self._buf = bytearray()
        self.malformed = 0

    def reset(self) -> None:
        """Forget the buffered tail (after a purge or a mode change); keeps the counter."""
        self._buf.clear()

    @property
    def pending(self) -> int:
        """Bytes held back as the start of a possible frame."""
        return len(self._buf)

    def feed(self, data: bytes) -> list:
        self._buf += data
        buf = self._buf
        out = []
        i = 0
        n = len(buf)
        rejected = False  # bytes right after a rejected candidate belong to it: count once
        while True:
            j = buf.find(START, i)
            if j < 0:
                self.malformed += i < n and not rejected
                i = n
                break
            self.malformed += j > i and not rejected
            rejected = False
            if n - j < FRAME_LEN:
                i = j
                break
            try:
                out.append(self._decode(bytes(buf[j:j + FRAME_LEN])))
            except ValueError:  # the decoder's way of saying "not a frame"
                self.malformed += 1
                rejected = True
                i = j + 1
                continue
            i = j + FRAME_LEN
        del buf[:i]
        return out
