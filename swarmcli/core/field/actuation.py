"""From a request (a field and a gradient at a point) to coil currents, and back.

The actuation matrix at a point stacks, per coil, its field per ampere (3 rows) and the five
independent components of the symmetric part of its gradient per ampere (``rig.GRADIENT_ROWS``):
8 rows, one column per coil. A request's field and five gradient components (a symmetric,
traceless gradient) are realised by bounded least squares (scipy's ``lsq_linear``, each current
within +-I_max), the field rows weighed by 1 / |B| and the gradient rows by 1 / |G| of the
request, so that each part counts by its relative error. Where the bounds leave the request
within reach, the residual is nil and the request is met exactly (``feasible``); where they
bind, what the currents realise falls short, and ``shortfall`` says by how much.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.optimize import linprog, lsq_linear

from swarmcli.core.field.rig import CoilRig, five_of, full_gradient

FEASIBLE_TOLERANCE = 1e-3  # a request met to 0.1 % of its field and of its gradient
FIELD_FLOOR_T = 1e-4  # the scales of a request that asks (almost) nothing of a part
GRADIENT_FLOOR_T_PER_M = 1e-2


def actuation_matrix(rig: CoilRig, point: np.ndarray) -> np.ndarray:
    """(8, k): the field per ampere (rows Bx, By, Bz) and the five gradient components per
    ampere (Gxx, Gxy, Gxz, Gyy, Gyz) of each coil at ``point`` (3,) in m."""
    return Allocator(rig, point).matrix


@dataclass
class Allocation:
    """Currents for a request and what they realise at the point."""

    point_m: np.ndarray
    requested_field_T: np.ndarray
    requested_gradient_T_per_m: np.ndarray  # (3, 3), symmetric and traceless
    currents_A: np.ndarray
    field_T: np.ndarray  # realised
    gradient_T_per_m: np.ndarray  # realised, as measured (3, 3)
    max_current_A: float
    field_error: float  # |realised - requested| / |requested| (floored scales)
    gradient_error: float
    matrix: np.ndarray  # (8, k): the actuation matrix at the point
    weights: np.ndarray  # (8,): its rows' weights in the solve (1/|B|, 1/|G| of the request)

    @property
    def condition_number(self) -> float:
        """Of the weighted actuation matrix (computed when asked: a steered trial solves
        every major step and never asks)."""
        return float(np.linalg.cond(self.weights[:, None] * self.matrix))

    @property
    def feasible(self) -> bool:
        return max(self.field_error, self.gradient_error) <= FEASIBLE_TOLERANCE

    @property
    def saturated(self) -> list[int]:
        """The coils whose current is at the limit."""
        limit = self.max_current_A * (1 - 1e-6)
        return [i for i, c in enumerate(self.currents_A) if abs(c) >= limit]


def _scales(field_T: np.ndarray, five: np.ndarray) -> tuple[float, float]:
    """The request's scales: |B| and the norm of its five gradient components, floored."""
    return (max(math.sqrt(field_T @ field_T), FIELD_FLOOR_T),
            max(math.sqrt(five @ five), GRADIENT_FLOOR_T_PER_M))


def _length(v: np.ndarray) -> float:
    return math.sqrt(v @ v)


def currents_for(rig: CoilRig, point: np.ndarray, field_T: np.ndarray,
                 gradient_five_T_per_m: np.ndarray, max_current_A: float) -> Allocation:
    """The currents, each within +-``max_current_A``, that realise the field (3,) in T and the
    gradient given by its five components (Gxx, Gxy, Gxz, Gyy, Gyz) in T/m at ``point`` (m),
    by weighted bounded least squares; and what they realise."""
    return Allocator(rig, point).solve(field_T, gradient_five_T_per_m, max_current_A)


