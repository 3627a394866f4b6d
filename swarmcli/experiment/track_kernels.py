"""The per-frame passes of ``track.track_frame`` over a whole 8-bit frame, fused (numba):
the contrast (background minus frame, or frame minus background, in steps of 1/Q grey level)
is never stored; one pass takes Otsu's histogram of it (every ``step``-th row and column), one
finds the pixels above the threshold. Integer arithmetic throughout: the same pixels and counts
as numpy's passes over the stored contrast (``track``'s general path)."""

from __future__ import annotations

from typing import Any

import numpy as np
from numba import njit

OPTIONS: dict[str, Any] = {"cache": True, "nogil": True}


@njit(**OPTIONS)
def contrast_histogram(frame, bgq, shift, dark, step, offset, hist):  # pragma: no cover
    """Add to ``hist`` (int64) the contrast of every ``step``-th row and column, at
    contrast + ``offset``."""
    h, w = bgq.shape
    for i in range(0, h, step):
        for j in range(0, w, step):
            v = np.int64(frame[i, j]) << shift
            c = np.int64(bgq[i, j]) - v if dark else v - np.int64(bgq[i, j])
            hist[c + offset] += 1


@njit(**OPTIONS)
def above(frame, bgq, shift, dark, limit, out, rows, cols):  # pragma: no cover
    """The flat indices (row-major, as ``np.flatnonzero``) of the pixels whose contrast is
    above ``limit``, into ``out``, and their rows and columns into ``rows`` and ``cols``;
    returns how many."""
    h, w = bgq.shape
    n = 0
    for i in range(h):
        for j in range(w):
            v = np.int64(frame[i, j]) << shift
            c = np.int64(bgq[i, j]) - v if dark else v - np.int64(bgq[i, j])
            if c > limit:
                out[n] = i * w + j
                rows[n] = i
                cols[n] = j
                n += 1
    return n


# The passes over the kept pixels (n of them: their flat indices idx, rows and columns, in
# row-major order): the box they are labelled in, their blobs' sizes, weights and moments.


@njit(**OPTIONS)
def box_of(rows, cols, n):  # pragma: no cover
    """The bounding box of the kept pixels: (a bool image of the box with them set, its first
    row, its first column)."""
    r0 = rows[0]
    r1 = rows[n - 1] + 1
    q0 = cols[0]
    q1 = cols[0] + 1
    for i in range(n):
        q0 = min(q0, cols[i])
        q1 = max(q1, cols[i] + 1)
    box = np.zeros((r1 - r0, q1 - q0), np.bool_)
    for i in range(n):
        box[rows[i] - r0, cols[i] - q0] = True
    return box, r0, q0


@njit(**OPTIONS)
def keep_blobs(idx, rows, cols, n, r0, q0, labels, count, min_area):  # pragma: no cover
    """The kept pixels whose blob (``labels`` of ``box_of``'s box, 1 .. ``count``) has at
    least ``min_area`` pixels, moved to the front of idx, rows and cols in order: (how many,
    how many such blobs)."""
    sizes = np.zeros(count + 1, np.int64)
    for i in range(n):
        sizes[labels[rows[i] - r0, cols[i] - q0]] += 1
    blobs = 0
    for b in range(1, count + 1):
        if sizes[b] >= min_area:
            blobs += 1
    m = 0
    for i in range(n):
        b = labels[rows[i] - r0, cols[i] - q0]
        if b > 0 and sizes[b] >= min_area:
            idx[m] = idx[i]
            rows[m] = rows[i]
            cols[m] = cols[i]
            m += 1
    return m, blobs


@njit(**OPTIONS)
def weigh(frame, bgq, shift, dark, level, q, rows, cols, n, out):  # pragma: no cover
    """out[i] = the contrast over the frame's ``level`` of kept pixel i, in grey levels
    (``q`` steps a level): what the stored contrast holds there."""
    for i in range(n):
        v = np.int64(frame[rows[i], cols[i]]) << shift
        c = (np.int64(bgq[rows[i], cols[i]]) - v if dark
             else v - np.int64(bgq[rows[i], cols[i]]))
        out[i] = (c - level) / q


@njit(**OPTIONS)
def moments(rows, cols, wts, n, x0, y0):  # pragma: no cover
    """The weights' sum, centre (cx, cy) and second central moments (cxx, cyy, cxy) of the
    kept pixels at their centres (column + 0.5 + x0, row + 0.5 + y0); NaN but the sum where
    they weigh nothing."""
    total = 0.0
    sx = 0.0
    sy = 0.0
    for i in range(n):
        total += wts[i]
        sx += wts[i] * (cols[i] + (0.5 + x0))
        sy += wts[i] * (rows[i] + (0.5 + y0))
    if not total > 0.0:
        return total, np.nan, np.nan, np.nan, np.nan, np.nan
    cx = sx / total
    cy = sy / total
    sxx = 0.0
    syy = 0.0
    sxy = 0.0
    for i in range(n):
        dx = cols[i] + (0.5 + x0) - cx
        dy = rows[i] + (0.5 + y0) - cy
        sxx += wts[i] * dx * dx
        syy += wts[i] * dy * dy
        sxy += wts[i] * dx * dy
    return total, cx, cy, sxx / total, syy / total, sxy / total
