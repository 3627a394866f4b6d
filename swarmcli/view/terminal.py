"""Terminal view of live steering (rich): network canvas and gauges, plain status lines, LiveView.

The only module that imports rich. ``render`` builds the whole screen for a terminal of a given
size from a ``ViewState`` snapshot: a braille canvas of the vessels and the swarm (``canvas``),
gauges beside it (wide terminals) or below it (tall ones), a message line and the key help.
``status_line`` is the same state as one plain line for non-terminals. ``LiveView`` shows the
frames in a rich Live display on the alternate screen, or prints status lines when stdout is
not a terminal, and restores the terminal on every way out of its ``with`` block.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from rich.console import Console, RenderableType
from rich.live import Live
from rich.text import Span, Text

from swarmcli.view import canvas as cv
from swarmcli.view.state import ViewState

FOOTER_ROWS = 2  # message, key help
SIDE_MIN, SIDE_MAX = 33, 56  # width of the gauge panel beside the canvas
BELOW_COLUMN = 40  # width of one gauge column below the canvas
CELL_STYLE = {
    cv.EMPTY: "",
    cv.OUTLINE: "grey62",
    cv.INPUT: "bold magenta",
    cv.PARTICLES_1: "dim yellow",
    cv.PARTICLES_FEW: "yellow",
    cv.PARTICLES_MANY: "bold bright_yellow",
    cv.PARTICLES_DENSE: "bold bright_white on dark_orange3",
    cv.GOAL: "bold green",
    cv.JUNCTION: "bold dodger_blue1",
    cv.LABEL: "grey62",
    cv.GOAL_LABEL: "bold green",
    cv.TRACK: "dodger_blue1",
    cv.MASK: "yellow",
    cv.ELLIPSE: "bold magenta",
    cv.START: "bold cyan",
    cv.CENTROID: "bold bright_red",
    cv.TRACKED: "bold bright_cyan",
}
STATE_STYLE = {"waiting": "bold cyan", "running": "bold green", "paused": "bold yellow",
               "stopped": "bold red", "quitting": "bold magenta"}
BAR, TRACK = "█", "─"


@dataclass(frozen=True)
class Screen:
    """One composed screen: its lines and where the canvas sits on it."""

    lines: list[Text]
    canvas: cv.Canvas
    origin: tuple[int, int]  # (row, col) of the canvas's top-left cell on the screen
    side: bool  # gauges beside the canvas (True) or below it


def render(state: ViewState, width: int, height: int) -> RenderableType:
    """The whole screen for a terminal of width x height cells: at most that many, no wrapping."""
    return _join(compose(state, width, height).lines)


def compose(state: ViewState, width: int, height: int) -> Screen:
    """Lay the screen out: the canvas beside or above the gauges, whichever shows it larger."""
    width, height = max(int(width), 1), max(int(height), 1)
    body = max(height - FOOTER_ROWS, 1)
    bounds = state.network.polygon.bounds
    side_w = min(max(SIDE_MIN, round(0.3 * width)), SIDE_MAX)
    side_cols = max(width - side_w - 1, 1)
    side_vp = cv.Viewport.fit(bounds, side_cols, body)
    spare = side_cols - _needed_cols(side_vp, bounds)
    if spare > 0:  # the canvas is limited by its height: give the panel the spare columns
        side_w = max(min(side_w + spare, SIDE_MAX), side_w)
        side_cols = max(width - side_w - 1, 1)
    ncols = max(width // BELOW_COLUMN, 1)
    col_w = max(width // ncols, 1)
    below_panel = _panel(state, col_w, None)
    below_rows = max(body - math.ceil(len(below_panel) / ncols) - 1, 1)
    below_vp = cv.Viewport.fit(bounds, width, below_rows)
    side = side_vp.scale >= below_vp.scale or below_rows < 4
    if side:
        pic = _draw(state, side_cols, body)
        panel = _panel(state, side_w, body)
        sep = Text("│", style="grey35")
        lines = []
        for r in range(body):
            row = panel[r] if r < len(panel) else Text()
            lines.append(Text.assemble(_canvas_line(pic, r), sep, _fit(row, side_w)))
    else:
        pic = _draw(state, width, below_rows)
        lines = [_canvas_line(pic, r) for r in range(below_rows)]
        lines.append(Text("─" * width, style="grey35"))
        per = math.ceil(len(below_panel) / ncols)
        for r in range(body - below_rows - 1):
            parts = [_fit(below_panel[k * per + r] if k * per + r < len(below_panel) and r < per
                          else Text(), col_w) for k in range(ncols)]
            lines.append(Text.assemble(*parts))
    lines.append(_fit(Text(_clean(state.message), style="bold"), width))
    lines.append(_fit(Text(_clean(state.keys_help), style="grey62"), width))
    lines = [_fit(line, width, pad=False) for line in lines[:height]]
    return Screen(lines, pic, (0, 0), side)


def render_beside(draw: Callable[[int, int], cv.Canvas],
                  panel: Sequence[Sequence[Sequence[tuple[str, str]]]], message: str,
                  keys_help: str, width: int, height: int) -> RenderableType:
    """A canvas drawn by ``draw(cols, rows)`` with a panel beside it (sections of lines of
    (text, style) pieces), then the message and the key help: the screen of the replay of an
    experiment log (``view/experiment.py``)."""
    width, height = max(int(width), 1), max(int(height), 1)
    body = max(height - FOOTER_ROWS, 1)
    side_w = min(max(SIDE_MIN, round(0.3 * width)), SIDE_MAX)
    pic = draw(max(width - side_w - 1, 1), body)
    sections = [[Text.assemble(*((_clean(t), s) for t, s in line)) for line in section]
                for section in panel]
    rows = [row for section in sections for row in section]
    if len(rows) + len(sections) - 1 <= body:  # a blank line between sections where they fit
        rows = [row for k, section in enumerate(sections)
                for row in ([Text()] if k else []) + section]
    sep = Text("│", style="grey35")
    lines = [Text.assemble(_canvas_line(pic, r), sep,
                           _fit(rows[r] if r < len(rows) else Text(), side_w))
             for r in range(body)]
    lines.append(_fit(Text(_clean(message), style="bold"), width))
    lines.append(_fit(Text(_clean(keys_help), style="grey62"), width))
    return _join([_fit(line, width, pad=False) for line in lines[:height]])


def _needed_cols(vp: cv.Viewport, bounds: tuple[float, float, float, float]) -> int:
    """Columns the network and its margins take at the viewport's scale."""
    dots = (bounds[2] - bounds[0]) * vp.scale + 2 * cv.MARGIN_DOTS[0]
    return math.ceil(dots / cv.DOTS_X) + 1


