"""Kinematics of the Novint Falcon (a delta arm): inverse, forward, Jacobian.

The model is the one libnifalcon uses (after R.E. Stamper's thesis), restated from the fact sheet
(`falcon-protocol.md` section 6). Frame: metres, x right, y up, z towards the user; arm 1 on top,
then clockwise. Each arm's motor angle theta1 follows from the grip position in closed form; the
encoder count is N = (theta1 [deg] - 35) / 0.0364347 after homing.

Jacobian: libnifalcon's z column uses sin(theta2)^2 where the derivative of its own inverse
kinematics gives sin(theta2) * sin(theta3); swarm uses the corrected term, and its motor commands
(``motors.py``) are the correct tau = J^T F. ``lnf=True`` gives libnifalcon's z column instead.

Forward kinematics (``forward``): with the three theta1 known, each arm's knee is fixed and the
grip lies on a torus around it. These closure equations (the inverse kinematics restated) are
smooth up to and past the edge of the reach, where theta1(p) has a square-root edge (an arm
stretched) on which Newton's method on the angles stalls. Newton's method solves them, damped:
a step is at most ``MAX_STEP_M`` long and a backtracking (Armijo) line search halves it until
it lowers the sum of the squared closure errors enough. It starts from ``guess`` (the last good
position: the common case, two or three steps), then from the seeds of a 2 cm table over the
workspace nearest to the encoders in angle space. A solution counts when the inverse kinematics
there give the encoders' angles (to 1e-7 rad; this rules out the other elbow branch) in the
working mode (det dtheta/dp < 0, as everywhere in the workspace). The encoders are quantised:
near the edge of the reach, rounded angles can lie just past it; a pose whose angles are within
half a count of them produces them too, and it is searched for at the corners, then the middles
of the edges and faces, of that half-count cube. Any other encoders are ones no pose produces:
KinematicsError (the failure costs well under 2 ms). One gap is known: within about 1e-9 m of
the edge, where the reach is thinner than a count (the workspace's upper corners, where a
stretched arm meets a parallel singularity), that search can miss without a guess.
"""

from __future__ import annotations

import functools
import math
from typing import cast

import numpy as np

WORKSPACE_CENTRE_M = (0.0, 0.0, 0.125)
WORKSPACE_HALF_M = 0.05

# Geometry (m), libnifalcon's FalconGeometry values.
A = 0.060  # leg base -> knee
B = 0.1025  # shin parallelogram length
C = 0.01443  # u-offset shin joint -> effector centre
D = 0.01125  # shin -> effector joint
E = D  # knee -> shin joint
F = -0.025  # v-offset shin joint -> effector centre
R = 0.0400  # u of the leg base from the origin
S = -0.02309  # v of the leg base from the origin
PHI = np.radians([105.0, -15.0, -135.0])  # arm directions (90, -30, -150 deg plus the 15 deg tilt)
_COS_PHI, _SIN_PHI = np.cos(PHI), np.sin(PHI)

THETA0_DEG = 35.0  # arm angle at encoder 0 after homing
DEG_PER_COUNT = 0.0364347  # 1280 counts per motor turn, capstan ratio 7.7193
HALF_COUNT_RAD = math.radians(DEG_PER_COUNT) / 2  # the encoders' quantisation, +- half a count

# A solution of the closure equations is the pose when the inverse kinematics there give the
# encoders' angles to this (far below the quantisation; not tighter, because next to a
# stretched arm theta1(p) has a square-root edge and loses half its digits).
_MATCH_RAD = 1e-7
_NEWTON_MAX_ITER = 12  # from a seed it takes at most 6 over the reach
MAX_STEP_M = 0.02  # the longest Newton step per axis (a far guess cannot jump far)
_ARMIJO = 1e-4  # sufficient decrease of the squared error: by 2 * _ARMIJO * gain of it at least
_MIN_GAIN = 1.0 / 1024
_CLOSURE_TOL_M = 1e-9  # Newton on the closure equations stops after a step this small (m)
_N_SEEDS = 4  # seeds tried, nearest first, when the guess does not converge
_N_EDGE_SEEDS = 1  # of those, tried (without a guess) for points near the edge
_EDGE_GATE_RAD = 8 * math.radians(DEG_PER_COUNT)  # how near the edge that search is worth it
# The seed table: a 2 cm grid over the workspace and 3 cm around it (414 poses), kept where the
# inverse kinematics are valid and in the working mode.
_SEED_BOX_M = ((-0.08, 0.08), (-0.08, 0.08), (0.03, 0.22))
_SEED_STEP_M = 0.02


