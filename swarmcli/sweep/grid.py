"""Sweep grids: ``--vary`` specs, the paper's presets, grid points and the seed of each trial.

A ``--vary`` spec is ``NAME=a,b,c`` (a list) or ``NAME=lo:hi:step`` (an inclusive range of
numbers); NAME is a trial option of ``swarm steer`` (``gradient-limit`` or ``gradient_limit``)
or ``controller``. Numbers are in the CLI's units and checked against ``core.params``' ranges.
The grid is the product of the axes, the first axis varying slowest.
"""

from __future__ import annotations

import hashlib
import itertools
import json
import math
from dataclasses import dataclass, field
from typing import Any

from swarmcli.core.model.params import SPEC_BY_KEY, TEXT_PARAMS, Params
from swarmcli.errors import ParameterError

TEXT_AXES = ("network", "goal", "start", "flow-model", *TEXT_PARAMS, "controller")
FIXED_ONLY = {
    "seed": "trial seeds derive from --seed, the point and the trial (give --seed)",
    "input": "the sweep's input is its autopilot (give --controller, or --vary controller=...)",
    "flow-field": "a flow-field file is one flow (give --flow-field, or vary flow)",
}
MAX_VALUES = 100_000  # on one axis
MAX_TRIALS = 1_000_000  # in one sweep


OPERATOR_PREFIX = "operator."  # --vary operator.KEY=...: the simulated operator's parameters


def operator_axes() -> tuple[str, ...]:
    from swarmcli.device.operator import OPERATOR_KEYS

    return tuple(OPERATOR_PREFIX + k for k in OPERATOR_KEYS)


def axis_names() -> tuple[str, ...]:
    """Every name a --vary spec may use."""
    return tuple(sorted({*SPEC_BY_KEY, *TEXT_AXES, *operator_axes()} - set(FIXED_ONLY)))


def normalise(name: str) -> str:
    return name.strip().replace("_", "-").lower()


@dataclass(frozen=True)
class Axis:
    """One varied setting and its values (user units; numbers as float, or int if whole)."""

    key: str
    values: tuple[Any, ...]

    def spec(self) -> str:
        return f"{self.key}={','.join(_text(v) for v in self.values)}"


def _text(value: Any) -> str:
    return f"{value:g}" if isinstance(value, float) else str(value)


def _clean(x: float) -> float:
    """Undo the binary noise of stepping (0.005 * 3 -> 0.015), to 12 significant digits."""
    return float(f"{x:.12g}")


def parse_vary(spec: str) -> Axis:
    """A ``--vary`` spec as an axis; a bad spec raises ParameterError naming it."""
    name, sep, raw = spec.partition("=")
    where = f"--vary {spec}"
    if not sep or not name.strip() or not raw.strip():
        raise ParameterError(f"{where}: expected NAME=VALUES, a list a,b,c or a range "
                             "lo:hi:step, e.g. flow=0.005:0.06:0.005")
    key = normalise(name)
    if key in FIXED_ONLY:
        raise ParameterError(f"{where}: {key} cannot be varied: {FIXED_ONLY[key]}")
    if key not in axis_names():
        raise ParameterError(f"{where}: unknown parameter {name.strip()!r}; allowed: "
                             f"{', '.join(axis_names())}")
    raw = raw.strip()
    if ":" in raw:
        values = _range(key, raw, where)
    else:
        items = [v.strip() for v in raw.split(",")]
        if any(not v for v in items):
            raise ParameterError(f"{where}: an empty value in the list; allowed: values "
                                 "separated by single commas")
        values = tuple(_value(key, v, where) for v in items)
    seen: set = set()
    for v in values:
        if v in seen:
            raise ParameterError(f"{where}: {_text(v)} is given twice; allowed: each value "
                                 "once")
        seen.add(v)
    if len(values) > MAX_VALUES:
        raise ParameterError(f"{where}: {len(values)} values; allowed: at most {MAX_VALUES}")
    return Axis(key, values)


