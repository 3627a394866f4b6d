"""The 3-D minor loop's faster helpers (issue 33's speed goal) against the geometry they
replace: the one-pass end test and wall choice, the reflection's friction without a
square root, and the finer cells where the grid allows them."""

from __future__ import annotations

import math
from types import FunctionType
from typing import Any

import numpy as np

from swarmcli.core.grid.tubes import FINE_CELLS_PER_RADIUS, distances, tube_tables
from swarmcli.core.kernels import tube_walls
from swarmcli.core.kernels.tube_tables import SEG_INV_R2, SEG_RADIUS
from swarmcli.core.network.tubes import TubeNetwork, load_any


def _tree() -> TubeNetwork:
    net = load_any("tree5-3d")
    assert isinstance(net, TubeNetwork)
    return net


NET = _tree()
TABLES = tube_tables(NET, 2.5e-5)
ROWS = TABLES.capsules.rows


def _plain() -> dict[str, Any]:
    """The helpers as plain Python calling one another (a compiled helper has no CPython
    wrapper: region.HELPER), as kernels.tube_cuda rebinds them for its device copies."""
    ns = dict(vars(tube_walls))
    for name in ("capsule_d2", "candidate", "inside_or_nearest", "reflect_off"):
        ns[name] = FunctionType(getattr(tube_walls, name).py_func.__code__, ns)
    return ns


PLAIN = _plain()
capsule_d2 = PLAIN["capsule_d2"]
inside_or_nearest = PLAIN["inside_or_nearest"]
reflect_off = PLAIN["reflect_off"]


def test_the_one_pass_end_test_is_the_inside_test_and_the_nearest_wall_whatever_the_hint():
    lo, hi = NET.bounds_m()[:, 0], NET.bounds_m()[:, 1]
    pts = np.random.default_rng(3).uniform(lo, hi, (400, 3))
    d, _ = distances(pts, TABLES.capsules)
    gap = d - ROWS[:, SEG_RADIUS]
    every = np.zeros(0, np.int32)
    for p, g in zip(pts, gap, strict=True):
        for hint in (-1, int(np.argmin(g)), int(np.argmax(g))):
            s, q2, tq = inside_or_nearest(*p, 0, len(ROWS), every, True, ROWS, hint)
            if (g <= 0).any():
                assert s == -2
            else:
                assert s == int(np.argmin(g))
                assert (q2, tq) == capsule_d2(ROWS, s, *p)


def test_a_step_straight_into_the_wall_is_mirrored_and_friction_stops_a_slide_it_outweighs():
    s = int(np.argmax(ROWS[:, 6]))  # the longest capsule: a point mid-way, off its axis
    a, u, r = ROWS[s, 0:3], ROWS[s, 3:6], ROWS[s, SEG_RADIUS]
    n = np.cross(u, [0.0, 0.0, 1.0])
    n /= np.linalg.norm(n)
    x = a + 0.5 * ROWS[s, 6] * u + 0.99 * r * n
    for friction, along, want_along in ((0.3, 0.0, 0.0), (1.0, 0.2, 0.0), (0.1, 0.2, 0.1)):
        d = 0.02 * r * n + along * 0.02 * r * u  # 0.01 r out through the wall
        q2, tq = capsule_d2(ROWS, s, *(x + d))
        end = np.array(reflect_off(*x, *d, friction, s, ROWS, q2, tq))
        rel = end - x
        assert math.isclose(rel @ n, 0.0, abs_tol=1e-12 * r)  # 0.99 r + 0.02 r mirrored at r
        assert math.isclose(rel @ u, want_along * 0.02 * r, rel_tol=1e-9, abs_tol=1e-15)


def test_capsules_carry_one_over_the_radius_squared():
    np.testing.assert_allclose(ROWS[:, SEG_INV_R2] * ROWS[:, SEG_RADIUS] ** 2, 1.0, rtol=1e-15)


def test_cells_are_a_quarter_of_the_narrowest_radius_where_the_grid_allows():
    h = 1.0 / TABLES.cells.inv_h
    assert math.isclose(h, ROWS[:, SEG_RADIUS].min() / FINE_CELLS_PER_RADIUS, rel_tol=1e-12)
    coarse = tube_tables(NET, 2.5e-5, cell_m=2 * h)  # the lists stay right at either size
    assert math.isclose(1.0 / coarse.cells.inv_h, 2 * h, rel_tol=1e-12)
