"""The simulation starts where the camera did: chains seeded from a frame of an experiment log.

``swarm steer --start-from EXP.h5[@T]`` reads the experiment log (``replay.experiment``), picks
the tracked frame nearest the video time T (default: the log's ``start_s``, where the motion
began) and turns what was seen there into a ``session.settings.SeededStart``:

- **a mask** (``swarm track --save-masks``): the mask's pixels, each mapped to network mm
  through the log's recorded scale or registration (``experiment.scale.PixelScale``: the pixel
  (col, row) covers col..col+1, row..row+1 and maps to a quad whose local linear map is the
  Jacobian), chosen as the tracker weighs them: by darkness (background minus frame, less the
  frame's median offset, clipped at 0; brightness for ``--bright`` logs; divided by the
  background with ``--flat-field``) when the video is found at its recorded path or beside
  the log with the recorded SHA-256, else all alike;
- **no mask**: a Gaussian with the frame's centroid and second-moment ellipse (its axes are
  standard deviations).

The session (``session.settings``) draws each trial's positions with the trial's seed and keeps
only those inside the lumen. The start's name, which the session log keeps as its ``start``
attribute (schemas/log-v1.md, Seeded starts), records the source in full:
``experiment:PATH@T:WEIGHTS:SHA256`` (PATH as given, T the requested time in seconds as Python
writes floats, WEIGHTS ``darkness``, ``uniform`` or ``ellipse``, SHA256 the experiment log's),
so that the start can be drawn again from it (``from_label``) and a changed file refused.
"""

from __future__ import annotations

import math
import re
from collections.abc import Callable
from pathlib import Path

import numpy as np

from swarmcli.errors import ParameterError, TrackError
from swarmcli.experiment.scale import PixelScale
from swarmcli.session.settings import SeededStart

PREFIX = "experiment:"
WEIGHTS = ("darkness", "uniform", "ellipse")
LABEL = re.compile(rf"^{PREFIX}(?P<path>.+)@(?P<t>[^@:]+):(?P<how>[a-z]+):(?P<sha>[0-9a-f]{{64}})$")


def parse(text: str) -> tuple[Path, float | None]:
    """``EXP.h5`` or ``EXP.h5@T`` (T in seconds of the video) as (path, T or None)."""
    path, at, when = text.rpartition("@")
    if not at or Path(text).exists():
        return Path(text), None
    try:
        t = float(when)
    except ValueError:
        raise ParameterError(f"--start-from {text!r}; allowed: EXP.h5 or EXP.h5@T with T in "
                             "seconds of the video") from None
    if not math.isfinite(t):
        raise ParameterError(f"--start-from {text!r}: T must be a finite number of seconds")
    return Path(path), t


def seeded_start(text: str, warn: Callable[[str], None] | None = None) -> SeededStart:
    """The start ``--start-from TEXT`` asks for (see the module); refuses, in one line, a file
    that is not an experiment log, T outside the tracked video and a frame without particles."""
    path, t = parse(text)
    return _build(path, t, weights=None, warn=warn)


def from_label(label: str, base: Path | None = None) -> SeededStart:
    """The start a session log's ``start`` attribute records, drawn up again from the same
    experiment log (at its recorded path, else beside ``base``, the session log's folder):
    refused when the file's SHA-256 or the weights it can give differ from the recording."""
    m = LABEL.match(label)
    if m is None:
        raise ParameterError(f"start {label!r} is not a start seeded from an experiment log")
    path = Path(m["path"])
    if not path.is_file() and base is not None and (base / path.name).is_file():
        path = base / path.name
    from swarmcli.replay.experiment import sha256_of

    if not path.is_file():
        raise ParameterError(f"start {label!r}: the experiment log {m['path']} is not found "
                             f"(nor beside the session log)")
    if sha256_of(path) != m["sha"]:
        raise ParameterError(f"start {label!r}: {path} is not the experiment log the session "
                             "started from (its SHA-256 differs)")
    return _build(path, float(m["t"]), weights=m["how"], shown=m["path"])


def _build(path: Path, t: float | None, weights: str | None,
           warn: Callable[[str], None] | None = None, shown: str | None = None) -> SeededStart:
    from swarmcli.fileio import refuse_special_file
    from swarmcli.replay.experiment import is_experiment, read_experiment, sha256_of

    what = f"--start-from {path}" if t is None else f"--start-from {path}@{t:g}"
    if not path.exists():
        raise ParameterError(f"{what}: no such file; allowed: an experiment log (swarm track)")
    refuse_special_file(path, "--start-from", allowed="an experiment log (swarm track)")
    if not is_experiment(path):
        raise ParameterError(f"{what}: not an experiment log; allowed: a log made by swarm "
                             "track VIDEO -o EXP.h5")
    try:
        exp = read_experiment(path, masks=True)
    except TrackError as e:
        raise ParameterError(f"{what}: {e}") from None
    fr, attrs = exp.frames, exp.attrs
    times = np.asarray(fr["time"], float)
    fps = float(attrs.get("video_fps") or 0) or (1 / np.median(np.diff(times))
                                                 if len(times) > 1 else 1.0)
    when = float(exp.summary.get("start_s", times[0])) if t is None else t
    half = 0.5 / fps
    if not times[0] - half <= when <= times[-1] + half:
        raise ParameterError(f"{what}: {when:g} s is outside the tracked video; allowed: "
                             f"{times[0]:g} to {times[-1]:g} s")
    k = int(np.argmin(np.abs(times - when)))
    if not bool(fr["detected"][k]):
        raise ParameterError(f"{what}: no particles were found in the frame at "
                             f"{times[k]:g} s (row {k}); allowed: a time with particles")
    scale = _scale(attrs)
    tracking = attrs.get("tracking") or {}
    if "masks" in fr:
        how, centres, cells, w = _mask_start(exp, k, scale, tracking, weights, warn)
        gaussian = False
    else:
        how, gaussian = "ellipse", True
        centres, cells, w = _ellipse(fr, k)
    if weights is not None and how != weights:
        raise ParameterError(f"{what}: the start was drawn with {weights} weights, and "
                             f"{path} now gives {how} ones (is the video still there?)")
    sha = sha256_of(path)
    label = f"{PREFIX}{shown or path}@{when!r}:{how}:{sha}"
    source = {"file": path.name, "sha256": sha, "time_s": when, "frame_time_s": float(times[k]),
              "row": k, "weights": how}
    return SeededStart(label, centres, cells, w, gaussian, source,
                       scale.mm_per_px if scale.kind == "scale" else None)


