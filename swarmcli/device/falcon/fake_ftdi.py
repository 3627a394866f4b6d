"""The fake Falcon's USB side: a duck-typed pyusb backend emulating the FTDI bridge chip.

Serves the descriptors (device, configuration, interface 0 with bulk endpoints 0x81/0x02, string
descriptors), the FTDI vendor requests with the return values pyusb and pyftdi expect (0 for every
OUT request), and bulk transfers: writes go to the device (fake_dsp.FakeFalcon), reads return
64-byte packets of 2 status bytes + up to 62 payload bytes, or just the 2 status bytes when there
is no data (never a timeout, like the chip). Errors are pyusb's own exception types with the errno
libusb would give: EACCES on open, EBUSY on claim, ENODEV after an unplug, EPIPE for an unknown
request.
"""

from __future__ import annotations

import array
import errno

from swarmcli.device.falcon import transport
from swarmcli.device.falcon.fake_dsp import FakeFalcon

PACKET = 64
_STRING_MANUFACTURER, _STRING_PRODUCT, _STRING_SERIAL = 1, 2, 3


class _Descriptor:
    def __init__(self, **fields):
        self.__dict__.update(fields)


def _fill(buf, raw: bytes) -> int:
    """Copy ``raw`` into the start of pyusb's array('B') buffer; returns the count."""
    n = min(len(raw), len(buf))
    buf[:n] = array.array("B", raw[:n])
    return n


def _usb_error(message: str, code: int, err: int) -> transport.USBError:
    return transport.USBError(message, code, err)


class _Handle:
    def __init__(self, device: FakeFalcon):
        self.device = device
        self.open = True


