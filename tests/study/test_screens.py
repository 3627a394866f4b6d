"""The study's screens: instructions, NASA-TLX and the rest screen driven through a real pty
(a live study run with the simulated Falcon), and the screens' keys with a scripted terminal."""

from __future__ import annotations

import csv
import fcntl
import os
import re
import select
import struct
import subprocess
import sys
import termios
import time

import pytest

from swarmcli.study.protocol import LikertItem
from swarmcli.study.screens import likert, nasa_tlx, rest, simulated_answers

PROTOCOL = """\
format = 1
[study]
name = "live"
repetitions = 1
input = "mock"
instructions = "Steer the swarm into the upper outlet."
[trial]
network = "y"
flow-model = "poiseuille"
duration = 1
particles = 20
[conditions.low]
gradient-limit = 100
[conditions.high]
gradient-limit = 1000
[breaks]
rest_s = 2
[questionnaires]
after_block = ["nasa-tlx"]
"""
RIGHT, LEFT, UP = b"\x1b[C", b"\x1b[D", b"\x1b[A"


def drive(args: list[str], steps: list[tuple[str, bytes]], timeout: float = 150.0):
    """Run swarm on a pty; each step waits for its text to appear after the previous step's
    text (not anywhere in the output so far), then types its bytes. Returns (code, output)."""
    master, slave = os.openpty()
    fcntl.ioctl(slave, termios.TIOCSWINSZ, struct.pack("HHHH", 30, 100, 0, 0))
    env = dict(os.environ, TERM="xterm-256color", COLUMNS="100", LINES="30")
    proc = subprocess.Popen([sys.executable, "-m", "swarmcli", *args], stdin=slave,
                            stdout=slave, stderr=slave, env=env, close_fds=True,
                            start_new_session=True)
    os.close(slave)
    out, cursor, pending = bytearray(), 0, list(steps)
    deadline = time.monotonic() + timeout
    try:
        while time.monotonic() < deadline:
            if pending and (at := out.find(pending[0][0].encode(), cursor)) >= 0:
                text, keys = pending.pop(0)
                cursor = at + len(text)
                os.write(master, keys)
            ready, _, _ = select.select([master], [], [], 0.1)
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
    return code, bytes(out), pending


def test_a_live_study_run_in_a_terminal(tmp_path):
    """Instructions, a live trial in the view, NASA-TLX by the arrow keys, the rest screen's
    countdown, the next block's trial and its TLX; the answers land in trials.csv."""
    study = tmp_path / "live"
    study.mkdir()
    (study / "protocol.toml").write_text(PROTOCOL)
    steps = [("Press space to begin.", b" ")]
    steps += [(f"[{k}/6]", RIGHT + RIGHT + b"\r") for k in range(1, 7)]  # 50 -> 60
    steps += [("The next block starts in 2 s", b" "),  # keys in the countdown are dropped
              ("Press space to go on.", b" ")]
    steps += [("[1/6]", LEFT + b"\r")]  # mental 45
    steps += [("[2/6]", UP)]  # back to mental: 45 -> 40
    steps += [("[1/6]", LEFT + b"\r")]
    steps += [(f"[{k}/6]", LEFT + b"\r") for k in range(2, 7)]  # 45 each
    code, out, pending = drive(["study", "run", str(study), "--participant", "P01"], steps)
    text = out.decode("utf-8", "replace")
    assert code == 0 and not pending, (pending, text[-3000:])
    assert "Steer the swarm into the upper outlet." in text
    assert "Mental Demand" in text and "Frustration" in text
    assert "The next block starts in 1 s" in text
    assert re.search("[\u2801-\u28ff]", text)  # the live view's braille canvas was shown
    with open(study / "participants" / "P01" / "trials.csv", newline="") as fh:
        rows = list(csv.DictReader(fh))
    assert [r["block"] for r in rows] == ["1", "2"]
    assert [r["input"] for r in rows] == ["mock", "mock"]
    first, second = rows
    assert first["tlx_mental"] == "60" and first["tlx_raw"] == "60"
    assert second["tlx_mental"] == "40" and second["tlx_physical"] == "45"
    assert {r["questionnaire_source"] for r in rows} == {"participant"}
    from swarmcli.replay.reader import LogReader

    with LogReader(study / "participants" / "P01" / first["log"]) as r:
        assert r.attrs["mode"] == "live" and r.closed_cleanly
        assert r.attrs["participant"] == "P01"


