"""``swarm network``: show and check network files, and make them from a picture or a drawing.

``show`` and ``check`` are here; ``from-image``, ``from-svg`` and ``from-dxf`` are in
``network_import.py``, which registers them on ``network_app``.
"""

from __future__ import annotations

import typer

network_app = typer.Typer(
    name="network",
    help="Vessel networks: show and check network files; make them from an image, SVG or DXF.",
    no_args_is_help=True,
    rich_markup_mode=None,
)
