"""Keyboard input: byte decoding, the held-keys model, cbreak mode and a live pseudo-terminal."""

from __future__ import annotations

import io
import math
import os
import select
import subprocess
import sys
import termios
import textwrap
import time
from pathlib import Path

import pytest

from swarmcli.device.key_source import cbreak
from swarmcli.device.keyboard import KeyboardInput, KeyDecoder
from swarmcli.errors import DeviceError, ParameterError

REPO = Path(__file__).resolve().parents[2]
LFLAGS = termios.ECHO | termios.ICANON

# -- decoder ------------------------------------------------------------------------------------

SINGLE = [
    (b"\x1b[A", "up"), (b"\x1b[B", "down"), (b"\x1b[C", "right"), (b"\x1b[D", "left"),
    (b"\x1bOA", "up"), (b"\x1bOB", "down"), (b"\x1bOC", "right"), (b"\x1bOD", "left"),
    (b"\x1b[1;2A", "up"),  # shift+arrow still steers
    (b"w", "up"), (b"W", "up"), (b"s", "down"), (b"S", "down"),
    (b"a", "left"), (b"A", "left"), (b"d", "right"), (b"D", "right"),
    (b"+", "more"), (b"=", "more"), (b"-", "less"), (b"_", "less"),
    (b" ", "toggle"), (b"r", "reset"), (b"R", "reset"), (b"p", "pause"), (b"P", "pause"),
    (b"q", "quit"), (b"Q", "quit"), (b"m", "marker"), (b"M", "marker"),
]


@pytest.mark.parametrize(("data", "key"), SINGLE)
def test_each_key_decodes_whole_and_byte_by_byte(data, key):
    assert KeyDecoder().feed(data) == [key]
    dec = KeyDecoder()
    got = [k for i in range(len(data)) for k in dec.feed(data[i : i + 1])]
    assert got == [key]
    assert not dec.pending


def test_split_escape_waits_for_the_rest():
    dec = KeyDecoder()
    assert dec.feed(b"\x1b") == []
    assert dec.pending
    assert dec.feed(b"[") == []
    assert dec.feed(b"Aq") == ["up", "quit"]


@pytest.mark.parametrize(
    "junk",
    [b"\x1b[H", b"\x1b[3~", b"\x1b[15~", b"\x1b[1;5P", b"\x1bOP", b"\x1bx", b"\x1b[200~",
     b"x", b"1", b"\t", b"\r", b"\x00", b"\x7f", b"\xc3\xa9"],
)
def test_unknown_bytes_and_sequences_are_dropped_whole(junk):
    assert KeyDecoder().feed(junk + b"q") == ["quit"]
    dec = KeyDecoder()
    got = [k for i in range(len(junk)) for k in dec.feed(junk[i : i + 1])]
    assert got + dec.feed(b"q") == ["quit"]  # never a stray "[", "~" or digit as a key


def test_lone_escape_is_dropped_by_flush():
    dec = KeyDecoder()
    assert dec.feed(b"\x1b") == []
    assert dec.flush() == []
    assert not dec.pending
    assert dec.feed(b"[A") == ["left"]  # after the flush "[" is junk, "A" is plain a/A
    assert dec.feed(b"\x1b\x1b[B") == ["down"]  # ESC ESC: the first is a lone ESC


def test_broken_sequence_restarts_at_the_next_escape():
    assert KeyDecoder().feed(b"\x1b[1\x1b[C") == ["right"]
    assert KeyDecoder().feed(b"\x1bO\x1bOD") == ["left"]


def test_mixed_stream_in_odd_chunks():
    stream = b"w\x1b[C+ \x1bOD\x1b[5~-rpmq\x1b[Bxd"
    expected = ["up", "right", "more", "toggle", "left", "less", "reset", "pause", "marker",
                "quit", "down", "right"]
    assert KeyDecoder().feed(stream) == expected
    for size in (1, 2, 3, 5):
        dec = KeyDecoder()
        got = [k for i in range(0, len(stream), size) for k in dec.feed(stream[i : i + size])]
        assert got == expected, size


# -- the held-keys model (injected clock) -----------------------------------------------------

LIMIT = 0.5  # T/m


def make(**kw):
    return KeyboardInput(LIMIT, clock=lambda: 0.0, **kw)


def test_press_right_gives_plus_x_at_the_magnitude():
    kb = make()
    assert kb.magnitude_T_per_m == pytest.approx(0.25)
    assert kb.peak_T_per_m == LIMIT
    assert kb.poll(now=0.0) == ((0.0, 0.0), [])
    kb.feed(b"\x1b[C", now=1.0)
    (gx, gy), cmds = kb.poll(now=1.05)
    assert (gx, gy) == pytest.approx((0.25, 0.0)) and cmds == []
    kb.feed(b"a", now=2.0)
    assert kb.poll(now=2.0)[0] == pytest.approx((-0.25, 0.0))
    kb.feed(b"s", now=3.0)
    assert kb.poll(now=3.0)[0] == pytest.approx((0.0, -0.25))