def _draw(state: ViewState, cols: int, rows: int) -> cv.Canvas:
    # shades of density for a large swarm: as many chains per cell as a reference swarm's
    weight = min(1.0, cv.REFERENCE_CHAINS / max(state.particles, 1))
    return cv.draw(state.network, state.positions, state.status, state.goal,
                   state.next_junction, state.gradient_mT_per_m, state.limit_mT_per_m, cols, rows,
                   density=state.density, weight=weight,
                   tracked=None if state.camera is None else state.camera[:3])


def _canvas_line(pic: cv.Canvas, r: int) -> Text:
    """Row r of the canvas as a Text, one span per run of cells with the same layer."""
    text = pic.chars[r].astype("<u4").tobytes().decode("utf-32-le")
    codes = pic.layers[r]
    cuts = np.flatnonzero(np.diff(codes)) + 1
    starts = np.concatenate([[0], cuts])
    ends = np.concatenate([cuts, [len(codes)]])
    spans = [Span(int(s), int(e), CELL_STYLE[int(codes[s])])
             for s, e in zip(starts, ends, strict=True) if codes[s] != cv.EMPTY]
    return Text(text, spans=spans, no_wrap=True, overflow="crop")


def _join(lines: Sequence[Text]) -> Text:
    out = Text("\n").join(lines)
    out.no_wrap, out.overflow = True, "crop"
    return out


