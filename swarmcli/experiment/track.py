"""Tracking a filmed swarm: each frame's particles found, weighed and measured.

The pipeline, per frame, is the paper's (binarise, then centres of mass) made robust to what a
lab camera sees:

1. **Contrast.** The frame's grey level against a background image: the median of frames
   spread over the video (its key frames where it has 15 or more, decoded alone; else
   frames at even steps) (``median``, the default: particles that move vanish from it, a
   fixed speck of dust stays in it and so drops out), the first frame (``first``), or an image
   file. Dark particles (the default) weigh by darkness, background minus frame; bright ones
   by frame minus background; negative values are clipped, so bright gaps between particles
   do not pull the centre. ``flat_field`` divides the contrast by the background (uneven
   illumination). The frame's own offset (a lamp that slowly brightens) is removed as the
   median contrast over the region.
2. **Noise and threshold.** The contrast's noise is its standard deviation over the region,
   clipped at three deviations (so that the particles do not count). The threshold is Otsu's on the
   contrast histogram (scikit-image) or ``threshold`` (grey levels of 255). A frame whose
   threshold is below ``NOISE_SIGMAS`` noise deviations has no particles in it: a threshold
   that does not separate them from the background by several deviations detects nothing.
3. **Particles.** Pixels above the threshold, inside the region of interest (``roi`` or a
   ``mask`` image), in connected blobs (8-connectivity, scipy.ndimage) of at least
   ``min_area`` pixels: the others are specks.
4. **Measures.** With each kept pixel weighted by its contrast: the centre of mass, the
   covariance (the spread ellipse's axes as standard deviations, and its orientation), the
   area of the kept pixels and the number of blobs. Positions go to mm through a
   ``PixelScale`` (experiment.scale), y up.

``track`` runs it over a ``device.camera.Frames`` and returns a ``Track``; ``summary`` gives
the paper's measure (centre of mass of the start and end frames: distance, time per mm) and a
robust one (a least-squares line of the distance from the start centroid against time).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from swarmcli.device.camera import Frames
from swarmcli.errors import TrackError
from swarmcli.experiment.scale import PixelScale

if TYPE_CHECKING:
    from swarmcli.core.network.vessels import Network
    from swarmcli.experiment.regions import VesselMap

NOISE_SIGMAS = 4.0  # a threshold below this many noise deviations detects nothing
MIN_NOISE = 0.5  # grey levels: the noise assumed at least (an 8-bit frame's rounding)
Q, QSHIFT = 4, 2  # the contrast is worked in int16 steps of 1/Q grey level (Q = 2**QSHIFT)
MAX_BACKGROUND_FRAMES = 41  # frames the median background is taken over, at most
MAX_VIDEO_S = 1e6  # --start and --end: about 11 days of video at most
PROBE_PIXELS = 40_000  # pixels a frame's level and noise are estimated from, about
OTSU_FULL_PIXELS = 2_000_000  # frames above this take Otsu's histogram from every 2nd row/col
MIN_KEY_FRAMES = 15  # a video with this many key frames takes its background from them
BACKGROUND_BYTES = 128 << 20  # ... and at most this many pixels' bytes for them
WHOLE_FRAME_SHARE = 0.3  # a threshold that keeps more of the region than this is refused
STILL_FRAMES = 5  # --start auto: the first frames, taken as still, give the centroid's noise
MOVED_SIGMAS = 6.0  # ... moved: this many deviations (and at least 0.5 px) from where it was
MOVED_FRAMES = 3  # ... for this many frames in a row


@dataclass(frozen=True)
class TrackOptions:
    """Every option that changes a track (kept in the experiment log)."""

    background: str = "median"  # median | first | an image file
    flat_field: bool = False
    roi: tuple[int, int, int, int] | None = None  # x0, y0, x1, y1 in pixels, x1/y1 excluded
    mask: str | None = None
    threshold: float | None = None  # grey levels (of 255); None: Otsu
    dark: bool = True
    min_area_px: int = 4
    save_masks: bool = False
    start_s: float | str | None = None  # seconds, "auto", or None (the first frame)
    end_s: float | None = None

    def describe(self) -> dict:
        return {k: (list(v) if isinstance(v, tuple) else v) for k, v in asdict(self).items()}


@dataclass
class Track:
    """Per-frame measures of a tracked video (arrays of one row per frame)."""

    frames: Frames
    options: TrackOptions
    scale: PixelScale
    time_s: np.ndarray
    centroid_mm: np.ndarray  # (n, 2); NaN where nothing was detected
    centroid_px: np.ndarray  # (n, 2) continuous image coordinates (col, row)
    area_mm2: np.ndarray
    spread_mm: np.ndarray  # (n, 2): major and minor axis, standard deviations
    orientation_deg: np.ndarray  # the major axis from +x, counterclockwise (y up)
    blobs: np.ndarray
    threshold: np.ndarray  # contrast units (0-1 of the grey range)
    noise: np.ndarray
    detected: np.ndarray
    first_frame: int  # the video frame of row 0
    start_frame: int  # the row where the motion begins (the measure's start)
    end_frame: int  # the row of the measure's end
    masks: np.ndarray | None = None  # (n, h, w) uint8 of the region, when saved
    region: tuple[int, int, int, int] = (0, 0, 0, 0)  # x0, y0, x1, y1 of the masks
    background: np.ndarray | None = None  # grey levels of 255, of the region
    first_image: np.ndarray | None = None
    last_image: np.ndarray | None = None
    vessels: VesselMap | None = None  # the registered network's pixel labels, when given
    vessel_share: np.ndarray | None = None  # (n, V) of each frame's weight; NaN: none seen
    outlet_share: np.ndarray | None = None  # (n, O): in each outlet's end region


def _region(frames: Frames, roi: tuple[int, int, int, int] | None) -> tuple[int, int, int, int]:
    if roi is None:
        return 0, 0, frames.width, frames.height
    x0, y0, x1, y1 = roi
    if not (0 <= x0 < x1 <= frames.width and 0 <= y0 < y1 <= frames.height):
        raise TrackError(f"--roi {x0},{y0},{x1},{y1}; allowed: 0 <= x0 < x1 <= {frames.width} "
                         f"and 0 <= y0 < y1 <= {frames.height} (pixels of the frame)")
    return x0, y0, x1, y1


def _image(path: str, frames: Frames, what: str) -> np.ndarray:
    from swarmcli.device.camera import read_still

    p = Path(path)
    if not p.is_file():
        raise TrackError(f"{what} {path}: no such image file")
    a = read_still(p)
    if a.shape != (frames.height, frames.width):
        raise TrackError(f"{what} {path}: {a.shape[1]}x{a.shape[0]} pixels; allowed: the "
                         f"video's {frames.width}x{frames.height}")
    return a


def background_of(frames: Frames, how: str, dark: bool = True) -> np.ndarray:
    """The background image (float32, grey levels of 255): the median of frames spread over
    the video, taken again without the particles each sample shows; the first frame; or an
    image file."""
    from itertools import islice

    if how == "first":
        for f in frames.frames():
            return np.asarray(f, np.float32)
        raise TrackError(f"{frames.path}: no frames")
    if how != "median":
        return np.asarray(_image(how, frames, "--background"), np.float32)
    per = frames.width * frames.height
    n = max(3, min(MAX_BACKGROUND_FRAMES, BACKGROUND_BYTES // max(per, 1)))
    total = frames.count if frames.count is not None else frames.estimated_count
    every = max(1, math.ceil((total or n) / n))  # spread over the whole video
    taken: list = []
    if frames.kind == "video":  # its key frames, if they are enough: no full decode
        keys = list(islice(frames.key_frames(), 4 * n))
        if len(keys) >= MIN_KEY_FRAMES:
            taken = keys[::max(1, math.ceil(len(keys) / n))]
    if not taken:
        taken = list(islice(frames.frames(every), n))
    if not taken:
        raise TrackError(f"{frames.path}: no frames")
    sample = np.stack(taken)  # (n, h, w), uint8 for 8-bit video
    first = np.median(sample, axis=0).astype(np.float32)
    if len(sample) < 3:
        return first
    # a second pass without the particles: a swarm that rests for a while would otherwise
    # darken the median where it rested, and pull the centroid back from where it went
    hidden = np.zeros(sample.shape, bool)
    for k, f in enumerate(sample):
        c = (first - f) if dark else (f - first)
        c -= np.median(c[::3, ::3])
        t = _otsu(c)
        if t >= NOISE_SIGMAS * max(_noise(c[::3, ::3]), MIN_NOISE):
            hidden[k] = _dilated(c > t, 3)
    touched = np.flatnonzero(hidden.any(axis=0))
    if touched.size == 0:
        return first
    # the median of each touched pixel over the samples that do not hide it
    values = sample.reshape(len(sample), -1)[:, touched].astype(np.float32).T  # (m, n)
    values[hidden.reshape(len(sample), -1)[:, touched].T] = np.inf
    values.sort(axis=1)
    valid = np.isfinite(values).sum(axis=1)
    lo, hi = np.maximum(valid - 1, 0) // 2, np.maximum(valid, 1) // 2
    med = 0.5 * (np.take_along_axis(values, lo[:, None], 1)[:, 0]
                 + np.take_along_axis(values, np.minimum(hi, valid - 1).clip(0)[:, None], 1)
                 [:, 0])
    out = first.ravel().copy()
    out[touched] = np.where(valid > 0, med, out[touched])
    return out.reshape(first.shape)


def _dilated(mask: np.ndarray, iterations: int) -> np.ndarray:
    """``ndimage.binary_dilation(mask, iterations=...)``, worked in the box of the mask's
    pixels widened by the iterations (the same result; a swarm is a small part of a frame)."""
    from scipy import ndimage

    rows, cols = np.flatnonzero(mask.any(axis=1)), np.flatnonzero(mask.any(axis=0))
    out = np.zeros_like(mask)
    if rows.size == 0:
        return out
    r0, r1 = max(rows[0] - iterations, 0), min(rows[-1] + iterations + 1, mask.shape[0])
    c0, c1 = max(cols[0] - iterations, 0), min(cols[-1] + iterations + 1, mask.shape[1])
    out[r0:r1, c0:c1] = ndimage.binary_dilation(mask[r0:r1, c0:c1], iterations=iterations)
    return out


def _noise(values: np.ndarray) -> float:
    """The standard deviation of the background's contrast: clipped at 3 deviations, three
    times, so that particles do not count (the median absolute deviation would step with
    the 8-bit grey levels)."""
    v = values.ravel()
    sd = float(v.std())
    for _ in range(3):
        kept = v[np.abs(v) < 3 * sd]
        if kept.size < 16:
            break
        sd = float(kept.std())
    return sd


def _level_noise(hist: np.ndarray, offset: int) -> tuple[int, float]:
    """The median of the values whose histogram ``hist`` is (bin k: the value k - offset;
    integers, steps of 1/Q level), and their noise about it: ``_noise`` of the values less
    the median, worked on the histogram (the same clipping), in the values' steps."""
    used = np.flatnonzero(hist)
    lo, hi = int(used[0]), int(used[-1]) + 1
    counts = hist[lo:hi]
    half = int(counts.sum()) // 2  # np.partition's middle: the first value past half of them
    level = lo + int(np.searchsorted(np.cumsum(counts), half, side="right")) - offset
    v = np.arange(lo - offset - level, hi - offset - level, dtype=np.float64)
    w = counts.astype(np.float64)
    sd = _weighted_sd(v, w)
    for _ in range(3):
        kept = np.abs(v) < 3 * sd
        if w[kept].sum() < 16:
            break
        sd = _weighted_sd(v[kept], w[kept])
    return level, sd


