"""Inputs that need no hardware: no input, a constant gradient, and a gradient script (CSV).

An input answers ``gradient_at(t_s)`` with the commanded gradient (gx, gy) in T/m at simulated
time t. Users write gradients in mT/m; the conversion happens here, once. A script is a CSV of
``t_s,gx_mT_per_m,gy_mT_per_m`` rows (header optional, ``#`` comments allowed); each row's
gradient holds from its time until the next row's, and the gradient is zero before the first.

In a 3-D network (``session.tubes``) the gradient has a third, vertical component: a constant
``GX,GY,GZ`` and a script with a fourth column ``gz_mT_per_m`` give (gx, gy, gz); their
``dims`` is 3, and a 2-D trial refuses them (``check_dims``).
"""

from __future__ import annotations

import bisect
import csv
import math
from dataclasses import dataclass
from pathlib import Path

from swarmcli.core.model.params import MAX_GRADIENT_T_PER_M
from swarmcli.device.inputs import Input
from swarmcli.errors import InputSpecError

MT = 1e-3  # mT/m -> T/m
# a commanded gradient beyond the largest gradient-limit any trial may have is nonsense, not
# something to clip (1e308 mT/m); a script's times end within the longest trial (a day)
MAX_INPUT_MT_PER_M = MAX_GRADIENT_T_PER_M / MT
MAX_SCRIPT_S = 86_400.0
SCRIPT_HEADER = ("t_s", "gx_mT_per_m", "gy_mT_per_m")
SCRIPT_HEADER_3D = (*SCRIPT_HEADER, "gz_mT_per_m")
HEADLESS_KINDS = "none, constant:GX,GY (mT/m), script:FILE, autopilot[:NAME]"


@dataclass(frozen=True)
class NoInput(Input):
    """Zero gradient: the swarm goes where the flow takes it."""

    kind: str = "none"

    def gradient_at(self, t_s: float) -> tuple[float, float]:
        return (0.0, 0.0)

    @property
    def peak_T_per_m(self) -> float:
        return 0.0


@dataclass(frozen=True)
class ConstantInput(Input):
    """The same gradient (T/m) at all times."""

    gx: float
    gy: float
    kind: str = "constant"

    def gradient_at(self, t_s: float) -> tuple[float, float]:
        return (self.gx, self.gy)

    @property
    def peak_T_per_m(self) -> float:
        return math.hypot(self.gx, self.gy)


@dataclass(frozen=True)
class ConstantInput3D(Input):
    """The same 3-D gradient (T/m, (GX, GY, GZ)) at all times: a 3-D network's input."""

    gx: float
    gy: float
    gz: float
    kind: str = "constant"
    dims: int = 3

    def gradient_at(self, t_s: float) -> tuple[float, float, float]:  # type: ignore[override]
        return (self.gx, self.gy, self.gz)

    @property
    def peak_T_per_m(self) -> float:
        return math.hypot(self.gx, self.gy, self.gz)


@dataclass(frozen=True)
class ScriptInput(Input):
    """A gradient held piecewise constant between the rows of a script."""

    times: tuple[float, ...]
    gradients: tuple[tuple[float, float], ...]  # T/m
    path: str = ""
    kind: str = "script"

    def gradient_at(self, t_s: float) -> tuple[float, float]:
        # A tiny slack makes a row at t = 0.15 apply at the major step that starts at 0.15,
        # whatever rounding produced that step's time.
        k = bisect.bisect_right(self.times, t_s + 1e-9) - 1
        return (0.0,) * self.dims if k < 0 else self.gradients[k]  # type: ignore[return-value]

    @property
    def dims(self) -> int:
        """3: a script of four columns (gz_mT_per_m), for a 3-D network; else 2."""
        return len(self.gradients[0]) if self.gradients else 2

    @property
    def peak_T_per_m(self) -> float:
        return max((math.hypot(*g) for g in self.gradients), default=0.0)


def parse_input(spec: str, allowed: str = HEADLESS_KINDS, limit_T_per_m: float = 0.5):
    """Turn an ``--input`` value into an input object (an autopilot uses the gradient limit)."""
    kind, _, arg = spec.partition(":")
    if kind == "autopilot":
        from swarmcli.device.autopilot import parse_autopilot

        return parse_autopilot(spec, limit_T_per_m)
    if kind == "none" and not arg:
        return NoInput()
    if kind == "constant":
        parts = arg.split(",")
        try:
            if len(parts) not in (2, 3):
                raise ValueError
            values = [float(p) for p in parts]
        except ValueError:
            raise InputSpecError(
                f"--input {spec!r}: constant needs two numbers, e.g. constant:500,0 (mT/m), "
                "or three in a 3-D network (GX,GY,GZ)"
            ) from None
        if not all(math.isfinite(v) for v in values):
            raise InputSpecError(f"--input {spec!r}: the gradient must be finite")
        if max(abs(v) for v in values) > MAX_INPUT_MT_PER_M:
            raise InputSpecError(f"--input {spec!r}: a gradient component of up to "
                                 f"{MAX_INPUT_MT_PER_M:g} mT/m is allowed (the largest "
                                 "gradient-limit)")
        if len(values) == 3:
            gx, gy, gz = values
            return ConstantInput3D(gx * MT, gy * MT, gz * MT)
        gx, gy = values
        return ConstantInput(gx * MT, gy * MT)
    if kind == "script" and arg:
        return load_script(arg)
    raise InputSpecError(f"--input {spec!r} is not available here; allowed: {allowed}")


