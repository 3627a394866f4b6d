"""The Falcon driver end to end against the fake backend (the real driver code, no other fakes)."""

from __future__ import annotations

import math

import pytest

from swarmcli.device.falcon import fake, kinematics, transport
from swarmcli.device.falcon.codec import (
    LED_GREEN,
    LED_RED,
    Command,
    Reply,
    encode_command,
    encode_reply,
)
from swarmcli.device.falcon.driver import Falcon
from swarmcli.device.falcon.firmware import synthetic_image, validate_image
from swarmcli.errors import (
    EXIT_BAD_INPUT,
    EXIT_DEVICE,
    DeviceBusyError,
    DeviceError,
    DeviceLostError,
    DeviceNotFoundError,
    DevicePermissionError,
    FirmwareError,
    FirmwareLoadError,
    UsbBackendError,
)


def _wave(t: float) -> tuple[float, float, float]:
    return (0.03 * math.sin(7 * t), 0.02 * math.cos(5 * t), 0.125 + 0.03 * math.sin(3 * t))


def _buttons(t: float) -> int:
    return int(t * 37) % 16


def _dedupe(seq):
    out = []
    for x in seq:
        if not out or out[-1] != x:
            out.append(x)
    return out


# --- firmware probe and load -----------------------------------------------------------------

def test_firmware_already_running_needs_no_file(running):
    backend, falcon = running
    assert falcon.firmware_running()
    assert falcon.ensure_firmware(None) == "running"
    assert backend.devices[0].uploads == [] and backend.devices[0].resets == 0


def test_no_firmware_probe_is_false_through_status_only_reads(make_backend):
    backend = make_backend()
    with Falcon.open(backend=backend) as falcon:
        assert not falcon.firmware_running()
        assert falcon.stats.received == 0 and falcon.stats.timeouts == 10
        assert falcon.exchange(Command((0, 0, 0))) is None


def test_load_from_a_synthetic_image_file(make_backend, image, image_file):
    backend = make_backend(homed=True)
    progress = []
    warnings = []
    with Falcon.open(backend=backend) as falcon:
        state = falcon.ensure_firmware(str(image_file), progress=lambda *a: progress.append(a),
                                       on_warning=warnings.append)
        assert state == "loaded"
        dev = backend.devices[0]
        assert dev.uploads == [image.data] and dev.state == "running"
        assert (dev.baud, dev.latency_ms) == (1_500_000.0, 1)
        assert progress[-1] == (len(image.data), len(image.data))
        assert len(progress) == math.ceil(len(image.data) / 62)
        assert any("unknown SHA-256" in w for w in warnings)
        reply = falcon.exchange(Command((5, 6, 7), leds=LED_GREEN))
        assert reply == dev.replies[-1]
        assert falcon.ensure_firmware(None) == "running"


def test_load_from_the_environment_variable(make_backend, image_file, monkeypatch):
    monkeypatch.setenv("SWARM_FALCON_FIRMWARE", str(image_file))
    backend = make_backend()
    with Falcon.open(backend=backend) as falcon:
        assert falcon.ensure_firmware(None) == "loaded"
    assert backend.devices[0].state == "running"


def test_missing_firmware_names_both_ways_to_give_it(make_backend, tmp_path):
    backend = make_backend()
    with Falcon.open(backend=backend) as falcon:
        with pytest.raises(FirmwareError) as e:
            falcon.ensure_firmware(None)
        for needed in ("--firmware PATH", "SWARM_FALCON_FIRMWARE", "libnifalcon"):
            assert needed in str(e.value)
        assert e.value.exit_code == EXIT_BAD_INPUT
        with pytest.raises(FirmwareError, match="not found"):
            falcon.ensure_firmware(str(tmp_path / "nope.bin"))
    assert backend.devices[0].resets == 0  # nothing was sent to the boot loader


def test_invalid_image_is_refused_before_the_device_is_touched(make_backend, tmp_path):
    bad = tmp_path / "bad.bin"
    bad.write_bytes(synthetic_image(4)[:-2])  # no terminator
    backend = make_backend()
    with Falcon.open(backend=backend) as falcon:
        with pytest.raises(FirmwareError, match="terminator"):
            falcon.ensure_firmware(str(bad))
    assert backend.devices[0].resets == 0 and backend.devices[0].uploads == []


@pytest.mark.parametrize("options", [
    {"handshake": "leading_zero"}, {"handshake": "split"}, {"handshake_after": 7},
    {"autobaud_reply": b"\x13A"}, {"cts_after_autobaud": False},
])
def test_handshake_and_autobaud_variants_load(make_backend, image, options):
    backend = make_backend(**options)
    with Falcon.open(backend=backend) as falcon:
        falcon.load_firmware(image, retries=1)
        assert falcon.exchange(Command((0, 0, 0))) is not None
    assert backend.devices[0].uploads == [image.data]


