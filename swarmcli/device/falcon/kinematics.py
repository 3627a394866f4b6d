"""Kinematics of the Novint Falcon (a delta arm): inverse, forward, Jacobian, force -> motors.

The model is the one libnifalcon uses (after R.E. Stamper's thesis), restated from the fact sheet
(`falcon-protocol.md` section 6). Frame: metres, x right, y up, z towards the user; arm 1 on top,
then clockwise. Each arm's motor angle theta1 follows from the grip position in closed form; the
encoder count is N = (theta1 [deg] - 35) / 0.0364347 after homing.

Jacobian: libnifalcon's z column uses sin(theta2)^2 where the derivative of its own inverse
kinematics gives sin(theta2) * sin(theta3); the corrected term is the default (``lnf=True`` keeps
the original for bit-compatible force vectors). Forward kinematics is a full-step Newton iteration
with the corrected Jacobian, which converges in a few steps over the workspace.
"""

from __future__ import annotations

import math
from typing import cast

import numpy as np

from swarmcli.device.falcon.codec import MOTOR_LIMIT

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

_NEWTON_TOL_RAD = 1e-9
_NEWTON_MAX_ITER = 30


class KinematicsError(ValueError):
    """A position outside the Falcon's reach, or encoders the forward solver cannot match."""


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


def _arm_angles(p) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """theta1, theta2, theta3 (rad) of the three arms at position p (scalar maths: fast)."""
    x, y, z = _as_point(p)
    t1, t2, t3 = [], [], []
    for cphi, sphi in _ARMS:
        px = cphi * x + sphi * y - R
        py = -sphi * x + cphi * y - S
        c3 = (py + F) / B
        if not -1.0 <= c3 <= 1.0:
            raise _out_of_reach(x, y, z)
        theta3 = math.acos(c3)
        s3 = math.sin(theta3)
        k = z * z + px * px + 2 * C * px + _K0 - B * B * s3 * s3 - 2 * B * (D + E) * s3
        l0 = k - 2 * A * px - 2 * A * C
        l1 = -4 * A * z
        l2 = k + 2 * A * px + 2 * A * C
        disc = l1 * l1 - 4 * l0 * l2
        if disc < 0 or l2 == 0:
            raise _out_of_reach(x, y, z)
        theta1 = 2 * math.atan((-l1 - math.sqrt(disc)) / (2 * l2))
        c2 = (-px + A * math.cos(theta1) - C) / (-D - E - B * s3)
        if not -1.0 <= c2 <= 1.0:
            raise _out_of_reach(x, y, z)
        t1.append(theta1)
        t2.append(math.acos(c2))
        t3.append(theta3)
    return np.array(t1), np.array(t2), np.array(t3)


def _out_of_reach(x: float, y: float, z: float) -> KinematicsError:
    return KinematicsError(f"position ({x:.4g}, {y:.4g}, {z:.4g}) m is outside the Falcon's reach")


def inverse(p) -> np.ndarray:
    """theta1 (rad) of each arm at grip position p (m); KinematicsError outside the reach."""
    return _arm_angles(p)[0]


def angles_of(encoders) -> np.ndarray:
    """Arm angles theta1 (rad) from the three encoder counts (valid after homing)."""
    n = np.asarray(encoders, dtype=float).reshape(3)
    return np.radians(THETA0_DEG + n * DEG_PER_COUNT)


def encoders_of(p) -> tuple[int, int, int]:
    """The encoder counts the Falcon reports with the grip at p (m), rounded to integers."""
    counts = (np.degrees(inverse(p)) - THETA0_DEG) / DEG_PER_COUNT
    return cast("tuple[int, int, int]", tuple(int(round(float(c))) for c in counts))


