"""Rigs: a field linear in the coil currents, ``B(x) = sum_k I_k b_k(x) + b_0(x)``.

A ``CoilRig`` gives, at any points of its workspace, each coil's field per ampere and its
gradient per ampere (``per_amp``), and the field that does not depend on the currents
(``offset``: zero for most rigs). The ``IdealRig`` is the paper's assumption: one field and one
gradient everywhere, whatever the currents; it has no coils.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

# the order of a request's and of the actuation matrix's rows: the field, then the five
# independent components of a symmetric, traceless gradient
FIELD_ROWS = ("Bx", "By", "Bz")
GRADIENT_ROWS = ("Gxx", "Gxy", "Gxz", "Gyy", "Gyz")


def full_gradient(five: np.ndarray) -> np.ndarray:
    """The 3x3 gradient of its five independent components (Gxx, Gxy, Gxz, Gyy, Gyz) for a
    field free of curl (symmetric) and of divergence (traceless): Gzz = -(Gxx + Gyy)."""
    gxx, gxy, gxz, gyy, gyz = (float(v) for v in five)
    return np.array([[gxx, gxy, gxz], [gxy, gyy, gyz], [gxz, gyz, -(gxx + gyy)]])


def five_of(g: np.ndarray) -> np.ndarray:
    """The five components of a 3x3 gradient, its symmetric part's (Gxx, Gxy, Gxz, Gyy, Gyz):
    a measured gradient is symmetric and traceless only nearly."""
    s = 0.5 * (g + np.swapaxes(g, -1, -2))
    return s.reshape(*s.shape[:-2], 9)[..., _FIVE]


_FIVE = [0, 1, 2, 4, 5]  # (0, 0), (0, 1), (0, 2), (1, 1), (1, 2) of a 3x3, flattened


@dataclass
class CoilRig:
    """A rig of coils; subclasses give ``per_amp``. ``workspace``: the calibrated box, (3, 2)
    of (min, max) in m per axis; ``extrapolates``: whether the model holds outside it (a
    multipole model does, as far as its physics goes; an interpolated map does not)."""

    name: str
    coils: list[str]
    workspace: np.ndarray
    kind: str = ""
    extrapolates: bool = False

    def per_amp(self, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """At points (n, 3) in m: each coil's field per ampere (n, 3, k) in T/A and its
        gradient per ampere (n, 3, 3, k) in T/(A m)."""
        raise NotImplementedError

    def offset(self, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The field (n, 3) and gradient (n, 3, 3) that do not depend on the currents."""
        n = len(points)
        return np.zeros((n, 3)), np.zeros((n, 3, 3))

    @property
    def centre(self) -> np.ndarray:
        return self.workspace.mean(axis=1)

    def inside(self, points: np.ndarray, tolerance: float = 1e-9) -> np.ndarray:
        """Which points (n, 3) lie in the calibrated box."""
        p = np.atleast_2d(points)
        lo, hi = self.workspace[:, 0] - tolerance, self.workspace[:, 1] + tolerance
        return np.all((p >= lo) & (p <= hi), axis=1)

    def field(self, points: np.ndarray, currents: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The field (n, 3) in T and its gradient (n, 3, 3) in T/m at points under currents."""
        currents = np.asarray(currents, dtype=np.float64)
        if currents.shape != (len(self.coils),):
            raise ValueError(f"{len(currents)} currents for a rig of {len(self.coils)} coils")
        b, g = self.per_amp(np.atleast_2d(np.asarray(points, dtype=np.float64)))
        b0, g0 = self.offset(np.atleast_2d(points))
        return b @ currents + b0, g @ currents + g0


@dataclass
class IdealRig:
    """The paper's rig: the field ``field_T`` (3,) and the gradient ``gradient_T_per_m``
    (3, 3) the same everywhere; what a trial asks is what it gets."""

    name: str = "ideal"
    field_T: np.ndarray = field(default_factory=lambda: np.array([3e-3, 0.0, 0.0]))
    gradient_T_per_m: np.ndarray = field(default_factory=lambda: np.zeros((3, 3)))
    kind: str = "ideal"
    coils: list[str] = field(default_factory=list)
