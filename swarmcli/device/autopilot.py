"""The autopilot as an input: ``--input autopilot[:NAME]`` (``core.control``) plays the operator.

The loops call ``observe(sim)`` before each major step, so the autopilot sees the particles of
the trial that is running; a new trial (a new Simulation) resets the controller.
"""

from __future__ import annotations

from swarmcli.core.control.autopilots import (
    DEFAULT_AUTOPILOT,
    Controller,
    controller_names,
    make_controller,
)
from swarmcli.device.inputs import Input
from swarmcli.errors import InputSpecError, ParameterError

OPERATOR = "operator"


def autopilot_names() -> tuple[str, ...]:
    """Every autopilot: the model's controllers and the simulated operator."""
    return (*controller_names(), OPERATOR)


def make_autopilot(name: str, operator: dict | None = None) -> Controller:
    """A new autopilot by name (``operator``: the simulated operator's parameters, user keys);
    ValueError names the allowed ones."""
    if name == OPERATOR:
        from swarmcli.device.operator import OperatorController, operator_params

        return OperatorController(operator_params(operator))
    if operator:
        raise ParameterError(f"operator parameters are for autopilot:{OPERATOR}, not {name!r}")
    try:
        return make_controller(name)
    except ValueError:
        raise ValueError(f"autopilot {name!r} is unknown; allowed: "
                         f"{', '.join(autopilot_names())}") from None


class AutopilotInput(Input):
    """A controller from ``core.control`` behind the input interface of the loops."""

    kind = "autopilot"

    def __init__(self, name: str, limit_T_per_m: float, operator: dict | None = None):
        try:
            self.controller = make_autopilot(name, operator)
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
            self.controller.reset(sim.raster, sim.goal, sim.params.gradient_limit_T_per_m,
                                  seed=sim.params.seed)
            self._sim = sim

    def gradient_at(self, t_s: float) -> tuple[float, float]:
        if self._sim is None:
            return (0.0, 0.0)
        sim = self._sim
        return self.controller.command(t_s, sim.positions, sim.status)


def parse_autopilot(spec: str, limit_T_per_m: float) -> AutopilotInput:
    """``autopilot`` (the default autopilot), ``autopilot:NAME``, or
    ``autopilot:operator:KEY=VALUE,...`` (the simulated operator's parameters)."""
    _, sep, name = spec.partition(":")
    if sep and not name:
        raise InputSpecError(f"--input {spec!r}: name an autopilot; allowed: "
                             f"{', '.join(autopilot_names())}")
    name, _, rest = name.partition(":")
    operator = split_operator(rest, spec) if rest else None
    if operator is not None and name != OPERATOR:
        raise InputSpecError(f"--input {spec!r}: KEY=VALUE settings are for "
                             f"autopilot:{OPERATOR}; allowed: autopilot:{name}")
    try:
        return AutopilotInput(name or DEFAULT_AUTOPILOT, limit_T_per_m, operator)
    except ParameterError as e:
        raise InputSpecError(f"--input {spec!r}: {e}") from None


def check_autopilot(spec: str) -> str:
    """An autopilot's name, or ``operator:KEY=VALUE,...``, checked (ParameterError names what
    is wrong); returned as given."""
    name, _, rest = spec.partition(":")
    if name not in autopilot_names():
        raise ParameterError(f"autopilot {name!r} is unknown; allowed: "
                             f"{', '.join(autopilot_names())}")
    if rest:
        if name != OPERATOR:
            raise ParameterError(f"autopilot {spec!r}: KEY=VALUE settings are for "
                                 f"{OPERATOR}; allowed: {name}")
        from swarmcli.device.operator import operator_params

        operator_params(split_operator(rest, spec))
    return spec


def operator_spec(settings: dict[str, str]) -> str:
    """The simulated operator with these settings, as a controller name
    (``operator:KEY=VALUE,...``; ``split_operator`` reads it back)."""
    return OPERATOR + ":" + ",".join(f"{k}={v}" for k, v in settings.items())


def split_operator(text: str, spec: str) -> dict[str, str]:
    """``KEY=VALUE,KEY=VALUE`` as a dict (the operator's settings in an input spec)."""
    out: dict[str, str] = {}
    for part in (p.strip() for p in text.split(",") if p.strip()):
        key, eq, value = part.partition("=")
        if not eq or not key.strip() or not value.strip():
            raise InputSpecError(f"--input {spec!r}: {part!r} is not KEY=VALUE; allowed: "
                                 f"autopilot:{OPERATOR}:reaction-s=0.3,tremor-mm=0.2,...")
        out[key.strip()] = value.strip()
    return out
