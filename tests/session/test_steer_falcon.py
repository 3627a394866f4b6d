"""``swarm steer`` with a Falcon, end to end in a subprocess: the mock, an unplug, bad options.

The unplug and permission cases use ``--input falcon`` with SWARM_USB_BACKEND naming a backend
module written into a temporary folder (outside the project), as a user would inject their own.
"""

from __future__ import annotations

import math
import os
import signal
import subprocess
import sys
import textwrap
from types import SimpleNamespace

import numpy as np
import pytest

from swarmcli.replay.reader import LogReader

STEER = [sys.executable, "-m", "swarmcli", "steer", "--particles", "50"]

BACKENDS = textwrap.dedent("""
    from swarmcli.device.falcon import fake
    from swarmcli.device.falcon.input import mock_buttons, mock_trajectory

    def unplugging():  # the mock operator, then the cable is pulled 2.5 s in
        return fake.get_backend(firmware_running=True, trajectory=mock_trajectory,
                                buttons=mock_buttons, homing_after=300, unplug_after=2500)

    def forbidden():
        return fake.get_backend(permission_denied=True)

    def none():
        return fake.get_backend(devices=0)
""")


def run(args: list[str], tmp_path, backend: str | None = None, timeout: float = 120):
    env = dict(os.environ)
    env.pop("SWARM_FALCON_FIRMWARE", None)
    env.pop("SWARM_USB_BACKEND", None)
    if backend is not None:
        (tmp_path / "outside_backends.py").write_text(BACKENDS)
        env["PYTHONPATH"] = os.pathsep.join([str(tmp_path), env.get("PYTHONPATH", "")])
        env["SWARM_USB_BACKEND"] = f"outside_backends:{backend}"
    return subprocess.run([*STEER, *args], stdin=subprocess.DEVNULL, capture_output=True,
                          text=True, timeout=timeout, env=env)


def device_columns(r: LogReader):
    frames = [r.frame(i) for i in range(r.frames)]
    return (np.array([f.device_position_m for f in frames]),
            np.array([f.device_buttons for f in frames]),
            np.array([f.device_force_N for f in frames]),
            np.array([f.gradient_mT_per_m for f in frames]))


@pytest.mark.slow
def test_mock_session_records_the_grip(tmp_path):
    log = tmp_path / "mock.h5"
    proc = run(["--input", "mock", "--duration", "3", "--log", str(log)], tmp_path)
    assert proc.returncode == 0, proc.stderr
    assert "input mock (as asked)" in proc.stderr and "firmware loaded" in proc.stderr
    assert proc.stdout.splitlines()[-1].startswith("  trial 1: ")  # the button started it
    with LogReader(log) as r:
        assert r.closed_cleanly and r.attrs["input_kind"] == "mock"
        assert [t["trial"] for t in r.trials] == [1]
        assert r.summary["duration_s"] == pytest.approx(3.0, abs=0.06)
        position, buttons, force, gradient = device_columns(r)
    # frame 0 is the trial's start state, before any input; every later frame has the grip
    assert np.isfinite(position[1:]).all() and np.isfinite(force[1:]).all()
    assert (np.abs(position[1:, :2]) < 0.06).all()
    assert ((position[1:, 2] > 0.08) & (position[1:, 2] < 0.17)).all()
    assert (buttons[1:4] & 4).any()  # the centre button that started the trial, still held
    size = np.linalg.norm(force[1:], axis=1)
    # the spring, within the limit; a frame may show zero force where a watchdog fired on a
    # loaded machine (the I/O thread or the major loop stalled), but most frames render it
    assert size.max() <= 4.0 + 1e-5 and np.median(size[-10:]) > 0.5
    rendered = size[-10:] > 0.5
    assert (force[-10:][rendered, 1] < 0).all() and (position[-10:, 1] > 0.02).all()  # pulled down
    g = np.hypot(gradient[-10:, 0], gradient[-10:, 1])
    assert ((g > 100) & (g <= 500 + 1e-9)).all() and (gradient[-10:, 1] > 0).all()


def test_unplug_ends_the_session_with_device_lost_and_exit_3(tmp_path):
    log = tmp_path / "unplug.h5"
    proc = run(["--input", "falcon", "--duration", "10", "--log", str(log)], tmp_path,
               backend="unplugging")
    assert proc.returncode == 3, proc.stderr
    errors = [ln for ln in proc.stderr.splitlines() if "error" in ln.lower()]
    assert len(errors) == 1 and errors[0].startswith("swarm: error: ")
    assert "disappeared" in errors[0] or "lost" in errors[0]
    assert "Traceback" not in proc.stderr
    with LogReader(log) as r:
        kinds = [e.kind for e in r.events()]
        assert "device-lost" in kinds and kinds[-1] == "close"
        assert r.trials[0]["stop_reason"] == "device lost"
        assert 0.5 < r.summary["duration_s"] < 3.0
        position, _, force, _ = device_columns(r)
        assert np.isfinite(position[1:]).all() and np.isfinite(force[1:]).all()


def test_permission_denied_is_one_line_with_the_udev_rule_and_no_log(tmp_path):
    log = tmp_path / "never.h5"
    proc = run(["--input", "falcon", "--log", str(log)], tmp_path, backend="forbidden")
    assert proc.returncode == 3
    (line,) = [ln for ln in proc.stderr.splitlines() if ln.startswith("swarm: error:")]
    assert 'ATTRS{idVendor}=="0403"' in line and "udev" in line
    assert not log.exists()