def test_handshake_never_answered_fails_clearly(make_backend, image):
    backend = make_backend(handshake="never")
    with Falcon.open(backend=backend) as falcon:
        with pytest.raises(FirmwareLoadError) as e:
            falcon.load_firmware(image, retries=2)
    msg = str(e.value)
    assert "after 2 attempts" in msg and "handshake" in msg and "\n" not in msg
    assert e.value.exit_code == EXIT_DEVICE
    assert backend.devices[0].resets == 2 and backend.devices[0].handshake_requests == 40


def test_handshake_answered_only_in_a_later_cycle(make_backend, image):
    backend = make_backend(handshake_after=25)  # more than one cycle's 20 tries
    with Falcon.open(backend=backend) as falcon:
        falcon.load_firmware(image, retries=3)
    assert backend.devices[0].resets == 2 and backend.devices[0].state == "running"


def test_retries_with_reopen_then_success(make_backend, image):
    backend = make_backend(never_start=2)
    with Falcon.open(backend=backend) as falcon:
        claims = backend.claims
        falcon.load_firmware(image, retries=5)
        assert backend.claims == claims + 2  # the device was reopened before each retry
        assert falcon.exchange(Command((1, 1, 1))) is not None
    assert len(backend.devices[0].uploads) == 3


def test_no_start_after_upload(make_backend, image):
    backend = make_backend(never_start=True)
    with Falcon.open(backend=backend) as falcon:
        with pytest.raises(FirmwareLoadError, match="did not start"):
            falcon.load_firmware(image, retries=3)
    assert len(backend.devices[0].uploads) == 3


def test_wrong_image_for_a_device_that_checks_the_hash(make_backend, image):
    backend = make_backend(require_sha256="0" * 64)
    with Falcon.open(backend=backend) as falcon:
        with pytest.raises(FirmwareLoadError, match="did not start"):
            falcon.load_firmware(image, retries=1)


def test_echo_mismatch_errors_after_every_retry(make_backend, image):
    backend = make_backend(echo_mismatch=True, echo_mismatch_at=100)
    with Falcon.open(backend=backend) as falcon:
        with pytest.raises(FirmwareLoadError) as e:
            falcon.load_firmware(image, retries=3)
    assert "echo mismatch at byte 100" in str(e.value)
    assert backend.devices[0].uploads == []  # the driver stopped mid-upload each time
    assert backend.devices[0].upload_attempts == 3


def test_echo_mismatch_once_then_success(make_backend, image):
    backend = make_backend(echo_mismatch=1)
    with Falcon.open(backend=backend) as falcon:
        falcon.load_firmware(image, retries=2)
    assert backend.devices[0].uploads == [image.data]


def test_reload_over_running_firmware(make_backend, image):
    backend = make_backend(firmware_running=True)
    with Falcon.open(backend=backend) as falcon:
        falcon.load_firmware(validate_image(synthetic_image(7)))
        assert falcon.firmware_running()
    assert backend.devices[0].resets == 1


# --- run-time exchange ------------------------------------------------------------------------

def test_1000_cycles_are_encoded_correctly_both_ways(make_backend):
    backend = make_backend(firmware_running=True, homed=True, trajectory=_wave,
                           buttons=_buttons)
    dev = backend.devices[0]
    sent = []
    with Falcon.open(backend=backend) as falcon:
        for i in range(1000):
            cmd = Command(((i * 37) % 8191 - 4095, 4095 - (i * 53) % 8191, (i % 17) - 8),
                          leds=(LED_GREEN, LED_RED, 0)[i % 3], homing=i % 2 == 0)
            reply = falcon.exchange(cmd)
            sent.append(cmd)
            assert reply == dev.replies[-1]
            t = 0.001 * (i + 1)
            assert reply.encoders == kinematics.encoders_of(_wave(t))
            assert reply.buttons == _buttons(t) and reply.all_homed
        assert dev.commands == sent
        assert (falcon.stats.sent, falcon.stats.received, falcon.stats.resent,
                falcon.stats.malformed) == (1000, 1000, 0, 0)
        p = kinematics.forward(reply.encoders)
        assert max(abs(a - b) for a, b in zip(p, _wave(1.0), strict=True)) < 5e-4