class KinematicsError(ValueError):
    """A position outside the Falcon's reach, or encoders that no pose of the Falcon produces."""


def _as_point(p) -> tuple[float, float, float]:
    try:
        x, y, z = (float(v) for v in p)
    except (TypeError, ValueError):
        raise KinematicsError(f"a position is 3 finite numbers in metres, got {p!r}") from None
    if not (math.isfinite(x) and math.isfinite(y) and math.isfinite(z)):
        raise KinematicsError(f"a position is 3 finite numbers in metres, got {p!r}")
    return x, y, z


_ARMS = tuple(zip(_COS_PHI.tolist(), _SIN_PHI.tolist(), strict=True))
_K0 = A * A + C * C - D * D - E * E - 2 * D * E
_DE = D + E

# One arm's state: theta1 (rad), cos/sin theta2, cos/sin theta3, sin(theta1 - theta2).
_Arm = tuple[float, float, float, float, float, float]


def _arm(cphi: float, sphi: float, x: float, y: float, z: float) -> _Arm | None:
    """The state of the arm at angle phi with the grip at (x, y, z); None out of its reach."""
    px = cphi * x + sphi * y - R
    py = -sphi * x + cphi * y - S
    c3 = (py + F) / B
    if not -1.0 <= c3 <= 1.0:
        return None
    s3 = math.sqrt(1.0 - c3 * c3)
    k = z * z + px * px + 2 * C * px + _K0 - B * B * s3 * s3 - 2 * B * _DE * s3
    l0 = k - 2 * A * px - 2 * A * C
    l1 = -4 * A * z
    l2 = k + 2 * A * px + 2 * A * C
    disc = l1 * l1 - 4 * l0 * l2
    if disc < 0 or l2 == 0:
        return None
    t = (-l1 - math.sqrt(disc)) / (2 * l2)  # tan(theta1 / 2), the physical root
    tt = 1.0 + t * t
    c1, s1 = (1.0 - t * t) / tt, 2.0 * t / tt
    c2 = (-px + A * c1 - C) / (-_DE - B * s3)
    if not -1.0 <= c2 <= 1.0:
        return None
    s2 = math.sqrt(1.0 - c2 * c2)  # theta2 = acos(c2) lies in [0, pi]
    return 2.0 * math.atan(t), c2, s2, c3, s3, s1 * c2 - c1 * s2


def _state(x: float, y: float, z: float) -> tuple[_Arm, _Arm, _Arm] | None:
    (ca, sa), (cb, sb), (cc, sc) = _ARMS
    a1 = _arm(ca, sa, x, y, z)
    if a1 is None:
        return None
    a2 = _arm(cb, sb, x, y, z)
    if a2 is None:
        return None
    a3 = _arm(cc, sc, x, y, z)
    if a3 is None:
        return None
    return a1, a2, a3


def _m_rows(arms, lnf: bool = False) -> tuple[float, ...] | None:
    """dtheta1/dp (rad/m) as 9 numbers, row by row (rows = arms); None where singular."""
    out: list[float] = []
    for (cphi, sphi), (_, c2, s2, c3, s3, s12) in zip(_ARMS, arms, strict=True):
        den = -A * s3 * s12
        if den == 0.0:
            return None
        out += ((cphi * c2 * s3 - sphi * c3) / den, (sphi * c2 * s3 + cphi * c3) / den,
                (s2 * s2 if lnf else s2 * s3) / den)
    return tuple(out)


def _det3(m) -> float:
    a, b, c, d, e, f, g, h, i = m
    return a * (e * i - f * h) - b * (d * i - f * g) + c * (d * h - e * g)


