"""What a sweep runs: the trial settings of every grid point, resolved and checked, and the
trial jobs (``worker.PointJob``) of its points.

Settings are layered as in ``swarm steer``, with a preset below the config file: defaults <
preset < config file < options < the point's values. Every point is resolved once in the
parent, so a bad value fails before the sweep starts. The plan runs nothing and knows no
backend: ``flows`` says which flow fields it needs, ``study`` runs them and its trials, in
that order, through ``executor``.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from pathlib import Path
from typing import TYPE_CHECKING, Any

from swarmcli.device.autopilot import (
    autopilot_names,
    check_autopilot,
    operator_spec,
    split_operator,
)
from swarmcli.errors import ConfigError, ParameterError, SwarmError
from swarmcli.session.settings import TrialSettings, is_3d, load_config, resolve
from swarmcli.sweep import grid
from swarmcli.sweep.worker import PointJob

if TYPE_CHECKING:
    from swarmcli.session.coils import TrialRig

DEFAULT_TRIALS = 10
LOG_SCALE = (2000, 20000, False)  # large-swarm logs: sample, threshold, full (as steer)


@dataclass(frozen=True)
class PlannedPoint:
    point: grid.Point
    controller: str
    options: dict[str, Any]  # the user-level settings, as options of swarm steer
    settings: TrialSettings


@dataclass(frozen=True)
class SweepPlan:
    axes: tuple[grid.Axis, ...]
    preset: str | None
    trials: int
    controller: str
    seed: int
    points: tuple[PlannedPoint, ...]
    fixed: dict[str, Any]  # every fixed setting, resolved (defaults included), user units
    logs: bool = True
    log_every: int = 1
    log_scale: tuple[int, int, bool] = LOG_SCALE  # large swarms: sample, threshold, full

    @property
    def total_trials(self) -> int:
        return len(self.points) * self.trials

    def settings(self) -> dict[str, Any]:
        """What makes two sweeps the same sweep (stored in the manifest, compared on resume)."""
        out = {"controller": self.controller, "seed": self.seed, "trials": self.trials,
               "preset": self.preset, "axes": {a.key: list(a.values) for a in self.axes},
               "fixed": self.fixed, "logs": self.logs, "log_every": self.log_every,
               "log_scale": list(self.log_scale)}
        rig = self.points[0].settings.rig if self.points else None
        if rig is not None:  # a sweep steered through a rig's coils (swarm sweep --rig)
            out["rig"] = rig.describe()
        return out

    def with_rig(self, rig: TrialRig | None) -> SweepPlan:
        """The plan with every point steered through ``rig`` (``--rig``; None: as it is),
        each point's network checked against the calibrated volume (one line, exit 2)."""
        if rig is None:
            return self
        from swarmcli.core.network.vessels import load_network

        points = tuple(replace(p, settings=replace(p.settings, rig=rig)) for p in self.points)
        for p in points:
            # a field file's network is checked by its run; a 3-D network refuses a rig
            # (flows.check_tube_point)
            if p.settings.flow_field is None and not is_3d(p.settings):
                rig.drive(p.settings.params, load_network(p.settings.network))
        return replace(self, points=points)

    def seeds(self, p: PlannedPoint) -> list[tuple[int, int]]:
        return [(i, grid.trial_seed(self.seed, p.point.values, i)) for i in range(self.trials)]

    def job(self, p: PlannedPoint, trials, log_dir: str | None,
            batch: bool = True) -> PointJob:
        """The job of ``trials`` ((index, seed) pairs) of point ``p``, logging into
        ``log_dir`` if the plan keeps logs."""
        return PointJob(p.point.index, p.point.label, p.settings, p.controller, tuple(trials),
                        log_dir if self.logs else None, self.log_every, self.log_scale,
                        batch, str(p.point.values.get(PARTICIPANT, "")))


def resolved_user(settings: TrialSettings) -> dict[str, Any]:
    """Every setting of a trial in user units (no seed, no input)."""
    out = {"network": settings.network, "goal": settings.goal, "start": settings.start,
           "flow-model": settings.flow_model, "flow-field": settings.flow_field}
    out.update(settings.params.to_user())
    out.pop("seed")
    return out


