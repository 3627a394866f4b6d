"""Multipole electromagnet models (MPEM): each coil a set of point dipoles, in closed form.

A source at s with unit direction m and coefficient c gives, per ampere of its coil, at p
(r = p - s): ``B = c (3 r (r . m) / |r|^5 - m / |r|^3)`` and the gradient
``G_ij = c (3 (delta_ij (r . m) + r_i m_j + m_i r_j) / |r|^5 - 15 r_i r_j (r . m) / |r|^7)``
(symmetric and traceless, as a field in free space is). The form of the model is that of the
ETH Zurich Multi-Scale Robotics Lab's calibrations (Petruska, Edelmann, Nelson, "Model-based
calibration for magnetic manipulation", IEEE Trans. Magn. 2017); an ``Offset``, where a model
has one, is a field that does not depend on the currents.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from swarmcli.core.field.rig import CoilRig


@dataclass
class Sources:
    """Point dipoles: positions (m, 3) in m, unit directions (m, 3), coefficients (m,)."""

    positions: np.ndarray
    directions: np.ndarray
    coefficients: np.ndarray

    def field(self, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The field (n, 3) and gradient (n, 3, 3) of all the sources at points (n, 3)."""
        r = points[:, None, :] - self.positions[None, :, :]  # (n, m, 3)
        d2 = np.einsum("nmi,nmi->nm", r, r)
        if np.any(d2 == 0.0):
            raise ValueError("a point is at a source of the multipole model")
        inv = 1.0 / np.sqrt(d2)
        inv3, inv5 = inv ** 3, inv ** 5
        inv7 = inv5 * inv * inv
        m = self.directions[None, :, :]
        rm = np.einsum("nmi,nmi->nm", r, np.broadcast_to(m, r.shape))
        c = self.coefficients[None, :]
        b = c[..., None] * (3.0 * r * (rm * inv5)[..., None] - m * inv3[..., None])
        eye = np.eye(3)[None, None]
        g = c[..., None, None] * (
            3.0 * inv5[..., None, None] * (eye * rm[..., None, None]
                                           + r[..., :, None] * m[..., None, :]
                                           + m[..., :, None] * r[..., None, :])
            - 15.0 * (rm * inv7)[..., None, None] * r[..., :, None] * r[..., None, :])
        return b.sum(axis=1), g.sum(axis=1)


@dataclass
class Multipole(CoilRig):
    """A multipole model: ``coil_sources`` the dipoles of each coil (field per ampere),
    ``offset_sources`` those of a field independent of the currents (or None)."""

    coil_sources: list[Sources] = field(default_factory=list)
    offset_sources: Sources | None = None
    extrapolates: bool = True

    def per_amp(self, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        p = np.atleast_2d(np.asarray(points, dtype=np.float64))
        parts = [s.field(p) for s in self.coil_sources]
        return (np.stack([b for b, _ in parts], axis=-1),
                np.stack([g for _, g in parts], axis=-1))

    def offset(self, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        if self.offset_sources is None:
            return super().offset(points)
        return self.offset_sources.field(np.atleast_2d(np.asarray(points, dtype=np.float64)))