def _m_of_angles(theta1, theta2, theta3, lnf: bool) -> np.ndarray:
    """dtheta1/dp (rad/m), rows = arms, from the arm angles."""
    s3, c3 = np.sin(theta3), np.cos(theta3)
    c2, s2 = np.cos(theta2), np.sin(theta2)
    den = -A * s3 * np.sin(theta1 - theta2)
    zcol = s2 * s2 if lnf else s2 * s3
    m = np.column_stack([_COS_PHI * c2 * s3 - _SIN_PHI * c3,
                         _SIN_PHI * c2 * s3 + _COS_PHI * c3,
                         zcol])
    return m / den[:, None]


def jacobian(p, lnf: bool = False) -> np.ndarray:
    """dp/dtheta1 (m/rad), 3x3, at p; ``lnf=True`` uses libnifalcon's (inexact) z column."""
    m = _m_of_angles(*_arm_angles(p), lnf)
    try:
        j = np.linalg.inv(m)
    except np.linalg.LinAlgError:
        j = None
    if j is None or not np.all(np.isfinite(j)):
        raise KinematicsError(f"position {_as_point(p)} m is singular")
    return j


def forward(encoders, guess=None) -> np.ndarray:
    """Grip position (m) from encoder counts by Newton's method; KinematicsError if it fails.

    ``guess`` (the previous position, say) speeds it up; the default is the workspace centre.
    """
    target = angles_of(encoders)
    if not np.all(np.isfinite(target)):
        raise KinematicsError(f"encoder counts {encoders!r} are not finite")
    p = np.array(_as_point(WORKSPACE_CENTRE_M if guess is None else guess))
    try:
        angles = _arm_angles(p)
    except KinematicsError:
        p = np.array(WORKSPACE_CENTRE_M)
        angles = _arm_angles(p)
    err = target - angles[0]
    worst = float(np.max(np.abs(err)))
    for _ in range(_NEWTON_MAX_ITER):
        if worst < _NEWTON_TOL_RAD:
            return p
        try:
            step = np.linalg.solve(_m_of_angles(*angles, False), err)
        except np.linalg.LinAlgError:
            raise KinematicsError(f"forward kinematics met a singular pose for encoders "
                                  f"{tuple(encoders)}") from None
        gain = 1.0
        while True:  # full Newton steps; halve only when a step leaves the reach or gets worse
            trial = p + gain * step
            try:
                trial_angles = _arm_angles(trial)
                trial_err = target - trial_angles[0]
                trial_worst = float(np.max(np.abs(trial_err)))
                if trial_worst < worst:
                    break
            except KinematicsError:
                pass
            gain /= 2
            if gain < 1 / 1024:
                raise KinematicsError(f"encoders {tuple(encoders)} match no reachable position")
        p, angles, err, worst = trial, trial_angles, trial_err, trial_worst
    raise KinematicsError(f"forward kinematics did not converge for encoders {tuple(encoders)}")


def motor_commands(p, force_N, gain: float = 10000.0, limit: int = MOTOR_LIMIT,
                   lnf: bool = False) -> tuple[int, int, int]:
    """Motor commands that render the Cartesian force ``force_N`` (N) with the grip at p (m).

    tau = J^T F (N m at the arms), command = -gain * tau, scaled uniformly (direction kept) so
    that no command exceeds ``limit``, then truncated towards zero like libnifalcon.
    """
    f = np.asarray(force_N, dtype=float).reshape(-1)
    if f.shape != (3,) or not np.all(np.isfinite(f)):
        raise KinematicsError(f"a force is 3 finite numbers in newtons, got {force_N!r}")
    if not (math.isfinite(gain) and limit >= 0):
        raise KinematicsError(f"gain {gain!r} and limit {limit!r} must be finite and >= 0")
    cmd = -gain * (jacobian(p, lnf=lnf).T @ f)
    peak = float(np.max(np.abs(cmd)))
    if not math.isfinite(peak):
        raise KinematicsError(f"force {tuple(f)} N at {_as_point(p)} m is not renderable")
    if peak > limit:
        cmd = cmd * (limit / peak)
    return cast("tuple[int, int, int]", tuple(max(-limit, min(limit, int(c))) for c in cmd))