def _range(key: str, raw: str, where: str) -> tuple[Any, ...]:
    operator = key.startswith(OPERATOR_PREFIX) and key != OPERATOR_PREFIX + "base"
    spec = SPEC_BY_KEY.get(key)
    if spec is None and not operator:
        raise ParameterError(f"{where}: {key} is a text setting; allowed: a list of values "
                             "a,b,c (ranges lo:hi:step are for numbers)")
    parts = raw.split(":")
    if len(parts) != 3:
        raise ParameterError(f"{where}: a range is lo:hi:step (three numbers), not {raw!r}")
    if operator:
        lo, hi, step = (_operator_number(p.strip(), where) for p in parts)
    else:
        lo, hi, step = (_number(key, p.strip(), where, check=False) for p in parts)
    if step == 0:
        raise ParameterError(f"{where}: the step is 0; allowed: a step above 0")
    if step < 0:
        raise ParameterError(f"{where}: the step {_text(step)} is negative; allowed: a step "
                             "above 0 (lo:hi:step with lo <= hi)")
    if lo > hi:
        raise ParameterError(f"{where}: the range is empty ({_text(lo)} > {_text(hi)}); "
                             "allowed: lo:hi:step with lo <= hi")
    span = (hi - lo) / step
    count = round(span) + 1 if abs(span - round(span)) < 1e-9 else math.floor(span) + 1
    if count > MAX_VALUES:
        raise ParameterError(f"{where}: {count} values; allowed: at most {MAX_VALUES}")
    if spec is not None and spec.integer:
        values = [int(lo) + i * int(step) for i in range(count)]
    else:
        values = [_clean(lo + i * step) for i in range(count)]
    for v in values:
        if operator:
            _check_operator(key, v, where)
        else:
            _check(key, v, where)
    return tuple(values)


def _number(key: str, text: str, where: str, check: bool = True) -> float | int:
    spec = SPEC_BY_KEY[key]
    try:
        x = float(text)
    except ValueError:
        raise ParameterError(f"{where}: {text!r} is not a number; allowed: "
                             f"{spec.allowed()}") from None
    if not math.isfinite(x):
        raise ParameterError(f"{where}: {text!r} is not finite; allowed: {spec.allowed()}")
    if spec.integer:
        if not x.is_integer():
            raise ParameterError(f"{where}: {text!r} is not a whole number; allowed: "
                                 f"{spec.allowed()}")
        value: float | int = int(x)
    else:
        value = _clean(x)
    if check:
        _check(key, value, where)
    return value


def _check(key: str, value: Any, where: str) -> None:
    try:
        Params.from_user({key: value})
    except ParameterError as e:
        raise ParameterError(f"{where}: {e}") from None


def _operator_number(text: str, where: str) -> float:
    try:
        x = float(text)
    except ValueError:
        raise ParameterError(f"{where}: {text!r} is not a number") from None
    if not math.isfinite(x):
        raise ParameterError(f"{where}: {text!r} is not finite")
    return _clean(x)


def _check_operator(key: str, value: Any, where: str) -> Any:
    from swarmcli.device.operator import operator_params

    try:
        operator_params({key.removeprefix(OPERATOR_PREFIX): value})
    except ParameterError as e:
        raise ParameterError(f"{where}: {e}") from None
    return value


def _value(key: str, text: str, where: str) -> Any:
    if key in SPEC_BY_KEY:
        return _number(key, text, where)
    if key.startswith(OPERATOR_PREFIX):
        if key == OPERATOR_PREFIX + "base":
            return _check_operator(key, text, where)
        return _check_operator(key, _operator_number(text, where), where)
    if key == "controller":
        from swarmcli.device.autopilot import check_autopilot

        try:
            check_autopilot(text)
        except ParameterError as e:
            raise ParameterError(f"{where}: {e}") from None
    elif key in TEXT_PARAMS and text not in TEXT_PARAMS[key][1]:
        raise ParameterError(f"{where}: {key} {text!r} is not allowed; allowed: "
                             f"{', '.join(TEXT_PARAMS[key][1])}")
    elif key == "flow-model":
        from swarmcli.core.flow.field import FLOW_MODELS

        if text not in FLOW_MODELS:
            raise ParameterError(f"{where}: flow model {text!r} is not known; allowed: "
                                 f"{', '.join(FLOW_MODELS)}")
    return text  # network, goal and start are checked when the networks are loaded


