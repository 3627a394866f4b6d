"""Linear interpolation of scattered CFD points, with the BLAS on one thread.

scipy's ``LinearNDInterpolator`` computes a barycentric transform per simplex of its Delaunay
triangulation through one tiny LAPACK call each. OpenBLAS runs each such call on its thread
pool, and on a machine whose cores are busy (a sweep's workers, a test run on every core)
its threads wait for each other: on the 2-core machine with both cores taken, the 133,000
tetrahedra of a 20,000-point table took 22 s instead of 0.8 s on one thread. The calls are
too small to gain anything from threads, so ``linear_at`` runs them on one
(``threadpoolctl``) whatever the machine's load.
"""

from __future__ import annotations

import numpy as np


def linear_at(points: np.ndarray, values: np.ndarray, queries: np.ndarray) -> np.ndarray:
    """``LinearNDInterpolator(points, values)(queries)``: NaN outside the points' hull."""
    from scipy.interpolate import LinearNDInterpolator
    from threadpoolctl import threadpool_limits

    with threadpool_limits(limits=1, user_api="blas"):
        return LinearNDInterpolator(points, values)(queries)
