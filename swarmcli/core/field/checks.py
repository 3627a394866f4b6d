"""Checks of a measured calibration: points that jump from their neighbours, and how far the
measured gradient is from that of a field in free space (curl- and divergence-free).

A point jumps when every axis through it says so: along each axis, a cubic through the four
nearest other nodes predicts the field at the point, and the smallest of those misses (the
vector's length) exceeds ``JUMP_RATIO`` times the map's typical step between neighbouring
nodes (the median length of the field's change from a node to the next). A smooth field misses
by a small fraction of a step; a point read wrongly misses by several.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from swarmcli.core.field.maps import FieldMaps

JUMP_RATIO = 1.0
FREE_SPACE_TOLERANCE = 0.10  # a 95th percentile of |div| or |curl| above 10 % of |G|


def _lagrange(at: float, nodes: tuple[float, ...]) -> np.ndarray:
    return np.array([np.prod([(at - o) / (n - o) for o in nodes if o != n]) for n in nodes])


# the cubic predictions of a node from four others: offsets relative to it, and the weights
_STENCILS = {
    "interior": ((-2, -1, 1, 2), _lagrange(0.0, (-2.0, -1.0, 1.0, 2.0))),
    "first": ((1, 2, 3, 4), _lagrange(0.0, (1.0, 2.0, 3.0, 4.0))),
    "second": ((-1, 1, 2, 3), _lagrange(0.0, (-1.0, 1.0, 2.0, 3.0))),
}


def _misses(values: np.ndarray) -> np.ndarray:
    """(nx, ny, nz): the smallest over axes of how far the cubic through the four nearest
    other nodes along the axis misses each node's vector (values: (nx, ny, nz, 3))."""
    out = np.full(values.shape[:3], np.inf)
    for axis in range(3):
        w = np.moveaxis(values, axis, 0)
        n = len(w)
        if n < 5:
            continue
        pred = np.empty_like(w)
        offsets, weights = _STENCILS["interior"]
        pred[2:n - 2] = sum(wt * w[2 + o:n - 2 + o] for o, wt in zip(offsets, weights,
                                                                       strict=True))
        for i, name, sign in ((0, "first", 1), (1, "second", 1), (n - 1, "first", -1),
                              (n - 2, "second", -1)):
            offsets, weights = _STENCILS[name]
            pred[i] = sum(wt * w[i + sign * o] for o, wt in zip(offsets, weights, strict=True))
        miss = np.linalg.norm(np.moveaxis(w - pred, 0, axis), axis=-1)
        out = np.minimum(out, miss)
    return out


@dataclass
class Jump:
    coil: int
    index: tuple[int, int, int]
    at_m: np.ndarray
    miss_T_per_A: float
    step_T_per_A: float


def jumps(maps: FieldMaps) -> list[Jump]:
    """The points of each coil's map that jump from their neighbours, worst first per coil."""
    found: list[Jump] = []
    for coil in range(maps.values.shape[-1]):
        v = maps.values[..., coil]
        steps = np.concatenate([np.linalg.norm(np.diff(v, axis=a), axis=-1).ravel()
                                for a in range(3)])
        step = float(np.median(steps))
        miss = _misses(v)
        if step == 0.0 or not np.isfinite(miss).any():
            continue
        bad = np.argwhere(miss > JUMP_RATIO * step)
        for i in np.argsort(-miss[tuple(bad.T)]):
            ix, iy, iz = (int(j) for j in bad[i])
            at = np.array([maps.axes[0][ix], maps.axes[1][iy], maps.axes[2][iz]])
            found.append(Jump(coil, (ix, iy, iz), at, float(miss[ix, iy, iz]), step))
    return found


@dataclass
class FreeSpace:
    """How far a coil's measured gradient is from symmetric and traceless, over the nodes:
    |trace G| / |G| and |G - G^T| / |G| (Frobenius norms), their medians and 95th
    percentiles."""

    coil: int
    divergence_median: float
    divergence_p95: float
    curl_median: float
    curl_p95: float

    @property
    def ok(self) -> bool:
        return max(self.divergence_p95, self.curl_p95) <= FREE_SPACE_TOLERANCE


def free_space(maps: FieldMaps) -> list[FreeSpace]:
    """Per coil, the divergence and curl of the interpolated gradient at the grid's nodes."""
    grid = np.stack(np.meshgrid(*maps.axes, indexing="ij"), axis=-1).reshape(-1, 3)
    _, g = maps.per_amp(grid)  # (n, 3, 3, k)
    out = []
    for coil in range(g.shape[-1]):
        gc = g[..., coil]
        size = np.linalg.norm(gc, axis=(1, 2))
        keep = size > 0
        div = np.abs(np.trace(gc, axis1=1, axis2=2))[keep] / size[keep]
        curl = np.linalg.norm(gc - np.swapaxes(gc, 1, 2), axis=(1, 2))[keep] / size[keep]
        out.append(FreeSpace(coil, float(np.median(div)), float(np.percentile(div, 95)),
                             float(np.median(curl)), float(np.percentile(curl, 95))))
    return out
