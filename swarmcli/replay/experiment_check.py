"""``swarm check`` of an experiment log: its layout and content against ``schemas/log-v2.md``,
and the tracked video against its recorded SHA-256 where the video can be found.

``check_experiment(path)`` opens the log read-only (``experiment_file``) and returns an
``ExperimentCheck``: every way the file breaks the spec (attributes, the frame datasets and
their lengths, times, centroids where particles were found, the masks' shape, region and
content, the summary against the frames), and what became of the video: found next to the
log (by its recorded name) or at its recorded path, and whether its SHA-256 matches. A video
that cannot be found is a note, not a problem: a log copied without its video is still valid.
A file that is not an experiment log of version 2, or whose chunks cannot be read, raises
``LogFileError`` (exit 2), as for sessions.
"""

from __future__ import annotations

import datetime as dt
import math
import re
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from swarmcli.errors import LogFileError
from swarmcli.replay import experiment as exp
from swarmcli.replay.check import MAX_LISTED, CheckResult
from swarmcli.replay.experiment_file import ExperimentFile, json_value

# root attribute -> (python types allowed, what it must be)
ATTRS: dict[str, tuple[tuple[type, ...], str]] = {
    "format": ((str,), "a string"), "format_version": ((int,), "an integer"),
    "kind": ((str,), "a string"), "state": ((str,), "a string"),
    "created": ((str,), "a string"), "swarm_version": ((str,), "a string"),
    "video_name": ((str,), "a string"), "video_path": ((str,), "a string"),
    "video_kind": ((str,), "a string"), "video_width": ((int,), "an integer"),
    "video_height": ((int,), "an integer"), "video_frames": ((int,), "an integer"),
    "video_fps": ((float, int), "a number"), "video_codec": ((str,), "a string"),
    "video_sha256": ((str,), "a string"),
}
JSON_ATTRS = ("tracking", "scale", "summary")
VIDEO_KINDS = ("video", "folder", "tiff")
TRACKING_KEYS = ("background", "flat_field", "roi", "mask", "threshold", "dark", "min_area_px",
                 "save_masks", "start_s", "end_s")
SUMMARY_KEYS = ("video", "frames", "fps", "first_frame", "detected_frames", "start_s", "end_s",
                "start_xy_mm", "end_xy_mm", "distance_mm", "duration_s", "speed_mm_s",
                "time_per_mm_s", "fit_speed_mm_s", "fit_time_per_mm_s", "fit_r2",
                "fit_speed_se_mm_s")
# /frames dataset -> (dtype kinds, shape per frame)
FRAMES: dict[str, tuple[str, tuple[int, ...]]] = {
    "time": ("f", ()), "centroid": ("f", (2,)), "centroid_px": ("f", (2,)), "area": ("f", ()),
    "spread": ("f", (2,)), "orientation": ("f", ()), "blobs": ("iu", ()),
    "detected": ("iub", ()), "threshold": ("f", ()), "noise": ("f", ()),
}
IMAGES = ("background", "first", "last")
MASK_BLOCK_BYTES = 32 << 20  # masks checked this many bytes of frames at a time
SHA256 = re.compile(r"^[0-9a-f]{64}$")
REL = 1e-6  # relative slack of the numbers the checker recomputes


@dataclass
class ExperimentCheck(CheckResult):
    """A check of an experiment log: the session result's fields, and the video's fate."""

    video: dict = field(default_factory=dict)  # name, found (path or None), sha256_matches

    def to_dict(self) -> dict:
        return {**super().to_dict(), "kind": exp.KIND,
                "format_version": exp.EXPERIMENT_VERSION, "video": self.video}

    def text(self) -> str:
        head = (f"{self.path}: {'valid' if self.valid else 'INVALID'} {exp.FORMAT_NAME} "
                f"v{exp.EXPERIMENT_VERSION} experiment, {self.frames} frames, state "
                f"{self.state!r}")
        lines = [head] + [f"  - {p}" for p in self.problems[:MAX_LISTED]]
        if len(self.problems) > MAX_LISTED:
            lines.append(f"  ... and {len(self.problems) - MAX_LISTED} more")
        lines.append(f"  video: {self.video.get('text', 'not checked')}")
        return "\n".join(lines)