def _weighted_sd(v: np.ndarray, w: np.ndarray) -> float:
    total = float(w.sum())
    mean = float(np.sum(w * v)) / total
    return math.sqrt(float(np.sum(w * (v - mean) ** 2)) / total)


def _otsu(c: np.ndarray, q: int = 2) -> float:
    """Otsu's threshold of the contrast (grey levels), on its histogram in steps of 1/q grey
    level (a median background is whole or half levels; scikit-image's threshold_otsu)."""
    return _otsu_q(np.rint(c * q).astype(np.int16), q)


def _otsu_q(cq: np.ndarray, q: int) -> float:
    """Otsu's threshold, in grey levels, of a contrast in integer steps of 1/q grey level."""
    lo = int(cq.min())
    hist = np.bincount((cq - np.int16(lo)).view(np.uint16).ravel())
    if np.count_nonzero(hist) < 2:
        return math.inf  # one value: nothing to separate
    return _otsu_hist(hist, lo, q)


def _otsu_hist(hist: np.ndarray, lo: int, q: int) -> float:
    """Otsu's threshold of the histogram of the values lo, lo + 1, ... (steps of 1/q)."""
    from skimage.filters import threshold_otsu

    centres = (np.arange(len(hist)) + lo) / q
    return float(threshold_otsu(hist=(hist, centres)))


