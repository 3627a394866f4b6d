"""Measured field maps, one per coil, on one regular grid: interpolated by tricubic splines.

Each coil's field per ampere, sampled at the nodes of a grid (a calibration's maps), becomes a
tensor-product cubic B-spline through every node (not-a-knot ends: scipy's
``make_interp_spline`` along each axis in turn, then ``NdBSpline``). The interpolant equals the
maps at the nodes, and its derivatives, continuous between them, are the gradient that forces
use: the derivative of the field as it was measured, which is not exactly free of curl and
divergence (``checks``).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from scipy.interpolate import NdBSpline, make_interp_spline

from swarmcli.core.field.rig import CoilRig

_DERIVATIVES = ((1, 0, 0), (0, 1, 0), (0, 0, 1))


def tricubic(axes: tuple[np.ndarray, ...], values: np.ndarray) -> NdBSpline:
    """The tricubic interpolating spline of ``values`` (nx, ny, nz, ...) on the grid of
    ``axes`` (each increasing, at least 4 nodes); trailing dimensions are interpolated
    together."""
    c, knots = values, []
    for axis, nodes in enumerate(axes):
        s = make_interp_spline(nodes, c, k=3, axis=axis)
        knots.append(s.t)
        c = np.moveaxis(s.c, 0, axis)  # BSpline keeps its interpolation axis first
    return NdBSpline(tuple(knots), c, 3)


@dataclass
class FieldMaps(CoilRig):
    """A rig of measured maps: ``axes`` the grid's nodes in m, ``values`` (nx, ny, nz, 3, k)
    the field per ampere of each coil in T/A at every node."""

    axes: tuple[np.ndarray, ...] = ()
    values: np.ndarray = field(default_factory=lambda: np.zeros((0, 0, 0, 3, 0)))
    _spline: NdBSpline | None = field(default=None, repr=False, compare=False)

    def __post_init__(self) -> None:
        nx, ny, nz, _, k = self.values.shape
        self._spline = tricubic(self.axes, self.values.reshape(nx, ny, nz, 3 * k))

    def per_amp(self, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        p = np.atleast_2d(np.asarray(points, dtype=np.float64))
        k = self.values.shape[-1]
        spline = self._spline
        assert spline is not None
        b = spline(p).reshape(len(p), 3, k)
        g = np.stack([spline(p, nu=nu).reshape(len(p), 3, k) for nu in _DERIVATIVES],
                     axis=2)  # (n, 3 field components, 3 derivatives, k)
        return b, g
