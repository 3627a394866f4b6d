"""Figures: the one package that imports matplotlib (lazily, with the Agg backend).

Each figure module (flow, ...) gets pyplot from ``pyplot()`` and writes through
``save_figure``, so a figure lands whole or not at all (``fileio.atomic_path``); nothing else
in swarm imports matplotlib, so ``swarm --help`` and the live loop never pay for it.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from swarmcli.errors import ParameterError, SwarmError
from swarmcli.fileio import atomic_path


def pyplot():
    """matplotlib.pyplot on the non-interactive Agg backend, unless pyplot is loaded already
    or a notebook's kernel runs this (the Python API's figures then show where the user's
    backend shows them)."""
    import os
    import sys

    import matplotlib

    if ("matplotlib.pyplot" not in sys.modules and "ipykernel" not in sys.modules
            and "inline" not in os.environ.get("MPLBACKEND", "")):
        matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def save_figure(fig: Any, path: str | Path, what: str = "", *,
                error: type[SwarmError] = ParameterError, **savefig: Any) -> Path:
    """Write ``fig`` to ``path`` (PNG, SVG or PDF by its extension) and close it. It goes to
    a temporary beside ``path`` renamed into place at the end, so a failing or interrupted
    write leaves neither a half file nor a changed one; an OSError is one ``error`` line
    naming ``what`` (or the path)."""
    path = Path(path)
    try:
        with atomic_path(path, what, error=error) as tmp:
            # the format by the target's name: the temporary keeps its suffix, but say it
            fig.savefig(tmp, format=path.suffix.lstrip(".").lower() or None, **savefig)
    finally:
        pyplot().close(fig)
    return path
