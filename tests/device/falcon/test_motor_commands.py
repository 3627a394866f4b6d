"""The 1 kHz path in plain floats: the same motor commands as the numpy matrix version, and no
numpy call in the haptic loop per packet once it has a pose."""

from __future__ import annotations

import math
import random

import pytest

from swarmcli.device.falcon import codec, driver, grip, haptics, kinematics, motors
from swarmcli.device.falcon.codec import MOTOR_LIMIT, Reply
from swarmcli.device.falcon.grip import GripMapping
from swarmcli.device.falcon.haptics import HapticLoop
from swarmcli.device.falcon.kinematics import WORKSPACE_CENTRE_M

CX, CY, CZ = WORKSPACE_CENTRE_M


def reference(p, f, gain=10000.0, limit=MOTOR_LIMIT):
    return motors._motor_commands_matrix(p, motors._as_force(f), gain, limit, lnf=False)


def reachable_sample(n: int, seed: int) -> list[tuple[float, float, float]]:
    """Random grip positions over the box around the workspace, kept where they are reachable
    (the edge of the reach included: the box is wider than it)."""
    rng = random.Random(seed)
    out: list[tuple[float, float, float]] = []
    while len(out) < n:
        p = (rng.uniform(-0.075, 0.075), rng.uniform(-0.075, 0.075), rng.uniform(0.05, 0.2))
        if kinematics.reachable(p):
            out.append(p)
    return out


def test_float_commands_are_the_matrix_commands_over_the_workspace():
    rng = random.Random(28)
    clamped = unclamped = zero = 0
    for p in reachable_sample(20000, seed=4):
        size = rng.choice((0.0, 0.01, 0.3, 1.0, 3.0, 9.0, 50.0))  # N; 0 is zero force
        f = tuple(size * rng.uniform(-1.0, 1.0) for _ in range(3))
        got = motors.motor_commands(p, f)
        assert got == reference(p, f), (p, f)
        assert all(type(c) is int for c in got)
        peak = max(abs(c) for c in got)
        clamped += peak == MOTOR_LIMIT
        unclamped += 0 < peak < MOTOR_LIMIT - 1
        zero += got == (0, 0, 0)
    assert clamped > 1000 and unclamped > 1000 and zero > 2000  # every case was exercised


@pytest.mark.parametrize("limit", [MOTOR_LIMIT, 4096, 1000, 1])
def test_at_the_clamp_the_largest_command_is_the_limit(limit):
    # c * (limit / peak) rounds just below the limit for some c; truncated, that was limit - 1
    for p in reachable_sample(2000, seed=limit):
        f = (300.0, -200.0, 100.0)
        got = motors.motor_commands(p, f, limit=limit)
        assert max(abs(c) for c in got) == limit
        assert got == reference(p, f, limit=limit)


def test_gain_and_limit_reach_both_versions_alike():
    p, f = (0.01, -0.02, 0.13), (1.0, -2.0, 0.5)
    for gain, limit in ((1.0, MOTOR_LIMIT), (10000.0, 0), (-5000.0, 2000), (1e6, 100)):
        assert motors.motor_commands(p, f, gain, limit) == reference(p, f, gain, limit)


@pytest.mark.parametrize("bad", [(1.0, 2.0), "abc", None, (1.0, math.nan, 0.0)])
def test_a_bad_force_is_refused_in_one_line(bad):
    with pytest.raises(kinematics.KinematicsError, match=r"^a force is 3 finite numbers"):
        motors.motor_commands((0.0, 0.0, 0.11), bad)


def test_out_of_reach_is_refused_like_the_jacobian():
    with pytest.raises(kinematics.KinematicsError, match="outside the Falcon's reach"):
        motors.motor_commands((0.0, 0.0, 0.4), (1.0, 0.0, 0.0))


def test_forward_xyz_is_forward_as_floats():
    p = (0.012, -0.031, 0.117)
    counts = kinematics.encoders_of(p)
    got = kinematics.forward_xyz(counts, guess=(0.01, -0.03, 0.12))
    assert all(type(v) is float for v in got)
    assert got == tuple(kinematics.forward(counts, guess=(0.01, -0.03, 0.12)).tolist())


class NoNumpy:
    """Stands in for numpy in kinematics and motors: any use fails the test."""

    def __getattr__(self, name: str):
        raise AssertionError(f"numpy used on the per-packet path: np.{name}")


class Clock:
    def __init__(self) -> None:
        self.t = 0.0

    def __call__(self) -> float:
        return self.t


class MovingGrip:
    """A Falcon look-alike whose grip circles round the centre: new encoders every packet."""

    def __init__(self, clock: Clock, n: int):
        path = [(CX + 0.03 * math.cos(k / 50), CY + 0.03 * math.sin(k / 50), CZ - 0.01)
                for k in range(n + 1)]
        self.encoders = [kinematics.encoders_of(p) for p in path]  # numpy allowed here
        self.clock, self.sent = clock, []

    def exchange(self, cmd, timeout_s: float = 0.01) -> Reply:
        self.sent.append(cmd.motors)
        self.clock.t += 0.001
        return Reply(self.encoders[len(self.sent) - 1], 0, 7)

    def send_zero(self) -> None:
        pass


@pytest.mark.parametrize("mode", ["spring", "guide"])
def test_the_haptic_loop_calls_no_numpy_per_packet(monkeypatch, mode):
    clock = Clock()
    falcon = MovingGrip(clock, 300)
    loop = HapticLoop(falcon, mode=mode, mapping=GripMapping(0.5), clock=clock)
    loop.set_guide((0.8, -0.3))
    loop.heartbeat()
    loop.step()  # the first pose comes from the seed table (numpy is allowed there)
    monkeypatch.setattr(kinematics, "np", NoNumpy())
    monkeypatch.setattr(motors, "np", NoNumpy())
    for _ in range(299):
        loop.heartbeat()
        assert loop.step()
    state = loop.state()
    assert state.kinematics_ok and state.why_zero == ""
    assert sum(m != (0, 0, 0) for m in falcon.sent) > 290  # forces were rendered all along
    assert len(set(falcon.encoders)) > 200  # the grip moved: forward ran on most packets


def test_the_rest_of_the_io_path_does_not_import_numpy():
    for module in (haptics, driver, codec, grip):
        assert not any(getattr(v, "__name__", "") == "numpy" for v in vars(module).values()), module
