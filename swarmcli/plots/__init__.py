"""Figures: the one package that imports matplotlib (lazily, with the Agg backend).

Each figure module (flow, ...) gets pyplot from ``pyplot()``; nothing else in swarm imports
matplotlib, so ``swarm --help`` and the live loop never pay for it.
"""

from __future__ import annotations


def pyplot():
    """matplotlib.pyplot on the non-interactive Agg backend."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt
