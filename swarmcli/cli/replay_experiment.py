"""``swarm replay EXP.h5``: play an experiment log (a tracked video) back in the terminal.

The same player (``replay/player.py``: speed, window, loop, pause, step, seek, marks) and keys
as a session's replay; each frame is drawn by ``view/experiment.py``: the video frame's edge,
the mask of the particles (when ``--save-masks`` kept them), the spread ellipse, the centroid
and its track so far, in mm. The marks ``[``/``]`` jump between are the measure's start and
end. When stdout is not a terminal the log's marks and summary are printed instead (``--json``:
one object), as for sessions. Masks are read a frame at a time (``replay/experiment_file``).
"""

from __future__ import annotations

import contextlib
import json
import math
import sys
import time
from pathlib import Path

import numpy as np
import typer

from swarmcli.errors import LogFileError, ParameterError
from swarmcli.replay.experiment import Experiment
from swarmcli.replay.experiment_check import read_checked
from swarmcli.replay.experiment_file import ExperimentFile


def pixel_scale(exp: Experiment):
    """The log's pixel-to-mm map (``experiment.scale.PixelScale``) from its attributes."""
    from swarmcli.experiment.scale import PixelScale

    sc, h = exp.attrs.get("scale") or {}, exp.attrs.get("video_height")
    kind = sc.get("kind") if isinstance(sc, dict) else None
    try:
        if kind == "scale" and isinstance(h, int):
            return PixelScale("scale", float(sc["mm_per_px"]), h)
        if kind in ("affine", "homography") and isinstance(h, int):
            m = tuple(tuple(float(v) for v in row) for row in sc["matrix"])
            return PixelScale(kind, 0.0, h, m)
    except (KeyError, TypeError, ValueError):
        pass
    raise LogFileError(f"{exp.path}: its scale {sc!r} cannot be read; swarm check "
                       f"{exp.path} says what is wrong")


class ExperimentSource:
    """What the player needs of an experiment log: its times and marks (it never grows)."""

    recording = False

    def __init__(self, exp: Experiment):
        from swarmcli.replay import transforms as tf

        self.times = exp.frames["time"]
        s = exp.summary
        self.marks = tf.marks([float(self.times[0])],
                              [(s[k], k) for k in ("start_s", "end_s") if k in s])

    def refresh(self) -> None:
        return None


class ExperimentScreen:
    """Player states -> ``ExperimentViewState`` (the frame, the track so far, the mask)."""

    def __init__(self, exp: Experiment, masks: ExperimentFile | None):
        self.exp, self.masks = exp, masks
        self.scale = pixel_scale(exp)
        a, fr = exp.attrs, exp.frames
        w, h = int(a["video_width"]), int(a["video_height"])
        xs, ys = self.scale.to_mm(np.array([0, w, w, 0]), np.array([0, 0, h, h]))
        self.frame_mm = np.column_stack([xs, ys])
        self.on = fr["detected"] == 1
        self.region = masks.mask_region if masks is not None else None
        if masks is not None and self.region is None:
            raise LogFileError(f"{exp.path}: its masks have no region; swarm check "
                               f"{exp.path} says what is wrong")
        start = exp.summary.get("start_xy_mm")
        self.start = (float(start[0]), float(start[1])) if start else None

    def mask_mm(self, index: int) -> np.ndarray | None:
        """The centres of frame ``index``'s mask pixels in mm; None without masks."""
        if self.masks is None or self.region is None:
            return None
        rows, cols = np.nonzero(self.masks.mask(index))
        x, y = self.scale.to_mm(cols + 0.5 + self.region[0], rows + 0.5 + self.region[1])
        return np.column_stack([x, y])

    def view_state(self, ps):
        from swarmcli.device.replay_keys import KEYS_HELP
        from swarmcli.view.experiment import ExperimentViewState

        fr, i = self.exp.frames, ps.index
        seen = bool(self.on[i])
        c, sp = fr["centroid"][i], fr["spread"][i]
        upto = np.flatnonzero(self.on[:i + 1])
        return ExperimentViewState(
            frame_mm=self.frame_mm, track_mm=fr["centroid"][upto],
            centroid_mm=(float(c[0]), float(c[1])) if seen else None,
            spread_mm=(float(sp[0]), float(sp[1])) if seen else None,
            orientation_deg=float(fr["orientation"][i]) if seen else None,
            mask_mm=self.mask_mm(i), start_mm=self.start, index=i, frames=len(fr["time"]),
            time_s=float(fr["time"][i]), end_s=float(fr["time"][-1]),
            area_mm2=float(fr["area"][i]), blobs=int(fr["blobs"][i]),
            video=str(self.exp.attrs.get("video_name", "")), log_path=str(self.exp.path),
            summary=self.exp.summary, replay=ps.label,
            message=ps.message or f"{fr['time'][i]:7.2f} s  frame {i}", keys_help=KEYS_HELP)


