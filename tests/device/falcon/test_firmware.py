"""Firmware images: boot-table walk, refusals, known hashes, where the file comes from."""

from __future__ import annotations

import hashlib

import pytest

from swarmcli.device.falcon import firmware
from swarmcli.device.falcon.firmware import (
    FirmwareError,
    firmware_path,
    load_image,
    synthetic_image,
    validate_image,
)
from swarmcli.errors import EXIT_BAD_INPUT


def _words(*values: int) -> bytes:
    return b"".join(v.to_bytes(2, "little") for v in values)


HEADER = _words(0x08AA, *[0] * 8, 0x003F, 0x8002)


def test_synthetic_image_is_a_valid_boot_table():
    data = synthetic_image(words=2)
    assert len(data) == 34
    img = validate_image(data)
    assert img.blocks == (firmware.BootBlock(0x003F8002, 2),)
    assert img.entry_point == 0x003F8002
    assert img.sha256 == hashlib.sha256(data).hexdigest()
    assert not img.known and img.name is None
    assert any("unknown SHA-256" in w for w in img.warnings)


def test_several_blocks_are_walked_in_order():
    img = validate_image(synthetic_image(words=5, blocks=3))
    assert [b.words for b in img.blocks] == [5, 5, 5]
    assert [b.address for b in img.blocks] == [0x003F8002, 0x003F8007, 0x003F800C]


def test_a_table_laid_out_like_nvent_firmware_walks():
    sizes = [(3643, 0x003F8002), (241, 0x003F8E3D), (336, 0x000093A2), (2, 0x003F8000)]
    body = b"".join(_words(n, a >> 16, a & 0xFFFF) + bytes(2 * n) for n, a in sizes)
    data = HEADER + body + _words(0)
    assert len(data) == 8492  # the size of nvent_firmware.bin
    img = validate_image(data)
    assert [(b.words, b.address) for b in img.blocks] == sizes
    assert not any("size" in w for w in img.warnings)


def test_known_hash_gives_the_name_and_no_warning(monkeypatch):
    data = synthetic_image(words=3)
    digest = hashlib.sha256(data).hexdigest()
    monkeypatch.setitem(firmware.KNOWN_IMAGES, digest, "nvent_firmware.bin")
    img = validate_image(data)
    assert img.known and img.name == "nvent_firmware.bin" and img.warnings == ()


def test_the_four_known_images_are_listed():
    assert sorted(firmware.KNOWN_IMAGES.values()) == [
        "novint_T0.bin", "novint_T2.bin", "nvent_firmware.bin", "test_firmware.bin"]
    assert all(len(h) == 64 and int(h, 16) >= 0 for h in firmware.KNOWN_IMAGES)


def test_unusual_header_values_only_warn():
    data = _words(0x08AA, 1, *[0] * 7, 0x0000, 0x1234) + _words(1, 0, 0x10, 0xBEEF, 0)
    img = validate_image(data)
    assert any("reserved" in w for w in img.warnings)
    assert any("entry point" in w for w in img.warnings)


@pytest.mark.parametrize(("data", "match"), [
    (HEADER[:20], "too short"),
    (bytes(70 * 1024), "too large"),
    (synthetic_image(2) + b"\x00", "odd length"),
    (_words(0x1234) + synthetic_image(2)[2:], "key"),
    (synthetic_image(2)[:-2], "terminator"),
    (HEADER + _words(50, 0x3F, 0x8002) + bytes(20) + _words(0), "runs past the end"),
    (synthetic_image(2) + _words(0, 0), "after the end"),
    (HEADER + _words(0), "no code blocks"),
])
def test_broken_images_are_refused(data, match):
    with pytest.raises(FirmwareError, match=match) as e:
        validate_image(data, "fw.bin")
    assert "fw.bin" in str(e.value)
    assert e.value.exit_code == EXIT_BAD_INPUT
    assert "\n" not in str(e.value)


def test_load_image_reads_and_validates(tmp_path):
    path = tmp_path / "fw.bin"
    path.write_bytes(synthetic_image(4))
    assert load_image(path).data == synthetic_image(4)
    path.write_bytes(b"\xaa\x08" * 7)
    with pytest.raises(FirmwareError, match=str(path)):
        load_image(path)


def test_missing_file_says_where_to_get_it_and_how_to_pass_it(tmp_path):
    with pytest.raises(FirmwareError) as e:
        load_image(tmp_path / "nvent_firmware.bin")
    msg = str(e.value)
    for needed in ("not found", "libnifalcon", "firmware/", "Novint driver", "--firmware PATH",
                   "SWARM_FALCON_FIRMWARE"):
        assert needed in msg
    with pytest.raises(FirmwareError, match="folder"):
        load_image(tmp_path)


def test_firmware_path_prefers_the_option_then_the_environment(monkeypatch, tmp_path):
    assert firmware_path(None) is None
    monkeypatch.setenv("SWARM_FALCON_FIRMWARE", str(tmp_path / "env.bin"))
    assert firmware_path(None) == tmp_path / "env.bin"
    assert firmware_path(str(tmp_path / "opt.bin")) == tmp_path / "opt.bin"
    monkeypatch.setenv("SWARM_FALCON_FIRMWARE", "  ")
    assert firmware_path("") is None