def check_experiment(path: str | Path) -> ExperimentCheck:
    """Check an experiment log (see the module); raises LogFileError where it cannot be read."""
    with ExperimentFile(path) as f:
        a = f.attrs
        if a.get("format") != exp.FORMAT_NAME or a.get("kind") != exp.KIND:
            raise LogFileError(f"{path}: not an experiment log (format {a.get('format')!r}, "
                               f"kind {a.get('kind')!r})")
        if a.get("format_version") != exp.EXPERIMENT_VERSION:
            raise LogFileError(f"{path}: an experiment log of format version "
                               f"{a.get('format_version')!r}; this swarm reads version "
                               f"{exp.EXPERIMENT_VERSION}")
        res = ExperimentCheck(str(path), str(a.get("state")))
        p = res.problems
        doc = _attributes(a, p)
        frames = _frames(f, p)
        res.frames = len(frames["time"]) if "time" in frames else 0
        if frames:
            _content(frames, doc, a, p)
        _images(f, a, doc.get("tracking"), p)
        _masks(f, a, doc, frames, p)
        if frames and isinstance(doc.get("summary"), dict):
            _summary(doc["summary"], frames, a, p)
    res.video = video_check(Path(path), a, p)
    return res


def _is_int(v) -> bool:
    return isinstance(v, int) and not isinstance(v, bool)


def _attributes(a: dict, p: list[str]) -> dict:
    """The root attributes: types, values, the JSON ones decoded (returned by name)."""
    for key, (types, want) in ATTRS.items():
        v = a.get(key)
        if key not in a:
            p.append(f"root attribute {key} is missing")
        elif not isinstance(v, types) or isinstance(v, bool):
            p.append(f"root attribute {key} is {type(v).__name__} {v!r}, not {want}")
    if a.get("state") != "closed":
        p.append(f"state {a.get('state')!r}; an experiment log is written whole: 'closed'")
    if isinstance(a.get("video_kind"), str) and a["video_kind"] not in VIDEO_KINDS:
        p.append(f"video_kind {a['video_kind']!r} is not one of {', '.join(VIDEO_KINDS)}")
    for key in ("video_width", "video_height", "video_frames"):
        if _is_int(a.get(key)) and a[key] < 1:
            p.append(f"{key} = {a[key]} is not a positive integer")
    fps = a.get("video_fps")
    if isinstance(fps, float | int) and not (math.isfinite(fps) and fps > 0):
        p.append(f"video_fps = {fps!r} is not a number > 0")
    if isinstance(a.get("video_sha256"), str) and not SHA256.match(a["video_sha256"]):
        p.append(f"video_sha256 {a['video_sha256']!r} is not 64 lower-case hex digits")
    if isinstance(a.get("created"), str):
        try:
            dt.datetime.strptime(a["created"], "%Y-%m-%dT%H:%M:%S%z")
        except ValueError:
            p.append(f"created {a['created']!r} is not an ISO 8601 time with offset")
    doc: dict = {}
    for key in JSON_ATTRS:
        value = json_value(a.get(key))
        if key not in a:
            p.append(f"root attribute {key} is missing")
        elif not isinstance(value, dict):
            p.append(f"root attribute {key} is not a JSON object")
        else:
            doc[key] = value
    tracking = doc.get("tracking")
    if tracking is not None:
        missing = [k for k in TRACKING_KEYS if k not in tracking]
        if missing:
            p.append(f"tracking lacks {', '.join(missing)}")
    sc = doc.get("scale")
    if sc is not None:
        if sc.get("kind") == "scale":
            s = sc.get("mm_per_px")
            if not (isinstance(s, float | int) and math.isfinite(s) and s > 0):
                p.append(f"scale: mm_per_px {s!r} is not a number > 0")
        elif sc.get("kind") in ("affine", "homography"):
            m = np.asarray(sc.get("matrix"), dtype=object)
            if m.shape != (3, 3) or not all(isinstance(v, float | int) for v in m.flat):
                p.append("scale: matrix is not 3x3 numbers")
        else:
            p.append(f"scale: kind {sc.get('kind')!r} is not scale, affine or homography")
    summary = doc.get("summary")
    if summary is not None:
        missing = [k for k in SUMMARY_KEYS if k not in summary]
        if missing:
            p.append(f"summary lacks {', '.join(missing)}")
    return doc