class Allocator:
    """``currents_for`` at one point, its rig's field there evaluated once: a trial steered
    through the coils asks for new currents at the same point every major step."""

    def __init__(self, rig: CoilRig, point: np.ndarray):
        self.point = np.asarray(point, dtype=np.float64)
        b, g = rig.per_amp(self.point[None, :])
        b0, g0 = rig.offset(self.point[None, :])
        self._b, self._g, self._b0, self._g0 = b[0], g[0], b0[0], g0[0]
        self.matrix = np.vstack([self._b, five_of(np.moveaxis(self._g, -1, 0)).T])  # (8, k)
        self._offset = np.concatenate([self._b0, five_of(self._g0)])
        # as many coils as rows, well conditioned: the exact solution, whatever the weights
        square = self.matrix.shape[0] == self.matrix.shape[1]
        self._inverse = (np.linalg.inv(self.matrix)
                         if square and np.linalg.cond(self.matrix) < 1e10 else None)

    def solve(self, field_T: np.ndarray, gradient_five_T_per_m: np.ndarray,
              max_current_A: float) -> Allocation:
        """As ``currents_for`` at this point."""
        field_T = np.asarray(field_T, dtype=np.float64)
        five = np.asarray(gradient_five_T_per_m, dtype=np.float64)
        want_g = full_gradient(five)
        wanted = np.concatenate([field_T, five]) - self._offset
        sb, sg = _scales(field_T, five)
        w = np.array([1 / sb] * 3 + [1 / sg] * 5)
        # the least-squares currents without bounds; where they keep within them they are the
        # bounded problem's solution too (a convex problem), else the bounds bind: BVLS
        if self._inverse is not None:
            currents = self._inverse @ wanted
        else:
            currents = np.linalg.lstsq(w[:, None] * self.matrix, w * wanted, rcond=None)[0]
        if np.abs(currents).max() > max_current_A:
            solved = lsq_linear(w[:, None] * self.matrix, w * wanted,
                                bounds=(-max_current_A, max_current_A), method="bvls",
                                tol=1e-12)
            currents = np.clip(solved.x, -max_current_A, max_current_A)
        b, g = self._b @ currents + self._b0, self._g @ currents + self._g0
        return Allocation(
            point_m=self.point, requested_field_T=field_T, requested_gradient_T_per_m=want_g,
            currents_A=currents, field_T=b, gradient_T_per_m=g, max_current_A=max_current_A,
            field_error=_length(b - field_T) / sb,
            gradient_error=_length(five_of(g) - five) / sg,
            matrix=self.matrix, weights=w,
        )


def largest_gradient(rig: CoilRig, point: np.ndarray, direction: np.ndarray, field_T: float,
                     max_current_A: float) -> float | None:
    """The largest pulling gradient (b . grad) B along ``direction`` (a unit vector) that the
    coils reach at ``point`` with the field ``field_T`` along the same direction and each
    current within +-``max_current_A`` (a linear programme: the field exact, the force along
    the direction, the other gradient components free); None where that field is out of
    reach."""
    point = np.asarray(point, dtype=np.float64)
    d = np.asarray(direction, dtype=np.float64)
    d = d / np.linalg.norm(d)
    b, g = rig.per_amp(point[None, :])
    b0, g0 = rig.offset(point[None, :])
    k = b.shape[-1]
    pull = np.einsum("ijk,j->ik", g[0], d)  # (3, k): G d per ampere of each coil
    # unknowns: the k currents, then s; rows: B I = field d - b0;  G I d - s d = -G0 d
    a_eq = np.block([[b[0], np.zeros((3, 1))], [pull, -d[:, None]]])
    b_eq = np.concatenate([field_T * d - b0[0], -(g0[0] @ d)])
    cost = np.zeros(k + 1)
    cost[-1] = -1.0
    bounds = [(-max_current_A, max_current_A)] * k + [(0.0, None)]
    done = linprog(cost, A_eq=a_eq, b_eq=b_eq, bounds=bounds, method="highs")
    return float(done.x[-1]) if done.status == 0 else None
