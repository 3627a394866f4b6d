"""Synthetic vessel pictures for the importer tests: thick polylines painted onto a pixel grid."""

from __future__ import annotations

import numpy as np


def paint(shape: tuple[int, int], strokes, mm_per_px: float) -> np.ndarray:
    """A boolean (rows, columns) mask: each stroke is (points in mm, width mm) or (points,
    (width at the start, width at the end)) for a taper; y up, the origin bottom-left."""
    h, w = shape
    cols, rows = np.meshgrid(np.arange(w), np.arange(h))
    x = (cols + 0.5) * mm_per_px
    y = (h - rows - 0.5) * mm_per_px
    mask = np.zeros(shape, dtype=bool)
    for points, width in strokes:
        p = np.asarray(points, dtype=float)
        w0, w1 = (width, width) if np.isscalar(width) else width
        seg = np.hypot(*np.diff(p, axis=0).T)
        total = seg.sum()
        s0 = 0.0
        for (ax, ay), (bx, by), ls in zip(p[:-1], p[1:], seg, strict=True):
            t = np.clip(((x - ax) * (bx - ax) + (y - ay) * (by - ay)) / ls ** 2, 0, 1)
            d = np.hypot(x - ax - t * (bx - ax), y - ay - t * (by - ay))
            local = w0 + (w1 - w0) * (s0 + t * ls) / total
            mask |= d <= local / 2
            s0 += ls
        # flat ends: nothing needed, the clipped projection paints round joins only inside
    return mask


def arc(centre, radius, a0_deg, a1_deg, n=40):
    a = np.radians(np.linspace(a0_deg, a1_deg, n))
    return np.stack([centre[0] + radius * np.cos(a), centre[1] + radius * np.sin(a)], axis=1)


def to_image(mask: np.ndarray, dark: bool = False, noise: float = 0.0, seed: int = 0):
    """8-bit grey: vessels 200 on 30 (or 30 on 200 with dark), with optional Gaussian noise."""
    img = np.where(mask, 30, 200) if dark else np.where(mask, 200, 30)
    img = img.astype(float)
    if noise:
        img += np.random.default_rng(seed).normal(0, noise, img.shape)
    return np.clip(img, 0, 255).astype(np.uint8)
