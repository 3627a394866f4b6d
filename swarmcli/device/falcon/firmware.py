"""Falcon firmware images: find the file the user supplies, validate its boot table, know its hash.

The firmware is Novint's and not redistributable: swarm never bundles or downloads it. The user
passes its path with ``--firmware PATH`` or ``SWARM_FALCON_FIRMWARE``; it is needed only when the
Falcon was power-cycled (the program lives in the DSP's RAM).

Format: a TI C28x boot-ROM boot table of little-endian 16-bit words: key 0x08AA, 8 reserved words,
the entry point (high word, low word), then blocks of {size in words, destination high, low,
data...}, ended by a size word 0 that must be exactly the end of the file. Clearly broken files
(odd length, wrong key, a block running past the end, bytes after the terminator, absurd size) are
refused; a valid table that is not one of the four known images is accepted with ``known`` False
and the reasons in ``warnings``, so the caller can tell the user.
"""

from __future__ import annotations

import hashlib
import os
from dataclasses import dataclass
from pathlib import Path
from typing import NamedTuple

from swarmcli.errors import FirmwareError

__all__ = ["BootBlock", "FirmwareError", "FirmwareImage", "KNOWN_IMAGES", "ENV_VAR",
           "firmware_path", "load_image", "validate_image", "synthetic_image", "where_to_get"]

ENV_VAR = "SWARM_FALCON_FIRMWARE"
BOOT_KEY = 0x08AA
ENTRY_POINT = 0x003F8002  # the entry point of every known image
MIN_BYTES = 24  # key + 8 reserved + entry (2 words) + terminator
MAX_BYTES = 64 * 1024  # far more than the DSP's RAM; anything larger is not a Falcon image
USUAL_BYTES = (7 * 1024, 9 * 1024)  # the known images are 7.3-8.5 kB

KNOWN_IMAGES: dict[str, str] = {
    "1119e39c39fab1f37678ea62dfc715b23dd86ee7f13d78f88f707d9f09b896a1": "nvent_firmware.bin",
    "b2700d5cd5ca217e48565fb4de5a502a636c53f6e01ebd0cad193e9f84856c6a": "test_firmware.bin",
    "ae838730af34b5822c9c3949859b446614af0410730b832cc17a6ad627ea64a4": "novint_T0.bin",
    "e0ae3598670fa1c8d9277bd6943c99b3152b97c400c46c1c42c60de77ff4e816": "novint_T2.bin",
}


class BootBlock(NamedTuple):
    """One block of the boot table: destination address (22-bit word address) and length."""

    address: int
    words: int


@dataclass(frozen=True)
class FirmwareImage:
    """A validated boot table; ``name`` is the known file it matches (None: unknown image)."""

    data: bytes
    sha256: str
    name: str | None
    blocks: tuple
    entry_point: int = ENTRY_POINT
    warnings: tuple[str, ...] = ()

    @property
    def known(self) -> bool:
        return self.name is not None

    def describe(self) -> str:
        """One line for the user: file name or 'unknown image', size, blocks, hash prefix."""
        label = self.name or "unknown image"
        return (f"{label}: {len(self.data)} bytes, {len(self.blocks)} blocks, "
                f"sha256 {self.sha256[:12]}")


def where_to_get() -> str:
    """The sentence that tells a user where the firmware comes from and how to pass it."""
    return ("the Falcon firmware is not shipped with swarm: use nvent_firmware.bin from the "
            "firmware/ folder of libnifalcon or from a Novint driver install, and pass it with "
            f"--firmware PATH or {ENV_VAR}=PATH")


def _words(data: bytes) -> list[int]:
    return [data[i] | (data[i + 1] << 8) for i in range(0, len(data), 2)]


