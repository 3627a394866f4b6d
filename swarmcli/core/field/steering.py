"""Steering through the coils, the field's side: an operator's command as a request, where a
network sits in the calibrated volume, the coils' lag, and the field over the network's plane.

- ``request_for``: a command (a field magnitude, a 2-D pulling gradient and the field's
  direction) as the field (3,) and the five gradient components that ``actuation.currents_for``
  realises: the field of that size along the direction, and the symmetric, traceless gradient
  of least norm whose pull ``(b . grad) B = G b`` is the commanded one.
- ``Placement``: the network's plane in the rig's frame. The network's bounding-box centre sits
  at the workspace centre (x, y), in the plane z = the workspace centre's z (the rig file does
  not say otherwise: no calibration form has a place for it); ``outside`` says whether the
  network's extent leaves the calibrated box.
- ``first_order_lag``: the coils' lag over one major step (the mean current over the step).
- ``PlaneTables``: each coil's field and gradient per ampere at the nodes of a coarse grid
  over the network, evaluated once per trial (splines or dipoles), so that a major step's
  field and gradient there are two matrix products with the currents.

SI units throughout (m, T, T/m, A, s). numpy only.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from swarmcli.core.field.rig import CoilRig

# nodes of the plane's field table: 0.2 mm (the maps' own step is 1 mm; bilinear between the
# nodes, the drift of the real calibration is within 0.1 % of the splines')
TABLE_SPACING_M = 2e-4


def request_for(field_T: float, gradient_xy_T_per_m: tuple[float, float],
                direction_xy: tuple[float, float]) -> tuple[np.ndarray, np.ndarray]:
    """The field (3,) in T and the five gradient components (Gxx, Gxy, Gxz, Gyy, Gyz) in T/m
    that ask for a field of ``field_T`` along the unit in-plane ``direction_xy`` = b and a
    pull ``G b = g = (gx, gy, 0)``: of the symmetric, traceless gradients that pull so, the one
    of least Frobenius norm, which asks nothing of the coils that the pull does not need.

    With t the in-plane unit normal to b, g = a b + c t, it is
    ``G = a (3/2 b b^T - 1/2 I) + c (b t^T + t b^T)``: it pulls so (G b = a b + c t), and it is
    orthogonal to every symmetric, traceless H with H b = 0 (the freedom left), so no other
    one is smaller. Along b (c = 0) it is the axisymmetric gradient of a pull along the field.
    """
    bx, by = (float(v) for v in direction_xy)
    gx, gy = (float(v) for v in gradient_xy_T_per_m)
    tx, ty = -by, bx
    a = gx * bx + gy * by
    c = gx * tx + gy * ty
    five = np.array([a * (1.5 * bx * bx - 0.5) + 2.0 * c * bx * tx,
                     1.5 * a * bx * by + c * (bx * ty + tx * by),
                     0.0,
                     a * (1.5 * by * by - 0.5) + 2.0 * c * by * ty,
                     0.0])
    return np.array([field_T * bx, field_T * by, 0.0]), five


def first_order_lag(current_A: np.ndarray, command_A: np.ndarray, period_s: float,
                    tau_s: float) -> tuple[np.ndarray, np.ndarray]:
    """The coils' currents under a first-order lag of time constant ``tau_s`` toward
    ``command_A`` held over one major step of ``period_s``: (their mean over the step, which
    drives the step's chains; their value at its end, where the next step starts). tau 0: no
    lag, both the command."""
    if tau_s <= 0.0:
        return command_A.copy(), command_A.copy()
    decay = math.exp(-period_s / tau_s)
    gap = current_A - command_A
    return command_A + gap * (tau_s / period_s) * (1.0 - decay), command_A + gap * decay


@dataclass(frozen=True)
class Placement:
    """The network's plane in the rig's frame: a network point (x, y) in m is the rig point
    (x + shift_m[0], y + shift_m[1], z_m)."""

    shift_m: tuple[float, float]
    z_m: float

    @classmethod
    def centred(cls, rig: CoilRig, bounds_m: tuple[float, float, float, float]) -> Placement:
        """The network's bounding-box centre (bounds: minx, miny, maxx, maxy) at the
        workspace centre."""
        c = rig.centre
        minx, miny, maxx, maxy = bounds_m
        return cls((float(c[0] - (minx + maxx) / 2), float(c[1] - (miny + maxy) / 2)),
                   float(c[2]))

    def to_rig(self, xy_m: np.ndarray) -> np.ndarray:
        """(n, 2) network points as (n, 3) rig points."""
        xy = np.atleast_2d(np.asarray(xy_m, dtype=np.float64))
        out = np.empty((len(xy), 3))
        out[:, 0] = xy[:, 0] + self.shift_m[0]
        out[:, 1] = xy[:, 1] + self.shift_m[1]
        out[:, 2] = self.z_m
        return out

    def outside(self, rig: CoilRig, bounds_m: tuple[float, float, float, float]
                ) -> tuple[float, float] | None:
        """A corner (m, network frame) of the network's bounding box that lies outside the
        calibrated box, or None."""
        minx, miny, maxx, maxy = bounds_m
        corners = np.array([[minx, miny], [maxx, miny], [minx, maxy], [maxx, maxy]])
        inside = rig.inside(self.to_rig(corners), tolerance=1e-7)
        if inside.all():
            return None
        x, y = corners[int(np.argmin(inside))]
        return float(x), float(y)


@dataclass
class PlaneTables:
    """Each coil's field per ampere and gradient per ampere at the nodes of a grid over the
    network's plane that lie near the network (``nodes``: their flat indices iy nx + ix, node
    (iy, ix) at (x0 + ix h, y0 + iy h) in network m): ``b`` (m 3, k) in T/A and ``g`` (m 9, k)
    in T/(A m), one row per component, so that a step's field is one matrix-vector product;
    ``b0`` (m 3,) and ``g0`` (m 9,) the part that does not depend on the currents."""

    x0: float
    y0: float
    h: float
    nx: int
    ny: int
    nodes: np.ndarray
    b: np.ndarray
    g: np.ndarray
    b0: np.ndarray
    g0: np.ndarray

    @staticmethod
    def grid(bounds_m: tuple[float, float, float, float], spacing_m: float = TABLE_SPACING_M
             ) -> tuple[float, float, int, int]:
        """(x0, y0, nx, ny) of a grid of ``spacing_m`` that covers the bounds with a node to
        spare on every side (so that a chain's four nodes always exist)."""
        minx, miny, maxx, maxy = bounds_m
        nx = int(math.ceil((maxx - minx) / spacing_m)) + 3
        ny = int(math.ceil((maxy - miny) / spacing_m)) + 3
        return ((minx + maxx) / 2 - (nx - 1) * spacing_m / 2,
                (miny + maxy) / 2 - (ny - 1) * spacing_m / 2, nx, ny)

    @classmethod
    def over(cls, rig: CoilRig, placement: Placement,
             bounds_m: tuple[float, float, float, float], spacing_m: float = TABLE_SPACING_M,
             keep: np.ndarray | None = None) -> PlaneTables:
        """Tables on ``grid(bounds_m, spacing_m)``, at the nodes where ``keep`` (ny, nx) is
        True (None: all)."""
        x0, y0, nx, ny = cls.grid(bounds_m, spacing_m)
        gx, gy = np.meshgrid(x0 + spacing_m * np.arange(nx), y0 + spacing_m * np.arange(ny))
        nodes = np.flatnonzero(np.ones((ny, nx), bool) if keep is None else keep)
        points = placement.to_rig(np.stack([gx.ravel()[nodes], gy.ravel()[nodes]], axis=1))
        b, g = rig.per_amp(points)
        b0, g0 = rig.offset(points)
        k = b.shape[-1]
        return cls(float(x0), float(y0), float(spacing_m), nx, ny, nodes,
                   np.ascontiguousarray(b.reshape(-1, k)), np.ascontiguousarray(g.reshape(-1, k)),
                   b0.reshape(-1), g0.reshape(-1))

    def realise(self, currents_A: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The field (m, 3) and gradient (m, 3, 3) at the kept nodes under the currents."""
        c = np.asarray(currents_A, dtype=np.float64)
        return (self.b @ c + self.b0).reshape(-1, 3), (self.g @ c + self.g0).reshape(-1, 3, 3)


def pull_of(field_T: np.ndarray, gradient_T_per_m: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """|B| (n,) and the pull ``(b . grad) B = G b`` (n, 3) in T/m, b the field's unit
    vector (zero where there is no field)."""
    size = np.sqrt((field_T * field_T).sum(axis=1))
    unit = np.divide(field_T, size[:, None], out=np.zeros_like(field_T),
                     where=size[:, None] > 0)
    return size, (gradient_T_per_m @ unit[:, :, None])[:, :, 0]


__all__ = ["Placement", "PlaneTables", "TABLE_SPACING_M", "first_order_lag", "pull_of",
           "request_for"]
