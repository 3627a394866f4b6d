"""The Falcon input of the live loop, on the fake USB Falcon through the real driver.

These run the I/O thread in real time (a second or two each); they wait for conditions with a
generous deadline instead of asserting timings.
"""

from __future__ import annotations

import math
import time
from types import SimpleNamespace

import pytest

from swarmcli.device.falcon import fake
from swarmcli.device.falcon.codec import MOTOR_LIMIT
from swarmcli.device.falcon.input import (
    MOCK_HOMING_COMMANDS,
    FalconInput,
    HapticSettings,
    MockFalconInput,
    mock_buttons,
    mock_trajectory,
)
from swarmcli.device.falcon.kinematics import WORKSPACE_CENTRE_M
from swarmcli.device.falcon.transport import DeviceInfo
from swarmcli.errors import (
    EXIT_BAD_INPUT,
    EXIT_DEVICE,
    DeviceLostError,
    DeviceNotFoundError,
    DevicePermissionError,
    FirmwareError,
    ParameterError,
)

LIMIT = 0.5  # T/m
CX, CY, CZ = WORKSPACE_CENTRE_M


def wait_for(condition, timeout: float = 10.0, every: float = 0.01):
    """Poll ``condition()`` until it returns something true; fail after ``timeout`` s."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        value = condition()
        if value:
            return value
        time.sleep(every)
    raise AssertionError(f"condition not met within {timeout} s")


def test_mock_homes_starts_a_trial_steers_and_closes_with_zero_force():
    inp = MockFalconInput(LIMIT)
    commands: list[str] = []
    with inp:
        assert inp.firmware.startswith("loaded") and inp.kind == "mock"
        device = inp._backend.devices[0]
        assert device.uploads  # the synthetic image went through the real upload path

        def toggled():
            gradient, cmds = inp.poll()
            if not inp.loop.state().homed:
                assert gradient == (0.0, 0.0)
            commands.extend(cmds)
            return "toggle" in commands

        wait_for(toggled)
        assert commands == ["toggle"]
        state = inp.loop.state()
        assert state.homed and state.replies > MOCK_HOMING_COMMANDS

        def steering():
            gradient, _ = inp.poll()
            return gradient if math.hypot(*gradient) > 0.3 * LIMIT else None

        gx, gy = wait_for(steering)
        assert gy > 0 and gx > 0 and math.hypot(gx, gy) <= LIMIT  # up and to the right
        raw = inp.raw_input()
        assert all(math.isfinite(v) for v in raw.position_m)
        assert raw.position_m[1] > CY + 0.01  # the grip is up
        force = math.sqrt(sum(f * f for f in raw.force_N))
        assert 0.5 < force <= 4.0 and raw.force_N[1] < 0  # the spring pulls it back down
    last = device.commands[-1]
    assert last.motors == (0, 0, 0)
    assert all(abs(m) <= MOTOR_LIMIT for c in device.commands for m in c.motors)
    assert any(c.motors != (0, 0, 0) for c in device.commands)
    assert not inp.loop.running


def test_falcon_input_honours_swarm_usb_backend(monkeypatch):
    monkeypatch.setenv("SWARM_USB_BACKEND", "swarmcli.device.falcon.fake:running_backend")
    inp = FalconInput(LIMIT, HapticSettings(mode="off"))
    inp.preflight()
    with inp:
        assert inp.firmware == "running"
        state = wait_for(lambda: inp.poll() and inp.loop.state().replies > 50 and
                         inp.loop.state())
        assert state.homed and math.dist(state.position_m[:2], (CX, CY)) == pytest.approx(
            0.02, abs=2e-3)  # the running fake circles 2 cm round the centre
        assert "FAKE0001" in inp.describe() and "forces off" in inp.describe()


def test_selecting_a_falcon_by_serial_or_index():
    backend = fake.get_backend(devices=2, serials=("A1", "B2"), firmware_running=True,
                               homed=True)
    with FalconInput(LIMIT, HapticSettings(falcon="B2"), backend=backend) as inp:
        assert inp.falcon.info.serial == "B2"
    with FalconInput(LIMIT, HapticSettings(falcon="1"), backend=backend) as inp:
        assert inp.falcon.info.index == 1


def info(index=0, serial="S1", accessible=True) -> DeviceInfo:
    return DeviceInfo(index, serial, 1, 4, "FALCON HAPTIC", accessible)


def test_preflight_reports_a_missing_or_forbidden_falcon_before_the_session():
    inp = FalconInput(LIMIT)
    inp.preflight(lambda: [info()])  # there: nothing raised
    with pytest.raises(DeviceNotFoundError, match="no Novint Falcon found") as e:
        inp.preflight(lambda: [])
    assert e.value.exit_code == EXIT_DEVICE
    with pytest.raises(DeviceNotFoundError, match="with serial 'X9'"):
        FalconInput(LIMIT, HapticSettings(falcon="X9")).preflight(lambda: [info()])
    with pytest.raises(DeviceNotFoundError, match="with index 2"):
        FalconInput(LIMIT, HapticSettings(falcon="2")).preflight(lambda: [info()])
    with pytest.raises(DevicePermissionError, match='ATTRS{idVendor}=="0403"'):
        inp.preflight(lambda: [info(accessible=False)])


def test_permission_denied_shows_the_udev_rule():
    backend = fake.get_backend(permission_denied=True)
    with pytest.raises(DevicePermissionError, match="udev") as e:
        FalconInput(LIMIT, backend=backend).__enter__()
    assert "\n" not in str(e.value) and e.value.exit_code == EXIT_DEVICE


def test_no_firmware_and_no_file_names_both_ways_to_give_it(monkeypatch):
    monkeypatch.delenv("SWARM_FALCON_FIRMWARE", raising=False)
    with pytest.raises(FirmwareError, match="--firmware PATH or SWARM_FALCON_FIRMWARE") as e:
        FalconInput(LIMIT, backend=fake.get_backend()).__enter__()
    assert e.value.exit_code == EXIT_BAD_INPUT


def test_firmware_file_is_loaded_when_none_runs(tmp_path):
    from swarmcli.device.falcon.firmware import synthetic_image

    image = tmp_path / "fw.bin"
    image.write_bytes(synthetic_image(words=16))
    backend = fake.get_backend(homed=True)
    with FalconInput(LIMIT, HapticSettings(firmware=str(image)), backend=backend) as inp:
        assert inp.firmware == "loaded"
        assert backend.devices[0].uploads[-1] == image.read_bytes()


def test_unplug_surfaces_as_device_lost_and_the_thread_stops():
    backend = fake.get_backend(firmware_running=True, homed=True, unplug_after=400)
    inp = FalconInput(LIMIT, backend=backend)
    with inp:
        def lost():
            try:
                inp.poll()
            except DeviceLostError as e:
                return e
            return None

        error = wait_for(lost)
        assert error.exit_code == EXIT_DEVICE and "\n" not in str(error)
        assert not inp.loop.running
    assert inp.falcon.lost


def test_an_exception_in_the_loop_stops_it_with_a_zero_force_packet(monkeypatch):
    backend = fake.get_backend(firmware_running=True, homed=True,
                               trajectory=lambda t: (CX + 0.03, CY, CZ))
    inp = FalconInput(LIMIT, backend=backend)
    with inp:
        loop = inp.loop
        wait_for(lambda: inp.poll() and loop.state().force_N != (0.0, 0.0, 0.0))
        original = loop._render

        def broken(p, guide):
            if loop.replies > 200:
                raise ZeroDivisionError("injected")
            return original(p, guide)

        monkeypatch.setattr(loop, "_render", broken)
        wait_for(lambda: not loop.running)
        device = backend.devices[0]
        assert device.commands[-1].motors == (0, 0, 0)
        assert any(c.motors != (0, 0, 0) for c in device.commands)
        with pytest.raises(Exception, match="haptic loop failed.*ZeroDivisionError") as e:
            inp.poll()
        assert e.value.exit_code == EXIT_DEVICE


class Upward:
    """An autopilot that always asks for the full gradient straight up."""

    def reset(self, raster, goal, limit):
        self.limit = limit

    def command(self, t_s, positions, status):
        return (0.0, self.limit)


def sim(t: float, finished: bool = False):
    return SimpleNamespace(raster=None, goal="o4", time_s=t, finished=finished, positions=None,
                           status=None, params=SimpleNamespace(gradient_limit_T_per_m=LIMIT))


def test_guide_pulls_toward_the_autopilot_only_while_the_trial_advances(monkeypatch):
    import swarmcli.core.control.autopilots as control

    monkeypatch.setattr(control, "make_controller", lambda name: Upward())
    backend = fake.get_backend(firmware_running=True, homed=True)  # grip still at the centre
    with FalconInput(LIMIT, HapticSettings(mode="guide"), backend=backend) as inp:
        trial = sim(0.0)
        inp.observe(trial)
        assert inp.loop._guide == (0.0, 1.0)
        state = wait_for(lambda: inp.poll() and inp.loop.state().force_N[1] > 0.5 and
                         inp.loop.state())
        assert abs(state.force_N[0]) < 0.05 and state.force_N[1] <= 4.0  # pulled up
        inp.observe(trial)  # the same time again: stopped or paused, only the spring
        assert inp.loop._guide == (0.0, 0.0)
        trial.time_s = 0.05
        inp.observe(trial)
        assert inp.loop._guide == (0.0, 1.0)
        inp.observe(sim(3.0, finished=True))
        assert inp.loop._guide == (0.0, 0.0)


def test_settings_are_checked():
    with pytest.raises(ParameterError, match="max-force"):
        HapticSettings(max_force_N=9.5)
    with pytest.raises(ParameterError, match="--haptics"):
        HapticSettings(mode="strong")
    assert HapticSettings(falcon="3").selector() == (3, None)
    assert HapticSettings(falcon="FAKE0002").selector() == (0, "FAKE0002")


def test_mock_script_presses_then_moves():
    assert mock_buttons(0.2) == 0 and mock_buttons(0.7) == 4 and mock_buttons(1.0) == 0
    assert mock_trajectory(0.5) == WORKSPACE_CENTRE_M
    x, y, _ = mock_trajectory(3.0)
    assert x > CX and y > CY + 0.02