def _check_options(o: TrackOptions) -> None:
    if o.threshold is not None and not (0.0 < o.threshold < 255.0):
        raise TrackError(f"--threshold {o.threshold:g}; allowed: grey levels above 0 and "
                         "below 255")
    if o.min_area_px < 1:
        raise TrackError(f"--min-area {o.min_area_px}; allowed: a number of pixels >= 1")


@dataclass
class FrameState:
    """What every frame of a video is measured against (``prepare`` makes it): the region,
    the background in the contrast's steps, the flat field, the mask, the vessels, and the
    work arrays one frame is measured in (so a state measures one frame at a time)."""

    options: TrackOptions
    scale: PixelScale
    region: tuple[int, int, int, int]  # x0, y0, x1, y1
    background: np.ndarray  # float32 grey levels of 255, of the region
    bgq: np.ndarray  # int16: the background in steps of 1/Q grey level
    flat: np.ndarray | None  # float32: 255 / background, with flat_field
    inside: np.ndarray | None  # bool: the mask's region
    region_px: int
    stride: int  # the level and noise estimate's step (rows and columns)
    otsu_step: int  # Otsu's histogram's step
    vessels: VesselMap | None
    c: np.ndarray  # int16 work array: the contrast
    fq: np.ndarray  # int16 work array: the frame in steps of 1/Q
    hist: np.ndarray | None = None  # the fused passes' histogram (None: the stored contrast)
    kept: np.ndarray | None = None  # ... and the pixels above the threshold
    probe: np.ndarray | None = None  # ... and the level and noise probe's histogram
    rows: np.ndarray | None = None  # ... and the kept pixels' rows and columns (int32)
    cols: np.ndarray | None = None


