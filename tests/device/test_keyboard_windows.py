"""The keyboard on Windows: msvcrt keys decode to the POSIX actions, and swarmcli imports there.

A stand-in ``msvcrt`` (kbhit/getwch fed from a queue) goes into sys.modules and sys.platform is
"win32", so that the Windows branch runs here unchanged.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import threading
import time
import types
from collections import deque
from pathlib import Path

import pytest

import swarmcli
from swarmcli.device import key_source
from swarmcli.device.key_source import ConsoleKeys, TerminalKeySource
from swarmcli.device.keyboard import KeyboardInput, KeyDecoder
from swarmcli.device.replay_keys import TerminalKeys
from swarmcli.errors import DeviceError


class FakeMsvcrt(types.ModuleType):
    """msvcrt's kbhit and getwch over a queue of the characters getwch would return."""

    def __init__(self) -> None:
        super().__init__("msvcrt")
        self.queue: deque[str] = deque()
        self.lock = threading.Lock()

    def type(self, *chars: str) -> None:
        with self.lock:  # a special key's two characters arrive together, as on a console
            self.queue.extend(chars)

    def kbhit(self) -> bool:
        return bool(self.queue)

    def getwch(self) -> str:
        with self.lock:
            return self.queue.popleft()


@pytest.fixture
def windows(monkeypatch):
    fake = FakeMsvcrt()
    monkeypatch.setitem(sys.modules, "msvcrt", fake)
    monkeypatch.setattr(sys, "platform", "win32")
    monkeypatch.setattr(key_source.os, "isatty", lambda fd: fd == 0)  # fd 0 is the console
    return fake


def decode(data: bytes) -> list[str]:
    return KeyDecoder().feed(data)


# (what getwch returns, what a POSIX terminal sends for the same key)
SAME_KEYS = [
    (("\xe0", "H"), b"\x1b[A"), (("\xe0", "P"), b"\x1b[B"), (("\xe0", "K"), b"\x1b[D"),
    (("\xe0", "M"), b"\x1b[C"), (("\x00", "H"), b"\x1bOA"), (("\x00", "P"), b"\x1bOB"),
    (("\x00", "K"), b"\x1bOD"), (("\x00", "M"), b"\x1bOC"),
    *[((c,), c.encode()) for c in " qQrRpPmMwWaAsSdD+=-_"],
]


@pytest.mark.parametrize(("chars", "posix"), SAME_KEYS)
def test_console_keys_mean_what_the_terminal_keys_mean(windows, chars, posix):
    windows.type(*chars)
    with key_source.key_source(0) as source:
        assert isinstance(source, ConsoleKeys)
        assert source.wait(0.0)
        data = source.read()
    assert data is not None
    assert decode(data) == decode(posix) and decode(data)  # a key, and the same one
    assert not windows.queue


def test_other_special_keys_and_a_typed_a_grave_are_dropped(windows):
    # F1, Home, Delete; a lone "\xe0" (nothing after it) is the letter a-grave; then "w" is kept
    windows.type("\x00", ";", "\xe0", "G", "\xe0", "S", "\xe0")
    with ConsoleKeys(0) as source:
        assert source.read() == b""  # keys came, none of them ours: not the end of the input
        windows.type("é", "w")
        assert decode(source.read() or b"") == ["up"]


def test_wait_times_out_without_a_key(windows):
    with ConsoleKeys(0, poll_s=0.001) as source:
        assert not source.wait(0.01)


def test_the_platform_picks_the_source(windows, monkeypatch):
    assert isinstance(key_source.key_source(0), ConsoleKeys)
    monkeypatch.setattr(sys, "platform", "linux")
    assert isinstance(key_source.key_source(0), TerminalKeySource)


def test_no_console_or_no_msvcrt_is_a_one_line_device_error(windows, monkeypatch):
    with pytest.raises(DeviceError, match=r"needs a terminal \(descriptor 5 is not one\)"):
        ConsoleKeys(5).__enter__()
    monkeypatch.setitem(sys.modules, "msvcrt", None)  # import msvcrt raises ImportError
    with pytest.raises(DeviceError) as e:
        KeyboardInput(0.3, fd=0).__enter__()
    assert "no msvcrt console" in str(e.value) and "\n" not in str(e.value)


def wait_for(check, what: str):
    deadline = time.monotonic() + 5.0
    while not check():
        assert time.monotonic() < deadline, f"the reader thread never delivered {what}"
        time.sleep(0.002)


