"""From pixels to millimetres: a plain scale, a scale bar, or a registration to the network.

Pixels are addressed as image tools show them: column x to the right, row y down, from the
top-left corner, the centre of pixel (col, row) at (col + 0.5, row + 0.5). Without a
registration, swarm's coordinates are mm from the frame's bottom-left corner, x right, y up:
(x, y) = (col + 0.5, height - row - 0.5) * mm_per_px for a pixel centre. ``--register
COL,ROW:X,Y;...`` maps image points to network points (mm, y up): three or more pairs fit an
affine map, four or more a homography (``--register-model``), by least squares
(scikit-image's transforms); points on one line are refused.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass, field

import numpy as np

from swarmcli.errors import TrackError

_NUM = r"[-+]?(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?"
_PAIR = re.compile(rf"^\s*({_NUM})\s*,\s*({_NUM})\s*$")
MAX_MM_PER_PX = 1e3
MIN_MM_PER_PX = 1e-6


@dataclass(frozen=True)
class PixelScale:
    """How a pixel position becomes mm: ``kind`` "scale" (``mm_per_px``) or "affine" /
    "homography" (``matrix``: 3x3, from (col, row, 1) to (x, y, w))."""

    kind: str
    mm_per_px: float
    height: int
    matrix: tuple[tuple[float, ...], ...] = ()
    points: tuple[tuple[float, float, float, float], ...] = field(default=())
    residual_mm: float = 0.0  # RMS of the registration at its points

    def to_mm(self, col: np.ndarray, row: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Continuous image coordinates (pixel centres at +0.5) to swarm's mm, y up."""
        col, row = np.asarray(col, float), np.asarray(row, float)
        if self.kind == "scale":
            return col * self.mm_per_px, (self.height - row) * self.mm_per_px
        m = np.asarray(self.matrix)
        x = m[0, 0] * col + m[0, 1] * row + m[0, 2]
        y = m[1, 0] * col + m[1, 1] * row + m[1, 2]
        w = m[2, 0] * col + m[2, 1] * row + m[2, 2]
        return x / w, y / w

    def area_mm2(self, col: float, row: float) -> float:
        """The area of one pixel at (col, row), in mm^2 (the Jacobian of the map there)."""
        if self.kind == "scale":
            return self.mm_per_px ** 2
        h = 0.5
        x0, y0 = self.to_mm(np.array([col - h, col + h, col]), np.array([row, row, row - h]))
        x1, y1 = self.to_mm(np.array([col]), np.array([row + h]))
        ax, ay = x0[1] - x0[0], y0[1] - y0[0]
        bx, by = x1[0] - x0[2], y1[0] - y0[2]
        return abs(ax * by - ay * bx)

    def describe(self) -> dict:
        out: dict = {"kind": self.kind}
        if self.kind == "scale":
            out["mm_per_px"] = self.mm_per_px
        else:
            out["matrix"] = [list(r) for r in self.matrix]
            out["points"] = [list(p) for p in self.points]
            out["residual_mm"] = self.residual_mm
        return out


def plain(mm_per_px: float, height: int, name: str = "--mm-per-px") -> PixelScale:
    if not (math.isfinite(mm_per_px) and MIN_MM_PER_PX <= mm_per_px <= MAX_MM_PER_PX):
        raise TrackError(f"{name} {mm_per_px:g}; allowed: {MIN_MM_PER_PX:g} to "
                         f"{MAX_MM_PER_PX:g} mm per pixel")
    return PixelScale("scale", float(mm_per_px), height)


def scale_bar(text: str, height: int) -> PixelScale:
    """``X0,Y0,X1,Y1:MM``: two pixels MM millimetres apart."""
    bad = TrackError(f"--scale-bar {text!r}; allowed: X0,Y0,X1,Y1:MM (two pixel positions "
                     "and the distance between them in mm), e.g. 100,50,600,50:5")
    if text.count(":") != 1:
        raise bad
    pts, mm = text.split(":")
    try:
        x0, y0, x1, y1 = (float(v) for v in pts.split(","))
        length = float(mm)
    except ValueError:
        raise bad from None
    px = math.hypot(x1 - x0, y1 - y0)
    if not all(map(math.isfinite, (x0, y0, x1, y1, length))) or length <= 0:
        raise bad
    if px == 0:
        raise TrackError(f"--scale-bar {text!r}: its two pixels are the same; allowed: two "
                         "different pixels a known distance apart")
    return plain(length / px, height, "--scale-bar")


