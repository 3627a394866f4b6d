"""Force -> motor commands of the Novint Falcon: tau = J^T F, in plain floats at 1 kHz.

The haptic loop calls ``motor_commands`` every millisecond, so it works in floats and the math
module: J^T F = M^-T F with M = dtheta/dp (``kinematics``), solved by Cramer's rule. The numpy
matrix version (``_motor_commands_matrix``) stays for libnifalcon's own vectors (``lnf=True``:
its z column, and the matrix its ``getForces`` really applies: it transposes J in place on
column-major storage, so the upper triangle is overwritten before it is read and the matrix used
is the symmetric one built from J's lower triangle), and as the reference that the float version
is checked against (the same integers).
"""

from __future__ import annotations

import math
from typing import cast

import numpy as np

from swarmcli.device.falcon.codec import MOTOR_LIMIT
from swarmcli.device.falcon.kinematics import (
    KinematicsError,
    _as_point,
    _m_rows,
    _out_of_reach,
    _solve3,
    _state,
    jacobian,
)


def motor_commands(p, force_N, gain: float = 10000.0, limit: int = MOTOR_LIMIT,
                   lnf: bool = False) -> tuple[int, int, int]:
    """Motor commands that render the Cartesian force ``force_N`` (N) with the grip at p (m).

    tau = J^T F (N m at the arms), command = -gain * tau, scaled uniformly (direction kept) so
    that no command exceeds ``limit`` (the largest one is then +-limit), then truncated towards
    zero like libnifalcon (KinematicsError out of reach, at a singularity, for a bad force).
    ``lnf=True`` replaces J^T F by what libnifalcon's ``getForces`` computes: tau = S F, S the
    symmetric matrix of the lower triangle of its Jacobian (with its sin(theta2)^2 z column).
    These are libnifalcon's (wrong) motor vectors, a median 14 deg away from J^T F (random force
    directions over the reachable +-5 cm workspace): a reference for comparisons, never a force
    to render. They are libnifalcon's integers but where a command lies within about 1e-9 of an
    integer (it codes pi as 3.14159265 and inverts J its own way, which moves the last bits),
    and within ``limit``: beyond it libnifalcon scales only above 30 N m and sends the rest
    unclamped, where this scales uniformly as above.
    """
    f = _as_force(force_N)
    if not (math.isfinite(gain) and limit >= 0):
        raise KinematicsError(f"gain {gain!r} and limit {limit!r} must be finite and >= 0")
    if lnf:
        return _motor_commands_matrix(p, f, gain, limit, lnf=True)
    x, y, z = _as_point(p)
    arms = _state(x, y, z)
    if arms is None:
        raise _out_of_reach(x, y, z)
    m = _m_rows(arms)
    tau = None if m is None else _solve3(m[0::3] + m[1::3] + m[2::3], *f)  # M^T tau = F
    if tau is None:
        raise KinematicsError(f"position {(x, y, z)} m is singular")
    return _counts((-gain * tau[0], -gain * tau[1], -gain * tau[2]), limit, f, (x, y, z))


def _motor_commands_matrix(p, f: tuple[float, float, float], gain: float, limit: int,
                           lnf: bool) -> tuple[int, int, int]:
    """``motor_commands`` through the Jacobian as a numpy matrix: libnifalcon's vectors with
    ``lnf=True``; with False, the reference that the float version is checked against."""
    j = jacobian(p, lnf=lnf)
    if lnf:  # J.setTranspose(J.getData()) on column-major storage: the lower triangle mirrored
        tau = (np.tril(j) + np.tril(j, -1).T) @ np.array(f)
    else:
        tau = j.T @ np.array(f)
    c0, c1, c2 = (-gain * tau).tolist()
    return _counts((c0, c1, c2), limit, f, _as_point(p))


def _as_force(force_N) -> tuple[float, float, float]:
    try:
        fx, fy, fz = (float(v) for v in force_N)
    except (TypeError, ValueError):
        fx = fy = fz = math.nan
    if not (math.isfinite(fx) and math.isfinite(fy) and math.isfinite(fz)):
        raise KinematicsError(f"a force is 3 finite numbers in newtons, got {force_N!r}")
    return fx, fy, fz


def _counts(cmd: tuple[float, float, float], limit: int, f, p) -> tuple[int, int, int]:
    """Commands scaled uniformly to within +-limit, truncated towards zero."""
    peak = max(abs(cmd[0]), abs(cmd[1]), abs(cmd[2]))
    if not math.isfinite(peak):
        raise KinematicsError(f"force {f} N at {p} m is not renderable")
    if peak > limit:
        # The largest is the limit itself: c * (limit / peak) can round it to just below, and
        # truncation would then send limit - 1 or not, by the last bit of the Jacobian.
        scale = limit / peak
        cmd = cast("tuple[float, float, float]", tuple(
            math.copysign(limit, c) if abs(c) == peak else c * scale for c in cmd))
    c0, c1, c2 = (max(-limit, min(limit, int(c))) for c in cmd)
    return c0, c1, c2