# -- presets ----------------------------------------------------------------------------------

@dataclass(frozen=True)
class Preset:
    """A study of the paper: its axes, fixed settings (overridable) and trials per point."""

    name: str
    summary: str
    axes: tuple[Axis, ...]
    fixed: dict[str, Any] = field(default_factory=dict)
    trials: int = 10


PRESETS = {
    "fig7": Preset(
        "fig7", "Fig. 7: success vs flow 0.005-0.06 m/s, clump and split starts",
        (Axis("start", ("clump", "split")), parse_vary("flow=0.005:0.06:0.005")),
        {"gradient-limit": 500.0, "field": 3.0, "particles": 500}),
    "fig8": Preset(
        "fig8", "Fig. 8: success vs gradient limit 100-1000 mT/m at 0.02 m/s, clump start",
        (parse_vary("gradient-limit=100:1000:100"),),
        {"flow": 0.02, "start": "clump", "field": 3.0, "particles": 500}),
}


def preset_of(names: list[str] | None) -> Preset | None:
    if not names:
        return None
    if len(names) > 1:
        raise ParameterError(f"--preset {' and --preset '.join(names)}: presets conflict; "
                             "allowed: one --preset per sweep (run each preset on its own)")
    name = names[0].strip().lower()
    if name not in PRESETS:
        raise ParameterError(f"--preset {names[0]!r} is unknown; allowed: "
                             f"{', '.join(PRESETS)}")
    return PRESETS[name]


def axes_of(vary: list[str] | None, preset: Preset | None,
            fixed: set[str] = frozenset()) -> tuple[Axis, ...]:
    """The sweep's axes: the preset's, then each --vary; a setting varied twice, or varied
    and given a fixed value (``fixed``: the options given on the command line), conflicts."""
    axes = list(preset.axes if preset else ())
    owner = {a.key: f"--preset {preset.name}" for a in axes}
    for spec in vary or ():
        axis = parse_vary(spec)
        if axis.key in owner:
            raise ParameterError(f"--vary {spec}: {owner[axis.key]} varies {axis.key} "
                                 "already; allowed: each setting varied once")
        owner[axis.key] = f"--vary {spec}"
        axes.append(axis)
    for key in sorted(fixed):
        if key in owner:
            raise ParameterError(f"--{key} conflicts with {owner[key]}: a setting is either "
                                 "fixed or varied; allowed: one of them")
    return tuple(axes)


# -- points and seeds -------------------------------------------------------------------------

@dataclass(frozen=True)
class Point:
    """One setting of every axis; ``index`` is its place in the grid (0, 1, ...)."""

    index: int
    items: tuple[tuple[str, Any], ...]

    @property
    def values(self) -> dict[str, Any]:
        return dict(self.items)

    @property
    def label(self) -> str:
        return " ".join(f"{k}={_text(v)}" for k, v in self.items) or "(one point)"


def points(axes: tuple[Axis, ...], trials: int = 1) -> list[Point]:
    """Every point of the grid (the first axis varies slowest)."""
    count = math.prod(len(a.values) for a in axes)
    if count * trials > MAX_TRIALS:
        raise ParameterError(f"the grid has {count} points x {trials} trials = "
                             f"{count * trials} trials; allowed: at most {MAX_TRIALS}")
    keys = [a.key for a in axes]
    return [Point(i, tuple(zip(keys, combo, strict=True)))
            for i, combo in enumerate(itertools.product(*(a.values for a in axes)))]


def trial_seed(base_seed: int, values: dict[str, Any], trial: int) -> int:
    """The start-position seed of trial ``trial`` (0, 1, ...) at a point: a stable digest of
    the sweep's seed, the point's values and the trial, in 0 .. 2^63 - 1."""
    doc = json.dumps([int(base_seed), sorted(values.items()), int(trial)],
                     separators=(",", ":"))
    return int.from_bytes(hashlib.sha256(doc.encode()).digest()[:8], "big") >> 1