@dataclass(frozen=True)
class FrameMeasure:
    """One frame as ``track`` measures it (its row of a ``Track``)."""

    detected: bool  # particles kept (with weight)
    centroid_px: tuple[float, float]  # continuous image coordinates; NaN: nothing kept
    centroid_mm: tuple[float, float]
    area_mm2: float  # 0 where nothing was kept
    spread_mm: tuple[float, float]  # major, minor (standard deviations); NaN
    orientation_deg: float
    blobs: int
    threshold: float  # contrast units (0-1 of the grey range); NaN: none
    noise: float
    whole: bool  # the threshold keeps more than WHOLE_FRAME_SHARE of the region
    vessel_share: np.ndarray | None = None
    outlet_share: np.ndarray | None = None
    mask: np.ndarray | None = None  # uint8 of the region, with save_masks


def prepare(frames: Frames, scale: PixelScale, options: TrackOptions, *,
            background: np.ndarray | None = None, network: Network | None = None,
            goal: str | None = None) -> FrameState:
    """The state ``track_frame`` measures ``frames``' frames against: the options checked,
    the region and mask, the vessels of a ``network``, and the background (``background``:
    this one, of the whole frame, grey levels of 255; None: the options', ``background_of``)."""
    try:
        import skimage  # noqa: F401  (Otsu's threshold)
    except ImportError:
        raise TrackError("swarm track needs scikit-image: pip install 'swarmcli[track]'"
                         ) from None
    o = options
    _check_options(o)
    x0, y0, x1, y1 = _region(frames, o.roi)
    inside = None
    if o.mask is not None:
        inside = _image(o.mask, frames, "--mask")[y0:y1, x0:x1] > 127.5
        if not inside.any():
            raise TrackError(f"--mask {o.mask}: no pixel inside (white marks the region)")
    vessels = None
    if network is not None:
        from swarmcli.experiment.regions import vessel_map

        vessels = vessel_map(network, scale, (x0, y0, x1, y1), goal)
    if background is None:
        background = background_of(frames, o.background, o.dark)
    elif background.shape != (frames.height, frames.width):
        raise TrackError(f"a background of {background.shape[1]}x{background.shape[0]} "
                         f"pixels; allowed: the video's {frames.width}x{frames.height}")
    bg = np.ascontiguousarray(np.asarray(background, np.float32)[y0:y1, x0:x1])
    bgq = np.rint(bg * Q).astype(np.int16)  # the contrast is worked in steps of 1/Q level
    flat = (255.0 / np.maximum(bg, 1.0)).astype(np.float32) if o.flat_field else None
    h, w = y1 - y0, x1 - x0
    region_px = int(inside.sum()) if inside is not None else h * w
    stride = max(1, int(math.sqrt(h * w / PROBE_PIXELS)))  # the level and noise estimate's
    otsu_step = 2 if h * w > OTSU_FULL_PIXELS else 1  # Otsu's histogram: a quarter of a large
    #                                                   frame (half a million pixels or more)
    # an 8-bit background over the whole region: 8-bit frames take the fused passes
    fused = flat is None and inside is None and 0 <= int(bgq.min()) and int(bgq.max()) <= 255 * Q
    state = FrameState(o, scale, (x0, y0, x1, y1), bg, bgq, flat, inside, region_px, stride,
                      otsu_step, vessels, np.empty((h, w), np.int16),
                      np.empty((h, w), np.int16),
                      np.zeros(2 * HIST_OFFSET + 1, np.int64) if fused else None,
                      np.empty(h * w, np.intp) if fused else None,
                      np.zeros(2 * HIST_OFFSET + 1, np.int64) if fused else None,
                      np.empty(h * w, np.int32) if fused else None,
                      np.empty(h * w, np.int32) if fused else None)
    _load_kernels(state, frames, fused)
    return state