def make_plan(options: dict[str, Any], config: str | Path | None = None, *,
              vary: list[str] | None = None, presets: list[str] | None = None,
              trials: int | None = None, controller: str | None = None,
              seed: int | None = None, logs: bool = True, log_every: int = 1,
              log_scale: tuple[int, int, bool] = LOG_SCALE,
              participants: int | None = None) -> SweepPlan:
    """The plan of a sweep from the options of ``swarm sweep`` (None: not given);
    ``participants``: a cohort of that many simulated participants (--controller operator),
    an axis of its own."""
    from swarmcli.core.control.autopilots import DEFAULT_AUTOPILOT

    preset = grid.preset_of(presets)
    given = {k.replace("_", "-"): v for k, v in options.items() if v is not None}
    axes = grid.axes_of(vary, preset, set(given))
    if participants is not None:
        if participants < 1:
            raise ParameterError(f"--participants {participants}; allowed: at least 1")
        if any(a.key == PARTICIPANT for a in axes):
            raise ParameterError("--participants and --vary participant conflict; allowed: "
                                 "one of them")
        axes = (grid.Axis(PARTICIPANT, tuple(participant_label(j)
                                            for j in range(1, participants + 1))), *axes)
    layered = dict(load_config(config)) if config is not None else {}
    if "input" in layered:
        kind, _, name = str(layered.pop("input")).partition(":")
        if kind != "autopilot":
            raise ConfigError(f"config file {config}: input = {kind!r}; a sweep's input is its "
                              "autopilot: allowed: autopilot[:NAME], or leave input out")
        controller = controller or name or None
    if seed is None:
        seed = int(layered.get("seed", 0))
    layered.pop("seed", None)
    if controller is not None and not controller.strip():  # --controller '': not the default
        raise ParameterError(f"--controller {controller!r} is empty; allowed: "
                             f"{', '.join(autopilot_names())}")
    controller = controller or DEFAULT_AUTOPILOT
    if controller.partition(":")[0] not in autopilot_names():
        raise ParameterError(f"--controller {controller!r} is unknown; allowed: "
                             f"{', '.join(autopilot_names())}")
    try:
        check_autopilot(controller)
    except ParameterError as e:
        raise ParameterError(f"--controller {controller!r}: {e}") from None
    trials = trials or (preset.trials if preset else DEFAULT_TRIALS)
    if trials < 1:
        raise ParameterError(f"--trials {trials}; allowed: at least 1")
    if log_every < 1:
        raise ParameterError(f"--log-every {log_every}; allowed: at least 1")
    if log_scale[0] < 1 or log_scale[1] < 0:
        raise ParameterError(f"--log-sample {log_scale[0]} / --log-threshold {log_scale[1]}; "
                             "allowed: a sample of at least 1 chain, a threshold >= 0")
    base = {**(preset.fixed if preset else {}), **layered, **given}
    planned = []
    for point in grid.points(axes, trials):
        values = point.values
        ctrl = values.pop("controller", controller)
        who = values.pop(PARTICIPANT, None)
        if who is not None:
            ctrl = with_participant(ctrl, who, int(seed), point.label)
        ctrl = with_operator(ctrl, values, point.label)
        opts = {**base, **values}
        try:
            settings = resolve({**opts, "input": f"autopilot:{ctrl}"})
        except SwarmError as e:
            raise type(e)(f"sweep point {point.label}: {e}") from None
        planned.append(PlannedPoint(point, ctrl, opts, settings))
    axis_keys = {a.key for a in axes}
    try:
        base_settings = resolve(base)
    except SwarmError:  # valid only with the points' values (e.g. a long duration, varied dt)
        base_settings = planned[0].settings
    fixed = {k: v for k, v in resolved_user(base_settings).items() if k not in axis_keys}
    return SweepPlan(axes, preset.name if preset else None, trials, controller, int(seed),
                     tuple(planned), fixed, logs, log_every, tuple(log_scale))


PARTICIPANT = "participant"  # the axis of --participants: p01, p02, ...


def participant_label(number: int) -> str:
    return f"p{number:02d}"


def with_participant(controller: str, who: str, seed: int, label: str) -> str:
    """The operator of simulated participant ``who`` (``p07``) of the sweep's cohort: its own
    drawn limits (device.operator.participant_settings), the point's settings over them."""
    from swarmcli.device.operator import participant_settings

    name, _, rest = controller.partition(":")
    if name != "operator":
        raise ParameterError(f"--participants draws simulated participants of --controller "
                             f"operator, not {name!r}; allowed: --controller operator")
    drawn = participant_settings(seed, int(who.lstrip("p")))
    drawn.update(split_operator(rest, controller))
    return operator_spec(drawn)


def with_operator(controller: str, values: dict[str, Any], label: str) -> str:
    """The point's autopilot with its ``operator.KEY`` values (taken out of ``values``) as
    the simulated operator's settings: ``operator:KEY=VALUE,...``."""
    mine = {k.removeprefix(grid.OPERATOR_PREFIX): values.pop(k) for k in list(values)
            if k.startswith(grid.OPERATOR_PREFIX)}
    if not mine:
        return controller
    name, _, rest = controller.partition(":")
    if name != "operator":
        raise ParameterError(f"sweep point {label}: operator.* values are for --controller "
                             f"operator, not {name!r}")
    settings = split_operator(rest, controller)
    settings.update({k: grid._text(v) for k, v in mine.items()})
    return operator_spec(settings)
