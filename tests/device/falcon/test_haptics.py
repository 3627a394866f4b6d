"""The haptic I/O loop: homing gate, force bounds, watchdogs, zero force on stop and on errors.

Most tests drive ``HapticLoop.step`` by hand with an injected clock against a scripted device
double (a ``Falcon`` look-alike answering from a grip position); the last ones run the thread
against the real driver on the fake USB backend.
"""

from __future__ import annotations

import math
import time

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from swarmcli.device.falcon import kinematics
from swarmcli.device.falcon.codec import LED_GREEN, LED_RED, MOTOR_LIMIT, Command, Reply
from swarmcli.device.falcon.grip import GripMapping
from swarmcli.device.falcon.haptics import HapticLoop
from swarmcli.device.falcon.kinematics import WORKSPACE_CENTRE_M, encoders_of
from swarmcli.errors import EXIT_DEVICE, DeviceError, DeviceLostError, ParameterError

CX, CY, CZ = WORKSPACE_CENTRE_M


class Clock:
    def __init__(self) -> None:
        self.t = 0.0

    def __call__(self) -> float:
        return self.t


class ScriptedFalcon:
    """Answers each command from scripted functions of the command count; 1 ms per exchange."""

    def __init__(self, clock: Clock, position=lambda n: (CX + 0.02, CY, CZ), homed=lambda n: 7,
                 buttons=lambda n: 0, silent=lambda n: False, encoders=None, fail_at=None):
        self.clock, self.position, self.homed, self.buttons = clock, position, homed, buttons
        self.silent, self.encoders, self.fail_at = silent, encoders, fail_at
        self.commands: list[Command] = []
        self.zeros_sent = 0

    def exchange(self, cmd: Command, timeout_s: float = 0.01) -> Reply | None:
        self.commands.append(cmd)
        n = len(self.commands)
        self.clock.t += 0.001
        if self.fail_at is not None and n >= self.fail_at[0]:
            raise self.fail_at[1]
        if self.silent(n):
            return None
        enc = self.encoders(n) if self.encoders else encoders_of(self.position(n))
        return Reply(enc, self.buttons(n), self.homed(n))

    def send_zero(self) -> None:
        self.zeros_sent += 1
        last = self.commands[-1] if self.commands else Command((0, 0, 0))
        self.commands.append(Command((0, 0, 0), last.leds, last.homing))


def make(clock: Clock, falcon=None, **kw) -> tuple[HapticLoop, ScriptedFalcon]:
    falcon = falcon or ScriptedFalcon(clock)
    kw.setdefault("mapping", GripMapping(0.5))
    return HapticLoop(falcon, clock=clock, **kw), falcon


def run_steps(loop: HapticLoop, n: int, heartbeat: bool = True) -> None:
    for _ in range(n):
        if heartbeat:
            loop.heartbeat()
        loop.step()


def size(v) -> float:
    return math.sqrt(sum(c * c for c in v))


def test_no_force_before_homing_then_a_spring_once_homed():
    clock = Clock()
    falcon = ScriptedFalcon(clock, homed=lambda n: 0 if n < 50 else (3 if n < 60 else 7))
    loop, _ = make(clock, falcon)
    run_steps(loop, 59)
    assert all(c.motors == (0, 0, 0) and c.leds == LED_RED and c.homing
               for c in falcon.commands)
    assert loop.state().why_zero == "not homed" and not loop.state().homed
    run_steps(loop, 20)
    late = falcon.commands[-10:]
    assert all(c.leds == LED_GREEN and not c.homing and c.motors != (0, 0, 0) for c in late)
    s = loop.state()
    assert s.homed and s.why_zero == ""
    # the grip is 2 cm right of the neutral point: 4 N * 2/5 to the left (80 N/m)
    assert s.position_m == pytest.approx((CX + 0.02, CY, CZ), abs=2e-4)
    expected = tuple(-80.0 * (p - c) for p, c in zip(s.position_m, WORKSPACE_CENTRE_M,
                                                       strict=True))
    assert s.force_N == pytest.approx(expected, abs=1e-9)
    assert s.force_N == pytest.approx((-1.6, 0.0, 0.0), abs=0.02)


def test_losing_homing_zeroes_the_force_at_once():
    clock = Clock()
    falcon = ScriptedFalcon(clock, homed=lambda n: 7 if n < 30 else 6)
    loop, _ = make(clock, falcon)
    run_steps(loop, 40)
    first_lost = 30  # reply 30 says "not homed": command 31 on are zero and red
    assert falcon.commands[first_lost - 1].motors != (0, 0, 0)
    assert all(c.motors == (0, 0, 0) and c.leds == LED_RED and c.homing
               for c in falcon.commands[first_lost:])


