"""Grip rules without a device: mapping to the gradient, debouncing, homing LEDs, force models."""

from __future__ import annotations

import math

import pytest
from hypothesis import given
from hypothesis import strategies as st

from swarmcli.device.falcon.codec import LED_GREEN, LED_RED
from swarmcli.device.falcon.grip import (
    BUTTON_CENTRE,
    BUTTON_MINUS,
    BUTTON_PLUS,
    Debouncer,
    GripMapping,
    Homing,
    check_max_force,
    commands_of,
    guide_force,
    spring_force,
)
from swarmcli.device.falcon.kinematics import WORKSPACE_CENTRE_M
from swarmcli.errors import EXIT_BAD_INPUT, ParameterError

CX, CY, CZ = WORKSPACE_CENTRE_M
LIMIT = 0.5  # T/m


def at(dx: float, dy: float, dz: float = 0.0) -> tuple[float, float, float]:
    return (CX + dx, CY + dy, CZ + dz)


# -- mapping ---------------------------------------------------------------------------------


def test_centre_and_dead_zone_command_nothing():
    m = GripMapping(LIMIT)
    assert m.gradient(at(0, 0)) == (0.0, 0.0)
    assert m.gradient(at(0.002, -0.001)) == (0.0, 0.0)  # 2.2 mm < 5% of 5 cm


def test_full_deflection_is_the_limit_in_every_direction():
    m = GripMapping(LIMIT)
    assert m.gradient(at(0.05, 0)) == pytest.approx((LIMIT, 0.0))
    assert m.gradient(at(0, -0.05)) == pytest.approx((0.0, -LIMIT))
    gx, gy = m.gradient(at(0.05 / math.sqrt(2), 0.05 / math.sqrt(2)))
    assert math.hypot(gx, gy) == pytest.approx(LIMIT) and gx == pytest.approx(gy)
    assert m.gradient(at(0.2, 0)) == pytest.approx((LIMIT, 0.0))  # beyond the edge: the limit


def test_mapping_is_linear_outside_the_dead_zone_and_ignores_z():
    m = GripMapping(LIMIT, dead_zone=0.0)
    assert m.gradient(at(0.025, 0)) == pytest.approx((LIMIT / 2, 0.0))
    assert m.gradient(at(-0.01, 0.02, 0.04)) == pytest.approx(m.gradient(at(-0.01, 0.02, -0.03)))
    assert m.gradient(at(-0.01, 0.02)) == pytest.approx((-0.1, 0.2))
    d = GripMapping(LIMIT, dead_zone=0.1)  # rescaled: continuous at the dead zone's edge
    assert math.hypot(*d.gradient(at(0.00501, 0))) < 0.001 * LIMIT


def test_not_finite_positions_command_nothing():
    assert GripMapping(LIMIT).gradient((math.nan, 0.0, CZ)) == (0.0, 0.0)


@given(st.floats(-0.2, 0.2), st.floats(-0.2, 0.2))
def test_gradient_never_exceeds_the_limit_and_inverts(dx, dy):
    m = GripMapping(LIMIT)
    g = m.gradient(at(dx, dy))
    assert math.hypot(*g) <= LIMIT * (1 + 1e-12)
    u, v = m.deflection(at(dx, dy))
    if math.hypot(u, v) > 0:  # the grip position commanding (u, v) commands it again
        assert m.deflection(m.position_of((u, v))) == pytest.approx((u, v), abs=1e-9)


# -- buttons ---------------------------------------------------------------------------------


def test_debounce_ignores_bounces_shorter_than_the_stable_time():
    d = Debouncer(stable_s=0.02)
    t = 0.0
    for raw in (4, 0, 4, 0, 4, 0):  # contact bounce at 1 kHz
        assert d.update(raw, t) == 0
        t += 0.001
    assert d.state == 0
    pressed = [d.update(4, t + k * 0.001) for k in range(25)]
    assert pressed.count(BUTTON_CENTRE) == 1 and pressed.index(BUTTON_CENTRE) == 20
    assert d.state == BUTTON_CENTRE
    for k in range(10):  # a short drop while held does not release (or press again)
        assert d.update(0 if k % 2 else 4, t + 0.03 + k * 0.001) == 0
    assert d.state == BUTTON_CENTRE