def validate_image(data: bytes, source: str = "<bytes>") -> FirmwareImage:
    """Walk the boot table of ``data``; FirmwareError naming ``source`` when it is broken."""
    data = bytes(data)
    size = len(data)
    if size < MIN_BYTES:
        raise FirmwareError(f"firmware {source} is {size} bytes: too short for a boot table "
                            f"(at least {MIN_BYTES})")
    if size > MAX_BYTES:
        raise FirmwareError(f"firmware {source} is {size} bytes: too large for a Falcon image "
                            f"(at most {MAX_BYTES}; the known images are 7-9 kB)")
    if size % 2:
        raise FirmwareError(f"firmware {source} has an odd length ({size} bytes); a boot table "
                            "is made of 16-bit words")
    w = _words(data)
    if w[0] != BOOT_KEY:
        raise FirmwareError(f"firmware {source} starts with {w[0]:#06x}, not the boot-table key "
                            f"{BOOT_KEY:#06x}: not a Falcon firmware image")
    warnings: list[str] = []
    if any(w[1:9]):
        warnings.append("reserved words 1-8 are not zero")
    entry = (w[9] << 16) | w[10]
    if entry != ENTRY_POINT:
        warnings.append(f"entry point {entry:#010x} differs from the known {ENTRY_POINT:#010x}")
    blocks: list[BootBlock] = []
    i = 11
    while True:
        if i >= len(w):
            raise FirmwareError(f"firmware {source} ends without the 0x0000 terminator of its "
                                "boot table (truncated file?)")
        n = w[i]
        if n == 0:
            break
        if i + 3 + n > len(w):
            raise FirmwareError(f"firmware {source}: block {len(blocks) + 1} ({n} words at word "
                                f"{i}) runs past the end of the file (truncated file?)")
        blocks.append(BootBlock((w[i + 1] << 16) | w[i + 2], n))
        i += 3 + n
    if i != len(w) - 1:
        extra = 2 * (len(w) - 1 - i)
        raise FirmwareError(f"firmware {source} has {extra} bytes after the end of its boot "
                            "table: not a Falcon firmware image")
    if not blocks:
        raise FirmwareError(f"firmware {source} holds no code blocks")
    digest = hashlib.sha256(data).hexdigest()
    name = KNOWN_IMAGES.get(digest)
    if name is None:
        warnings.append("not one of the known Novint images (unknown SHA-256)")
        if not USUAL_BYTES[0] <= size <= USUAL_BYTES[1]:
            warnings.append(f"unusual size {size} bytes (known images: 7-9 kB)")
    return FirmwareImage(data, digest, name, tuple(blocks), entry, tuple(warnings))


def load_image(path) -> FirmwareImage:
    """Read and validate the image at ``path``; FirmwareError that says what to do otherwise."""
    from swarmcli.fileio import refuse_special_file

    p = Path(path).expanduser()
    try:
        exists = p.exists()  # raises for a name too long (ENAMETOOLONG)
    except OSError as e:
        raise FirmwareError(f"firmware file {p}: {e.strerror or e}; allowed: a firmware "
                            "image (.bin) that exists") from None
    if not exists:
        raise FirmwareError(f"firmware file {p} not found; {where_to_get()}")
    refuse_special_file(p, "firmware file", allowed="a firmware image (.bin)",
                        error=FirmwareError)  # a FIFO would block the read
    if p.is_dir():
        raise FirmwareError(f"firmware path {p} is a folder; give the .bin file in it "
                            "(nvent_firmware.bin)")
    try:
        data = p.read_bytes()
    except OSError as e:
        raise FirmwareError(f"cannot read firmware file {p}: {e.strerror or e}") from None
    return validate_image(data, str(p))


def firmware_path(option: str | None) -> Path | None:
    """The firmware path to use: the option if given, else ``$SWARM_FALCON_FIRMWARE``, else None."""
    value = option if option else os.environ.get(ENV_VAR, "").strip()
    return Path(value).expanduser() if value else None


def synthetic_image(words: int = 8, blocks: int = 1) -> bytes:
    """A valid boot table with ``blocks`` blocks of ``words`` made-up data words (for tests).

    It contains no Novint code; the fake Falcon accepts it like a real image.
    """
    if words < 1 or blocks < 1:
        raise ValueError("a synthetic image needs at least one block of one word")
    out = [BOOT_KEY] + [0] * 8 + [ENTRY_POINT >> 16, ENTRY_POINT & 0xFFFF]
    address = ENTRY_POINT
    for b in range(blocks):
        out += [words, address >> 16, address & 0xFFFF]
        out += [(0x1234 + 0x0101 * (b * words + k)) & 0xFFFF for k in range(words)]
        address += words
    out.append(0)
    return b"".join(v.to_bytes(2, "little") for v in out)