def test_watchdog_zeroes_forces_when_the_major_loop_stalls():
    clock = Clock()
    loop, falcon = make(clock)
    loop.heartbeat()
    run_steps(loop, 50, heartbeat=False)  # 50 ms after the last heartbeat: still rendering
    assert falcon.commands[-1].motors != (0, 0, 0)
    run_steps(loop, 100, heartbeat=False)  # the major loop stalled: 150 ms without a beat
    sent = [c.motors for c in falcon.commands]
    assert sent[98] != (0, 0, 0)  # 99 ms
    assert all(m == (0, 0, 0) for m in sent[102:])
    s = loop.state()
    assert s.why_zero == "major loop stalled" and s.watchdog >= 45 and s.force_N == (0, 0, 0)
    run_steps(loop, 3)  # it beats again: forces resume
    assert falcon.commands[-1].motors != (0, 0, 0) and loop.state().why_zero == ""


def test_no_force_until_the_major_loop_has_started():
    clock = Clock()
    loop, falcon = make(clock)
    run_steps(loop, 20, heartbeat=False)
    assert all(c.motors == (0, 0, 0) for c in falcon.commands)
    assert loop.state().why_zero == "major loop idle"
    probe, falcon2 = make(clock, major_timeout_s=None)  # the probe: no major loop to watch
    run_steps(probe, 5, heartbeat=False)
    assert falcon2.commands[-1].motors != (0, 0, 0)


def test_watchdog_zeroes_forces_after_a_20_ms_gap_in_the_io_loop():
    clock = Clock()
    loop, falcon = make(clock)
    run_steps(loop, 10)
    clock.t += 0.025  # the I/O thread was not scheduled for 25 ms
    run_steps(loop, 1)
    assert falcon.commands[-1].motors == (0, 0, 0)
    assert loop.state().why_zero.startswith("no reply for 2")
    run_steps(loop, 1)  # a fresh reply: the spring comes back
    assert falcon.commands[-1].motors != (0, 0, 0)
    clock.t += 0.015  # 16 ms: under the limit, no trip
    run_steps(loop, 1)
    assert falcon.commands[-1].motors != (0, 0, 0)


def test_a_silent_device_gets_zero_force_after_20_ms():
    clock = Clock()
    falcon = ScriptedFalcon(clock, silent=lambda n: 20 <= n < 60)
    loop, _ = make(clock, falcon)
    run_steps(loop, 70)
    motors = [c.motors for c in falcon.commands]
    assert all(m != (0, 0, 0) for m in motors[5:38])  # up to 20 ms after the last reply
    assert all(m == (0, 0, 0) for m in motors[41:60])
    assert motors[-1] != (0, 0, 0)
    assert loop.state().no_reply == 40


def test_kinematics_that_do_not_converge_give_zero_force():
    clock = Clock()
    falcon = ScriptedFalcon(clock, encoders=lambda n: encoders_of((CX + 0.01, CY, CZ)) if n < 10
                            else (32000, -32000, 32000))
    loop, _ = make(clock, falcon)
    run_steps(loop, 20)
    assert falcon.commands[9].motors != (0, 0, 0)
    assert all(c.motors == (0, 0, 0) for c in falcon.commands[11:])
    s = loop.state()
    assert not s.kinematics_ok and s.why_zero == "kinematics did not converge"


CORNER_COUNTS = (356, 312, -2091)  # a pose near a lower corner of the +-5 cm workspace (issue 16)
CORNER_M = (-0.0433, -0.0496, 0.0854)  # libnifalcon's answer, to 0.1 mm
NO_POSE = (3000, -3000, 3000)  # arm angles within +-180 deg that no pose produces


def test_the_loop_recovers_on_the_next_packet_after_a_failure(monkeypatch):
    guesses = []
    forward = kinematics.forward_xyz

    def spy(encoders, guess=None):
        guesses.append((tuple(encoders), guess))
        return forward(encoders, guess=guess)

    monkeypatch.setattr(kinematics, "forward_xyz", spy)
    near_corner = encoders_of((-0.042, -0.048, 0.087))
    clock = Clock()
    falcon = ScriptedFalcon(clock, encoders=lambda n: near_corner if n < 10 else (
        NO_POSE if n < 15 else CORNER_COUNTS))
    loop, _ = make(clock, falcon)
    run_steps(loop, 9)
    good = loop.state()
    assert good.kinematics_ok and falcon.commands[-1].motors != (0, 0, 0)
    run_steps(loop, 5)  # replies 10-14: encoders no pose produces
    s = loop.state()
    assert not s.kinematics_ok and s.why_zero == "kinematics did not converge"
    assert all(c.motors == (0, 0, 0) for c in falcon.commands[10:14])
    assert s.position_m == good.position_m  # the last position stays published
    assert [g for g in guesses if g[0] == NO_POSE] == [(NO_POSE, good.position_m)]  # one solve
    run_steps(loop, 1)  # reply 15: the grip is at the corner
    s = loop.state()
    assert s.kinematics_ok and s.position_m == pytest.approx(CORNER_M, abs=1e-4)
    assert guesses[-1] == (CORNER_COUNTS, good.position_m)  # from the last good position
    run_steps(loop, 1)
    assert falcon.commands[15].motors != (0, 0, 0)  # the spring is back on the next command
    assert loop.state().why_zero == ""