def test_a_release_counts_after_the_stable_time_and_the_next_press_again():
    d = Debouncer(stable_s=0.01)
    presses = [d.update(raw, k * 0.001) for k, raw in
               enumerate([1] * 15 + [0] * 15 + [1] * 15)]
    assert [k for k, p in enumerate(presses) if p] == [10, 40]
    assert d.state == 1


def test_button_presses_become_commands():
    assert commands_of(BUTTON_CENTRE) == ["toggle"]
    assert commands_of(BUTTON_PLUS | BUTTON_MINUS) == ["marker", "pause"]
    assert commands_of(0) == []


# -- homing ----------------------------------------------------------------------------------


def test_homing_leds_red_until_all_arms_homed_then_green():
    h = Homing()
    assert h.leds == LED_RED and h.homing_bit and not h.ready
    for bits in (1, 3, 5, 6):
        h.update(bits)
        assert h.leds == LED_RED and h.homing_bit and not h.ready
        assert "not homed" in h.message and "push it straight" in h.message
    h.update(7)
    assert h.leds == LED_GREEN and not h.homing_bit and h.ready
    h.update(3)  # homing lost: red again, forces not allowed, homing requested again
    assert h.leds == LED_RED and h.homing_bit and not h.ready and h.lost == 1
    assert "arm 3" in h.message


# -- forces ----------------------------------------------------------------------------------


@given(st.floats(-0.3, 0.3), st.floats(-0.3, 0.3), st.floats(-0.3, 0.3),
       st.one_of(st.just(0.0), st.floats(1e-3, 9.0)))
def test_spring_is_bounded_and_points_to_neutral(dx, dy, dz, max_force):
    p = at(dx, dy, dz)
    f = spring_force(p, max_force)
    size = math.sqrt(sum(c * c for c in f))
    assert size <= max_force * (1 + 1e-12)
    dx, dy, dz = (a - b for a, b in zip(p, WORKSPACE_CENTRE_M, strict=True))
    d = math.sqrt(dx * dx + dy * dy + dz * dz)
    if size > 0 and d > 1e-9:  # opposite to the displacement (below 1 nm the direction of
        #                            a subnormal force is rounding, not physics)
        cos = -(f[0] * dx + f[1] * dy + f[2] * dz) / (size * d)
        assert cos == pytest.approx(1.0, abs=1e-9)


def test_spring_is_linear_up_to_the_edge_then_saturates():
    assert spring_force(at(0, 0), 4.0) == (0.0, 0.0, 0.0)
    assert spring_force(at(0.025, 0), 4.0) == pytest.approx((-2.0, 0.0, 0.0))
    assert spring_force(at(0, -0.05), 4.0) == pytest.approx((0.0, 4.0, 0.0))
    assert spring_force(at(0, 0, 0.1), 4.0) == pytest.approx((0.0, 0.0, -4.0))  # far out: max
    assert spring_force(at(0.03, 0.04), 3.0) == pytest.approx((-1.8, -2.4, 0.0))


def test_guide_pulls_toward_the_autopilots_choice_within_the_limit():
    m = GripMapping(LIMIT)
    up = guide_force(at(0, 0), 4.0, m, (0.0, 1.0), strength=0.5)
    assert up[1] > 0 and abs(up[0]) < 1e-12  # from the centre: pulled up
    target = m.position_of((0.0, 0.5))
    assert guide_force(target, 4.0, m, (0.0, 1.0), strength=0.5) == pytest.approx((0, 0, 0))
    assert guide_force(at(0, 0), 4.0, m, (0.0, 0.0)) == spring_force(at(0, 0), 4.0)
    far = guide_force(at(-0.2, -0.2), 4.0, m, (1.0, 1.0), strength=1.0)
    assert math.sqrt(sum(c * c for c in far)) <= 4.0 * (1 + 1e-12)
    assert guide_force(at(0, 0), 4.0, m, (math.nan, 0.0)) == spring_force(at(0, 0), 4.0)


def test_max_force_above_the_cap_is_refused_with_exit_2():
    assert check_max_force(9) == 9.0 and check_max_force("3.5") == 3.5
    for bad in (9.01, -1, math.nan, math.inf, "lots"):
        with pytest.raises(ParameterError, match="max-force") as e:
            check_max_force(bad)
        assert e.value.exit_code == EXIT_BAD_INPUT
