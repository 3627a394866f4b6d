"""``swarm steer`` live, end to end: in a pseudo-terminal, and with stdout piped."""

from __future__ import annotations

import fcntl
import os
import re
import select
import struct
import subprocess
import sys
import termios
import time

import numpy as np
import pytest

from swarmcli.replay.reader import LogReader

ARGS = ["steer", "--input", "constant:500,0", "--duration", "3"]


def run_in_pty(args: list[str], cols: int = 100, rows: int = 30, timeout: float = 120.0,
               keys: list[tuple[str, bytes]] = ()):
    """Run swarm with stdin, stdout and stderr on a pty; return (exit code, output bytes).

    keys: (text to wait for in the output, bytes to type then), in order.
    """
    master, slave = os.openpty()
    fcntl.ioctl(slave, termios.TIOCSWINSZ, struct.pack("HHHH", rows, cols, 0, 0))
    env = dict(os.environ, TERM="xterm-256color", COLUMNS=str(cols), LINES=str(rows))
    proc = subprocess.Popen([sys.executable, "-m", "swarmcli", *args], stdin=slave,
                            stdout=slave, stderr=slave, env=env, close_fds=True,
                            start_new_session=True)
    os.close(slave)
    out = bytearray()
    deadline = time.monotonic() + timeout
    pending = list(keys)
    try:
        while time.monotonic() < deadline:
            if pending and pending[0][0].encode() in out:
                os.write(master, pending.pop(0)[1])
                out += b"\0"  # the same text later on does not trigger the next key
                time.sleep(0.05)
            ready, _, _ = select.select([master], [], [], 0.2)
            if ready:
                try:
                    chunk = os.read(master, 65536)
                except OSError:  # EIO: the child closed the terminal
                    break
                if not chunk:
                    break
                out += chunk
            elif proc.poll() is not None:
                break
        code = proc.wait(timeout=max(1.0, deadline - time.monotonic()))
    finally:
        os.close(master)
        if proc.poll() is None:
            proc.kill()
    return code, bytes(out)


def test_live_session_in_a_terminal_shows_the_view_and_logs(tmp_path):
    log = tmp_path / "live.h5"
    code, out = run_in_pty([*ARGS, "--log", str(log)])
    text = out.decode("utf-8", "replace")
    assert code == 0, text[-2000:]
    assert "\x1b[" in text  # a full-screen view, with escape codes
    assert re.search("[\u2801-\u28ff]", text)  # braille canvas cells
    assert "mT/m" in text and "trial" in text.lower()
    assert "1 trial, " in text and "trial 1: " in text  # the summary after the view
    with LogReader(log) as r:
        assert r.closed_cleanly and r.attrs["mode"] == "live"
        assert 55 <= r.frames <= 62  # 3 s at 20 Hz, plus the start frame
        assert r.summary["duration_s"] == pytest.approx(3.0, abs=0.06)
    check = subprocess.run([sys.executable, "-m", "swarmcli", "check", str(log)],
                           capture_output=True, text=True, timeout=60)
    assert check.returncode == 0, check.stdout + check.stderr