def _solve3(m, r0: float, r1: float, r2: float) -> tuple[float, float, float] | None:
    """x with m x = r (Cramer's rule: no numpy call in the 1 kHz loop); None if singular."""
    a, b, c, d, e, f, g, h, i = m
    co0, co1, co2 = e * i - f * h, f * g - d * i, d * h - e * g
    det = a * co0 + b * co1 + c * co2
    if det == 0.0 or not math.isfinite(det):
        return None
    return ((co0 * r0 + (c * h - b * i) * r1 + (b * f - c * e) * r2) / det,
            (co1 * r0 + (a * i - c * g) * r1 + (c * d - a * f) * r2) / det,
            (co2 * r0 + (b * g - a * h) * r1 + (a * e - b * d) * r2) / det)


def _arm_angles(p) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """theta1, theta2, theta3 (rad) of the three arms at position p."""
    x, y, z = _as_point(p)
    arms = _state(x, y, z)
    if arms is None:
        raise _out_of_reach(x, y, z)
    return (np.array([a[0] for a in arms]), np.array([math.acos(a[1]) for a in arms]),
            np.array([math.acos(a[3]) for a in arms]))


def _out_of_reach(x: float, y: float, z: float) -> KinematicsError:
    return KinematicsError(f"position ({x:.4g}, {y:.4g}, {z:.4g}) m is outside the Falcon's reach")


def inverse(p) -> np.ndarray:
    """theta1 (rad) of each arm at grip position p (m); KinematicsError outside the reach."""
    return _arm_angles(p)[0]


def reachable(p) -> bool:
    """Whether the grip can be at p (m): valid inverse kinematics, in the working mode."""
    try:
        x, y, z = _as_point(p)
    except KinematicsError:
        return False
    arms = _state(x, y, z)
    m = None if arms is None else _m_rows(arms)
    return m is not None and _det3(m) < 0


def angles_of(encoders) -> np.ndarray:
    """Arm angles theta1 (rad) from the three encoder counts (valid after homing)."""
    n = np.asarray(encoders, dtype=float).reshape(3)
    return np.radians(THETA0_DEG + n * DEG_PER_COUNT)


def encoders_of(p) -> tuple[int, int, int]:
    """The encoder counts the Falcon reports with the grip at p (m), rounded to integers."""
    counts = (np.degrees(inverse(p)) - THETA0_DEG) / DEG_PER_COUNT
    return cast("tuple[int, int, int]", tuple(int(round(float(c))) for c in counts))


def jacobian(p, lnf: bool = False) -> np.ndarray:
    """dp/dtheta1 (m/rad), 3x3, at p; ``lnf=True`` uses libnifalcon's (inexact) z column."""
    x, y, z = _as_point(p)
    arms = _state(x, y, z)
    if arms is None:
        raise _out_of_reach(x, y, z)
    m = _m_rows(arms, lnf)
    j = None
    if m is not None:
        try:
            j = np.linalg.inv(np.array(m).reshape(3, 3))
        except np.linalg.LinAlgError:
            j = None
    if j is None or not np.all(np.isfinite(j)):
        raise KinematicsError(f"position {(x, y, z)} m is singular")
    return j


# -- forward kinematics ---------------------------------------------------------------------


def _targets(encoders) -> tuple[float, float, float]:
    try:
        n = [float(v) for v in encoders]
    except (TypeError, ValueError):
        n = []
    if len(n) != 3 or not all(math.isfinite(v) for v in n):
        raise KinematicsError(f"encoder counts are 3 finite numbers, got {encoders!r}")
    t0, t1, t2 = (math.radians(THETA0_DEG + v * DEG_PER_COUNT) for v in n)
    return t0, t1, t2


_Rows = tuple[tuple[float, float, float, float], ...]


def _knees(t0: float, t1: float, t2: float) -> _Rows:
    """Per arm: cos phi, sin phi, and the knee's u and w (a cos theta1, a sin theta1)."""
    return tuple((cphi, sphi, A * math.cos(t), A * math.sin(t))
                 for (cphi, sphi), t in zip(_ARMS, (t0, t1, t2), strict=True))