def test_a_grip_first_seen_at_a_corner_is_found():
    clock = Clock()
    falcon = ScriptedFalcon(clock, encoders=lambda n: CORNER_COUNTS)
    loop, _ = make(clock, falcon, major_timeout_s=None)
    run_steps(loop, 3, heartbeat=False)
    s = loop.state()
    assert s.kinematics_ok and s.to_dict()["position_m"] == pytest.approx(CORNER_M, abs=1e-4)
    assert falcon.commands[-1].motors != (0, 0, 0)


def test_haptics_off_sends_only_zero_force_but_reads_the_grip():
    clock = Clock()
    loop, falcon = make(clock, mode="off")
    run_steps(loop, 30)
    assert all(c.motors == (0, 0, 0) for c in falcon.commands)
    assert loop.state().position_m == pytest.approx((CX + 0.02, CY, CZ), abs=2e-4)


def test_debounced_press_becomes_one_toggle():
    clock = Clock()
    falcon = ScriptedFalcon(clock, buttons=lambda n: 4 if 10 <= n < 60 or n in (70, 72) else 0)
    loop, _ = make(clock, falcon)
    run_steps(loop, 100)
    assert loop.take_commands() == ["toggle"]
    assert loop.take_commands() == []
    assert loop.state().buttons == 0


@settings(max_examples=60, deadline=None)
@given(st.floats(-0.06, 0.06), st.floats(-0.06, 0.06), st.floats(0.08, 0.17),
       st.one_of(st.just(0.0), st.floats(1e-3, 9.0)), st.sampled_from(["spring", "guide"]),
       st.tuples(st.floats(-2, 2), st.floats(-2, 2)))
def test_force_and_motor_commands_stay_within_their_limits(x, y, z, max_force, mode, guide):
    clock = Clock()
    falcon = ScriptedFalcon(clock, position=lambda n: (x, y, z))
    try:
        encoders_of((x, y, z))
    except ValueError:
        return  # out of the Falcon's reach: nothing to simulate
    loop, _ = make(clock, falcon, mode=mode, max_force_N=max_force)
    loop.set_guide(guide)
    run_steps(loop, 5)
    s = loop.state()
    assert size(s.force_N) <= max_force * (1 + 1e-9)
    assert all(abs(m) <= MOTOR_LIMIT for c in falcon.commands for m in c.motors)
    assert loop.max_motor <= MOTOR_LIMIT


def test_bad_settings_are_refused():
    clock = Clock()
    with pytest.raises(ParameterError, match="max-force"):
        make(clock, max_force_N=9.5)
    with pytest.raises(ParameterError, match="--haptics 'hard'"):
        make(clock, mode="hard")


# -- the thread ------------------------------------------------------------------------------


def test_thread_ends_with_a_zero_force_packet():
    clock = Clock()
    falcon = ScriptedFalcon(clock)
    loop = HapticLoop(falcon, major_timeout_s=None, sleep=lambda s: time.sleep(0.0002),
                      clock=clock)
    with loop:
        deadline = time.monotonic() + 5
        while loop.state().replies < 50 and time.monotonic() < deadline:
            time.sleep(0.005)
        assert any(c.motors != (0, 0, 0) for c in falcon.commands)
    assert not loop.running
    assert falcon.commands[-1].motors == (0, 0, 0) and falcon.zeros_sent == 1
    assert loop.state().force_N == (0, 0, 0)


def test_an_exception_in_the_loop_zeroes_the_force_and_reaches_the_major_loop():
    clock = Clock()
    falcon = ScriptedFalcon(clock, fail_at=(40, RuntimeError("boom")))
    loop = HapticLoop(falcon, major_timeout_s=None, clock=clock, sleep=lambda s: None)
    loop.run()  # in this thread: returns once the error stopped it
    assert falcon.commands[-2].motors != (0, 0, 0)  # the spring was on
    assert falcon.commands[-1].motors == (0, 0, 0) and falcon.zeros_sent == 1
    with pytest.raises(DeviceError, match="haptic loop failed.*RuntimeError: boom") as e:
        loop.check()
    assert e.value.exit_code == EXIT_DEVICE


def test_device_lost_is_raised_as_it_is():
    clock = Clock()
    lost = DeviceLostError("Falcon 0 was unplugged")
    falcon = ScriptedFalcon(clock, fail_at=(10, lost))
    loop = HapticLoop(falcon, major_timeout_s=None, clock=clock, sleep=lambda s: None)
    loop.run()
    with pytest.raises(DeviceLostError) as e:
        loop.check()
    assert e.value is lost and e.value.exit_code == EXIT_DEVICE


def test_deadline_pacing_asks_for_the_rest_of_each_period():
    clock = Clock()  # every exchange takes 1 ms of the 2 ms period: sleeps of 1 ms
    falcon = ScriptedFalcon(clock, fail_at=(30, RuntimeError("end")))
    sleeps: list[float] = []

    def sleep(s: float) -> None:
        sleeps.append(s)
        clock.t += s

    loop = HapticLoop(falcon, rate_hz=500, major_timeout_s=None, clock=clock, sleep=sleep)
    loop.run()
    assert len(sleeps) == 29 and all(s == pytest.approx(0.001) for s in sleeps)
    assert loop.state().loop_hz == pytest.approx(500, rel=1e-6)