def test_live_session_with_stdout_piped_prints_plain_lines(tmp_path):
    log = tmp_path / "piped.h5"
    proc = subprocess.run([sys.executable, "-m", "swarmcli", *ARGS, "--log", str(log)],
                          stdin=subprocess.DEVNULL, capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr
    assert "\x1b" not in proc.stdout and "\x1b" not in proc.stderr
    lines = [ln for ln in proc.stdout.splitlines() if ln.strip()]
    status = [ln for ln in lines if "mT/m" in ln]
    assert 2 <= len(status) <= 6  # about one a second over 3 s
    assert lines[-1].startswith("  trial 1: ")
    with LogReader(log) as r:
        assert r.closed_cleanly and 55 <= r.frames <= 62


def test_keyboard_session_in_a_terminal(tmp_path):
    """The default input on a terminal is the keyboard: space starts trial 1, arrows steer,
    space stops it, q quits; the log holds the trial and the commanded gradient."""
    log = tmp_path / "keys.h5"
    right = b"\x1b[C"
    code, out = run_in_pty(
        ["steer", "--duration", "30", "--particles", "50", "--log", str(log)],
        keys=[("press space", b" "), ("running", right * 3), ("running", right * 5),
              ("running", b" "), ("stopped", b"q")])
    text = out.decode("utf-8", "replace")
    assert code == 0, text[-2000:]
    assert "input keyboard" in text
    with LogReader(log) as r:
        assert r.closed_cleanly and r.attrs["input_kind"] == "keyboard"
        assert [t["trial"] for t in r.trials] == [1]
        assert r.trials[0]["stop_reason"].startswith("stopped by the operator")
        gradient = np.array([r.frame(i).gradient_mT_per_m for i in range(r.frames)])
        assert (gradient[:, 0] > 0).any() and np.allclose(gradient[:, 1], 0)


def test_sigterm_gives_the_terminal_back_and_closes_the_log(tmp_path):
    """SIGTERM during a live keyboard session: exit 143, the view leaves the alternate screen
    and shows the cursor, the keyboard's cbreak mode is undone, the log is closed cleanly."""
    import signal

    log = tmp_path / "term.h5"
    master, slave = os.openpty()
    fcntl.ioctl(slave, termios.TIOCSWINSZ, struct.pack("HHHH", 30, 100, 0, 0))
    before = termios.tcgetattr(slave)
    env = dict(os.environ, TERM="xterm-256color")
    proc = subprocess.Popen([sys.executable, "-m", "swarmcli", "steer", "--particles", "50",
                             "--log", str(log)], stdin=slave, stdout=slave, stderr=slave,
                            env=env, close_fds=True, start_new_session=True)
    out = bytearray()
    deadline = time.monotonic() + 120
    sent = False
    while time.monotonic() < deadline:
        ready, _, _ = select.select([master], [], [], 0.2)
        if ready:
            try:
                chunk = os.read(master, 65536)
            except OSError:
                break
            if not chunk:
                break
            out += chunk
        if not sent and b"press space" in out:
            os.write(master, b" ")
            time.sleep(0.5)
            proc.send_signal(signal.SIGTERM)
            sent = True
        if proc.poll() is not None and not ready:
            break
    code = proc.wait(timeout=30)
    after = termios.tcgetattr(slave)
    os.close(master)
    os.close(slave)
    assert sent and code == 143, out.decode("utf-8", "replace")[-1500:]
    tail = bytes(out[out.rfind(b"\x1b[?1049h"):])
    assert b"\x1b[?1049l" in tail and b"\x1b[?25h" in tail  # alternate screen left, cursor on
    assert after[3] & termios.ECHO and after[3] & termios.ICANON
    assert after[3] == before[3]
    with LogReader(log) as r:
        assert r.closed_cleanly and r.summary["close_reason"] == "SIGTERM"


def test_falcon_session_in_a_terminal_also_takes_key_commands(tmp_path):
    """With the mock Falcon on a terminal the grip steers and its button starts the trial;
    the keyboard's q still ends the session (the grip has no quit button)."""
    log = tmp_path / "mock.h5"
    code, out = run_in_pty(
        ["steer", "--input", "mock", "--trials", "5", "--duration", "30", "--particles", "50",
         "--log", str(log)],
        keys=[("running", b"q")])
    text = out.decode("utf-8", "replace")
    assert code == 0, text[-2000:]
    assert "q quit" in text  # the view's help names the keys that work with a Falcon
    with LogReader(log) as r:
        assert r.closed_cleanly and r.attrs["input_kind"] == "mock"
        assert [t["trial"] for t in r.trials] == [1]
        assert r.trials[0]["stop_reason"] == "stopped: quit"
        assert np.isfinite(r.frame(r.frames - 1).device_position_m).all()


def test_the_simulated_operator_steers_a_live_session(tmp_path):
    """swarm steer --input autopilot:operator plays in the view, live, and its log holds the
    person's commands (within the limit, not the expert's: late and trembling)."""
    log = tmp_path / "operator.h5"
    code, out = run_in_pty(["steer", "--input", "autopilot:operator", "--duration", "2",
                            "--log", str(log)])
    text = out.decode("utf-8", "replace")
    assert code == 0, text[-2000:]
    assert re.search("[\u2801-\u28ff]", text) and "trial 1: " in text
    with LogReader(log) as r:
        assert r.closed_cleanly and r.attrs["input_kind"] == "autopilot"
        g = np.concatenate([b["gradient"] for _, b in r.blocks(names=("gradient",))])
    size = np.hypot(g[:, 0], g[:, 1])
    assert size.max() <= 500 * (1 + 1e-9) and size[1:].max() > 100
    assert len(np.unique(np.round(g[1:], 6), axis=0)) > 10  # a hand, not a few fixed pushes