def _closure(rows: _Rows, x: float, y: float, z: float,
             jac: list[float] | None) -> tuple[float, float, float] | None:
    """The arms' closure h_i (m^2) at (x, y, z), and their gradients into ``jac``; None where
    a shin cannot reach (|py + f| >= b)."""
    h: list[float] = []
    for cphi, sphi, ku, kw in rows:
        v = -sphi * x + cphi * y - S + F
        q2 = B * B - v * v
        if q2 <= 0.0:
            return None
        q = math.sqrt(q2)
        big = _DE + q
        u = cphi * x + sphi * y - R + C - ku
        w = z - kw
        h.append(0.5 * (u * u + w * w - big * big))
        if jac is not None:
            g = big * v / q
            jac += (u * cphi - g * sphi, u * sphi + g * cphi, w)
    return h[0], h[1], h[2]


def _solve_closure(rows: _Rows, x: float, y: float,
                   z: float) -> tuple[bool, float, float, float]:
    """Newton's method with a line search on the closure equations from (x, y, z).

    With theta1 known, arm i's knee is fixed and the grip must lie on a torus around it:
    h_i(p) = (u^2 + w^2 - L^2) / 2 = 0 with u = px + c - a cos theta1, w = pz - a sin theta1,
    L = d + e + sqrt(b^2 - (py + f)^2) (the inverse kinematics, restated). These are smooth
    up to and past the edge of the reach, where theta1(p) has a square-root edge (the arm
    stretched) and a Newton iteration on the angles stalls.
    Returns (converged, x, y, z): the solution, or the last point.
    """
    jac: list[float] = []
    h = _closure(rows, x, y, z, jac)
    if h is None:
        return False, x, y, z
    r2 = h[0] * h[0] + h[1] * h[1] + h[2] * h[2]
    for _ in range(_NEWTON_MAX_ITER):
        step = _solve3(jac, -h[0], -h[1], -h[2])
        if step is None:
            break
        dx, dy, dz = step
        size = max(abs(dx), abs(dy), abs(dz))
        if size < _CLOSURE_TOL_M:  # converging quadratically: this step leaves ~1e-17 m
            return True, x + dx, y + dy, z + dz
        if size > MAX_STEP_M:
            dx, dy, dz = dx * MAX_STEP_M / size, dy * MAX_STEP_M / size, dz * MAX_STEP_M / size
        gain = 1.0
        while True:  # backtracking: halve the step until it lowers sum h^2 enough
            xt, yt, zt = x + gain * dx, y + gain * dy, z + gain * dz
            jac = []
            ht = _closure(rows, xt, yt, zt, jac)
            if ht is not None:
                r2t = ht[0] * ht[0] + ht[1] * ht[1] + ht[2] * ht[2]
                if r2t <= r2 * (1.0 - 2.0 * _ARMIJO * gain):
                    break
            gain *= 0.5
            if gain < _MIN_GAIN:  # no descent: the tori do not meet near here
                return False, x, y, z
        x, y, z, h, r2 = xt, yt, zt, ht, r2t
    return False, x, y, z


def _error(t0: float, t1: float, t2: float, x: float, y: float, z: float) -> float:
    """The largest error (rad) of the arm angles at (x, y, z) against t; infinite if the
    pose is out of reach or outside the working mode (det dtheta/dp >= 0)."""
    arms = _state(x, y, z)
    if arms is None:
        return math.inf
    m = _m_rows(arms)
    if m is None or _det3(m) >= 0:
        return math.inf
    return max(abs(t0 - arms[0][0]), abs(t1 - arms[1][0]), abs(t2 - arms[2][0]))


@functools.cache
def _seed_table() -> tuple[np.ndarray, np.ndarray]:
    """(positions, theta1) of the seeds: a grid over the reach, in the working mode only."""
    axes = [np.arange(lo, hi + _SEED_STEP_M / 2, _SEED_STEP_M) for lo, hi in _SEED_BOX_M]
    pos, ang = [], []
    for x in axes[0].tolist():
        for y in axes[1].tolist():
            for z in axes[2].tolist():
                arms = _state(x, y, z)
                if arms is None:
                    continue
                m = _m_rows(arms)
                if m is not None and _det3(m) < 0:
                    pos.append((x, y, z))
                    ang.append([a[0] for a in arms])
    return np.array(pos), np.array(ang)