def load_script(path_str: str) -> ScriptInput:
    """Read and check a gradient script; any bad row is reported with its line number."""
    from swarmcli.fileio import refuse_special_file

    path = Path(path_str)
    refuse_special_file(path, "script", allowed="a gradient script (CSV t_s,gx,gy)",
                        error=InputSpecError)  # a FIFO would block the read
    try:
        text = path.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as e:
        raise InputSpecError(f"script {path_str}: cannot be read ({e})") from e
    times: list[float] = []
    grads: list[tuple[float, ...]] = []
    width = 0  # the rows' columns: 3, or 4 with gz_mT_per_m (3-D), the same in every row
    lines = text.splitlines()
    for line_no, line in enumerate(lines, start=1):
        try:
            row = next(csv.reader([line]), [])
        except csv.Error as e:
            raise InputSpecError(f"script {path_str} line {line_no}: not CSV ({e})") from None
        cells = [c.strip() for c in row]
        if not cells or not any(cells) or cells[0].startswith("#"):
            continue
        lowered = tuple(c.lower() for c in cells)
        if not times and lowered in (tuple(h.lower() for h in SCRIPT_HEADER),
                                     tuple(h.lower() for h in SCRIPT_HEADER_3D)):
            width = len(cells)
            continue
        if len(cells) not in (3, 4) or (width and len(cells) != width):
            allowed = (f"3 ({','.join(SCRIPT_HEADER)})" if width == 3 else
                       f"4 ({','.join(SCRIPT_HEADER_3D)}, as the first row)" if width else
                       f"3 ({','.join(SCRIPT_HEADER)}), or 4 in a 3-D network (and "
                       "gz_mT_per_m)")
            raise InputSpecError(
                f"script {path_str} line {line_no}: {len(cells)} columns; allowed: {allowed}"
            )
        width = len(cells)
        try:
            t, *g = (float(c) for c in cells)
        except ValueError:
            raise InputSpecError(
                f"script {path_str} line {line_no}: {str(row)[:80]} is not "
                f"{'three' if width == 3 else 'four'} numbers"
            ) from None
        if not all(math.isfinite(v) for v in (t, *g)):
            raise InputSpecError(f"script {path_str} line {line_no}: values must be finite")
        if max(abs(v) for v in g) > MAX_INPUT_MT_PER_M or t > MAX_SCRIPT_S:
            shown = ", ".join(f"{n} = {v:g}" for n, v in zip(("gx", "gy", "gz"), g,
                                                             strict=False))
            raise InputSpecError(
                f"script {path_str} line {line_no}: t_s = {t:g}, {shown}; "
                f"allowed: t_s up to {MAX_SCRIPT_S:g} s and a gradient component of up to "
                f"{MAX_INPUT_MT_PER_M:g} mT/m (the largest gradient-limit)")
        if t < 0 or (times and t <= times[-1]):
            raise InputSpecError(
                f"script {path_str} line {line_no}: t_s = {t:g}; allowed: >= 0 and greater "
                "than the previous row's"
            )
        times.append(t)
        grads.append(tuple(v * MT for v in g))
    if not times:
        raise InputSpecError(f"script {path_str}: no rows; expected {','.join(SCRIPT_HEADER)}")
    return ScriptInput(tuple(times), tuple(grads), path_str)  # type: ignore[arg-type]


def check_dims(source, network: str, three_d: bool) -> None:
    """Refuse an input of three components (``dims`` 3) for a 2-D network, in one line."""
    if three_d or getattr(source, "dims", 2) != 3:
        return
    what = ("constant:GX,GY,GZ" if isinstance(source, ConstantInput3D)
            else f"script {getattr(source, 'path', '')} with a gz_mT_per_m column")
    allowed = "constant:GX,GY" if isinstance(source, ConstantInput3D) else \
        "a script of t_s,gx_mT_per_m,gy_mT_per_m"
    raise InputSpecError(f"--input {what}: a vertical gradient needs a 3-D network, and "
                         f"network {network!r} is 2-D; allowed: {allowed}")