def _fit(text: Text, width: int, pad: bool = True) -> Text:
    text = text.copy()
    text.no_wrap, text.overflow = True, "crop"
    text.truncate(max(width, 0), overflow="ellipsis", pad=pad)
    return text


def _clean(s: object) -> str:
    """One line of printable text: control characters (escape codes among them) become '?'."""
    return "".join(ch if ch.isprintable() else "?" for ch in str(s).replace("\n", " "))


def _panel(state: ViewState, width: int, height: int | None) -> list[Text]:
    """The gauge lines for a column ``width`` wide; blank lines between sections where they fit."""
    sections = _sections(state, width)
    lines: list[Text] = [line for section in sections for line in section]
    for per_line in (2, 3, 4):  # too tall: the outlets share lines
        if height is None or len(lines) <= height:
            break
        sections = _sections(state, width, per_line)
        lines = [line for section in sections for line in section]
    room = (height - len(lines)) if height is not None else 0
    if room > 0:
        spaced: list[Text] = []
        for k, section in enumerate(sections):
            if k and room > 0:
                spaced.append(Text())
                room -= 1
            spaced.extend(section)
        lines = spaced
    return lines


def _sections(s: ViewState, width: int, per_line: int = 1) -> list[list[Text]]:
    bar_w = max(width - 16, 4)
    limit = s.limit_mT_per_m
    gx, gy = (float(v) for v in s.gradient_mT_per_m)
    size = math.hypot(gx, gy)
    at_limit = limit > 0 and size >= 0.999 * limit
    trial = f"trial {s.trial_number}" + (f" of {s.trials_planned}" if s.trials_planned else "")
    frac_t = s.trial_time_s / s.duration_s if s.duration_s > 0 else 0.0
    head = [
        Text.assemble((_clean(s.network.name), "bold"), " → goal ", (_clean(s.goal), "bold green")),
        Text.assemble(trial, "  ", ("● " + _clean(s.state), STATE_STYLE.get(s.state, "bold"))),
        Text.assemble("time ", f"{s.trial_time_s:6.1f} / {s.duration_s:.1f} s "),
        Text.assemble("     ", _bar(frac_t, max(width - 6, 1), "cyan")),
    ]
    grad = [
        Text.assemble(("gradient mT/m", "bold"), f"   limit {limit:g}"),
        _gauge("gx ", f"{gx:+7.1f}", _signed_bar(gx, limit, bar_w), "magenta"),
        _gauge("gy ", f"{gy:+7.1f}", _signed_bar(gy, limit, bar_w), "magenta"),
        _gauge("|g|", f"{size:7.1f}", _bar(size / limit if limit > 0 else 0.0, bar_w,
                                          "bold red" if at_limit else "magenta"),
               "bold red" if at_limit else "magenta"),
    ]
    out = _counts(s, width, per_line)
    warn = "bold yellow" if s.overruns else ""
    loop = [
        Text.assemble(("loop", "bold"), f" {s.loop_rate_hz:5.1f} Hz  jitter {s.jitter_ms:.2f} ms"),
        Text.assemble("overruns ", (f"{s.overruns}", warn), f"  kernel {s.kernel_ms:.2f} ms"),
    ] if not s.replay else [Text.assemble(("replay", "bold"), " ",
                                          _clean(s.replay.removeprefix("replay ")))]
    log = "off" if s.log_path is None else _clean(s.log_path)
    if len(log) > width - 6:  # keep the end of the path: the file name
        log = "…" + log[-max(width - 7, 1):]
    info = [Text.assemble("input ", (_clean(s.input_name), "bold")), Text(f"log   {log}")]
    if s.coils:
        info.append(Text(_clean(s.coils)[:max(width, 1)],
                         "bold red" if "SATURATED" in s.coils else ""))
    if s.camera is not None:  # the tracked swarm is the cyan ellipse on the canvas
        rate, _, seen = _clean(s.camera[3]).partition(": ")
        info += [Text(part[:max(width, 1)], "bright_cyan") for part in (rate, seen) if part]
    return [head, grad, out, loop, info]


