"""The Navier-Stokes solve's per-step matrices, assembled from arrays made once per mesh.

A Newton step needs the convection form linearised at the current velocity w (``fem._newton``):
K_ij = integral of ((w . grad) phi_j + (phi_j . grad) w) . phi_i over the domain, for the
P2 vector basis phi. scikit-fem's ``BilinearForm.assemble`` evaluates it by looping over the
144 pairs of an element's basis functions in Python and converting COO to CSR each time (about
0.25 s on the default tree5 mesh, three times per solve); the Jacobian is then stacked with
``bmat`` and condensed with ``skfem.condense`` (another 0.1 s). ``Convection`` keeps the CSR
pattern of the form with where each element entry goes in it, and reads the basis values,
gradients and quadrature weights from the basis, so an assembly is a few array products per
basis function, one batched product and one ``bincount``; ``CondensedJacobian`` maps the
blocks' entries straight to the condensed system's CSC arrays. Both give the same matrices as
the scikit-fem forms to rounding (the sums run in another order), which Newton's tolerance is
far above (tests/core/flow/test_fem.py compares them).
"""

from __future__ import annotations

from typing import Any

import numpy as np


class Convection:
    """The linearised convection form of a P2 vector basis (``basis_u``, scikit-fem's Basis)
    at any velocity: ``matrix(w)`` (CSR, n_u x n_u), w the velocity's dofs."""

    def __init__(self, basis_u: Any) -> None:
        self.basis = basis_u
        n = basis_u.N
        local = len(basis_u.basis)  # an element's basis functions (12: 6 nodes x 2 components)
        # the basis's own arrays (not copies): values (2, T, Q) and gradients (2, 2, T, Q)
        self.phi = [np.asarray(basis_u.basis[i][0]) for i in range(local)]
        self.dphi = [basis_u.basis[i][0].grad for i in range(local)]
        dofs = basis_u.element_dofs  # (L, T)
        rows = np.broadcast_to(dofs[:, None, :], (local, local, dofs.shape[1]))
        cols = np.broadcast_to(dofs[None, :, :], (local, local, dofs.shape[1]))
        # entry (i, j) of element t, in the order data() lays the element entries out (t, i, j)
        key = (rows.astype(np.int64) * n + cols).transpose(2, 0, 1).ravel()
        pattern, slot = np.unique(key, return_inverse=True)
        self.slot = slot.astype(np.int32 if len(pattern) < 2**31 else np.int64)
        self.indices = (pattern % n).astype(np.int32)
        self.indptr = np.searchsorted(pattern // n, np.arange(n + 1)).astype(np.int32)
        self.pattern = pattern  # row * n + column of each stored entry, sorted
        self.n = n

    def data(self, w: np.ndarray) -> np.ndarray:
        """The form's entries at velocity dofs w, in the pattern's order."""
        at = self.basis.interpolate(w)
        wv, wg = np.asarray(at), at.grad  # (2, T, Q), (2, 2, T, Q): wg[a, b] = d w_a / d x_b
        dx = self.basis.dx  # (T, Q): the quadrature weights
        local, (_, elements, points) = len(self.phi), wv.shape
        # per element: the test functions times the weights and, for each trial function
        # phi_j, (w . grad) phi_j + (phi_j . grad) w, each as (L, 2 Q): a batched product
        test = np.empty((elements, local, 2 * points))
        trial = np.empty((elements, local, 2 * points))
        for j, (phi, dphi) in enumerate(zip(self.phi, self.dphi, strict=True)):
            t = (dphi[:, 0] * wv[0] + dphi[:, 1] * wv[1]
                 + wg[:, 0] * phi[0] + wg[:, 1] * phi[1])  # (2, T, Q)
            trial[:, j] = t.transpose(1, 0, 2).reshape(elements, -1)
            test[:, j] = (phi * dx).transpose(1, 0, 2).reshape(elements, -1)
        entries = np.matmul(test, trial.transpose(0, 2, 1))  # (T, L_test, L_trial)
        return np.bincount(self.slot, weights=entries.ravel(), minlength=len(self.pattern))

    def matrix(self, w: np.ndarray):
        """The form at velocity dofs w (CSR)."""
        return self.matrix_of(self.data(w))

    def matrix_of(self, data: np.ndarray):
        """The form with the entries ``data`` (from ``data``), CSR."""
        from scipy.sparse import csr_matrix

        return csr_matrix((data, self.indices, self.indptr), shape=(self.n, self.n))

    def positions(self, A) -> np.ndarray:
        """Where each stored entry of a CSR matrix A (n x n, its pattern within the form's)
        sits in the form's data."""
        A = A.tocsr()
        rows = np.repeat(np.arange(A.shape[0], dtype=np.int64), np.diff(A.indptr))
        key = rows * self.n + A.indices
        at = np.searchsorted(self.pattern, key)
        if not (at < len(self.pattern)).all() or not (self.pattern[at] == key).all():
            raise ValueError("the matrix has entries outside the convection form's pattern")
        return at


class CondensedJacobian:
    """Newton's Jacobian [[a_uu + Re K, a_up], [a_pu, 0]] restricted to the free dofs
    (``inner``), as a CSC matrix, from K's data (``Convection.data``); the same matrix as
    ``skfem.condense(bmat(...), D=fixed)[0].tocsc()``, built by one gather."""

    def __init__(self, convection: Convection, stokes, n_u: int, fixed: np.ndarray) -> None:
        from scipy.sparse import bmat, csr_matrix

        stokes = stokes.tocsr()  # its slices are CSR too
        a_uu, a_up, a_pu = stokes[:n_u, :n_u], stokes[:n_u, n_u:], stokes[n_u:, :n_u]
        size = len(convection.pattern)
        self.a_uu = np.zeros(size)
        self.a_uu[convection.positions(a_uu)] = a_uu.data
        self.a_up, self.a_pu = a_up.data, a_pu.data
        # the same blocks holding 1 + the index of each entry in the values' vector
        # (a_uu + Re K, a_up, a_pu), condensed: each entry of the condensed matrix knows its source
        count = np.arange(1, size + len(self.a_up) + len(self.a_pu) + 1, dtype=np.float64)
        uu = csr_matrix((count[:size], convection.indices, convection.indptr),
                        shape=(n_u, n_u))
        up, pu = a_up.copy(), a_pu.copy()
        up.data = count[size:size + len(self.a_up)]
        pu.data = count[size + len(self.a_up):]
        whole = bmat([[uu, up], [pu, None]], "csr")
        self.inner = np.setdiff1d(np.arange(whole.shape[0]), fixed)
        cond = whole[self.inner][:, self.inner].tocsc()
        cond.sort_indices()
        self.source = cond.data.astype(np.int64) - 1
        self.indices, self.indptr, self.shape = cond.indices, cond.indptr, cond.shape

    def matrix(self, convection_data: np.ndarray, reynolds: float):
        """The condensed Jacobian at Reynolds number ``reynolds`` (CSC)."""
        from scipy.sparse import csc_matrix

        values = np.concatenate([self.a_uu + reynolds * convection_data, self.a_up, self.a_pu])
        return csc_matrix((values[self.source], self.indices, self.indptr), shape=self.shape)