def _frames(f: ExperimentFile, p: list[str]) -> dict[str, np.ndarray]:
    """The /frames datasets that have the spec's type and shape, read; the rest reported.
    Nothing is returned unless every dataset is there, right and of one length."""
    members = f.group("frames")
    if members is None:
        p.append("/frames is missing (or not a group)")
        return {}
    lengths, bad = {}, False
    for name, (kinds, shape) in FRAMES.items():
        lay = f.layout(f"frames/{name}")
        if lay is None:
            p.append(f"/frames/{name} is missing")
            bad = True
            continue
        if lay.dtype.kind not in kinds or len(lay.shape) < 1 or lay.shape[1:] != shape:
            want = "float" if kinds == "f" else "integer"
            p.append(f"/frames/{name} is {lay.dtype} {lay.shape}, not {want} "
                     f"{('n', *shape)}".replace("'n'", "n"))
            bad = True
            continue
        lengths[name] = lay.shape[0]
    if len(set(lengths.values())) > 1:
        p.append(f"frame datasets differ in length: {lengths}")
        bad = True
    if bad:
        return {}
    if not lengths or next(iter(lengths.values())) == 0:
        p.append("/frames holds no frames")
        return {}
    return {name: f.read(f"frames/{name}") for name in FRAMES}


def _content(fr: dict[str, np.ndarray], doc: dict, a: dict, p: list[str]) -> None:
    """Times, detections, centroids, areas, spreads and orientations frame by frame."""
    t, det = fr["time"], fr["detected"]
    found: dict[str, int] = {}

    def flag(what: str, bad) -> None:
        if np.count_nonzero(bad):
            found[what] = int(np.count_nonzero(bad))

    flag("times that are not finite", ~np.isfinite(t))
    flag("times that do not increase", ~(np.diff(t) > 0))
    flag("detected flags other than 0 or 1", (det != 0) & (det != 1))
    on = det == 1
    for name in ("centroid", "centroid_px"):
        flag(f"{name}s not finite where particles were found",
             on & ~np.isfinite(fr[name]).all(axis=1))
        flag(f"{name}s not NaN where none were found", ~on & ~np.isnan(fr[name]).all(axis=1))
    flag("areas not > 0 where particles were found", on & ~(fr["area"] > 0))
    sp = fr["spread"]
    flag("spreads not finite and >= 0 (major >= minor) where particles were found",
         on & ~((sp[:, 1] >= 0) & (sp[:, 0] >= sp[:, 1]) & np.isfinite(sp).all(axis=1)))
    o = fr["orientation"]
    flag("orientations outside (-90, 90] degrees where particles were found",
         on & ~((o > -90) & (o <= 90)))
    flag("blob counts not >= 1 where particles were found", on & ~(fr["blobs"] >= 1))
    flag("blob counts below 0", fr["blobs"] < 0)
    flag("noise levels not finite and >= 0", ~(fr["noise"] >= 0))
    for what, count in found.items():
        p.append(f"frames: {count} {what}")
    if _is_int(a.get("video_frames")) and len(t) > a["video_frames"]:
        p.append(f"/frames holds {len(t)} frames, more than the video's {a['video_frames']}")
    sc = doc.get("scale") or {}
    if sc.get("kind") == "scale" and _is_int(a.get("video_height")) and "mm_per_px" in sc:
        s, h = float(sc["mm_per_px"]), a["video_height"]
        px = fr["centroid_px"][on]
        want = np.column_stack([px[:, 0] * s, (h - px[:, 1]) * s])
        off = ~np.isclose(fr["centroid"][on], want, rtol=REL, atol=REL * s).all(axis=1)
        if off.any():
            p.append(f"frames: {int(off.sum())} centroids (mm) disagree with their pixel "
                     f"centroids at {s:g} mm per pixel")