def _counts(s: ViewState, width: int, per_line: int) -> list[Text]:
    """Chains through each outlet (the goal marked), the inlet, still in the network; with
    per_line > 1 the outlets share lines (networks with many outlets)."""
    n = max(s.particles, 1)
    count_w = max(len(str(s.particles)), 3)
    out = [Text.assemble(("chains", "bold"), f"   {s.particles} in all")]
    outlets = [(o, s.outlet_counts.get(o, 0), o == s.goal) for o in s.network.outlets]
    rest = [("inlet", s.inlet, False), ("network", s.in_network, False)]
    if per_line > 1:
        item_w = max(width // per_line - 1, 1)
        for k in range(0, len(outlets), per_line):
            line = Text()
            for name, count, is_goal in outlets[k:k + per_line]:
                item = f"{_clean(name)[:max(item_w - count_w - 2, 1)]}{'*' if is_goal else ''}"
                line.append(f"{item:<{item_w - count_w}}{count:>{count_w}d} ",
                            "bold green" if is_goal else "")
            out.append(line)
        outlets = []
    small_bar = width - (22 + count_w)
    for name, count, is_goal in outlets + rest:
        label = f"{_clean(name)[:7]:<7}" + (" goal" if is_goal else "     ")
        line = Text.assemble((label, "bold green" if is_goal else ""),
                             f" {count:>{count_w}d} {100 * count / n:5.1f}% ")
        if small_bar >= 4:
            line.append_text(_bar(count / n, small_bar, "green" if is_goal else "yellow"))
        out.append(line)
    return out


def _gauge(name: str, value: str, bar: Text, style: str) -> Text:
    return Text.assemble(name, " ", (value, style), " ", bar)


def _bar(frac: float, width: int, style: str) -> Text:
    """A bar filled from the left: frac of width cells (0..1)."""
    frac = min(max(frac if math.isfinite(frac) else 0.0, 0.0), 1.0)
    full = round(frac * width)
    return Text.assemble((BAR * full, style), (TRACK * (width - full), "grey35"))


def _signed_bar(value: float, limit: float, width: int) -> Text:
    """A bar filled from its centre mark: to the right for positive values, left for negative."""
    half = max(width // 2, 1)
    frac = min(abs(value) / limit, 1.0) if limit > 0 and math.isfinite(value) else 0.0
    full = round(frac * half)
    left = full if value < 0 else 0
    right = full if value > 0 else 0
    return Text.assemble((TRACK * (half - left), "grey35"), (BAR * left, "magenta"),
                         ("┼", "grey62"), (BAR * right, "magenta"),
                         (TRACK * (half - right), "grey35"))


def status_line(state: ViewState) -> str:
    """The state as one plain line of text (no escape codes), for a non-terminal stdout."""
    s = state
    gx, gy = (float(v) for v in s.gradient_mT_per_m)
    trial = f"{s.trial_number}" + (f"/{s.trials_planned}" if s.trials_planned else "")
    outlets = " ".join(
        f"{_clean(o)}{'*' if o == s.goal else ''}={s.outlet_counts.get(o, 0)}"
        for o in s.network.outlets)
    parts = [
        f"trial {trial} {_clean(s.state)}",
        f"t={s.trial_time_s:.1f}/{s.duration_s:.1f}s",
        f"g=({gx:+.1f},{gy:+.1f}) |g|={math.hypot(gx, gy):.1f}/{s.limit_mT_per_m:g} mT/m",
        f"goal {_clean(s.goal)}: {outlets} inlet={s.inlet} network={s.in_network}/{s.particles}",
        f"loop={s.loop_rate_hz:.1f}Hz jitter={s.jitter_ms:.2f}ms overruns={s.overruns} "
        f"kernel={s.kernel_ms:.2f}ms" if not s.replay else _clean(s.replay),
    ]
    if s.camera is not None:
        parts.append(_clean(s.camera[3]))
    if s.message:
        parts.append(_clean(s.message))
    return " | ".join(parts)


class LiveView:
    """A ``View`` as a context manager: rich Live on a terminal, status lines elsewhere.

    On a terminal, ``update`` redraws the whole screen (alternate screen, cursor hidden) at
    the caller's pace; leaving the ``with`` block by any way (an exception, or a signal the loop
    turns into one) leaves the alternate screen and shows the cursor again. Elsewhere ``update``
    prints ``status_line`` at most every ``plain_every_s`` seconds of ``clock``.
    """

    period_s = 0.1  # the live loop hands it a state about 10 times a second

    def __init__(self, console: Console | None = None, plain_every_s: float = 1.0,
                 clock: Callable[[], float] = time.monotonic,
                 screen: Callable[[Any, int, int], RenderableType] | None = None,
                 line: Callable[[Any], str] | None = None):
        self.console = console if console is not None else Console()
        self.plain_every_s = plain_every_s
        self.clock = clock
        # what a state looks like: the steer view's by default (view/experiment.py has its own)
        self._screen = screen if screen is not None else render
        self._line = line if line is not None else status_line
        self._live: Live | None = None
        self._last_plain: float | None = None

    @property
    def is_terminal(self) -> bool:
        return self.console.is_terminal

    def __enter__(self) -> LiveView:
        if self.is_terminal:
            live = Live(console=self.console, screen=True, auto_refresh=False, transient=False,
                        redirect_stdout=False, redirect_stderr=False)
            try:
                live.start()
            except BaseException:
                self._restore()
                raise
            self._live = live
        return self

    def update(self, state: Any) -> None:
        """Show a ``ViewState`` (or the state its ``screen`` and ``line`` take)."""
        if self._live is not None:
            width, height = self.console.size  # asked every frame: follows resizes
            self._live.update(self._screen(state, width, height), refresh=True)
            return
        if self.is_terminal:  # outside the with block: nothing to draw on
            return
        now = self.clock()
        if self._last_plain is None or now - self._last_plain >= self.plain_every_s:
            self._last_plain = now
            self.console.file.write(self._line(state) + "\n")
            self.console.file.flush()

    def __exit__(self, *exc) -> None:
        live, self._live = self._live, None
        if live is None:
            return
        try:
            live.stop()  # leaves the alternate screen and shows the cursor, in a finally
        except BaseException:
            self._restore()
            raise

    def _restore(self) -> None:
        """Leave the alternate screen and show the cursor, whatever state Live was left in."""
        try:
            self.console.set_alt_screen(False)
        finally:
            self.console.show_cursor(True)


def console(file=None) -> Console:
    """A rich console on stdout (or on ``file``), for the commands that draw on a terminal."""
    return Console() if file is None else Console(file=file)


def progress_bar(stream, label: str, unit: str):
    """A rich progress bar on ``stream``: done/total units, elapsed time, ETA, a description."""
    from rich.progress import (
        BarColumn,
        MofNCompleteColumn,
        Progress,
        TextColumn,
        TimeElapsedColumn,
        TimeRemainingColumn,
    )

    return Progress(TextColumn(label), BarColumn(), MofNCompleteColumn(), TextColumn(unit),
                    TimeElapsedColumn(), TextColumn("ETA"), TimeRemainingColumn(),
                    TextColumn("{task.description}"), console=Console(file=stream),
                    transient=False)