class FakeBackend:
    """pyusb backend with ``devices`` (FakeFalcon each) for assertions; see fake.get_backend."""

    def __init__(self, options):
        self.options = options
        self.devices = [FakeFalcon(i, s, options) for i, s in enumerate(options.serials)]
        self.opened = 0  # open_device calls
        self.claims = 0  # successful claims of interface 0: one per driver (re)open

    # --- enumeration and descriptors --------------------------------------------------------
    def enumerate_devices(self):
        return [d for d in self.devices if not d.unplugged]

    def get_device_descriptor(self, dev: FakeFalcon):
        return _Descriptor(
            bLength=18, bDescriptorType=1, bcdUSB=0x0200, bDeviceClass=0, bDeviceSubClass=0,
            bDeviceProtocol=0, bMaxPacketSize0=8, idVendor=transport.VID, idProduct=transport.PID,
            bcdDevice=0x0600, iManufacturer=_STRING_MANUFACTURER, iProduct=_STRING_PRODUCT,
            iSerialNumber=_STRING_SERIAL, bNumConfigurations=1, bus=1, address=10 + dev.index,
            port_number=1 + dev.index, port_numbers=(1 + dev.index,), speed=2)

    def get_configuration_descriptor(self, dev, config):
        if config != 0:
            raise IndexError("configuration index out of range")
        return _Descriptor(bLength=9, bDescriptorType=2, wTotalLength=32, bNumInterfaces=1,
                           bConfigurationValue=1, iConfiguration=0, bmAttributes=0x80,
                           bMaxPower=50, extra_descriptors=[])

    def get_interface_descriptor(self, dev, intf, alt, config):
        if (intf, alt, config) != (0, 0, 0):
            raise IndexError("interface index out of range")
        return _Descriptor(bLength=9, bDescriptorType=4, bInterfaceNumber=0, bAlternateSetting=0,
                           bNumEndpoints=2, bInterfaceClass=0xFF, bInterfaceSubClass=0xFF,
                           bInterfaceProtocol=0xFF, iInterface=_STRING_PRODUCT,
                           extra_descriptors=[])

    def get_endpoint_descriptor(self, dev, ep, intf, alt, config):
        if (intf, alt, config) != (0, 0, 0) or ep not in (0, 1):
            raise IndexError("endpoint index out of range")
        return _Descriptor(bLength=7, bDescriptorType=5,
                           bEndpointAddress=transport.EP_IN if ep == 0 else transport.EP_OUT,
                           bmAttributes=2, wMaxPacketSize=PACKET, bInterval=0, bRefresh=0,
                           bSynchAddress=0, extra_descriptors=[])

    def _strings(self, dev: FakeFalcon) -> dict[int, str]:
        return {_STRING_MANUFACTURER: "Novint Technologies", _STRING_PRODUCT: transport.PRODUCT,
                _STRING_SERIAL: dev.serial}

    # --- handles, configuration, interfaces ------------------------------------------------
    @staticmethod
    def _alive(handle: _Handle) -> FakeFalcon:
        if handle.device.unplugged:
            raise _usb_error("No such device (it may have been disconnected)", -4, errno.ENODEV)
        return handle.device

    def open_device(self, dev: FakeFalcon):
        if dev.unplugged:
            raise _usb_error("No such device (it may have been disconnected)", -4, errno.ENODEV)
        if self.options.permission_denied:
            raise _usb_error("Access denied (insufficient permissions)", -3, errno.EACCES)
        self.opened += 1
        return _Handle(dev)

    def close_device(self, handle: _Handle) -> None:
        if handle.device.claimed_by is handle:
            handle.device.claimed_by = None
        handle.open = False

    def set_configuration(self, handle, value) -> None:
        self._alive(handle)
        if value != 1:
            raise _usb_error("Invalid parameter", -2, errno.EINVAL)

    def get_configuration(self, handle) -> int:
        self._alive(handle)
        return 1

    def set_interface_altsetting(self, handle, intf, alt) -> None:
        self._alive(handle)

    def claim_interface(self, handle: _Handle, intf: int) -> None:
        dev = self._alive(handle)
        held = dev.claimed_by is not None and dev.claimed_by is not handle
        if self.options.busy == "process" or dev.kernel_driver or held:
            raise _usb_error("Resource busy", -6, errno.EBUSY)
        if dev.claimed_by is not handle:
            self.claims += 1
        dev.claimed_by = handle

    def release_interface(self, handle: _Handle, intf: int) -> None:
        dev = self._alive(handle)
        if dev.claimed_by is handle:
            dev.claimed_by = None

    def is_kernel_driver_active(self, handle, intf) -> bool:
        return self._alive(handle).kernel_driver

    def detach_kernel_driver(self, handle, intf) -> None:
        dev = self._alive(handle)
        if not dev.kernel_driver:
            raise _usb_error("Entity not found", -5, errno.ENOENT)
        dev.kernel_driver = False

    def attach_kernel_driver(self, handle, intf) -> None:
        self._alive(handle).kernel_driver = True

    def clear_halt(self, handle, ep) -> None:
        self._alive(handle)

    def reset_device(self, handle) -> None:
        self._alive(handle)

    def get_parent(self, dev):
        return None

    # --- control requests -----------------------------------------------------------------
    def ctrl_transfer(self, handle, bmRequestType, bRequest, wValue, wIndex, data, timeout):
        dev = self._alive(handle)
        if bmRequestType == 0x80 and bRequest == 6 and wValue >> 8 == 3:
            return self._string_descriptor(dev, wValue & 0xFF, data)
        if bmRequestType == 0x40:
            return self._vendor_out(dev, bRequest, wValue, wIndex)
        if bmRequestType == 0xC0:
            reply = {5: dev.status_bytes(), 0x0A: bytes([dev.latency_ms]), 0x0C: b"\xff",
                     0x90: b"\xff\xff"}.get(bRequest)
            if reply is not None:
                return _fill(data, reply)
        raise _usb_error("Pipe error", -9, errno.EPIPE)

    def _string_descriptor(self, dev: FakeFalcon, index: int, data) -> int:
        if index == 0:
            raw = bytes([4, 3, 0x09, 0x04])
        else:
            text = self._strings(dev).get(index)
            if text is None:
                raise _usb_error("Pipe error", -9, errno.EPIPE)
            body = text.encode("utf-16-le")
            raw = bytes([2 + len(body), 3]) + body
        return _fill(data, raw)

    def _vendor_out(self, dev: FakeFalcon, request: int, value: int, index: int) -> int:
        if request == transport.REQ_RESET:
            dev.purge()  # SIO reset or either purge: the queued output is gone
        elif request == transport.REQ_MODEM_CTRL:
            dev.set_modem(value)
        elif request == transport.REQ_FLOW_CTRL:
            dev.flow = index >> 8
        elif request == transport.REQ_SET_BAUD:
            dev.set_baud(value, index)
        elif request == transport.REQ_SET_DATA:
            dev.line = value
        elif request == transport.REQ_SET_LATENCY:
            if not 1 <= value <= 255:
                raise _usb_error("Invalid parameter", -2, errno.EINVAL)
            dev.latency_ms = value
        elif request not in (6, 7, 0x0B):  # event char, error char, bit mode: accepted
            raise _usb_error("Pipe error", -9, errno.EPIPE)
        return 0

    # --- bulk transfers -------------------------------------------------------------------
    def bulk_write(self, handle, ep, intf, data, timeout) -> int:
        dev = self._alive(handle)
        if ep != transport.EP_OUT:
            raise _usb_error("Pipe error", -9, errno.EPIPE)
        limit = self.options.unplug_after
        if limit is not None and dev.state == "running" and len(dev.commands) >= limit:
            dev.unplugged = True
            raise _usb_error("No such device (it may have been disconnected)", -4, errno.ENODEV)
        dev.receive(bytes(data))
        return len(data)

    def bulk_read(self, handle, ep, intf, buff, timeout) -> int:
        dev = self._alive(handle)
        if ep != transport.EP_IN:
            raise _usb_error("Pipe error", -9, errno.EPIPE)
        size = len(buff)
        if size < 2:
            raise _usb_error("Overflow", -8, errno.EOVERFLOW)
        packets, rest = divmod(size, PACKET)
        room = packets * (PACKET - 2) + max(0, rest - 2)
        payload = dev.read_payload(room)
        status = dev.status_bytes()
        out = bytearray()
        for i in range(0, len(payload), PACKET - 2):
            out += status + payload[i:i + PACKET - 2]
        if not out:
            out += status
        return _fill(buff, bytes(out))

    def intr_write(self, *args):
        raise _usb_error("Pipe error", -9, errno.EPIPE)

    intr_read = iso_write = iso_read = intr_write