def _load_kernels(state: FrameState, frames: Frames, fused: bool) -> None:
    """track_kernels loaded (compiled, the first time) now, not at the first frame: each on
    one pixel, with the types the frames give them."""
    from swarmcli.experiment import track_kernels

    x0, y0, x1, y1 = state.region
    h, w = y1 - y0, x1 - x0
    one, at, wts = np.zeros(1, np.intp), np.zeros(1, np.int32), np.ones(1)
    box, r0, q0 = track_kernels.box_of(at, at, 1)
    track_kernels.keep_blobs(one, at, at, 1, r0, q0, np.ones(box.shape, np.int32), 1, 1)
    track_kernels.moments(at, at, wts, 1, 0.0, 0.0)
    if fused:
        o, bgq = state.options, state.bgq
        f = np.zeros((frames.height, frames.width), np.uint8)[y0:y1, x0:x1]
        track_kernels.contrast_histogram(f, bgq, QSHIFT, o.dark, max(h, w), HIST_OFFSET,
                                         np.zeros_like(state.hist))  # one pixel
        track_kernels.above(f, bgq, QSHIFT, o.dark, 1 << 40, state.kept, state.rows,
                            state.cols)  # no pixel
        track_kernels.weigh(f, bgq, QSHIFT, o.dark, 0, float(Q), at, at, 1, wts)


_STRUCTURE = np.ones((3, 3), bool)  # 8-connectivity


def track_frame(state: FrameState, frame: np.ndarray, mask: bool | None = None
                ) -> FrameMeasure:
    """One frame (the whole frame, grey levels of 255) measured against ``state``: its row of
    the ``Track`` that ``track`` gives (see the module); with its mask where ``mask`` (None:
    where the options save masks)."""
    from scipy import ndimage

    from swarmcli.experiment import track_kernels

    o = state.options
    save_masks = o.save_masks if mask is None else mask
    x0, y0, x1, y1 = state.region
    h, w = y1 - y0, x1 - x0
    f = frame[y0:y1, x0:x1]
    if state.hist is not None and f.dtype == np.uint8:  # the fused passes (track_kernels)
        level, noise, t, detected, idx, rows, cols = _fused(state, f)
    else:
        level, noise, t, detected, idx = _stored(state, f)
        rows, cols = (a.astype(np.int32) for a in np.divmod(idx, w))
    n_blobs = 0
    wts = None
    total = 0.0
    if idx.size:
        # label within the box of the kept pixels only (the swarm is a small part); the
        # passes over the kept pixels (box, blob sizes, weights, moments) are track_kernels'
        box, r0, q0 = track_kernels.box_of(rows, cols, idx.size)
        labels, count = ndimage.label(box, _STRUCTURE)
        m, n_blobs = track_kernels.keep_blobs(idx, rows, cols, idx.size, r0, q0, labels,
                                              count, o.min_area_px)
        idx = idx[:m]
        if n_blobs:  # each kept pixel's contrast (over the frame's level)
            if state.hist is not None and f.dtype == np.uint8:
                wts = np.empty(m)
                track_kernels.weigh(f, state.bgq, QSHIFT, o.dark, level, float(Q), rows,
                                    cols, m, wts)
            else:
                wts = state.c.ravel()[idx] / float(Q)
            total, cx, cy, cxx, cyy, cxy = track_kernels.moments(rows, cols, wts, m,
                                                                 float(x0), float(y0))
    whole = bool(detected and idx.size / state.region_px > WHOLE_FRAME_SHARE)
    vs = os_ = None
    if state.vessels is not None:
        vs, os_ = state.vessels.shares(idx, wts if wts is not None else np.zeros(0))
    image = None
    if save_masks:
        image = np.zeros((h, w), np.uint8)
        image.ravel()[idx] = 1
    th = t / 255.0 if math.isfinite(t) else math.nan
    if wts is None or total <= 0:
        nan2 = (math.nan, math.nan)
        cmm = state.scale.to_mm(np.array([math.nan]), np.array([math.nan]))
        return FrameMeasure(False, nan2, (float(cmm[0][0]), float(cmm[1][0])), 0.0, nan2,
                            math.nan, 0, th, noise / 255.0, whole, vs, os_, image)
    scale = state.scale
    xmm, ymm = scale.to_mm(np.array([cx]), np.array([cy]))
    jac = _jacobian(scale, cx, cy)
    cov = jac @ np.array([[cxx, cxy], [cxy, cyy]]) @ jac.T
    vals, vecs = np.linalg.eigh(cov)
    spread = np.sqrt(np.maximum(vals[::-1], 0.0))
    major = vecs[:, 1]
    angle = math.degrees(math.atan2(major[1], major[0]))
    return FrameMeasure(True, (cx, cy), (float(xmm[0]), float(ymm[0])),
                        float(idx.size) * scale.area_mm2(cx, cy),
                        (float(spread[0]), float(spread[1])), (angle + 90.0) % 180.0 - 90.0,
                        n_blobs, th, noise / 255.0, whole, vs, os_, image)


