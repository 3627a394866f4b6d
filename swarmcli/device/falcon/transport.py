"""USB transport to the Falcon's FTDI bridge over pyusb; the only module of swarm that imports usb.

Finds Falcons (0403:cb48) through ``usb.core.find(..., backend=...)``, opens and claims interface 0,
sends the FTDI vendor requests (purge, latency, baud, line, DTR/RTS) and moves bulk data, removing
the two FTDI status bytes at the start of every 64-byte IN packet. A read that brings only status
bytes is "no data yet", not an error.

The backend is injectable: an explicit ``backend`` argument, else
``SWARM_USB_BACKEND=module:callable`` (the callable returns any pyusb backend, e.g. the fake
Falcon), else pyusb's default (libusb).
pyusb errors become swarm's DeviceError family: EACCES -> DevicePermissionError (with the udev
rule), EBUSY -> DeviceBusyError (after trying to detach a kernel driver), and any failure after
the device was opened -> DeviceLostError.
"""

from __future__ import annotations

import errno
import importlib
import os
from dataclasses import dataclass

import usb.core
import usb.util

# Exception types of pyusb, for code that must raise what pyusb raises (the fake backend).
# Imported by name (not bound as ``USBError = usb.core.USBError``) so that mypy sees types it
# can use in annotations: pyusb ships no type information, so they are Any to mypy.
from usb.core import NoBackendError, USBError, USBTimeoutError

from swarmcli.errors import (
    DeviceBusyError,
    DeviceError,
    DeviceLostError,
    DeviceNotFoundError,
    DevicePermissionError,
    UsbBackendError,
)

VID, PID = 0x0403, 0xCB48
PRODUCT = "FALCON HAPTIC"
INTERFACE = 0
EP_IN, EP_OUT = 0x81, 0x02
PACKET = 64  # full-speed bulk packet; the first 2 bytes of each IN packet are FTDI status
ENV_BACKEND = "SWARM_USB_BACKEND"

UDEV_RULE = ('SUBSYSTEM=="usb", ATTRS{idVendor}=="0403", ATTRS{idProduct}=="cb48", '
             'MODE="0660", GROUP="plugdev", TAG+="uaccess"')

# FTDI vendor requests (bmRequestType 0x40 out, 0xC0 in).
REQ_RESET, REQ_MODEM_CTRL, REQ_FLOW_CTRL, REQ_SET_BAUD, REQ_SET_DATA = 0, 1, 2, 3, 4
REQ_POLL_MODEM, REQ_SET_LATENCY, REQ_GET_LATENCY = 5, 9, 0x0A
RESET_SIO, PURGE_RX, PURGE_TX = 0, 1, 2
MODEM_CTS = 0x10
DATA_8N1 = 0x0008
_CTRL_TIMEOUT_MS = 1000

# Eighths of the divisor -> FTDI's 3-bit fraction code (BM/R family).
_FRACTION_CODE = {0: 0, 4: 1, 2: 2, 1: 3, 3: 4, 5: 5, 6: 6, 7: 7}
_CODE_EIGHTHS = {code: eighths for eighths, code in _FRACTION_CODE.items()}


def baud_divisor(baud: float) -> tuple[int, int]:
    """(wValue, wIndex) of FTDI SET_BAUDRATE for ``baud``: 3 MHz / (n + k/8), nearest eighth."""
    if not 183 <= baud <= 3_000_000:
        raise ValueError(f"baud rate {baud} is outside 183..3000000")
    eighths = round(24_000_000 / baud)
    if eighths < 12:
        return 0, 0  # wValue 0 means 3 Mbaud
    if eighths < 16:
        return 1, 0  # wValue 1 means 2 Mbaud
    n, frac = divmod(eighths, 8)
    code = _FRACTION_CODE[frac]
    return n | ((code & 3) << 14), code >> 2