class Keys:
    """A terminal that types a script of key names and records what is shown."""

    def __init__(self, keys: list[str], clock=None):
        self.keys = list(keys)
        self.shown: list[str] = []
        self.now = 0.0
        self.clock = clock or (lambda: self.now)

    def write(self, text: str) -> None:
        self.shown.append(text)

    def key(self, timeout_s=None):
        return self.keys.pop(0) if self.keys else None

    def drain(self) -> None:
        pass

    def wait_for_space(self, prompt: str) -> None:
        self.write(prompt)
        assert self.keys.pop(0) == "toggle"


def test_nasa_tlx_keys_limits_and_weights():
    # mental: 8 x right caps at 90; physical: 12 x left floors at 0; the rest confirmed at 50
    keys = ["right"] * 8 + ["toggle"] + ["left"] * 12 + ["toggle"] + ["toggle"] * 4
    keys += ["left"] * 15  # every pair: the left one (the earlier scale) wins
    out = nasa_tlx(Keys(keys), weights=True)
    assert out["tlx_mental"] == 90 and out["tlx_physical"] == 0 and out["tlx_effort"] == 50
    assert out["tlx_raw"] == pytest.approx((90 + 0 + 50 * 4) / 6)
    weights = [out[f"tlx_weight_{s}"] for s in
               ("mental", "physical", "temporal", "performance", "effort", "frustration")]
    assert weights == [5, 4, 3, 2, 1, 0] and sum(weights) == 15
    assert out["tlx_weighted"] == pytest.approx((90 * 5 + 0 * 4 + 50 * 3 + 50 * 2 + 50) / 15)
    capped = nasa_tlx(Keys(["right"] * 30 + ["toggle"] * 6))
    assert capped["tlx_mental"] == 100


def test_likert_and_rest_and_simulated_answers():
    items = (LikertItem("confidence", "I was confident.", 5),
             LikertItem("fun", "It was fun.", 7, ("no", "yes")))
    out = likert(Keys(["right", "right", "right", "toggle", "left", "toggle"]), items)
    assert out == {"likert_confidence": 5.0, "likert_fun": 3.0}
    term = Keys(["toggle"])
    slept: list[float] = []

    def sleep(s: float) -> None:
        slept.append(s)
        term.now += s

    rest(term, 3.0, 1, 3, sleep=sleep)  # type: ignore[arg-type]
    shown = "".join(term.shown)
    assert slept == [1.0, 1.0, 1.0]
    assert all(f"starts in {s} s" in shown for s in (3, 2, 1)) and "1 of 3 blocks" in shown
    a = simulated_answers(1, "P01", 2, ("nasa-tlx", "likert"), True, items)
    assert a == simulated_answers(1, "P01", 2, ("nasa-tlx", "likert"), True, items)
    assert all(a[f"tlx_{s}"] % 5 == 0 for s in ("mental", "effort"))
    assert 1 <= a["likert_fun"] <= 7 and sum(v for k, v in a.items()
                                             if k.startswith("tlx_weight_")) == 15


def test_a_trial_the_participant_quits_is_repeated_on_the_next_run(tmp_path):
    """q in the middle of a live trial ends the run; that trial is not in trials.csv, and
    the next run repeats it (attempt 2, marked) and goes on."""
    study = tmp_path / "live"
    study.mkdir()
    (study / "protocol.toml").write_text(PROTOCOL.replace("duration = 1", "duration = 3")
                                         .replace('after_block = ["nasa-tlx"]',
                                                  "after_block = []"))
    args = ["study", "run", str(study), "--participant", "P07"]
    code, out, pending = drive(args, [("Press space to begin.", b" "), ("running", b"q")])
    text = out.decode("utf-8", "replace")
    assert code == 0 and not pending, text[-2000:]
    assert "trial 1 was stopped before its end" in text
    folder = study / "participants" / "P07"
    assert not (folder / "trials.csv").exists() and (folder / "current.json").exists()
    code, out, pending = drive(args, [("Press space to go on.", b" ")])
    assert code == 0 and not pending, out.decode("utf-8", "replace")[-2000:]
    with open(folder / "trials.csv", newline="") as fh:
        rows = list(csv.DictReader(fh))
    assert [(r["order"], r["attempt"], r["repeated"]) for r in rows] == [
        ("1", "2", "1"), ("2", "1", "0")]
    assert sorted(p.name for p in folder.glob("o001-*.h5")) == [
        "o001-low-r1-a1.h5", "o001-low-r1-a2.h5"]
