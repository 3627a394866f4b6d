"""The fake Falcon as a pyusb backend: descriptors, FTDI requests, status bytes, state machine."""

from __future__ import annotations

import errno

import pytest
import usb.core
import usb.util

from swarmcli.device.falcon import codec, fake, kinematics, transport
from swarmcli.device.falcon.fake_dsp import boot_table_length
from swarmcli.device.falcon.firmware import synthetic_image


def _device(backend, i=0):
    return list(usb.core.find(find_all=True, idVendor=0x0403, idProduct=0xCB48,
                              backend=backend))[i]


def _vendor(dev, request, value, index=0):
    return dev.ctrl_transfer(0x40, request, value, index, None, 1000)


def test_descriptors_and_strings_as_pyusb_reads_them():
    backend = fake.get_backend(devices=2, serials=("A1", "B2"))
    devs = list(usb.core.find(find_all=True, idVendor=0x0403, idProduct=0xCB48,
                              backend=backend))
    assert len(devs) == 2
    dev = devs[1]
    assert (dev.idVendor, dev.idProduct, dev.bcdDevice, dev.bNumConfigurations) == (
        0x0403, 0xCB48, 0x0600, 1)
    assert dev.bus == 1 and dev.address == 11
    assert dev.serial_number == "B2"
    assert dev.product == "FALCON HAPTIC"
    assert dev.manufacturer == "Novint Technologies"
    cfg = dev.get_active_configuration()
    intf = cfg[(0, 0)]
    assert (intf.bInterfaceNumber, intf.bNumEndpoints, intf.bInterfaceClass) == (0, 2, 0xFF)
    eps = [(e.bEndpointAddress, e.bmAttributes, e.wMaxPacketSize) for e in intf]
    assert eps == [(0x81, 2, 64), (0x02, 2, 64)]
    usb.util.dispose_resources(dev)


def test_vendor_requests_return_zero_and_in_requests_fill_data():
    backend = fake.get_backend()
    dev = _device(backend)
    for request, value in [(0, 0), (0, 1), (0, 2), (1, 0x0101), (2, 0), (3, 0x4138), (4, 8),
                           (9, 16), (0x0B, 0)]:
        assert _vendor(dev, request, value) == 0
    falcon = backend.devices[0]
    assert (falcon.baud, falcon.latency_ms, falcon.dtr) == (9600.0, 16, True)
    assert bytes(dev.ctrl_transfer(0xC0, 5, 0, 0, 2)) == b"\x01\x60"
    assert bytes(dev.ctrl_transfer(0xC0, 0x0A, 0, 0, 1)) == b"\x10"
    with pytest.raises(usb.core.USBError) as e:
        dev.ctrl_transfer(0x40, 0x55, 0, 0, None)
    assert e.value.errno == errno.EPIPE
    usb.util.dispose_resources(dev)


@pytest.mark.parametrize(("baud", "divisor"), [(9600, (0x4138, 0)), (142857, (0x0015, 0)),
                                                (1_500_000, (0x0002, 0)),
                                                (140000, (0x0015, 1))])
def test_baud_divisor_encoding_round_trips(baud, divisor):
    assert transport.baud_divisor(baud) == divisor
    assert transport.baud_of_divisor(*divisor) == pytest.approx(baud, rel=0.003)


def test_every_read_starts_with_status_bytes_and_status_only_means_no_data():
    backend = fake.get_backend(firmware_running=True)
    dev = _device(backend)
    assert bytes(dev.read(0x81, 64, 100)) == b"\x01\x60"
    _vendor(dev, 3, 0x0002)  # 1.5 Mbaud: the firmware listens
    cmds = [codec.Command((i, -i, 0)) for i in range(5)]
    dev.write(0x02, b"".join(codec.encode_command(c) for c in cmds), 100)
    assert backend.devices[0].commands == cmds
    raw = bytes(dev.read(0x81, 512, 100))  # 5 replies = 80 payload bytes in 2 packets
    assert len(raw) == 84 and raw[0:2] == raw[64:66] == b"\x01\x60"
    payload, modem = transport.strip_status(raw)
    assert modem == 0x01
    assert codec.FrameParser().feed(payload) == backend.devices[0].replies
    assert bytes(dev.read(0x81, 64, 100)) == b"\x01\x60"
    usb.util.dispose_resources(dev)


def _load_by_hand(backend, dev, image: bytes, chunk=62):
    _vendor(dev, 9, 16)
    _vendor(dev, 3, 0x4138)
    _vendor(dev, 1, 0x0100)
    _vendor(dev, 1, 0x0101)
    dev.write(0x02, b"\nC\r")
    assert bytes(dev.read(0x81, 64))[2:] == b"\nD,\r"
    _vendor(dev, 1, 0x0100)
    _vendor(dev, 3, 0x0015)
    dev.write(0x02, b"A")
    raw = bytes(dev.read(0x81, 64))
    assert raw[2:] == b"A" and raw[0] & 0x10  # CTS raised after the auto-baud byte
    echo = b""
    for i in range(0, len(image), chunk):
        dev.write(0x02, image[i:i + chunk])
        echo += transport.strip_status(dev.read(0x81, 512))[0]
    return echo