@pytest.mark.parametrize(("options", "resends"), [
    ({"split_every": 1}, False), ({"garbage_every": 2}, False),
    ({"merge_every": 3}, True), ({"corrupt_every": 4}, True), ({"drop_every": 5}, True),
])
def test_partial_merged_corrupt_and_lost_frames(make_backend, options, resends):
    backend = make_backend(firmware_running=True, homed=True, trajectory=_wave,
                           buttons=_buttons, seed=3, **options)
    dev = backend.devices[0]
    sent = []
    # a frozen clock: re-sends and timeouts follow the read counts alone, not the machine's load
    with Falcon.open(backend=backend, clock=lambda: 0.0) as falcon:
        for i in range(200):
            cmd = Command((i, -i, 2 * i))
            sent.append(cmd)
            reply = falcon.exchange(cmd)
            assert reply is not None and reply == dev.replies[-1]
        stats = falcon.stats
        assert (stats.resent > 0) == resends
        assert stats.timeouts == 0
        if "garbage_every" in options or "corrupt_every" in options:
            assert stats.malformed > 0
    assert _dedupe(dev.commands)[:200] == sent  # re-sends repeat a command, never alter one


def test_status_only_reads_are_no_data(make_backend):
    backend = make_backend(firmware_running=True)
    link = transport.Link.open(backend=backend)
    try:
        assert link.read() == b""  # the chip answered with its 2 status bytes only
        assert link.modem_status == 0x01
        link.set_baudrate(1_500_000)
        link.write(encode_command(Command((0, 0, 0))))
        payload = link.read()
        assert payload == encode_reply(backend.devices[0].replies[-1]) and link.read() == b""
    finally:
        link.close()
    assert backend.devices[0].claimed_by is None


def test_silence_gives_none_not_an_error(make_backend):
    backend = make_backend(firmware_running=True, silent_after=3)
    with Falcon.open(backend=backend) as falcon:
        assert all(falcon.exchange(Command((0, 0, 0))) for _ in range(3))
        assert falcon.exchange(Command((0, 0, 0)), timeout_s=0.01) is None
        assert falcon.stats.timeouts == 1 and falcon.stats.resent == 1


def test_unplug_mid_loop_raises_device_lost(make_backend):
    backend = make_backend(firmware_running=True, unplug_after=100)
    falcon = Falcon.open(backend=backend)
    for _ in range(100):
        assert falcon.exchange(Command((10, 10, 10))) is not None
    with pytest.raises(DeviceLostError) as e:
        falcon.exchange(Command((10, 10, 10)))
    assert e.value.exit_code == EXIT_DEVICE and "\n" not in str(e.value)
    assert "lost" in str(e.value)
    assert falcon.lost
    with pytest.raises(DeviceLostError):
        falcon.send_zero()
    falcon.close()  # no error from a device that is gone
    falcon.close()
    assert transport.find_falcons(backend) == []


def test_zero_force_packet_on_close_keeps_the_leds(make_backend):
    backend = make_backend(firmware_running=True)
    falcon = Falcon.open(backend=backend)
    falcon.exchange(Command((900, -900, 300), leds=LED_GREEN, homing=True))
    falcon.close()
    assert backend.devices[0].commands[-1] == Command((0, 0, 0), leds=LED_GREEN, homing=True)
    assert backend.devices[0].claimed_by is None
    falcon.close()
    assert len(backend.devices[0].commands) == 2
    with pytest.raises(DeviceError, match="closed"):
        falcon.exchange(Command((0, 0, 0)))


def test_zero_force_packet_on_exception(make_backend):
    backend = make_backend(firmware_running=True)
    with pytest.raises(RuntimeError), Falcon.open(backend=backend) as falcon:
        falcon.exchange(Command((4000, 4000, 4000), leds=LED_RED))
        raise RuntimeError("the haptic loop crashed")
    assert backend.devices[0].commands[-1] == Command((0, 0, 0), leds=LED_RED)


def test_send_zero(running):
    backend, falcon = running
    falcon.exchange(Command((1, 2, 3), leds=LED_RED))
    reply = falcon.send_zero()
    assert isinstance(reply, Reply)
    assert backend.devices[0].commands[-1] == Command((0, 0, 0), leds=LED_RED)


# --- USB failures and device selection --------------------------------------------------------

def test_permission_denied_message_has_the_udev_rule(make_backend):
    backend = make_backend(permission_denied=True)
    assert [i.accessible for i in transport.find_falcons(backend)] == [False]
    with pytest.raises(DevicePermissionError) as e:
        Falcon.open(backend=backend)
    assert transport.UDEV_RULE in str(e.value)
    assert "udevadm" in str(e.value) and "\n" not in str(e.value)
    assert e.value.exit_code == EXIT_DEVICE


def test_interface_busy(make_backend):
    backend = make_backend(busy=True, firmware_running=True)
    with pytest.raises(DeviceBusyError, match="in use"):
        Falcon.open(backend=backend)


def test_interface_held_by_another_session(make_backend):
    backend = make_backend(firmware_running=True)
    with Falcon.open(backend=backend), pytest.raises(DeviceBusyError):
        Falcon.open(backend=backend)