def baud_of_divisor(w_value: int, w_index: int) -> float:
    """The baud rate an FTDI BM/R chip runs at for a SET_BAUDRATE (wValue, wIndex)."""
    n = w_value & 0x3FFF
    code = (w_value >> 14) | ((w_index & 1) << 2)
    if n == 0 and code == 0:
        return 3_000_000.0
    if n == 1 and code == 0:
        return 2_000_000.0
    return 3_000_000.0 / (n + _CODE_EIGHTHS[code] / 8)


def strip_status(raw) -> tuple[bytes, int | None]:
    """Payload of a bulk-IN transfer without the 2 status bytes of each 64-byte packet.

    Also returns the modem-status byte of the last packet (None for an empty transfer).
    """
    raw = bytes(raw)
    payload = b"".join(raw[i + 2:i + PACKET] for i in range(0, len(raw), PACKET))
    modem = raw[(len(raw) - 1) // PACKET * PACKET] if raw else None
    return payload, modem


def backend_from_env():
    """The pyusb backend named by ``SWARM_USB_BACKEND=module:callable``; None when unset."""
    spec = os.environ.get(ENV_BACKEND, "").strip()
    if not spec:
        return None
    where = f"{ENV_BACKEND}={spec!r}"
    module_name, sep, attr = spec.partition(":")
    if not sep or not module_name or not attr:
        raise UsbBackendError(f"{where} is not module:callable (for example "
                              "swarmcli.device.falcon.fake:get_backend)")
    try:
        module = importlib.import_module(module_name)
    except Exception as e:  # any import failure is the user's setting, reported in one line
        raise UsbBackendError(f"{where}: cannot import {module_name!r} "
                              f"({type(e).__name__}: {e})") from None
    func: object = module
    for part in attr.split("."):
        func = getattr(func, part, None)
        if func is None:
            raise UsbBackendError(f"{where}: module {module_name!r} has no {attr!r}")
    if not callable(func):
        raise UsbBackendError(f"{where}: {attr!r} is not callable")
    try:
        backend = func()
    except Exception as e:  # the user's callable failed; say so instead of a traceback
        raise UsbBackendError(f"{where}: {attr}() failed ({type(e).__name__}: {e})") from None
    if backend is None:
        raise UsbBackendError(f"{where}: {attr}() returned no backend (None); for pyusb's "
                              "libusb backends this means the library is not installed")
    if not callable(getattr(backend, "enumerate_devices", None)):
        raise UsbBackendError(f"{where}: {attr}() returned {type(backend).__name__}, not a "
                              "pyusb backend (no enumerate_devices)")
    return backend


def _errno_of(e: USBError) -> int | None:
    if e.errno is not None:
        return e.errno
    # Some backends fill only the libusb code.
    return {-1: errno.EIO, -3: errno.EACCES, -4: errno.ENODEV, -6: errno.EBUSY,
            -7: errno.ETIMEDOUT, -9: errno.EPIPE}.get(e.backend_error_code)


def permission_message(where: str) -> str:
    return (f"permission denied opening the Falcon ({where}); on Linux add the udev rule "
            f"{UDEV_RULE} to /etc/udev/rules.d/40-novint-falcon.rules, run "
            "'udevadm control --reload-rules && udevadm trigger' and replug the Falcon; "
            "on Windows bind WinUSB to it with Zadig")


def _open_error(e: USBError, where: str, action: str) -> DeviceError:
    code = _errno_of(e)
    if code == errno.EACCES:
        return DevicePermissionError(permission_message(where))
    if code == errno.EBUSY:
        return DeviceBusyError(f"the Falcon ({where}) is in use by another program or driver "
                               f"({action}: {e.strerror or e}); close other Falcon programs and "
                               "retry")
    if code in (errno.ENODEV, errno.ENOENT):
        return DeviceLostError(f"the Falcon ({where}) disappeared while {action}")
    if code == errno.ENOSYS or e.backend_error_code == -12:
        return DeviceError(f"libusb cannot open the Falcon ({where}): no usable driver is bound; "
                           "on Windows bind WinUSB to it with Zadig")
    return DeviceError(f"USB error while {action} the Falcon ({where}): {e.strerror or e}")


def _no_backend() -> DeviceError:
    return DeviceError("no USB backend: pyusb found no libusb library; install libusb 1.0 "
                       "(Debian/Ubuntu: apt install libusb-1.0-0, macOS: brew install libusb) "
                       f"or set {ENV_BACKEND}=module:callable")


@dataclass(frozen=True)
class DeviceInfo:
    """A Falcon found on the bus; ``index`` is its position in enumeration order."""

    index: int
    serial: str
    bus: int | None
    address: int | None
    product: str
    accessible: bool = True

    @property
    def where(self) -> str:
        place = f"bus {self.bus} address {self.address}" if self.bus is not None else "USB"
        return f"Falcon {self.index}, {place}" + (f", serial {self.serial}" if self.serial else "")


def _read_string(dev, index: int) -> str:
    """A string descriptor read with plain control transfers, so errors keep their errno."""
    if not index:
        return ""
    lang = dev.ctrl_transfer(0x80, 6, 0x0300, 0, 255, _CTRL_TIMEOUT_MS)
    langid = lang[2] | (lang[3] << 8) if len(lang) >= 4 else 0x0409
    buf = dev.ctrl_transfer(0x80, 6, 0x0300 | index, langid, 255, _CTRL_TIMEOUT_MS)
    length = min(len(buf), buf[0]) & ~1 if len(buf) else 0
    return bytes(buf[2:length]).decode("utf-16-le", errors="replace")


def _enumerate(backend) -> list[tuple[object, DeviceInfo]]:
    if backend is None:
        backend = backend_from_env()
    try:
        devices = list(usb.core.find(find_all=True, idVendor=VID, idProduct=PID,
                                     backend=backend))
    except NoBackendError:
        raise _no_backend() from None
    except USBError as e:
        raise DeviceError(f"cannot list USB devices: {e.strerror or e}") from None
    found = []
    for index, dev in enumerate(devices):
        serial, product, accessible = "", "", True
        try:
            serial = _read_string(dev, dev.iSerialNumber)
            product = _read_string(dev, dev.iProduct)
        except USBError as e:
            accessible = _errno_of(e) != errno.EACCES
        finally:
            usb.util.dispose_resources(dev)
        found.append((dev, DeviceInfo(index, serial, getattr(dev, "bus", None),
                                      getattr(dev, "address", None), product, accessible)))
    return found


def find_falcons(backend=None) -> list[DeviceInfo]:
    """Every connected Falcon (no claim, no I/O beyond reading its strings)."""
    return [info for _, info in _enumerate(backend)]


def _select(found, index: int, serial: str | None):
    if not found:
        raise DeviceNotFoundError(f"no Novint Falcon found (USB {VID:04x}:{PID:04x}); check the "
                                  "cable and the power supply")
    if serial is not None:
        for dev, info in found:
            if info.serial == serial:
                return dev, info
        have = ", ".join(info.serial or "?" for _, info in found)
        raise DeviceNotFoundError(f"no Falcon with serial {serial!r}; connected: {have}")
    if not 0 <= index < len(found):
        raise DeviceNotFoundError(f"Falcon index {index} not found: {len(found)} connected "
                                  f"(indices 0..{len(found) - 1})")
    return found[index]


class Link:
    """An open, claimed Falcon: FTDI control requests and bulk I/O without status bytes."""

    def __init__(self, dev, info: DeviceInfo):
        self._dev = dev
        self.info = info
        self.modem_status = 0  # last FTDI modem-status byte seen (CTS = 0x10)
        self._detached = False
        self._closed = False

    @classmethod
    def open(cls, index: int = 0, serial: str | None = None, backend=None) -> Link:
        """Find the Falcon by serial (if given) or index, open it and claim interface 0."""
        dev, info = _select(_enumerate(backend), index, serial)
        if not info.accessible:
            raise DevicePermissionError(permission_message(info.where))
        link = cls(dev, info)
        try:
            link._claim()
        except BaseException:
            usb.util.dispose_resources(dev)
            raise
        return link

    def _claim(self) -> None:
        where = self.info.where
        try:
            usb.util.claim_interface(self._dev, INTERFACE)
            return
        except USBError as e:
            if _errno_of(e) != errno.EBUSY:
                raise _open_error(e, where, "claiming") from None
            busy = e
        try:
            active = self._dev.is_kernel_driver_active(INTERFACE)
        except (NotImplementedError, USBError):
            active = False
        if not active:
            raise _open_error(busy, where, "claiming interface 0") from None
        try:
            self._dev.detach_kernel_driver(INTERFACE)
            self._detached = True
            usb.util.claim_interface(self._dev, INTERFACE)
        except USBError as e:
            raise DeviceBusyError(f"the Falcon ({where}) is held by a kernel driver (ftdi_sio?) "
                                  f"that could not be detached ({e.strerror or e}); unbind it or "
                                  "remove the new_id you gave ftdi_sio") from None

    def _lost(self, e: USBError, action: str) -> DeviceLostError:
        return DeviceLostError(f"Falcon lost ({self.info.where}): USB error while {action} "
                               f"({e.strerror or e}); check the cable and power, then restart")

    def control(self, request: int, value: int, index: int = 0) -> None:
        """One FTDI vendor OUT request with no data stage."""
        try:
            self._dev.ctrl_transfer(0x40, request, value, index, None, _CTRL_TIMEOUT_MS)
        except USBError as e:
            raise self._lost(e, f"sending FTDI request {request}") from None

    def purge(self) -> None:
        self.control(REQ_RESET, PURGE_RX)
        self.control(REQ_RESET, PURGE_TX)

    def set_latency(self, ms: int) -> None:
        self.control(REQ_SET_LATENCY, int(ms))

    def set_baudrate(self, baud: float) -> None:
        value, index = baud_divisor(baud)
        self.control(REQ_SET_BAUD, value, index)

    def set_line_8n1(self) -> None:
        self.control(REQ_SET_DATA, DATA_8N1)

    def set_flow_none(self) -> None:
        self.control(REQ_FLOW_CTRL, 0)

    def set_dtr(self, high: bool) -> None:
        self.control(REQ_MODEM_CTRL, 0x0101 if high else 0x0100)

    def set_rts(self, high: bool) -> None:
        self.control(REQ_MODEM_CTRL, 0x0202 if high else 0x0200)

    def poll_modem(self) -> int:
        try:
            raw = self._dev.ctrl_transfer(0xC0, REQ_POLL_MODEM, 0, 0, 2, _CTRL_TIMEOUT_MS)
        except USBError as e:
            raise self._lost(e, "polling the modem status") from None
        self.modem_status = raw[0] if len(raw) else 0
        return self.modem_status

    def write(self, data: bytes, timeout_ms: int = 1000) -> None:
        """Write all of ``data`` to the bulk-OUT endpoint."""
        data = bytes(data)
        try:
            while data:
                n = self._dev.write(EP_OUT, data, timeout_ms)
                if n <= 0:
                    raise USBError("zero-length write", None, errno.EIO)
                data = data[n:]
        except USBError as e:
            raise self._lost(e, "writing") from None

    def read(self, size: int = 8 * PACKET, timeout_ms: int = 100) -> bytes:
        """Payload of one bulk-IN transfer (b'' when only status bytes came or it timed out)."""
        try:
            raw = self._dev.read(EP_IN, size, timeout_ms)
        except USBTimeoutError:
            return b""
        except USBError as e:
            raise self._lost(e, "reading") from None
        payload, modem = strip_status(raw)
        if modem is not None:
            self.modem_status = modem
        return payload

    def close(self) -> None:
        """Release the interface and the handle; errors are ignored (the device may be gone)."""
        if self._closed:
            return
        self._closed = True
        try:
            usb.util.release_interface(self._dev, INTERFACE)
        except (USBError, ValueError):
            pass
        if self._detached:
            try:
                self._dev.attach_kernel_driver(INTERFACE)
            except (NotImplementedError, USBError):
                pass
        try:
            usb.util.dispose_resources(self._dev)
        except (USBError, ValueError):
            pass
