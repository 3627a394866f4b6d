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
def above(frame, bgq, shift, dark, limit, out):  # pragma: no cover
    """The flat indices (row-major, as ``np.flatnonzero``) of the pixels whose contrast is
    above ``limit``, into ``out``; returns how many."""
    h, w = bgq.shape
    n = 0
    for i in range(h):
        for j in range(w):
            v = np.int64(frame[i, j]) << shift
            c = np.int64(bgq[i, j]) - v if dark else v - np.int64(bgq[i, j])
            if c > limit:
                out[n] = i * w + j
                n += 1
    return n
