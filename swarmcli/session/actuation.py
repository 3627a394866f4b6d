"""Currents out to a real rig during a session (``swarm steer --rig CAL --actuator SPEC``).

``CoilSender`` is a session's step hook: after each major step it sends the currents that
drove the step (``sim.drive.last.currents_A``, the coils' lag included) to the actuator
(``swarmcli.device.actuators``), with the session's time at the step's end and a seq that
counts the steps sent. The actuator is opened by the command before the trial is set up and
closed by it on every way out, which sends zero currents last (``Actuator.close``); a missed
acknowledgement or a lost connection (``DeviceLostError``) ends the trial there.
"""

from __future__ import annotations

from typing import Any

from swarmcli.errors import ParameterError


class CoilSender:
    """Sends every major step's coil currents to ``actuator`` (see the module)."""

    def __init__(self, actuator: Any):
        self.actuator = actuator
        self.seq = 0
        self._sim: Any = None
        self._offset_s = 0.0  # session time at the start of the current trial
        self._last_s = 0.0

    def __call__(self, sim: Any) -> None:
        if sim is not self._sim:  # a new trial: its time starts again at 0
            self._sim, self._offset_s = sim, self._last_s
        drive = sim.drive
        if drive is None or drive.last is None:
            return
        t = self._offset_s + sim.time_s
        self.actuator.send(t, self.seq, drive.last.currents_A)
        self.seq += 1
        self._last_s = t


def open_for(spec: str | None, settings) -> Any:
    """The actuator of ``--actuator SPEC`` for the settings' rig, open (None without one);
    refused without a rig of coils (one line, exit 2)."""
    if spec is None:
        return None
    rig = settings.rig
    if rig is None or rig.ideal:
        raise ParameterError(f"--actuator {spec}: needs --rig with a calibration of coils "
                             "(field maps or a multipole model), whose currents it sends")
    from swarmcli.device.actuators import open_actuator

    return open_actuator(spec, rig.coils)


def chained(*hooks):
    """One step hook calling each of ``hooks`` that is not None, in order (None: none)."""
    present = [h for h in hooks if h is not None]
    if not present:
        return None

    def hook(sim: Any) -> None:
        for h in present:
            h(sim)

    return hook
