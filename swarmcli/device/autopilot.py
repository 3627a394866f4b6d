"""The autopilot as an input: ``--input autopilot[:NAME]`` (``core.control``) plays the operator.

The loops call ``observe(sim)`` before each major step, so the autopilot sees the particles of
the trial that is running; a new trial (a new Simulation) resets the controller.
"""

from __future__ import annotations

from swarmcli.core.control import DEFAULT_AUTOPILOT, controller_names, make_controller
from swarmcli.device.inputs import Input
from swarmcli.errors import InputSpecError


class AutopilotInput(Input):
    """A controller from ``core.control`` behind the input interface of the loops."""

    kind = "autopilot"

    def __init__(self, name: str, limit_T_per_m: float):
        try:
            self.controller = make_controller(name)
        except ValueError as e:
            raise InputSpecError(f"--input autopilot:{name}: {e}") from None
        self.name = name
        self.limit = float(limit_T_per_m)
        self._sim = None

    @property
    def peak_T_per_m(self) -> float:
        return self.limit

    def observe(self, sim) -> None:
        if sim is not self._sim:
            self.controller.reset(sim.raster, sim.goal, sim.params.gradient_limit_T_per_m)
            self._sim = sim

    def gradient_at(self, t_s: float) -> tuple[float, float]:
        if self._sim is None:
            return (0.0, 0.0)
        sim = self._sim
        return self.controller.command(t_s, sim.positions, sim.status)


def parse_autopilot(spec: str, limit_T_per_m: float) -> AutopilotInput:
    """``autopilot`` (the default autopilot) or ``autopilot:NAME``."""
    _, sep, name = spec.partition(":")
    if sep and not name:
        raise InputSpecError(f"--input {spec!r}: name an autopilot; allowed: "
                             f"{', '.join(controller_names())}")
    return AutopilotInput(name or DEFAULT_AUTOPILOT, limit_T_per_m)