def parse_pairs(text: str) -> list[tuple[float, float, float, float]]:
    """``COL,ROW:X,Y;COL,ROW:X,Y;...`` as (col, row, x, y) tuples."""
    out = []
    for part in (p for p in text.split(";") if p.strip()):
        halves = part.split(":")
        if len(halves) != 2:
            raise TrackError(f"--register {part!r}; allowed: COL,ROW:X,Y pairs separated by ';'")
        a, b = _PAIR.match(halves[0]), _PAIR.match(halves[1])
        if a is None or b is None:
            raise TrackError(f"--register {part!r}; allowed: COL,ROW:X,Y with numbers (pixels: "
                             "mm), e.g. 10,20:0,5")
        values = (float(a.group(1)), float(a.group(2)), float(b.group(1)), float(b.group(2)))
        if not all(map(math.isfinite, values)):
            raise TrackError(f"--register {part!r}: values must be finite")
        out.append(values)
    return out


def register(text: str, height: int, model: str | None = None) -> PixelScale:
    """A registration from three or more point pairs: affine (3+) or homography (4+; the
    default from 4 pairs on). Refuses points on one line and a degenerate fit."""
    from skimage.transform import AffineTransform, ProjectiveTransform

    pairs = parse_pairs(text)
    if len(pairs) < 3:
        raise TrackError(f"--register with {len(pairs)} point pairs; allowed: 3 or more "
                         "(affine), 4 or more (homography)")
    model = model or ("homography" if len(pairs) >= 4 else "affine")
    if model not in ("affine", "homography"):
        raise TrackError(f"--register-model {model!r}; allowed: affine, homography")
    if model == "homography" and len(pairs) < 4:
        raise TrackError("--register-model homography needs 4 or more point pairs; "
                         f"{len(pairs)} given")
    a = np.array(pairs)
    src, dst = a[:, :2] + 0.5, a[:, 2:]  # a named pixel means its centre
    for name, pts, unit in (("image", src, "pixels"), ("network", dst, "mm")):
        if _collinear(pts):
            raise TrackError(f"--register: the {name} points are on one line ({unit}); "
                             "allowed: three or more points not on one line")
    kind = AffineTransform if model == "affine" else ProjectiveTransform
    if hasattr(kind, "from_estimate"):  # scikit-image 0.26 and later
        tf = kind.from_estimate(src, dst)
        ok = bool(tf)
    else:
        tf = kind()
        ok = tf.estimate(src, dst)
    if not ok or not np.isfinite(tf.params).all():
        raise TrackError("--register: the points do not define a transform; allowed: "
                         "points spread over the frame")
    fitted = tf(src)
    rms = float(np.sqrt(np.mean(np.sum((fitted - dst) ** 2, axis=1))))
    m = tf.params / tf.params[2, 2]
    det = m[0, 0] * m[1, 1] - m[0, 1] * m[1, 0]
    scale = math.sqrt(abs(det))
    if not (MIN_MM_PER_PX <= scale <= MAX_MM_PER_PX):
        raise TrackError(f"--register gives {scale:g} mm per pixel; allowed: "
                         f"{MIN_MM_PER_PX:g} to {MAX_MM_PER_PX:g}")
    return PixelScale(model, scale, height, tuple(tuple(float(v) for v in r) for r in m),
                      tuple(pairs), rms)


def _collinear(pts: np.ndarray) -> bool:
    centred = pts - pts.mean(axis=0)
    s = np.linalg.svd(centred, compute_uv=False)
    return bool(s[0] == 0 or s[-1] <= 1e-9 * s[0])


def choose(height: int, mm_per_px: float | None, bar: str | None, reg: str | None,
           model: str | None = None) -> PixelScale:
    """The one scale the options give (at most one of them); none: 1 mm per pixel is not a
    guess swarm makes, so one is required."""
    given = [n for n, v in (("--mm-per-px", mm_per_px), ("--scale-bar", bar),
                            ("--register", reg)) if v is not None]
    if len(given) > 1:
        raise TrackError(f"{' and '.join(given)} given together; allowed: one of them")
    if mm_per_px is not None:
        return plain(mm_per_px, height)
    if bar is not None:
        return scale_bar(bar, height)
    if reg is not None:
        return register(reg, height, model)
    raise TrackError("no scale: give --mm-per-px, --scale-bar X0,Y0,X1,Y1:MM or "
                     "--register COL,ROW:X,Y;...")