def test_kernel_driver_is_detached_and_reattached(make_backend):
    backend = make_backend(busy="kernel", firmware_running=True)
    dev = backend.devices[0]
    with Falcon.open(backend=backend) as falcon:
        assert not dev.kernel_driver
        assert falcon.exchange(Command((0, 0, 0))) is not None
    assert dev.kernel_driver


def test_two_falcons_by_index_and_serial(make_backend):
    backend = make_backend(devices=2, firmware_running=True)
    infos = transport.find_falcons(backend)
    assert [(i.index, i.serial, i.product) for i in infos] == [
        (0, "FAKE0001", "FALCON HAPTIC"), (1, "FAKE0002", "FALCON HAPTIC")]
    with Falcon.open(index=1, backend=backend) as second, \
            Falcon.open(serial="FAKE0001", backend=backend) as first:
        assert (first.info.serial, second.info.serial) == ("FAKE0001", "FAKE0002")
        second.exchange(Command((2, 2, 2)))
        first.exchange(Command((1, 1, 1)))
    a, b = backend.devices
    assert a.commands[0] == Command((1, 1, 1)) and b.commands[0] == Command((2, 2, 2))
    assert len(a.commands) == len(b.commands) == 2  # the command and the zero on close
    with pytest.raises(DeviceNotFoundError, match="FAKE0001, FAKE0002"):
        Falcon.open(serial="XYZ", backend=backend)
    with pytest.raises(DeviceNotFoundError, match="index 2"):
        Falcon.open(index=2, backend=backend)


def test_reload_reopens_the_same_falcon_by_serial(make_backend, image):
    backend = make_backend(devices=2, serials=("S-A", "S-B"), never_start=1)
    with Falcon.open(serial="S-B", backend=backend) as falcon:
        falcon.load_firmware(image, retries=2)
        assert falcon.info.serial == "S-B"
    assert backend.devices[0].resets == 0 and len(backend.devices[1].uploads) == 2


def test_no_falcon_connected(make_backend):
    with pytest.raises(DeviceNotFoundError, match="no Novint Falcon"):
        Falcon.open(backend=make_backend(devices=0))


# --- backend injection ------------------------------------------------------------------------

INJECTED = []


def injected_backend():
    """A SWARM_USB_BACKEND target defined outside the package, like a user's own backend."""
    backend = fake.get_backend(firmware_running=True, devices=2, serials=("X1", "X2"))
    INJECTED.append(backend)
    return backend


def test_backend_injection_through_the_environment(monkeypatch):
    monkeypatch.setenv(transport.ENV_BACKEND, f"{__name__}:injected_backend")
    INJECTED.clear()
    assert [i.serial for i in transport.find_falcons()] == ["X1", "X2"]
    with Falcon.open(serial="X2") as falcon:
        assert falcon.exchange(Command((3, 3, 3))) is not None
    assert len(INJECTED) == 2
    assert INJECTED[1].devices[1].commands[0] == Command((3, 3, 3))


def test_shipped_fake_through_the_environment(monkeypatch):
    monkeypatch.setenv(transport.ENV_BACKEND, "swarmcli.device.falcon.fake:running_backend")
    with Falcon.open() as falcon:
        assert falcon.ensure_firmware(None) == "running"
        assert falcon.exchange(Command((0, 0, 0))).all_homed


@pytest.mark.parametrize(("value", "match"), [
    ("no_colon_here", "module:callable"), ("swarmcli.nope:get", "cannot import"),
    ("swarmcli.device.falcon.fake:nothing", "has no"),
    ("swarmcli.device.falcon.fake:ALWAYS", "not callable"),
    (f"{__name__}:_returns_none", "returned no backend"),
    (f"{__name__}:_raises", "failed"), (f"{__name__}:_not_a_backend", "not a pyusb backend"),
])
def test_bad_backend_settings_are_one_line_input_errors(monkeypatch, value, match):
    monkeypatch.setenv(transport.ENV_BACKEND, value)
    with pytest.raises(UsbBackendError, match=match) as e:
        Falcon.open()
    assert e.value.exit_code == EXIT_BAD_INPUT and "\n" not in str(e.value)
    assert "SWARM_USB_BACKEND" in str(e.value)


def _returns_none():
    return None


def _raises():
    raise OSError("boom")


def _not_a_backend():
    return object()


def test_no_libusb_is_one_clear_line(monkeypatch):
    import usb.backend.libusb0
    import usb.backend.libusb1
    import usb.backend.openusb

    for module in (usb.backend.libusb1, usb.backend.libusb0, usb.backend.openusb):
        monkeypatch.setattr(module, "get_backend", lambda *a, **k: None)
    with pytest.raises(DeviceError, match="libusb") as e:
        transport.find_falcons()
    assert "SWARM_USB_BACKEND" in str(e.value) and "\n" not in str(e.value)