def _images(f: ExperimentFile, a: dict, tracking: dict | None, p: list[str]) -> None:
    if f.group("images") is None:
        p.append("/images is missing (or not a group)")
        return
    h, w = a.get("video_height"), a.get("video_width")
    roi = (tracking or {}).get("roi")
    for name in IMAGES:
        lay = f.layout(f"images/{name}")
        if lay is None:
            p.append(f"/images/{name} is missing")
            continue
        if lay.dtype != np.float32 or len(lay.shape) != 2:
            p.append(f"/images/{name} is {lay.dtype} {lay.shape}, not a float32 image")
        elif name != "background" and lay.shape != (h, w):
            p.append(f"/images/{name} is {lay.shape[1]}x{lay.shape[0]} px, not the video's "
                     f"{w}x{h}")
        elif name == "background" and roi is None and lay.shape != (h, w):
            p.append(f"/images/background is {lay.shape[1]}x{lay.shape[0]} px, not the "
                     f"video's {w}x{h} (no --roi)")


def _masks(f: ExperimentFile, a: dict, doc: dict, fr: dict[str, np.ndarray],
           p: list[str]) -> None:
    """The masks where the tracking says it saved them: uint8 (n, h, w) of the region they
    name, inside the frame, 0 or 1, some pixels where particles were found and none where
    none were, and as many pixels as the area says (a plain scale)."""
    saved = (doc.get("tracking") or {}).get("save_masks")
    lay = f.layout("masks")
    if lay is None:
        if saved:
            p.append("the tracking saved masks (save_masks) but /masks is missing")
        return
    if saved is False:
        p.append("/masks is there but the tracking says save_masks false")
    n = len(fr["time"]) if fr else None
    if lay.dtype != np.uint8 or len(lay.shape) != 3:
        p.append(f"/masks is {lay.dtype} {lay.shape}, not uint8 (n, h, w)")
        return
    if n is not None and lay.shape[0] != n:
        p.append(f"/masks holds {lay.shape[0]} frames, not the {n} of /frames")
        return
    region = f.mask_region
    if region is None:
        p.append(f"/masks has no region [x0, y0, x1, y1] of integers "
                 f"({lay.attrs.get('region')!r})")
        return
    x0, y0, x1, y1 = region
    w, h = a.get("video_width"), a.get("video_height")
    if (x1 - x0, y1 - y0) != (lay.shape[2], lay.shape[1]):
        p.append(f"/masks are {lay.shape[2]}x{lay.shape[1]} px, not the {x1 - x0}x{y1 - y0} "
                 f"of their region {list(region)}")
        return
    if isinstance(w, int) and isinstance(h, int) and not (0 <= x0 < x1 <= w
                                                          and 0 <= y0 < y1 <= h):
        p.append(f"/masks' region {list(region)} is not inside the {w}x{h} px frame")
    if not fr:
        return
    counts = np.zeros(lay.shape[0], np.int64)
    odd = 0
    step = max(1, MASK_BLOCK_BYTES // max(lay.shape[1] * lay.shape[2], 1))
    for i0 in range(0, lay.shape[0], step):
        block = f.read("masks", slice(i0, i0 + step))
        odd += int(np.count_nonzero(block > 1))
        counts[i0:i0 + len(block)] = np.count_nonzero(block, axis=(1, 2))
    on = fr["detected"] == 1
    if odd:
        p.append(f"/masks: {odd} pixels other than 0 or 1")
    if np.count_nonzero(on & (counts == 0)):
        p.append(f"/masks: {int(np.count_nonzero(on & (counts == 0)))} frames with particles "
                 "found have an empty mask")
    if np.count_nonzero(~on & (counts > 0)):
        p.append(f"/masks: {int(np.count_nonzero(~on & (counts > 0)))} frames without "
                 "particles have pixels in their mask")
    sc = doc.get("scale") or {}
    if sc.get("kind") == "scale" and isinstance(sc.get("mm_per_px"), float | int):
        want = counts * float(sc["mm_per_px"]) ** 2
        off = on & ~np.isclose(fr["area"], want, rtol=REL)
        if off.any():
            p.append(f"/masks: {int(off.sum())} frames' mask pixels disagree with their area")


def _summary(s: dict, fr: dict[str, np.ndarray], a: dict, p: list[str]) -> None:
    """The stored summary against the frames: counts, the start and end rows, the distance."""
    t, c = fr["time"], fr["centroid"]
    if s.get("frames") != len(t):
        p.append(f"summary: frames {s.get('frames')!r}, but /frames holds {len(t)}")
    if s.get("detected_frames") != int(np.count_nonzero(fr["detected"] == 1)):
        p.append(f"summary: detected_frames {s.get('detected_frames')!r}, but "
                 f"{int(np.count_nonzero(fr['detected'] == 1))} frames have particles")
    if s.get("fps") != a.get("video_fps"):
        p.append(f"summary: fps {s.get('fps')!r} is not video_fps {a.get('video_fps')!r}")
    rows = []
    for key in ("start_s", "end_s"):
        v = s.get(key)
        k = (np.flatnonzero(np.isclose(t, v, rtol=0, atol=1e-9))
             if isinstance(v, float | int) else np.zeros(0, np.intp))
        if len(k) != 1:
            p.append(f"summary: {key} {v!r} is not the time of a frame")
            return
        rows.append(int(k[0]))
    for key, row in zip(("start_xy_mm", "end_xy_mm"), rows, strict=True):
        xy = s.get(key)
        if not (isinstance(xy, list) and len(xy) == 2
                and np.allclose(xy, c[row], rtol=REL, atol=1e-12)):
            p.append(f"summary: {key} {xy!r} is not the centroid at {t[row]:g} s "
                     f"({c[row].tolist()})")
    d = float(np.hypot(*(c[rows[1]] - c[rows[0]])))
    if not (isinstance(s.get("distance_mm"), float | int)
            and math.isclose(s["distance_mm"], d, rel_tol=REL, abs_tol=1e-12)):
        p.append(f"summary: distance_mm {s.get('distance_mm')!r} is not the {d:.6g} mm "
                 "between the start and end centroids")


def video_check(log: Path, a: dict, p: list[str]) -> dict:
    """Look for the video next to the log (by name), then at its recorded path; compare the
    SHA-256 of the first one found (a mismatch there sends the search on to the other)."""
    name, where, sha = a.get("video_name"), a.get("video_path"), a.get("video_sha256")
    out: dict = {"name": name, "found": None, "sha256_matches": None}
    places = []
    if isinstance(name, str) and name and Path(name).name == name:
        places.append(log.parent / name)
    if isinstance(where, str) and where:
        places.append(Path(where))
    seen: list[Path] = []
    for place in places:
        try:
            if not (place.is_file() or place.is_dir()) or any(place.samefile(q) for q in seen):
                continue
            digest = exp.sha256_of(place)
        except OSError:
            continue
        seen.append(place)
        out["found"], out["sha256_matches"] = str(place), digest == sha
        if digest == sha:
            out["text"] = f"{place}: SHA-256 matches the log's"
            return out
    if seen:
        p.append(f"video {seen[0]} has another SHA-256 than the one recorded "
                 f"({str(sha)[:16]}...): not the video that was tracked")
        out["found"] = str(seen[0])
        out["text"] = f"{seen[0]}: SHA-256 does NOT match the log's"
        return out
    looked = ", ".join(str(q) for q in places) or "no name or path recorded"
    out["text"] = f"{name} not found (looked at {looked}): its SHA-256 is not checked"
    return out


def read_checked(path: str | Path) -> exp.Experiment:
    """``read_experiment`` (no images) for the commands that use the frames (replay,
    report): a log whose frames or summary they would trip over is one LogFileError line
    that sends to ``swarm check``, not a traceback."""
    try:
        e = exp.read_experiment(path, images=False)
    except (KeyError, OSError, RuntimeError, ValueError) as err:
        raise LogFileError(f"{path}: the experiment log cannot be read ({err}); swarm check "
                           f"{path} says what is wrong") from None
    problems: list[str] = []
    for name, (kinds, shape) in FRAMES.items():
        a = e.frames.get(name)
        if a is None or a.dtype.kind not in kinds or a.shape[1:] != shape:
            problems.append(f"/frames/{name}")
    lengths = {len(a) for a in e.frames.values()}
    s = e.summary
    if not problems and (len(lengths) != 1 or lengths == {0}):
        problems.append("frame datasets of one length")
    if not isinstance(s, dict) or not all(isinstance(s.get(k), float | int)
                                          for k in ("start_s", "end_s")):
        problems.append("a summary with start_s and end_s")
    for key in ("video_width", "video_height"):
        if not _is_int(e.attrs.get(key)):
            problems.append(key)
    if problems:
        raise LogFileError(f"{path}: the experiment log lacks (or has damaged) "
                           f"{', '.join(problems)}; swarm check {path} says more")
    return e