def test_state_machine_from_power_on_to_running_and_back():
    backend = fake.get_backend(trajectory=lambda t: (0.0, 0.0, 0.11), homed=True)
    falcon = backend.devices[0]
    dev = _device(backend)
    _vendor(dev, 3, 0x0002)
    dev.write(0x02, codec.encode_command(codec.Command((0, 0, 0))))
    assert falcon.state == "no_firmware" and falcon.commands == []
    image = synthetic_image(words=100, blocks=2)
    assert boot_table_length(image + b"xyz") == len(image)
    assert boot_table_length(image[:-2]) is None
    assert _load_by_hand(backend, dev, image, chunk=58) == image  # any chunking is accepted
    assert falcon.state == "running" and falcon.uploads == [image]
    dev.write(0x02, codec.encode_command(codec.Command((1, 2, 3), homing=True)))
    assert falcon.state == "running" and falcon.commands == []  # still at 142 kbaud
    _vendor(dev, 3, 0x0002)
    dev.write(0x02, codec.encode_command(codec.Command((1, 2, 3), homing=True)))
    reply = codec.decode_reply(bytes(dev.read(0x81, 64))[2:])
    assert reply == codec.Reply((-516, -516, -516), buttons=0, homed=7)
    _vendor(dev, 1, 0x0100)
    _vendor(dev, 1, 0x0101)  # a DTR edge resets the DSP: the program is gone
    assert falcon.state == "handshake" and falcon.resets == 2
    usb.util.dispose_resources(dev)


def test_handshake_needs_9600_baud():
    backend = fake.get_backend()
    dev = _device(backend)
    _vendor(dev, 3, 0x0002)
    _vendor(dev, 1, 0x0100)
    _vendor(dev, 1, 0x0101)
    dev.write(0x02, b"\nC\r")
    assert bytes(dev.read(0x81, 64)) == b"\x01\x60"
    usb.util.dispose_resources(dev)


def test_homing_after_and_unhomed_encoders_count_from_power_on():
    traj = lambda t: (0.0, 0.0, 0.11 + 0.01 * t)  # noqa: E731 - a one-line path
    backend = fake.get_backend(firmware_running=True, trajectory=traj, homing_after=2)
    dev = _device(backend)
    _vendor(dev, 3, 0x0002)
    replies = []
    for _ in range(4):
        dev.write(0x02, codec.encode_command(codec.Command((0, 0, 0), homing=True)))
        replies.append(codec.decode_reply(bytes(dev.read(0x81, 64))[2:]))
    assert [r.homed for r in replies] == [0, 0, 7, 7]
    origin = kinematics.encoders_of(traj(0.0))
    true1 = kinematics.encoders_of(traj(0.001))
    assert replies[0].encoders == tuple(a - b for a, b in zip(true1, origin, strict=True))
    assert replies[3].encoders == kinematics.encoders_of(traj(0.004))  # absolute once homed
    usb.util.dispose_resources(dev)


def test_faults_raise_pyusb_errors_with_the_libusb_errno():
    dev = _device(fake.get_backend(permission_denied=True))
    with pytest.raises(usb.core.USBError) as e:
        dev.ctrl_transfer(0xC0, 5, 0, 0, 2)
    assert (e.value.errno, e.value.backend_error_code) == (errno.EACCES, -3)

    dev = _device(fake.get_backend(busy=True))
    with pytest.raises(usb.core.USBError) as e:
        usb.util.claim_interface(dev, 0)
    assert e.value.errno == errno.EBUSY

    backend = fake.get_backend(firmware_running=True, unplug_after=1)
    dev = _device(backend)
    _vendor(dev, 3, 0x0002)
    dev.write(0x02, codec.encode_command(codec.Command((0, 0, 0))))
    with pytest.raises(usb.core.USBError) as e:
        dev.write(0x02, codec.encode_command(codec.Command((0, 0, 0))))
    assert e.value.errno == errno.ENODEV
    with pytest.raises(usb.core.USBError):
        dev.read(0x81, 64)
    assert list(usb.core.find(find_all=True, backend=backend)) == []


@pytest.mark.parametrize("bad", [{"handshake": "loud"}, {"busy": "maybe"}, {"devices": -1},
                                 {"serials": ("A",), "devices": 2}, {"drop_every": -1},
                                 {"autobaud_reply": b"B"}, {"unplug_after": 1.5}])
def test_bad_fake_options_are_refused(bad):
    with pytest.raises(ValueError):
        fake.get_backend(**bad)
