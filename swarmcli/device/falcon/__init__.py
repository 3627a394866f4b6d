"""Novint Falcon over USB: codec, kinematics, firmware, pyusb transport, driver and a fake device.

Layers: ``codec`` (16-byte packets, pure), ``kinematics`` (pure; the 1 kHz path in plain floats),
``firmware`` (boot-table validation), ``transport`` (the only pyusb user), ``driver`` (a Falcon
session), ``fake`` (a pyusb backend that emulates the device for tests and ``--input mock``).
Importing this package imports none of them; ``Falcon`` and ``find_falcons`` load the USB
layers on first use.
"""

from __future__ import annotations

__all__ = ["Falcon", "DeviceInfo", "find_falcons"]


def __getattr__(name: str):
    if name == "Falcon":
        from swarmcli.device.falcon.driver import Falcon

        return Falcon
    if name in ("DeviceInfo", "find_falcons"):
        from swarmcli.device.falcon import transport

        return getattr(transport, name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
