"""core.flow.interp.linear_at: scipy's linear interpolation of scattered points, exactly, with
the BLAS on one thread while it runs (its per-simplex LAPACK calls stall on a busy machine's
thread pool) and as many as before afterwards."""

from __future__ import annotations

import numpy as np
import scipy.interpolate
from threadpoolctl import threadpool_info

from swarmcli.core.flow import interp


def _blas_threads() -> list[int]:
    return [i["num_threads"] for i in threadpool_info() if i["user_api"] == "blas"]


def test_linear_at_is_scipys_interpolation_on_one_blas_thread(monkeypatch):
    rng = np.random.default_rng(3)
    pts = rng.uniform(size=(400, 3))
    vals = np.column_stack([pts @ [1.0, 2.0, -1.0], pts[:, 0] ** 2])
    queries = rng.uniform(0.2, 0.8, size=(50, 3))
    want = scipy.interpolate.LinearNDInterpolator(pts, vals)(queries)
    before = _blas_threads()
    seen: list[list[int]] = []
    original = scipy.interpolate.LinearNDInterpolator

    class Watched(original):
        def __call__(self, x):
            seen.append(_blas_threads())
            return super().__call__(x)

    monkeypatch.setattr(scipy.interpolate, "LinearNDInterpolator", Watched)
    got = interp.linear_at(pts, vals, queries)
    np.testing.assert_array_equal(got, want)
    np.testing.assert_allclose(got[:, 0], queries @ [1.0, 2.0, -1.0], atol=1e-12)
    assert seen and seen[0] and set(seen[0]) == {1}
    assert _blas_threads() == before
    assert np.isnan(interp.linear_at(pts, vals, np.array([[5.0, 5.0, 5.0]]))).all()
