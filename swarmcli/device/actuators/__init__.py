"""Currents out to a real rig's coils: the ``Actuator`` (``base``: the rules every actuator
keeps, zero currents last on every way out), ``open_actuator(spec, coils)`` (``registry``:
``NAME[:ARGS]``, built-ins and plugins of the entry-point group ``swarmcli.actuators``), the
built-ins ``tcp:HOST:PORT`` (``tcp``, over ``wire``: schemas/actuator-tcp-v1.md), ``null``
and ``log:FILE`` (``offline``), and ``ping`` (``swarm rig ping``: the link's round trips).
May import signals, fileio and errors; numpy; the standard library's sockets.
"""

from __future__ import annotations

from swarmcli.device.actuators.base import Actuator
from swarmcli.device.actuators.registry import GROUP, available, open_actuator

__all__ = ["Actuator", "GROUP", "available", "open_actuator"]