def test_up_and_right_give_45_degrees_at_the_magnitude():
    kb = make()
    kb.feed(b"\x1b[A", now=0.0)
    kb.feed(b"d", now=0.02)
    (gx, gy), _ = kb.poll(now=0.1)
    assert math.hypot(gx, gy) == pytest.approx(0.25)
    assert math.degrees(math.atan2(gy, gx)) == pytest.approx(45.0)


def test_opposite_keys_cancel():
    kb = make()
    kb.feed(b"wsd", now=0.0)
    assert kb.poll(now=0.1)[0] == pytest.approx((0.25, 0.0))
    kb.feed(b"a", now=0.2)
    assert kb.poll(now=0.3)[0] == (0.0, 0.0)


def test_first_press_lasts_hold_s_only():
    kb = make(hold_s=0.6)
    kb.feed(b"d", now=10.0)
    assert kb.poll(now=10.59)[0] == pytest.approx((0.25, 0.0))
    assert kb.poll(now=10.61)[0] == (0.0, 0.0)


def test_auto_repeat_keeps_it_held_and_release_drops_it():
    kb = make(hold_s=0.6, repeat_hold_s=0.15)
    kb.feed(b"\x1b[C", now=0.0)
    t = 0.5  # auto-repeat delay, then a repeat every 40 ms
    while t < 3.0:
        kb.feed(b"\x1b[C", now=t)
        assert kb.poll(now=t + 0.02)[0] == pytest.approx((0.25, 0.0))
        t += 0.04
    last = t - 0.04
    assert kb.poll(now=last + 0.14)[0] == pytest.approx((0.25, 0.0))  # still within repeat_hold_s
    assert kb.poll(now=last + 0.16)[0] == (0.0, 0.0)  # released: no repeat for repeat_hold_s


def test_a_new_press_after_release_lasts_hold_s_again():
    kb = make(hold_s=0.6, repeat_hold_s=0.15)
    kb.feed(b"w", now=0.0)
    kb.feed(b"w", now=0.5)  # repeat: held until 0.65
    kb.feed(b"w", now=0.9)  # released at 0.65, so this is a fresh press: held until 1.5
    assert kb.poll(now=1.45)[0] == pytest.approx((0.0, 0.25))
    assert kb.poll(now=1.55)[0] == (0.0, 0.0)


def test_plus_minus_change_the_magnitude_and_clamp():
    kb = make(start_fraction=0.5, step_fraction=0.1)
    kb.feed(b"+")
    assert kb.magnitude_T_per_m == pytest.approx(0.30)
    kb.feed(b"++++++++")  # past the limit
    assert kb.magnitude_T_per_m == LIMIT
    kb.feed(b"d", now=0.0)
    assert kb.poll(now=0.1)[0] == pytest.approx((LIMIT, 0.0))
    kb.feed(b"-" * 9)
    assert kb.magnitude_T_per_m == pytest.approx(0.05)
    kb.feed(b"-_-")
    assert kb.magnitude_T_per_m == 0.0  # exactly zero, not a rounding residue
    assert kb.poll(now=0.2) == ((0.0, 0.0), [])
    kb.feed(b"=")
    assert kb.magnitude_T_per_m == pytest.approx(0.05)
    kb.magnitude_T_per_m = 7.0
    assert kb.magnitude_T_per_m == LIMIT


def test_commands_come_back_in_order_once():
    kb = make()
    kb.feed(b" m\x1b[Ap")
    kb.feed(b"rq", now=0.1)
    grad, cmds = kb.poll(now=0.2)
    assert cmds == ["toggle", "marker", "pause", "reset", "quit"]
    assert grad == pytest.approx((0.0, 0.25))  # "+", "-" and directions are not commands
    assert kb.poll(now=0.3)[1] == []


def test_default_clock_is_used_without_now():
    now = [5.0]
    kb = KeyboardInput(LIMIT, clock=lambda: now[0])
    kb.feed(b"d")
    now[0] = 5.5
    assert kb.poll()[0] == pytest.approx((0.25, 0.0))
    now[0] = 5.7
    assert kb.poll()[0] == (0.0, 0.0)


@pytest.mark.parametrize(
    "kw",
    [dict(limit_T_per_m=0.0), dict(limit_T_per_m=math.nan), dict(hold_s=0),
     dict(repeat_hold_s=-1), dict(start_fraction=1.5), dict(step_fraction=0.0)],
)
def test_bad_parameters(kw):
    args = dict(limit_T_per_m=LIMIT) | kw
    with pytest.raises(ParameterError) as e:
        KeyboardInput(args.pop("limit_T_per_m"), **args)
    assert "\n" not in str(e.value) and "allowed" in str(e.value)


# -- the terminal ----------------------------------------------------------------------------


def test_not_a_terminal_is_a_one_line_device_error(monkeypatch):
    r, w = os.pipe()
    try:
        with pytest.raises(DeviceError) as e, cbreak(r):
            pass
        msg = str(e.value)
        assert "needs a terminal" in msg and "none" in msg and "\n" not in msg
        with pytest.raises(DeviceError), KeyboardInput(LIMIT, fd=r):
            pass
    finally:
        os.close(r)
        os.close(w)
    monkeypatch.setattr(sys, "stdin", io.StringIO())  # no fileno()
    with pytest.raises(DeviceError, match="needs a terminal"), KeyboardInput(LIMIT):
        pass