def _detects(o: TrackOptions, t: float, noise: float) -> bool:
    """Otsu's threshold detects only what stands out of the noise; a given one is the user's
    call (and refused by track when it keeps most of the region)."""
    return 0 < t < math.inf and (o.threshold is not None
                                 or t >= NOISE_SIGMAS * max(noise, MIN_NOISE))


def _stored(state: FrameState, f: np.ndarray) -> tuple[int, float, float, bool, np.ndarray]:
    """The frame's level, noise (grey levels), threshold, whether it detects, and the flat
    indices of the region's pixels above it, from the contrast stored in ``state.c`` (any
    frame, mask or flat field)."""
    o = state.options
    c, fq, inside = state.c, state.fq, state.inside
    if f.dtype == np.uint8:
        np.left_shift(f, QSHIFT, out=fq, dtype=np.int16, casting="unsafe")
    else:
        np.rint(f * Q, out=fq, casting="unsafe")
    if o.dark:
        np.subtract(state.bgq, fq, out=c)
    else:
        np.subtract(fq, state.bgq, out=c)
    if state.flat is not None:
        np.rint(np.clip(c * state.flat, -32767, 32767), out=c, casting="unsafe")
    stride = state.stride
    probe = (c[::stride, ::stride] if inside is None else c[inside]).ravel()
    low = int(probe.min())
    level, spread = _level_noise(np.bincount(probe.astype(np.int32) - low), -low)
    noise = spread / Q
    c -= np.int16(level)
    step = state.otsu_step
    t = o.threshold if o.threshold is not None else _otsu_q(
        (c[::step, ::step] if inside is None else c[inside][::step ** 2]), Q)
    detected = _detects(o, t, noise)
    if not detected:
        return level, noise, t, False, np.zeros(0, np.intp)
    keep = c > min(math.floor(t * Q), 32767)
    if inside is not None:
        keep &= inside
    return level, noise, t, True, np.flatnonzero(keep)


HIST_OFFSET = 255 * Q  # the fused histogram's bin of contrast 0 (an 8-bit frame and background)


def _fused(state: FrameState, f: np.ndarray
           ) -> tuple[int, float, float, bool, np.ndarray, np.ndarray, np.ndarray]:
    """``_stored`` of an 8-bit frame over a whole region with an 8-bit background and no flat
    field, without storing the contrast: the level and noise from the probe's pixels alone,
    Otsu's histogram and the pixels above the threshold in one pass each
    (``track_kernels``), the same integers."""
    from swarmcli.experiment import track_kernels

    o = state.options
    probe, hist = state.probe, state.hist
    assert probe is not None and hist is not None
    probe[:] = 0
    track_kernels.contrast_histogram(f, state.bgq, QSHIFT, o.dark, state.stride, HIST_OFFSET,
                                     probe)
    level, spread = _level_noise(probe, HIST_OFFSET)
    noise = spread / Q
    t = o.threshold
    if t is None:
        if state.otsu_step == state.stride:  # Otsu's pixels are the probe's
            hist = probe
        else:
            hist[:] = 0
            track_kernels.contrast_histogram(f, state.bgq, QSHIFT, o.dark, state.otsu_step,
                                             HIST_OFFSET, hist)
        used = np.flatnonzero(hist)
        t = (math.inf if used.size < 2 else
             _otsu_hist(hist[used[0]:used[-1] + 1], int(used[0]) - HIST_OFFSET - level, Q))
    kept, rows, cols = state.kept, state.rows, state.cols
    assert kept is not None and rows is not None and cols is not None
    if not _detects(o, t, noise):
        return level, noise, t, False, kept[:0], rows[:0], cols[:0]
    limit = min(math.floor(t * Q), 32767) + level
    n = track_kernels.above(f, state.bgq, QSHIFT, o.dark, limit, kept, rows, cols)
    return level, noise, t, True, kept[:n], rows[:n], cols[:n]


