"""A trial's rig (``--rig CAL`` and its options): the calibration as read, how the trial steers
through it, and the per-trial ``engine.coils.CoilDrive`` built from them.

The ideal rig (``--rig ideal``, and no ``--rig``) has no coils: its trials take the engine's
one-drift path unchanged (``drive`` is None), so that they reproduce the results of a trial
without ``--rig`` bit for bit. A calibration of coils (field maps, a multipole model) makes a
``CoilDrive`` per trial, checked against the network (the calibrated volume) before anything
slow starts (``setup.check_trial``).
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field, replace
from typing import TYPE_CHECKING, Any

from swarmcli.core.engine.backend import RIG_ON_CUDA
from swarmcli.errors import ParameterError

if TYPE_CHECKING:
    from swarmcli.core.engine.coils import CoilDrive, RigOptions
    from swarmcli.core.model.params import Params
    from swarmcli.core.network.vessels import Network
    from swarmcli.importers.rig import Calibration


@dataclass(eq=False)
class TrialRig:
    """A calibration and the options that steer through it."""

    calibration: Calibration
    options: RigOptions
    _drives: dict[Any, CoilDrive] = field(default_factory=dict, repr=False)

    @property
    def ideal(self) -> bool:
        return self.calibration.form == "ideal"

    @property
    def coils(self) -> list[str]:
        return [] if self.ideal else list(self.calibration.rig.coils)

    def drive(self, params: Params, network: Network) -> CoilDrive | None:
        """This trial's CoilDrive (None: the ideal rig), made once per network and
        parameters (whatever the seed) and reset for each trial by its Simulation."""
        if self.ideal:
            return None
        from swarmcli.core.engine.coils import CoilDrive

        key = (network.name, network.polygon.bounds, replace(params, seed=0))
        if key not in self._drives:
            from swarmcli.core.field.rig import CoilRig

            rig = self.calibration.rig
            assert isinstance(rig, CoilRig)
            self._drives[key] = CoilDrive(rig, self.options, params, network.polygon,
                                          f"network {network.name!r}")
        return self._drives[key]

    def describe(self) -> dict[str, Any]:
        """The log's ``rig`` attribute (JSON): what the trial steered through, and how."""
        cal, o = self.calibration, self.options
        return {"source": cal.source, "form": cal.form, "sha256": cal.sha256,
                "name": cal.rig.name, "coils": self.coils,
                "max_current_A": o.max_current_A, "coil_tau_s": o.coil_tau_s,
                "target": o.target, "allow_extrapolation": o.allow_extrapolation,
                "placement": "the network's bounding-box centre at the workspace centre, "
                             "in the plane z = the workspace centre's z"}

    def options_args(self) -> list[str]:
        """The options of ``swarm steer`` that steer through this rig so (a sweep's rerun)."""
        o = self.options
        return ["--rig", self.calibration.source, "--max-current", f"{o.max_current_A:g}",
                "--coil-tau", f"{o.coil_tau_s:g}", "--rig-target", o.target,
                *(["--allow-extrapolation"] if o.allow_extrapolation else [])]

    def to_json(self) -> str:
        return json.dumps(self.describe())


def trial_rig(spec: str | None, max_current_A: float | None = None,
              coil_tau_s: float | None = None, target: str | None = None,
              allow_extrapolation: bool = False, backend: str = "cpu") -> TrialRig | None:
    """The rig of ``--rig SPEC`` and its options, checked (one line, exit 2); None without
    ``--rig`` (whose options are then refused)."""
    from swarmcli.core.engine.coils import RigOptions

    if spec is None:
        given = [name for name, v in (("--max-current", max_current_A),
                                      ("--coil-tau", coil_tau_s), ("--rig-target", target))
                 if v is not None] + (["--allow-extrapolation"] if allow_extrapolation else [])
        if given:
            raise ParameterError(f"{', '.join(given)} without --rig; allowed: with --rig CAL")
        return None
    defaults = RigOptions()
    options = RigOptions(
        defaults.max_current_A if max_current_A is None else max_current_A,
        defaults.coil_tau_s if coil_tau_s is None else coil_tau_s,
        defaults.target if target is None else target, allow_extrapolation)
    from swarmcli.importers.rig import read_calibration

    rig = TrialRig(read_calibration(spec), options)
    if not rig.ideal and backend == "cuda":
        raise ParameterError(RIG_ON_CUDA)
    return rig