def _scale(attrs: dict) -> PixelScale:
    s = attrs.get("scale") or {}
    kind = s.get("kind", "scale")
    height = int(attrs.get("video_height", 0))
    if kind == "scale":
        return PixelScale("scale", float(s["mm_per_px"]), height)
    m = tuple(tuple(float(v) for v in row) for row in s["matrix"])
    det = m[0][0] * m[1][1] - m[0][1] * m[1][0]
    return PixelScale(kind, math.sqrt(abs(det)), height, m)


def _jacobians(scale: PixelScale, col: np.ndarray, row: np.ndarray) -> np.ndarray:
    """d(x, y)/d(col, row) of the map at each point, mm per pixel, (n, 2, 2)."""
    e = 0.5
    x0, y0 = scale.to_mm(col - e, row)
    x1, y1 = scale.to_mm(col + e, row)
    x2, y2 = scale.to_mm(col, row - e)
    x3, y3 = scale.to_mm(col, row + e)
    return np.stack([np.stack([x1 - x0, x3 - x2], -1), np.stack([y1 - y0, y3 - y2], -1)], 1)


def _mask_start(exp, k: int, scale: PixelScale, tracking: dict, weights: str | None,
                warn: Callable[[str], None] | None):
    mask = np.asarray(exp.frames["masks"][k]) > 0
    roi = tracking.get("roi") or (0, 0)
    x0, y0 = int(roi[0]), int(roi[1])
    rows, cols = np.nonzero(mask)
    w = None
    if weights in (None, "darkness"):
        contrast = _contrast(exp, k, tracking, mask.shape, (x0, y0), warn)
        if contrast is not None:
            w = np.clip(contrast[rows, cols], 0.0, None)
            if not w.sum() > 0:
                w = None
    how = "darkness" if w is not None else "uniform"
    if w is None:
        w = np.ones(len(rows))
    col, row = cols + (x0 + 0.5), rows + (y0 + 0.5)
    x, y = scale.to_mm(col, row)
    centres = np.column_stack([x, y]) * 1e-3
    return how, centres, _jacobians(scale, col, row) * 1e-3, w / w.sum()


def _contrast(exp, k: int, tracking: dict, shape: tuple[int, int], corner: tuple[int, int],
              warn: Callable[[str], None] | None) -> np.ndarray | None:
    """The frame's contrast over the tracked region as the tracker weighs it (grey levels),
    from the video when it is found unchanged; None (and a warning) when it is not."""
    from swarmcli.device.camera import open_frames
    from swarmcli.replay.experiment import sha256_of

    a = exp.attrs
    recorded = Path(str(a.get("video_path", "")))
    video = next((p for p in (recorded, exp.path.parent / str(a.get("video_name", "")))
                  if str(p) not in ("", ".") and p.exists()), None)
    bg = exp.images.get("background")
    if video is None or bg is None or sha256_of(video) != a.get("video_sha256"):
        if warn is not None:
            warn(f"--start-from: the video {a.get('video_name')} is not found unchanged; the "
                 "mask's pixels are weighed alike (not by darkness)")
        return None
    index = int(exp.summary.get("first_frame", 0)) + k
    frame = None
    for i, f in enumerate(open_frames(video, float(a.get("video_fps") or 0) or None).frames()):
        if i == index:
            frame = np.asarray(f, np.float64)
            break
    if frame is None:
        return None
    (x0, y0), (h, w) = corner, shape
    f = frame[y0:y0 + h, x0:x0 + w]
    b = np.asarray(bg, np.float64) * 255.0
    c = (b - f) if tracking.get("dark", True) else (f - b)
    if tracking.get("flat_field"):
        c = c * (255.0 / np.maximum(b, 1.0))
    return c - float(np.median(c))


def _ellipse(fr: dict, k: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The frame's centroid and spread ellipse as a Gaussian: mean (1, 2) and Cholesky factor
    (1, 2, 2) of the covariance, m."""
    major, minor = (float(v) for v in fr["spread"][k])
    a = math.radians(float(fr["orientation"][k]))
    rot = np.array([[math.cos(a), -math.sin(a)], [math.sin(a), math.cos(a)]])
    cov = rot @ np.diag([major ** 2, max(minor, 1e-9 * major) ** 2]) @ rot.T
    chol = np.linalg.cholesky(cov) * 1e-3
    return np.asarray(fr["centroid"][k], float)[None, :] * 1e-3, chol[None], np.ones(1)