def replay_experiment(log: Path, *, speed: float, start_at: float | None, until: float | None,
                      loop: bool, start_paused: bool, as_json: bool) -> None:
    """The command: play on a terminal, else print the marks and the summary."""
    from swarmcli.view.terminal import console as make_console

    exp = read_checked(log)
    t = exp.frames["time"]
    if len(t) == 0:
        raise LogFileError(f"{log}: the experiment log has no frames to play")
    if start_at is not None and start_at > t[-1]:
        raise ParameterError(f"--start-at {start_at:g} s is after the log's last frame "
                             f"({t[-1]:g} s); allowed: 0 to {t[-1]:g} s")
    console = make_console()
    if not console.is_terminal:
        typer.echo(json.dumps(plain_json(exp, start_at, until), allow_nan=False) if as_json
                   else plain_text(exp, start_at, until))
        return
    with contextlib.ExitStack() as stack:
        masks = stack.enter_context(ExperimentFile(log)) if exp.has_masks else None
        result = play(exp, masks, console, speed=speed, start_at=start_at, until=until,
                      loop=loop, start_paused=start_paused)
    typer.echo(f"swarm: replay of {log} {'quit' if result.quit else 'ended'} at frame "
               f"{result.last_index}", err=True)


def play(exp: Experiment, masks: ExperimentFile | None, console, **options):
    """Play the log in the terminal view; keys from stdin when it is a terminal."""
    from swarmcli.device.replay_keys import TerminalKeys
    from swarmcli.replay.player import Player
    from swarmcli.view import experiment as view
    from swarmcli.view.terminal import LiveView

    screen = ExperimentScreen(exp, masks)
    with contextlib.ExitStack() as stack:
        keys = None
        if sys.stdin.isatty():
            keys = stack.enter_context(TerminalKeys(sys.stdin.fileno()))
        live = stack.enter_context(LiveView(console, screen=view.render, line=view.status_line))
        player = Player(ExperimentSource(exp), lambda ps: live.update(screen.view_state(ps)),
                        keys=keys.poll if keys else (lambda: []),
                        sleep=keys.wait if keys else time.sleep, hold_at_end=keys is not None,
                        **options)
        return player.run()


def _marks(exp: Experiment, start_at: float | None, until: float | None) -> list[dict]:
    s = exp.summary
    lo = -math.inf if start_at is None else start_at - 1e-9
    hi = math.inf if until is None else until + 1e-9
    out = []
    for key, kind in (("start_s", "start"), ("end_s", "end")):
        if key in s and lo <= s[key] <= hi:
            xy = s.get(f"{kind}_xy_mm") or [math.nan, math.nan]
            out.append({"time_s": s[key], "kind": kind,
                        "text": f"the measure {kind}s: centroid ({xy[0]:.3f}, {xy[1]:.3f}) mm"})
    return out


def plain_json(exp: Experiment, start_at: float | None = None,
               until: float | None = None) -> dict:
    return {"log": str(exp.path), "kind": "experiment", "frames": len(exp.frames["time"]),
            "video": exp.attrs.get("video_name"), "events": _marks(exp, start_at, until),
            "summary": exp.summary}


def plain_text(exp: Experiment, start_at: float | None = None,
               until: float | None = None) -> str:
    """The log's marks (in the window) and its summary: no escape codes."""
    from swarmcli.view.terminal import _clean

    a, s, fr = exp.attrs, exp.summary, exp.frames
    t = fr["time"]
    lines = [f"{_clean(exp.path)}: experiment of {_clean(a.get('video_name'))} "
             f"({a.get('video_width')}x{a.get('video_height')} px at {a.get('video_fps'):g} fps)"
             f"; {len(t)} frames, {t[-1] - t[0]:.2f} s, particles in "
             f"{int(np.count_nonzero(fr['detected'] == 1))}"
             + ("; masks kept" if exp.has_masks else "")]
    marks = _marks(exp, start_at, until)
    lines.append(f"events ({len(marks)}):")
    lines += [f"  {m['time_s']:8.2f} s  {m['kind']:<12} {m['text']}" for m in marks]
    lines.append("summary:")
    tpm, fit = s.get("time_per_mm_s"), s.get("fit_time_per_mm_s")
    lines.append(f"  centre of mass moved {s.get('distance_mm', math.nan):.3f} mm in "
                 f"{s.get('duration_s', math.nan):.2f} s: "
                 + (f"{tpm:.3f} s per mm" if tpm else "no motion"))
    if fit:
        lines.append(f"  line fit: {s['fit_speed_mm_s']:.4f} mm/s (r^2 {s['fit_r2']:.4f}), "
                     f"{fit:.3f} s per mm")
    return "\n".join(lines)