def read_until(fd: int, marker: bytes, out: bytes = b"", timeout_s: float = 3.0) -> bytes:
    """Read from fd onto out until marker appears in it; fail after timeout_s."""
    deadline = time.monotonic() + timeout_s
    while marker not in out:
        left = deadline - time.monotonic()
        if left <= 0 or not select.select([fd], [], [], left)[0]:
            raise AssertionError(f"timed out waiting for {marker!r}; got {out!r}")
        try:
            chunk = os.read(fd, 4096)
        except OSError:  # EIO: the other side closed
            chunk = b""
        if not chunk:
            raise AssertionError(f"closed before {marker!r}; got {out!r}")
        out += chunk
    return out


@pytest.fixture
def pty_pair():
    master, slave = os.openpty()
    yield master, slave
    os.close(master)
    os.close(slave)


def test_cbreak_sets_and_restores_after_an_exception(pty_pair):
    _, slave = pty_pair
    before = termios.tcgetattr(slave)
    assert before[3] & LFLAGS == LFLAGS
    with pytest.raises(RuntimeError, match="boom"), cbreak(slave):
        inside = termios.tcgetattr(slave)
        assert inside[3] & LFLAGS == 0
        assert inside[3] & termios.ISIG  # Ctrl-C still raises KeyboardInterrupt
        assert inside[6][termios.VMIN] == 1
        raise RuntimeError("boom")
    assert termios.tcgetattr(slave) == before


def test_cbreak_keeps_type_ahead(pty_pair):
    master, slave = pty_pair
    os.write(master, b"q")
    read_until(master, b"q")  # the echo: the byte now sits in the line buffer
    with cbreak(slave):
        assert select.select([slave], [], [], 2.0)[0], "type-ahead was discarded"
        assert os.read(slave, 16) == b"q"


def test_reader_thread_drops_a_lone_escape(pty_pair):
    master, slave = pty_pair
    with KeyboardInput(LIMIT, fd=slave) as kb:
        os.write(master, b"\x1b")
        for want in (True, False):  # the reader takes the ESC, then drops it when nothing follows
            deadline = time.monotonic() + 2.0
            while kb._decoder.pending is not want:
                assert time.monotonic() < deadline, f"pending never became {want}"
                time.sleep(0.005)
        os.write(master, b"q")
        deadline = time.monotonic() + 2.0
        cmds: list[str] = []
        while not cmds and time.monotonic() < deadline:
            cmds = kb.poll()[1]
            time.sleep(0.005)
        assert cmds == ["quit"]
    assert termios.tcgetattr(slave)[3] & LFLAGS == LFLAGS


CHILD = textwrap.dedent(
    """
    import sys, termios, time
    from swarmcli.device.keyboard import KeyboardInput

    def flags():
        return termios.tcgetattr(0)[3] & (termios.ECHO | termios.ICANON)

    print("BEFORE", flags(), flush=True)
    try:
        with KeyboardInput(1.0, hold_s=5.0) as kb:
            print("INSIDE", flags(), "READY", flush=True)
            got, grads = [], set()
            deadline = time.monotonic() + 3.0
            while "quit" not in got and time.monotonic() < deadline:
                grad, cmds = kb.poll()
                got += cmds
                if grad != (0.0, 0.0):
                    grads.add(grad)
                time.sleep(0.005)
            print("GOT", *got, "GRADS", sorted(grads), flush=True)
            raise RuntimeError("boom")
    finally:
        print("AFTER", flags(), "END", flush=True)
    """
)


def test_keys_reach_poll_and_the_terminal_is_restored_after_an_exception(pty_pair):
    master, slave = pty_pair
    before = termios.tcgetattr(slave)
    env = dict(os.environ, PYTHONPATH=str(REPO))
    child = subprocess.Popen(
        [sys.executable, "-c", CHILD], stdin=slave, stdout=slave, stderr=slave, cwd=REPO,
        env=env, close_fds=True,
    )
    try:
        out = read_until(master, b"READY")
        os.write(master, b"\x1b[C +m\x1bOAq")
        out = read_until(master, b"END", out)
        assert child.wait(timeout=3.0) == 1
        out = read_until(master, b"RuntimeError: boom", out)
    finally:
        if child.poll() is None:
            child.kill()
            child.wait()
    text = out.decode(errors="replace")
    lines = {ln.split()[0]: ln.split()[1:] for ln in text.splitlines() if ln.strip()}
    flags = before[3] & LFLAGS
    assert lines["BEFORE"] == [str(flags)] and flags == LFLAGS
    assert lines["INSIDE"][0] == "0"  # no echo, no line buffering while steering
    assert lines["AFTER"][0] == str(flags)  # restored, although the body raised
    assert "GOT toggle marker quit GRADS" in text
    assert "GRADS [(0.42426" in text  # up + right at 45 degrees, 0.5 + 0.1 T/m in all
    assert termios.tcgetattr(slave) == before  # the parent sees the same