def test_keyboard_input_steers_and_commands_from_the_console(windows):
    t = [0.0]
    keys = KeyboardInput(0.4, fd=0, clock=lambda: t[0], start_fraction=0.5, step_fraction=0.25)
    with keys:
        windows.type("\xe0", "M")  # right arrow
        wait_for(lambda: keys.poll()[0] != (0.0, 0.0), "the right arrow")
        assert keys.poll() == ((0.2, 0.0), [])
        windows.type("+", "d")  # magnitude up a step; D is right again (a repeat)
        wait_for(lambda: keys.magnitude_T_per_m == pytest.approx(0.3), "+")
        windows.type(" ", "m", "p", "r", "q")
        got: list[str] = []
        wait_for(lambda: got.extend(keys.poll()[1]) or len(got) >= 5, "the commands")
        assert got == ["toggle", "marker", "pause", "reset", "quit"]
        windows.type("\x00", "H")  # up too: the diagonal
        wait_for(lambda: keys.poll()[0][1] != 0.0, "the up arrow")
        gx, gy = keys.poll()[0]
        assert gx == pytest.approx(0.3 / 2**0.5) and gy == pytest.approx(0.3 / 2**0.5)
    t[0] = 10.0  # long after every press: nothing held
    assert keys.poll() == ((0.0, 0.0), [])


def test_replay_keys_read_the_console(windows):
    with TerminalKeys(0) as keys:
        windows.type("\xe0", "K", " ", "\xe0", "H", "]")
        assert keys.poll() == ["back", "pause", "faster", "next"]
        assert keys.poll() == []


IMPORTS = r"""
import importlib, json, signal, sys

names, preload = json.loads(sys.argv[1]), json.loads(sys.argv[2])
BLOCKED = {"termios", "tty", "fcntl", "pty", "resource"}
for name in preload:  # the libraries swarmcli imports, loaded as on this system
    try:
        importlib.import_module(name)
    except BaseException:
        pass
for name in list(sys.modules):
    if name.partition(".")[0] in BLOCKED:
        del sys.modules[name]
asked = []

class Blocked:
    def find_spec(self, name, path=None, target=None):
        if name.partition(".")[0] in BLOCKED:
            asked.append(name)
            raise ImportError(f"No module named {name!r} (POSIX only)")
        return None

sys.meta_path.insert(0, Blocked())
sys.platform = "win32"
for attr in ("SIGHUP", "SIGQUIT", "SIGTSTP", "SIGCONT", "SIGKILL", "SIGALRM", "SIGPIPE",
             "SIGCHLD", "SIGUSR1", "SIGUSR2", "SIGWINCH", "SIGTTIN", "SIGTTOU"):
    if hasattr(signal, attr):
        delattr(signal, attr)
for attr in ("fork", "forkpty", "openpty", "getpgrp", "killpg", "setsid", "getuid",
             "geteuid", "getgid", "tcgetpgrp"):
    if hasattr(__import__("os"), attr):
        delattr(__import__("os"), attr)
failed = {}
for name in names:
    try:
        importlib.import_module(name)
    except BaseException as e:
        failed[name] = f"{type(e).__name__}: {e}"
signums = getattr(sys.modules.get("swarmcli.signals"), "_SIGNUMS", None)
print(json.dumps({"failed": failed, "asked": sorted(set(asked)), "signums": signums,
                  "termios": repr(getattr(sys.modules.get("swarmcli.device.key_source"),
                                          "termios", "missing"))}))
"""

PRELOAD = r"""
import importlib, json, sys
for name in json.loads(sys.argv[1]):
    importlib.import_module(name)
print(json.dumps(sorted(n for n in sys.modules if n.partition(".")[0] != "swarmcli"
                        and n not in ("__main__", "__mp_main__"))))
"""


def swarmcli_modules() -> list[str]:
    root = Path(swarmcli.__file__).parent
    names = []
    for path in sorted(root.rglob("*.py")):
        parts = path.relative_to(root.parent).with_suffix("").parts
        if parts[-1] == "__main__":
            continue  # it runs the CLI
        names.append(".".join(parts[:-1] if parts[-1] == "__init__" else parts))
    return names


def test_every_module_imports_on_windows():
    names = swarmcli_modules()
    env = {**os.environ, "PYTHONDONTWRITEBYTECODE": "1"}

    def run(script: str, *args: str) -> str:
        done = subprocess.run([sys.executable, "-c", script, *args], capture_output=True,
                              text=True, env=env, timeout=300, check=False)
        assert done.returncode == 0, done.stderr
        return done.stdout.strip().splitlines()[-1]

    # The libraries come first, on this system's branches (their Windows branches need
    # Windows itself); then swarmcli's own modules see win32 and no POSIX-only module.
    preload = run(PRELOAD, json.dumps(names))
    result = json.loads(run(IMPORTS, json.dumps(names), preload))
    assert len(names) > 100
    assert result["failed"] == {}
    assert "termios" in result["asked"]  # the block was real: key_source asked for termios
    assert result["termios"] == "None"
    assert result["signums"] == [2, 15]  # SIGINT and SIGTERM: Windows has no SIGHUP