def _seeds_near(t0: float, t1: float, t2: float, n: int) -> list[tuple[float, float, float]]:
    """The n seeds whose arm angles are nearest to t, nearest first."""
    pos, ang = _seed_table()
    d = ((ang - np.array([t0, t1, t2])) ** 2).sum(axis=1)
    near = np.argpartition(d, n)[:n] if len(d) > n else np.arange(len(d))
    near = near[np.argsort(d[near])]
    return [cast("tuple[float, float, float]", tuple(pos[i].tolist())) for i in near]


def _search(t0: float, t1: float, t2: float,
            starts) -> tuple[tuple[float, float, float] | None, float]:
    """The pose with angles t from the first start that gives it; else None and the smallest
    angle error of the closure's solutions that are not it (rad; infinite if none): a
    solution with the elbow of an arm flipped, a little past the edge of the reach."""
    rows = _knees(t0, t1, t2)
    nearest = math.inf
    for x0, y0, z0 in starts:
        ok, x, y, z = _solve_closure(rows, x0, y0, z0)
        if ok:
            err = _error(t0, t1, t2, x, y, z)
            if err < _MATCH_RAD:
                return (x, y, z), err
            nearest = min(nearest, err)
    return None, nearest


def forward(encoders, guess=None) -> np.ndarray:
    """Grip position (m) from encoder counts; KinematicsError for encoders no pose produces.

    From ``guess`` (the last good position: the common case), then from the seeds nearest to
    the encoders; at the edge of the reach, a pose within half a count (module docstring).
    """
    return np.array(forward_xyz(encoders, guess))


def forward_xyz(encoders, guess=None) -> tuple[float, float, float]:
    """``forward`` as plain floats (x, y, z) in m: the haptic loop's call every packet, where
    a converging guess touches no numpy (only the seed search does, when the guess fails)."""
    t0, t1, t2 = _targets(encoders)
    if max(abs(t0), abs(t1), abs(t2)) >= math.pi:  # theta1 = 2 atan(.) lies in (-pi, pi)
        raise KinematicsError(f"encoders {tuple(encoders)} give arm angles beyond +-180 deg: "
                              "no pose of the Falcon produces them")
    first = [] if guess is None else [_as_point(guess)]
    nearest = math.inf
    if first:
        p, nearest = _search(t0, t1, t2, first)
        if p is not None:
            return p
    seeds = _seeds_near(t0, t1, t2, _N_SEEDS)
    p, near_seeds = _search(t0, t1, t2, seeds)
    if p is not None:
        return p
    nearest = min(nearest, near_seeds)
    # Encoders are rounded: at the edge of the reach, those of a pose there can stand for
    # angles just past it. A pose whose angles are within half a count of them does produce
    # them. Where the edge is flat on that scale, the corner of the half-count cube of angles
    # deepest inside the reach has one if any point of the cube has; where the reach is thin
    # (a stretched arm near a parallel singularity), the middles of the cube's edges and faces
    # often do.
    if nearest < _EDGE_GATE_RAD:
        h = HALF_COUNT_RAD - 2 * _MATCH_RAD
        starts = first or seeds[:_N_EDGE_SEEDS]
        for s0, s1, s2 in _HALF_COUNT_CUBE:
            p, _ = _search(t0 + s0 * h, t1 + s1 * h, t2 + s2 * h, starts)
            if p is not None:
                return p
    raise KinematicsError(f"encoders {tuple(encoders)} match no pose the Falcon can reach "
                          "(no pose gives arm angles within half a count of them)")


# The points of the half-count cube tried at the edge (in half counts): corners, then the
# middles of the edges, then of the faces.
_HALF_COUNT_CUBE = tuple(sorted(((s0, s1, s2) for s0 in (-1, 0, 1) for s1 in (-1, 0, 1)
                                 for s2 in (-1, 0, 1) if (s0, s1, s2) != (0, 0, 0)),
                                key=lambda s: -(s[0] * s[0] + s[1] * s[1] + s[2] * s[2])))
