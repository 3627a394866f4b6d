"""What the live view shows and what a view is: ``ViewState``, the ``View`` protocol, ``NoView``.

No rich here: the loops that feed a view import this module, and only a terminal session
imports the rich display (``terminal.LiveView``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Protocol, runtime_checkable

import numpy as np

from swarmcli.core.network.vessels import Network


@dataclass(frozen=True)
class ViewState:
    """A snapshot of everything the view shows, built by the live loop about 10 times a second."""

    network: Network  # geometry in metres
    positions: np.ndarray  # (N, 2) m, every chain
    status: np.ndarray  # (N,) int16: 0 in the network, 1 inlet, 2 + j outlet j
    goal: str
    next_junction: tuple[float, float] | None  # m; None: past the last bifurcation
    gradient_mT_per_m: tuple[float, float]  # commanded this step (after clipping to the limit)
    limit_mT_per_m: float
    outlet_counts: dict[str, int]  # outlet -> chains through it so far this trial
    inlet: int
    in_network: int
    particles: int
    trial_time_s: float
    duration_s: float  # the trial's time limit
    trial_number: int  # 1, 2, ...
    trials_planned: int | None
    state: str  # waiting, running, paused, stopped, quitting
    loop_rate_hz: float  # measured major-loop rate
    jitter_ms: float
    overruns: int
    kernel_ms: float
    input_name: str
    log_path: str | None
    message: str = ""
    keys_help: str = ""
    replay: str = ""  # a replay's status (e.g. "replay x2, paused"), shown instead of the loop
    # a subsampled log's density of every active chain: (counts (ny, nx), bin centres x (nx,)
    # and y (ny,) in m); positions then hold the sample only and the canvas draws the density
    density: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None
    # steering through a rig's coils: its status line (the currents, a saturated request;
    # view.state.coil_line); "" without a rig
    coils: str = ""
    # a camera beside the session (session.camera.CameraLink.view): the tracked swarm's
    # centroid (m), spread (major, minor axis, m; NaN: nothing seen), orientation (deg) and
    # the camera's status line; None without a camera
    camera: tuple[tuple[float, float], tuple[float, float], float, str] | None = None


def coil_line(currents_A, saturated, feasible: bool, limit_A: float) -> str:
    """The view's line of a rig's coils: each current (A), and which coils a request drives
    to the limit (``saturated``: their indices; ``feasible``: the request was met)."""
    amps = " ".join(f"{float(c):+.1f}" for c in currents_A)
    if saturated:
        where = ",".join(str(i + 1) for i in saturated)
        state = f"SATURATED (coil {where} at {limit_A:g} A)"
    else:
        state = "ok" if feasible else "short of the request"
    return f"coils A {amps}  {state}"



@runtime_checkable
class View(Protocol):
    """A display of the live loop; a context manager around the session."""

    period_s: float  # how often it wants a state (s); math.inf: once, when the session ends

    def __enter__(self) -> Any: ...

    def __exit__(self, *exc: object) -> None: ...

    def update(self, state: ViewState) -> None:
        """Show this snapshot."""
        ...


class NoView:
    """No display (a headless trial paced at real time, a benchmark): nothing is drawn."""

    period_s = math.inf

    def __enter__(self) -> NoView:
        return self

    def __exit__(self, *exc: object) -> None:
        return None

    def update(self, state: ViewState) -> None:
        return None