def track(frames: Frames, scale: PixelScale, options: TrackOptions,
          progress: Callable[[int], None] | None = None,
          network: Network | None = None, goal: str | None = None) -> Track:
    """Track every frame of ``frames`` between the options' start and end (see the module;
    each frame by ``track_frame``); with a ``network`` (the registration's: ``scale`` maps
    pixels to its mm), each frame's share of the weight in each vessel and each outlet's end
    region (experiment.regions)."""
    o = options
    _check_options(o)
    numeric_start = o.start_s if isinstance(o.start_s, (int, float)) else None
    for name, v in (("--start", numeric_start), ("--end", o.end_s)):
        if v is not None and not (math.isfinite(v) and 0 <= v <= MAX_VIDEO_S):
            raise TrackError(f"{name} {v:g}; allowed: seconds from 0 to {MAX_VIDEO_S:g}")
    if numeric_start is not None and o.end_s is not None and numeric_start >= o.end_s:
        raise TrackError(f"--start {numeric_start:g} s is not before --end {o.end_s:g} s")
    state = prepare(frames, scale, o, network=network, goal=goal)
    first = int(round(numeric_start * frames.fps)) if numeric_start is not None else 0
    last = int(math.floor(o.end_s * frames.fps)) if o.end_s is not None else None
    rows: list[FrameMeasure] = []
    times: list[float] = []
    first_image = last_image = None
    for k, frame in enumerate(frames.frames()):
        if k < first:
            continue
        if last is not None and k > last:
            break
        if first_image is None:
            first_image = frame
        last_image = frame
        rows.append(track_frame(state, frame))
        times.append(k / frames.fps)
        if progress is not None:
            progress(k)
    n = len(rows)
    if n == 0:
        raise TrackError(f"{frames.path}: no frames" + (" between --start and --end"
                                                        if first or last is not None else ""))
    detected_arr = np.array([m.detected for m in rows], bool)
    if not detected_arr.any():
        raise TrackError(f"{frames.path}: no particles found in any of its {n} frames (no "
                         f"threshold stands {NOISE_SIGMAS:g} noise deviations above the "
                         "background; try --bright, --threshold or --roi)")
    whole = sum(m.whole for m in rows)
    if whole > detected_arr.sum() / 2:
        raise TrackError(f"{frames.path}: the threshold selects most of the frame (over "
                         f"{WHOLE_FRAME_SHARE:.0%} of the region in {whole} of {n} frames); "
                         "allowed: a threshold that leaves the background out (check "
                         "--dark/--bright, --threshold, --background)")
    time_s = np.array(times)
    centroid = np.array([m.centroid_mm for m in rows], float)
    start = auto_start(time_s, centroid, detected_arr, scale.mm_per_px) \
        if o.start_s == "auto" else int(np.flatnonzero(detected_arr)[0])
    end = int(np.flatnonzero(detected_arr)[-1])
    if end <= start:
        raise TrackError(f"{frames.path}: the swarm is seen in too few frames after the start "
                         f"({start / frames.fps + first / frames.fps:.2f} s) to measure a "
                         "motion")
    vessels = state.vessels
    return Track(frames, o, scale, time_s, centroid,
                 np.array([m.centroid_px for m in rows], float),
                 np.array([m.area_mm2 for m in rows]),
                 np.array([m.spread_mm for m in rows], float),
                 np.array([m.orientation_deg for m in rows]),
                 np.array([m.blobs for m in rows], np.int32),
                 np.array([m.threshold for m in rows]), np.array([m.noise for m in rows]),
                 detected_arr, first, start, end,
                 np.stack([m.mask for m in rows]) if o.save_masks else None,  # type: ignore
                 state.region, state.background, first_image, last_image, vessels,
                 np.array([m.vessel_share for m in rows]) if vessels is not None else None,
                 np.array([m.outlet_share for m in rows]) if vessels is not None else None)


def _jacobian(scale: PixelScale, col: float, row: float) -> np.ndarray:
    """d(x, y)/d(col, row) of the pixel-to-mm map at a point (2x2)."""
    e = 0.5
    xs, ys = scale.to_mm(np.array([col - e, col + e, col, col]),
                         np.array([row, row, row - e, row + e]))
    return np.array([[xs[1] - xs[0], xs[3] - xs[2]], [ys[1] - ys[0], ys[3] - ys[2]]]) / (2 * e)


