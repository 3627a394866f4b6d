"""What the trial loops record to: the ``TrialLog`` protocol, a session log behind it, or none.

The headless loop, the live loop and the sweep's trials call every member of a ``TrialLog``
unconditionally: ``LogRecording`` writes them to a ``logfile.SessionWriter``; ``NoLog`` drops
them. A frame is handed over as the simulation itself (``frame_of``), so that a session without
a log never copies the particles' state out of the engine (a copy from the GPU with the cuda
backend, a reordering copy for large sorted swarms on the cpu).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any, Protocol, runtime_checkable

import numpy as np

from swarmcli.device.inputs import RawInput


@runtime_checkable
class TrialLog(Protocol):
    """Trials, frames and events of one session, in session time (s)."""

    @property
    def path(self) -> Path | None:
        """The log file (None: nothing is written)."""
        ...

    @property
    def frames(self) -> int:
        """Frames recorded so far."""
        ...

    @property
    def trial(self) -> int:
        """The number of the trial the next frame belongs to (0 before the first)."""
        ...

    @property
    def next_trial_start_s(self) -> float:
        """When a trial begun now starts in session time (0 for the first)."""
        ...

    @property
    def input_spec(self) -> str:
        """The session's ``--input``, for the trial-start text."""
        ...

    def start_trial(self, number: int, sim: Any, t0_s: float, text: str) -> None:
        """Trial ``number`` starts at session time ``t0_s``: its event and its start state."""
        ...

    def frame_of(self, sim: Any, t0_s: float, gradient_mT_per_m: tuple[float, float],
                 raw_input: RawInput | None = None) -> None:
        """The state of ``sim`` after a major step of the given gradient, the trial having
        started at session time ``t0_s``."""
        ...

    def end_trial(self, t_s: float, reason: str) -> None: ...

    def event(self, t_s: float, kind: str, text: str = "") -> None: ...

    def flush(self) -> None:
        """Write what waits in memory (the loop is about to wait for the operator)."""
        ...


class NoLog:
    """A session that is not recorded (``--no-log``, sweeps with ``--no-logs``)."""

    path: Path | None = None
    frames = 0
    trial = 0
    next_trial_start_s = 0.0
    input_spec = ""

    def start_trial(self, number: int, sim: Any, t0_s: float, text: str) -> None:
        return None

    def frame_of(self, sim: Any, t0_s: float, gradient_mT_per_m: tuple[float, float],
                 raw_input: RawInput | None = None) -> None:
        return None

    def end_trial(self, t_s: float, reason: str) -> None:
        return None

    def event(self, t_s: float, kind: str, text: str = "") -> None:
        return None

    def flush(self) -> None:
        return None


class LogRecording:
    """A ``TrialLog`` written to a session log (a ``logfile.SessionWriter``, open)."""

    def __init__(self, writer: Any):
        self.writer = writer

    @property
    def path(self) -> Path | None:
        return self.writer.path

    @property
    def frames(self) -> int:
        return self.writer.frames

    @property
    def trial(self) -> int:
        return self.writer.trial

    @property
    def next_trial_start_s(self) -> float:
        return self.writer.next_trial_start_s

    @property
    def input_spec(self) -> str:
        return self.writer.meta.input

    def start_trial(self, number: int, sim: Any, t0_s: float, text: str) -> None:
        self.writer.begin_trial(number, t0_s, text)
        self.writer.frame(t0_s + sim.time_s, (0.0, 0.0), sim.positions, sim.status,
                          inlet_speed_m_per_s=sim.inlet_speed_m_per_s, **coil_state(sim))

    def frame_of(self, sim: Any, t0_s: float, gradient_mT_per_m: tuple[float, float],
                 raw_input: RawInput | None = None) -> None:
        self.writer.frame(t0_s + sim.time_s, gradient_mT_per_m, sim.positions, sim.status,
                          exit_time=sim.exit_time + t0_s if t0_s else sim.exit_time,
                          raw_input=raw_input, inlet_speed_m_per_s=sim.inlet_speed_m_per_s,
                          **coil_state(sim))

    def end_trial(self, t_s: float, reason: str) -> None:
        self.writer.end_trial(t_s, reason)

    def event(self, t_s: float, kind: str, text: str = "") -> None:
        self.writer.event(t_s, kind, text)

    def flush(self) -> None:
        self.writer.flush()


def coil_state(sim: Any) -> dict[str, Any]:
    """A frame's coil currents (A) and the field (T) they make at the swarm's centroid, for a
    trial steered through a rig's coils (``sim.drive``); nothing for one without. Before the
    first major step the coils carry no current."""
    drive = getattr(sim, "drive", None)  # an engine's Simulation has one (None: no rig)
    if drive is None:
        return {}
    last = drive.last
    centroid = sim.centroid_m
    return {"coil_currents_A": np.zeros(drive.k) if last is None else last.currents_A,
            "rig_field_T": None if centroid is None else drive.field_at(centroid),
            "rig_saturated": None if last is None else bool(last.saturated)}


def recording(writer: Any | None) -> TrialLog:
    """The ``TrialLog`` of an open session writer, or ``NoLog`` for None."""
    return NoLog() if writer is None else LogRecording(writer)
