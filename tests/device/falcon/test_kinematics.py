"""Falcon kinematics against the fact sheet's test vectors and its own derivatives."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from swarmcli.device.falcon import kinematics as k
from swarmcli.device.falcon import motors
from swarmcli.device.falcon.codec import MOTOR_LIMIT


def test_inverse_at_the_sphere_centre():
    theta1, theta2, theta3 = k._arm_angles((0.0, 0.0, 0.11))
    np.testing.assert_allclose(np.degrees(theta1), [16.188] * 3, atol=5e-4)
    np.testing.assert_allclose(np.degrees(theta2), [131.730] * 3, atol=5e-4)
    np.testing.assert_allclose(np.degrees(theta3), [91.068] * 3, atol=5e-4)
    assert k.encoders_of((0.0, 0.0, 0.11)) == (-516, -516, -516)


def test_inverse_off_axis():
    np.testing.assert_allclose(np.degrees(k.inverse((0.02, -0.01, 0.13))),
                               [42.374, 20.061, 37.525], atol=5e-4)
    assert k.encoders_of((0.02, -0.01, 0.13)) == (202, -410, 69)


@pytest.mark.parametrize(("z", "count"), [(0.075, -1463), (0.125, -200), (0.175, 1056)])
def test_encoders_on_the_axis(z, count):
    assert k.encoders_of((0.0, 0.0, z)) == (count, count, count)


@pytest.mark.parametrize(("counts", "z"), [(0, 0.1345), (-1000, 0.0896), (1000, 0.1735)])
def test_forward_from_equal_encoders(counts, z):
    p = k.forward((counts, counts, counts))
    np.testing.assert_allclose(p[:2], 0.0, atol=1e-12)
    assert p[2] == pytest.approx(z, abs=1.5e-4)


def test_angles_of_inverts_the_encoder_formula():
    theta = k.angles_of((0, 27.446, -27.446))
    np.testing.assert_allclose(np.degrees(theta), [35.0, 36.0, 34.0], atol=1e-4)


# At (0, 0, 0.11) m. swarm renders tau = J^T F with the corrected Jacobian. The fact sheet's
# (1, 0, 0) N -> (-154, 527, -372) and (0, 1, 0) N -> (519, -125, -393) are J^T F as
# libnifalcon's source reads, and they are swarm's vectors here (at this pose the z column does
# not change J's first two rows); compiled libnifalcon sends (-154, 519, -323) and
# (519, -125, -323): its in-place transpose on column-major storage leaves the symmetric
# matrix of J's lower triangle. (0, 0, 1) N -> (-323, -323, -323) is libnifalcon's either way
# (that column of the matrix is J's last row) and (-241, -241, -241) with the corrected z column.
@pytest.mark.parametrize(("force", "lnf", "expected"), [
    ((1, 0, 0), True, (-154, 519, -323)), ((0, 1, 0), True, (519, -125, -323)),
    ((0, 0, 1), True, (-323, -323, -323)),
    ((1, 0, 0), False, (-154, 527, -372)), ((0, 1, 0), False, (519, -125, -393)),
    ((0, 0, 1), False, (-241, -241, -241)),
])
def test_force_to_motor_vectors(force, lnf, expected):
    assert motors.motor_commands((0.0, 0.0, 0.11), force, lnf=lnf) == expected


@pytest.mark.parametrize("p", [(0.02, -0.01, 0.13), (-0.03, 0.025, 0.09), (0.035, 0.03, 0.16)])
def test_libnifalcon_vectors_use_the_lower_triangle_mirrored(p):
    j = k.jacobian(p, lnf=True)
    # what J.setTranspose(J.getData()) leaves: element (r, c) = J[max(r, c), min(r, c)]
    s = np.array([[j[max(r, c), min(r, c)] for c in range(3)] for r in range(3)])
    for f in np.eye(3) * 0.05:
        assert motors.motor_commands(p, f, lnf=True) == tuple(int(v) for v in -10000.0 * (s @ f))
    # ... which is not J^T F: the force libnifalcon renders points elsewhere
    f = np.array([0.0, 0.1, 0.0])
    lnf, right = -10000.0 * (s @ f), -10000.0 * (j.T @ f)
    cos = lnf @ right / (np.linalg.norm(lnf) * np.linalg.norm(right))
    assert cos < np.cos(np.radians(1.0))


def _fd_m(p, h=1e-7):
    """dtheta1/dp by central differences of the inverse kinematics."""
    m = np.empty((3, 3))
    for j in range(3):
        dp = np.zeros(3)
        dp[j] = h
        m[:, j] = (k.inverse(np.add(p, dp)) - k.inverse(np.subtract(p, dp))) / (2 * h)
    return m


@pytest.mark.parametrize("p", [(0.0, 0.0, 0.11), (0.02, -0.01, 0.13), (-0.03, 0.025, 0.09),
                               (0.035, 0.03, 0.16)])
def test_corrected_jacobian_matches_the_derivative_of_the_inverse(p):
    m_fd = _fd_m(p)
    np.testing.assert_allclose(np.linalg.inv(k.jacobian(p)), m_fd, rtol=1e-5, atol=1e-4)
    # libnifalcon's z column (sin^2 theta2) does not match; its x and y columns do.
    m_lnf = np.linalg.inv(k.jacobian(p, lnf=True))
    np.testing.assert_allclose(m_lnf[:, :2], m_fd[:, :2], rtol=1e-5, atol=1e-4)
    assert np.max(np.abs(m_lnf[:, 2] - m_fd[:, 2]) / np.abs(m_fd[:, 2])) > 0.05


# A box the arms reach everywhere (the corners of the +-5 cm cube around the centre do not).
inside = st.tuples(st.floats(-0.035, 0.035), st.floats(-0.035, 0.035), st.floats(0.085, 0.165))


@settings(max_examples=200)
@given(inside)
def test_forward_recovers_the_position_from_its_encoders(p):
    counts = k.encoders_of(p)
    q = k.forward(counts)
    np.testing.assert_allclose(k.angles_of(counts), k.inverse(q), atol=1e-8)
    # encoder quantisation (0.036 deg) is worth well under a millimetre
    assert np.max(np.abs(q - np.asarray(p))) < 5e-4


def test_forward_uses_the_guess_and_converges_from_far():
    counts = k.encoders_of((0.03, -0.02, 0.15))
    a = k.forward(counts, guess=(-0.04, 0.04, 0.09))
    b = k.forward(counts, guess=a)
    np.testing.assert_allclose(a, b, atol=1e-9)


@pytest.mark.parametrize("p", [(0.0, 0.0, 0.5), (0.3, 0.0, 0.1), (0.0, 0.0, 0.0),
                               (float("nan"), 0.0, 0.1), (0.0, 0.1)])
def test_out_of_reach_positions_raise(p):
    with pytest.raises(k.KinematicsError):
        k.inverse(p)


@pytest.mark.parametrize("counts", [(30000, -30000, 30000), (5000, 5000, 5000),
                                    (3000, -3000, 3000), (-3000, -3000, -3000)])
def test_forward_fails_clearly_for_encoders_no_pose_produces(counts):
    with pytest.raises(k.KinematicsError, match="no pose"):
        k.forward(counts)
    with pytest.raises(k.KinematicsError, match="no pose"):
        k.forward(counts, guess=k.WORKSPACE_CENTRE_M)


@pytest.mark.parametrize("counts", [(1, 2), (1, 2, 3, 4), (float("nan"), 0, 0), "abc", None])
def test_forward_refuses_what_are_not_encoder_counts(counts):
    with pytest.raises(k.KinematicsError, match="3 finite numbers"):
        k.forward(counts)


# -- forward kinematics over the whole workspace --------------------------------------------

CENTRE = np.array(k.WORKSPACE_CENTRE_M)
HALF = k.WORKSPACE_HALF_M


def _round_trip(p, guess=None, edge: bool = False) -> float:
    """The encoders of p give back a pose that produces the same encoders (the round trip is
    exact to the encoders' quantisation) and lies within the quantisation box of p: half a count
    of each arm through the Jacobian; at the edge of the reach, where an arm's angle has a
    square-root edge and that linear bound does not hold, within 0.5 mm. Returns |q - p|."""
    counts = k.encoders_of(p)
    q = k.forward(counts, guess=guess)
    assert k.encoders_of(q) == counts, (p, counts, q)
    off = np.abs(q - np.asarray(p))
    if edge:
        assert np.all(off < 5e-4), (p, counts, q)
    else:
        bound = np.abs(k.jacobian(q)).sum(axis=1) * k.HALF_COUNT_RAD
        assert np.all(off <= 1.1 * bound + 1e-9), (p, counts, q, bound)
    return float(np.max(off))


def _top_of_reachable_box() -> float:
    """The highest z of the box x, y within +-5 cm of the centre, z from 7.5 cm, that the grip
    reaches everywhere (its top face on a 2.5 mm grid), by bisection."""
    face = np.linspace(-HALF, HALF, 41)

    def whole(z: float) -> bool:
        return all(k.reachable((x, y, z)) for x in face for y in face)

    lo, hi = CENTRE[2], CENTRE[2] + HALF
    assert whole(lo) and not whole(hi)
    for _ in range(30):
        mid = (lo + hi) / 2
        lo, hi = (mid, hi) if whole(mid) else (lo, mid)
    return lo


def test_the_reachable_box_and_beyond():
    top = _top_of_reachable_box()
    # the grip reaches the whole +-5 cm square from z = 7.5 cm up to 15.1 cm; above that the
    # arms stretch first at the corners (the workspace's upper corners are out of reach)
    assert 0.1505 < top < 0.1525
    assert all(k.reachable(CENTRE + HALF * np.array([sx, sy, -1])) for sx in (-1, 1)
               for sy in (-1, 1))
    assert not any(k.reachable(CENTRE + HALF * np.array([sx, sy, 1])) for sx in (-1, 1)
                   for sy in (-1, 1))
    assert k.reachable((0.0, 0.0, CENTRE[2] + HALF))


def test_forward_round_trips_over_the_whole_workspace():
    """A 5 mm grid over the +-5 cm workspace (z 7.5 to 17.5 cm) and the top of the reachable
    box, corners included: every pose the grip reaches comes back, with no start guess."""
    top = _top_of_reachable_box()
    xy = np.linspace(-HALF, HALF, 21)
    zs = np.append(np.linspace(CENTRE[2] - HALF, CENTRE[2] + HALF, 21), top)
    done = 0
    for z in zs.tolist():
        for x in xy.tolist():
            for y in xy.tolist():
                if z <= top:
                    assert k.reachable((x, y, z)), (x, y, z)  # the box is reachable throughout
                elif not k.reachable((x, y, z)):
                    continue
                _round_trip((x, y, z))
                done += 1
    assert done > 9000


def _fibonacci_sphere(n: int) -> np.ndarray:
    i = np.arange(n) + 0.5
    polar, azimuth = np.arccos(1 - 2 * i / n), np.pi * (1 + 5 ** 0.5) * i
    return np.stack([np.cos(azimuth) * np.sin(polar), np.sin(azimuth) * np.sin(polar),
                     np.cos(polar)], axis=1)


def test_forward_round_trips_at_the_edge_of_the_reach():
    """Along 2000 directions from the centre, where an arm stretches inside the workspace:
    1 um inside the edge with no guess, and at the edge (1e-12 m) from a guess 0.1 mm inside,
    where the rounded encoders can stand for angles just past the edge (the solver then gives
    a pose within half a count)."""
    edges, worst = 0, 0.0
    for d in _fibonacci_sphere(2000):
        reach = HALF / np.max(np.abs(d))  # to the workspace's surface
        if k.reachable(CENTRE + reach * d):
            continue
        lo, hi = 0.0, reach
        for _ in range(50):
            mid = (lo + hi) / 2
            lo, hi = (mid, hi) if k.reachable(CENTRE + mid * d) else (lo, mid)
        worst = max(worst, _round_trip(CENTRE + (lo - 1e-6) * d, edge=True),
                    _round_trip(CENTRE + (lo - 1e-12) * d, guess=CENTRE + (lo - 1e-4) * d,
                                edge=True))
        edges += 1
    assert edges > 200
    assert worst > 2e-5  # the edge is where a count is worth most


def test_the_corner_pose_of_issue_16_converges_to_libnifalcons_answer():
    counts = (356, 312, -2091)
    expected = (-0.0433, -0.0496, 0.0854)  # libnifalcon (to its 0.01 rad tolerance)
    for guess in (None, k.WORKSPACE_CENTRE_M, (0.04, 0.04, 0.16)):
        p = k.forward(counts, guess=guess)
        np.testing.assert_allclose(p, expected, atol=1e-4)
        np.testing.assert_allclose(k.inverse(p), k.angles_of(counts), atol=1e-9)


def test_an_arm_stretched_past_its_reach_fails_and_at_it_converges():
    lo, hi = CENTRE[2], 0.3  # the top of the axis: all three arms stretched
    for _ in range(60):
        mid = (lo + hi) / 2
        lo, hi = (mid, hi) if k.reachable((0.0, 0.0, mid)) else (lo, mid)
    counts = k.encoders_of((0.0, 0.0, lo))
    p = k.forward(counts)
    assert k.encoders_of(p) == counts
    assert p[2] == pytest.approx(lo, abs=2e-4)
    beyond = tuple(n + 20 for n in counts)
    with pytest.raises(k.KinematicsError, match="no pose"):
        k.forward(beyond, guess=p)


@settings(max_examples=100, deadline=None)
@given(inside, st.tuples(*[st.floats(-0.03, 0.03)] * 3))
def test_forward_gives_the_same_pose_from_any_guess(p, offset):
    counts = k.encoders_of(p)
    a = k.forward(counts)
    b = k.forward(counts, guess=np.asarray(p) + np.asarray(offset))
    np.testing.assert_allclose(a, b, atol=1e-9)


@settings(max_examples=200)
@given(inside, st.tuples(*[st.floats(-50, 50)] * 3))
def test_motor_commands_scale_uniformly_to_the_limit(p, f):
    full = -10000.0 * (k.jacobian(p).T @ np.asarray(f))
    got = np.array(motors.motor_commands(p, f))
    assert np.max(np.abs(got)) <= MOTOR_LIMIT
    peak = np.max(np.abs(full))
    if peak > MOTOR_LIMIT:
        # direction kept: the commands are the full ones scaled by one factor (up to truncation)
        np.testing.assert_allclose(got, full * MOTOR_LIMIT / peak, atol=1.0)
    else:
        np.testing.assert_allclose(got, np.trunc(full), atol=0)


def test_motor_commands_refuse_non_finite_forces():
    with pytest.raises(k.KinematicsError):
        motors.motor_commands((0, 0, 0.11), (float("inf"), 0, 0))
