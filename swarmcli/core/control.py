"""Autopilots: controllers that play the operator, one gradient per major step.

A controller sees what the operator sees: the network (its geometry and raster), the goal
outlet and the particle positions and statuses; not the flow field. ``reset`` is called once
per trial, ``command`` once per major step before the step runs; the gradient it returns (T/m)
is never larger than the limit it was reset with. Controllers are deterministic: the same
trial gives the same commands, serially, in a process pool or on a cluster.
"""

from __future__ import annotations

import math

import numpy as np

from swarmcli.core.grid import Raster


class Controller:
    """The interface every autopilot implements; this base is the ``none`` autopilot."""

    name = "none"
    summary = "zero input: the swarm splits with the flow"

    def reset(self, raster: Raster, goal: str, limit_T_per_m: float) -> None:
        """Start a trial in ``raster.network`` toward ``goal`` with this gradient limit."""
        self.raster, self.goal, self.limit = raster, goal, float(limit_T_per_m)

    def command(self, t_s: float, positions: np.ndarray, status: np.ndarray
                ) -> tuple[float, float]:
        """The gradient (T/m) for the major step that starts at trial time ``t_s``.

        ``positions`` (N, 2) in m and ``status`` (N,) (0 = still in the network) of every
        chain. Returns at most ``limit`` in magnitude.
        """
        return (0.0, 0.0)


def clip_to_limit(gx: float, gy: float, limit: float) -> tuple[float, float]:
    """(gx, gy) scaled down to the limit if larger; NaN becomes zero."""
    if not (math.isfinite(gx) and math.isfinite(gy)):
        return (0.0, 0.0)
    size = math.hypot(gx, gy)
    if size > limit:
        s = limit / size
        return (gx * s, gy * s)
    return (float(gx), float(gy))


CONTROLLERS: dict[str, type[Controller]] = {"none": Controller}
DEFAULT_AUTOPILOT = "none"  # the best controller once there is one


def controller_names() -> tuple[str, ...]:
    return tuple(CONTROLLERS)


def make_controller(name: str) -> Controller:
    """A new controller by name; ValueError names the allowed ones."""
    try:
        return CONTROLLERS[name]()
    except KeyError:
        raise ValueError(f"autopilot {name!r} is unknown; allowed: "
                         f"{', '.join(CONTROLLERS)}") from None