def test_no_falcon_connected_fails_before_the_session(tmp_path):
    proc = run(["--input", "falcon", "--no-log"], tmp_path, backend="none")
    assert proc.returncode == 3 and "no Novint Falcon found" in proc.stderr


def test_max_force_above_9_newtons_is_refused(tmp_path):
    proc = run(["--input", "mock", "--max-force", "9.5", "--no-log"], tmp_path)
    assert proc.returncode == 2
    (line,) = proc.stderr.strip().splitlines()
    assert "max-force" in line and "9" in line
    proc = run(["--input", "mock", "--haptics", "firm", "--no-log"], tmp_path)
    assert proc.returncode == 2 and "--haptics 'firm'" in proc.stderr


def test_without_input_a_connected_falcon_is_chosen_and_said_why():
    from swarmcli.device.chooser import choose_input

    settings = None  # no --input given
    assert choose_input(settings, False, find=lambda: [SimpleNamespace()]) == (
        "falcon", "no --input given; 1 Falcon connected")
    spec, why = choose_input(settings, True, find=lambda: [])
    assert spec == "keyboard" and "no Falcon found" in why and "terminal" in why
    spec, why = choose_input(settings, False, find=lambda: [])
    assert spec == "none" and "not a terminal" in why

    def no_libusb():
        from swarmcli.errors import DeviceError

        raise DeviceError("no USB backend: pyusb found no libusb library")

    spec, why = choose_input(settings, True, find=no_libusb)
    assert spec == "keyboard" and "no libusb" in why
    assert choose_input("mock", True, find=no_libusb) == ("mock", "as asked")


def test_falcon_inputs_take_no_argument():
    from swarmcli.device.chooser import make_input
    from swarmcli.errors import InputSpecError

    with pytest.raises(InputSpecError, match="--falcon"):
        make_input("falcon:1", 0.5)
    source = make_input("mock", 0.5)
    assert source.interactive and source.kind == "mock" and source.default_trials == 1
    assert math.isclose(source.peak_T_per_m, 0.5)


TRACING = textwrap.dedent("""
    import os

    from swarmcli.device.falcon import fake, fake_dsp
    from swarmcli.device.falcon.input import mock_buttons, mock_trajectory

    _trace = open(os.environ["SWARM_TEST_FORCE_TRACE"], "a", buffering=1)
    _answer = fake_dsp.FakeFalcon._answer

    def _traced(self, cmd):  # every motor command the device takes, a line each, at once
        _trace.write("%d %d %d\\n" % tuple(cmd.motors))
        return _answer(self, cmd)

    fake_dsp.FakeFalcon._answer = _traced

    def tracing():  # the mock operator's grip: the spring pulls it, so forces are not zero
        return fake.get_backend(firmware_running=True, trajectory=mock_trajectory,
                                buttons=mock_buttons, homing_after=300)
""")


def _as_in_a_terminal() -> None:
    """The child's SIGINT and SIGHUP at their defaults, as in a terminal (a background job
    ignores SIGINT, and nohup SIGHUP; swarm keeps an ignored signal ignored)."""
    for s in (signal.SIGINT, signal.SIGHUP):
        signal.signal(s, signal.SIG_DFL)


@pytest.mark.slow
@pytest.mark.parametrize("signum, code, phase", [(15, 143, "trial"), (2, 130, "trial"),
                                                 (1, 129, "trial"), (15, 143, "warm-up")])
def test_a_signal_during_a_falcon_session_leaves_its_force_zero_last(tmp_path, signum, code,
                                                                     phase):
    """SIGTERM, Ctrl-C or a closed terminal while the Falcon renders the spring in a trial,
    or while the kernels compile (an empty numba cache) with the device open: the process
    exits with the signal's code, and the last motor command the device took is zero."""
    import time

    trace = tmp_path / "forces.txt"
    (tmp_path / "outside_backends.py").write_text(TRACING)
    env = dict(os.environ)
    env.pop("SWARM_FALCON_FIRMWARE", None)
    env["PYTHONPATH"] = os.pathsep.join([str(tmp_path), env.get("PYTHONPATH", "")])
    env["SWARM_USB_BACKEND"] = "outside_backends:tracing"
    env["SWARM_TEST_FORCE_TRACE"] = str(trace)
    if phase == "warm-up":
        env["NUMBA_CACHE_DIR"] = str(tmp_path / "numba")  # empty: the compile takes seconds
    proc = subprocess.Popen([*STEER, "--input", "falcon", "--duration", "30", "--no-log"],
                            stdin=subprocess.DEVNULL, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, env=env,
                            preexec_fn=_as_in_a_terminal)
    try:
        deadline = time.monotonic() + 90
        pushed = 0
        while time.monotonic() < deadline and pushed < 200:  # the spring rendered a while
            time.sleep(0.2)
            if trace.exists():
                lines = trace.read_text().splitlines()
                if phase == "warm-up" and len(lines) >= 300:  # the device runs, the compile too
                    break
                pushed = sum(1 for line in lines
                             if line.strip() and line.split() != ["0", "0", "0"])
        assert phase == "warm-up" or pushed >= 200, "the spring never pushed"
        proc.send_signal(signum)
        _, err = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.communicate()
    assert proc.returncode == code, err
    assert "Traceback" not in err
    last = trace.read_text().splitlines()[-1].split()
    assert last == ["0", "0", "0"], (last, err[-400:])