def auto_start(time_s: np.ndarray, centroid: np.ndarray, detected: np.ndarray,
               mm_per_px: float) -> int:
    """The row where the swarm begins to move: the first frames (``STILL_FRAMES``) give where
    it rests and its centroid's noise; the motion is seen once the centroid stays
    ``MOVED_SIGMAS`` deviations away for ``MOVED_FRAMES`` frames; its start is where the line
    through the next frames' distances meets the resting noise."""
    rows = np.flatnonzero(detected)
    if len(rows) < STILL_FRAMES + MOVED_FRAMES:
        raise TrackError(f"--start auto needs the swarm at rest in its first {STILL_FRAMES} "
                         f"frames and then moving; it is seen in {len(rows)} frames")
    still = rows[:STILL_FRAMES]
    rest = np.median(centroid[still], axis=0)
    d = np.hypot(*(centroid - rest).T)
    noise = float(np.std(d[still])) if len(still) > 1 else 0.0
    limit = max(MOVED_SIGMAS * noise, 0.5 * mm_per_px)
    run = 0
    for k in rows[STILL_FRAMES:]:
        run = run + 1 if d[k] > limit else 0
        if run == MOVED_FRAMES:
            seen = k - MOVED_FRAMES + 1
            after = [r for r in rows if seen <= r < seen + 2 * MOVED_FRAMES + 2]
            if len(after) >= 2:
                slope, icpt = np.polyfit(time_s[after], d[after], 1)
                if slope > 0:
                    t0 = (float(np.mean(d[still])) - icpt) / slope
                    k0 = int(round(float(np.interp(t0, time_s, np.arange(len(time_s))))))
                    return int(min(max(k0, still[-1]), seen))
            return int(seen - 1)
    raise TrackError("--start auto: the swarm never moves beyond its resting noise "
                     f"({limit:.3g} mm); give --start in seconds")


def summary(tr: Track) -> dict:
    """The paper's measure between the start and end rows and the line fit (module text)."""
    s, e = tr.start_frame, tr.end_frame
    fps = tr.frames.fps
    c0, c1 = tr.centroid_mm[s], tr.centroid_mm[e]
    distance = float(np.hypot(*(c1 - c0)))
    duration = float(tr.time_s[e] - tr.time_s[s])
    use = np.flatnonzero(tr.detected[s:e + 1]) + s
    t = tr.time_s[use]
    d = np.hypot(*(tr.centroid_mm[use] - c0).T)
    fit: dict = {"fit_speed_mm_s": None, "fit_time_per_mm_s": None, "fit_r2": None,
                 "fit_speed_se_mm_s": None}
    if len(use) >= 3 and np.ptp(t) > 0:
        A = np.column_stack([t - t.mean(), np.ones_like(t)])
        (slope, icpt), *_ = np.linalg.lstsq(A, d, rcond=None)
        resid = d - A @ np.array([slope, icpt])
        ss_tot = float(np.sum((d - d.mean()) ** 2))
        r2 = 1.0 - float(np.sum(resid ** 2)) / ss_tot if ss_tot > 0 else 0.0
        se = math.sqrt(float(np.sum(resid ** 2)) / (len(t) - 2) / float(np.sum((t - t.mean())
                                                                          ** 2)))
        fit = {"fit_speed_mm_s": float(slope),
               "fit_time_per_mm_s": float(1.0 / slope) if slope > 0 else None,
               "fit_r2": r2, "fit_speed_se_mm_s": se}
    return {
        "video": tr.frames.path.name, "frames": int(len(tr.time_s)), "fps": fps,
        "first_frame": tr.first_frame,
        "detected_frames": int(tr.detected.sum()),
        "start_s": float(tr.time_s[s]), "end_s": float(tr.time_s[e]),
        "start_xy_mm": [float(v) for v in c0], "end_xy_mm": [float(v) for v in c1],
        "distance_mm": distance, "duration_s": duration,
        "speed_mm_s": distance / duration if duration > 0 else None,
        "time_per_mm_s": duration / distance if distance > 0 else None,
        **fit,
        **_shares(tr, e),
    }


def _shares(tr: Track, row: int) -> dict:
    """With a registered network: the success figure and the shares at ``row`` (the end)."""
    if tr.vessels is None or tr.vessel_share is None or tr.outlet_share is None:
        return {}
    from swarmcli.experiment.regions import share_summary

    shares = share_summary(tr.vessels, tr.vessel_share, tr.outlet_share, row,
                           float(tr.time_s[row]))
    return {"success_percent": shares["success_percent"], "shares": shares}
