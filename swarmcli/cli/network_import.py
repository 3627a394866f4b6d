"""``swarm network from-image``, ``from-svg`` and ``from-dxf``: network files from a picture of
vessels or a CAD drawing of a chip (registered on ``network.network_app``)."""

from __future__ import annotations

from swarmcli.cli.network import network_app  # noqa: F401  (the commands register on it)
