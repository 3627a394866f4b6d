"""Falcon kinematics against the fact sheet's test vectors and its own derivatives."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from swarmcli.device.falcon import kinematics as k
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


@pytest.mark.parametrize(("force", "lnf", "expected"), [
    ((1, 0, 0), True, (-154, 527, -372)), ((0, 1, 0), True, (519, -125, -393)),
    ((0, 0, 1), True, (-323, -323, -323)),
    ((1, 0, 0), False, (-154, 527, -372)), ((0, 1, 0), False, (519, -125, -393)),
    ((0, 0, 1), False, (-241, -241, -241)),
])
def test_force_to_motor_vectors(force, lnf, expected):
    assert k.motor_commands((0.0, 0.0, 0.11), force, lnf=lnf) == expected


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


def test_forward_fails_cleanly_for_impossible_encoders():
    with pytest.raises(k.KinematicsError):
        k.forward((30000, -30000, 30000))


@settings(max_examples=200)
@given(inside, st.tuples(*[st.floats(-50, 50)] * 3))
def test_motor_commands_scale_uniformly_to_the_limit(p, f):
    full = -10000.0 * (k.jacobian(p).T @ np.asarray(f))
    got = np.array(k.motor_commands(p, f))
    assert np.max(np.abs(got)) <= MOTOR_LIMIT
    peak = np.max(np.abs(full))
    if peak > MOTOR_LIMIT:
        # direction kept: the commands are the full ones scaled by one factor (up to truncation)
        np.testing.assert_allclose(got, full * MOTOR_LIMIT / peak, atol=1.0)
    else:
        np.testing.assert_allclose(got, np.trunc(full), atol=0)


def test_motor_commands_refuse_non_finite_forces():
    with pytest.raises(k.KinematicsError):
        k.motor_commands((0, 0, 0.11), (float("inf"), 0, 0))
