"""The replay player's clock loop with an injected clock, sleep and keys; --follow on a live log."""

from __future__ import annotations

import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from swarmcli.device.replay_keys import ReplayKeys
from swarmcli.errors import LogFileError
from swarmcli.replay.player import LogSource, Player
from swarmcli.replay.reader import LogReader

PERIOD = 0.05
WRITER = Path(__file__).parent / "paced_writer.py"


class Clock:
    """A fake wall clock: sleep moves it on; keys come at scripted times."""

    def __init__(self, keys=()):
        self.t = 0.0
        self.script = sorted(keys)  # (time, command)

    def __call__(self) -> float:
        return self.t

    def sleep(self, dt: float) -> None:
        assert dt >= 0
        self.t += dt if dt > 0 else 1e-4

    def keys(self) -> list[str]:
        due = [c for t, c in self.script if t <= self.t + 1e-12]
        self.script = [(t, c) for t, c in self.script if t > self.t + 1e-12]
        return due


class Source:
    def __init__(self, n=41, marks=()):
        self.times = np.arange(n) * PERIOD  # 0 .. 2 s
        self.marks = list(marks)
        self.recording = False

    def refresh(self) -> None:
        pass


def play(keys=(), source=None, **kw):
    clock = Clock(keys)
    shown = []
    kw.setdefault("max_fps", 0)  # every frame (decimation has its own test)
    player = Player(source or Source(), lambda s: shown.append((clock.t, s)), keys=clock.keys,
                    clock=clock, sleep=clock.sleep, **kw)
    result = player.run()
    return result, shown


def frames_at(shown):
    """(time, index) whenever the frame shown changes."""
    out = []
    for t, s in shown:
        if not out or out[-1][1] != s.index:
            out.append((round(t, 9), s.index))
    return out


def test_plays_each_frame_at_its_recorded_time():
    result, shown = play()
    got = frames_at(shown)
    assert [i for _, i in got] == list(range(41))
    assert [t for t, _ in got] == pytest.approx([k * PERIOD for k in range(41)], abs=1e-9)
    assert not result.quit and result.last_index == 40


def test_speed_scales_the_pace_and_changes_live():
    _, shown = play(speed=2.0)
    got = frames_at(shown)
    assert [t for t, _ in got] == pytest.approx([k * PERIOD / 2 for k in range(41)], abs=1e-9)
    _, shown = play(keys=[(0.5, "faster")])  # x2 from 0.5 s (frame 10) on
    got = dict((i, t) for t, i in frames_at(shown))
    assert got[10] == pytest.approx(0.5)
    assert got[11] == pytest.approx(0.525) and got[40] == pytest.approx(0.5 + 30 * 0.025)
    assert shown[-1][1].speed == 2.0


def test_start_paused_then_space_then_step():
    result, shown = play(keys=[(1.0, "pause"), (1.5, "pause"), (2.0, "step"), (2.5, "step"),
                               (3.0, "pause"), (10.0, "quit")], start_paused=True)
    got = frames_at(shown)
    assert got[0] == (0.0, 0)
    assert all(i == 0 for t, i in got if t < 1.0)  # paused: frame 0 until space
    at = dict((i, t) for t, i in got)
    assert at[1] == pytest.approx(1.05) and at[10] == pytest.approx(1.5)
    # paused at 1.5 s on frame 10; '.' shows 11 at 2.0 and 12 at 2.5, nothing in between
    assert at[11] == pytest.approx(2.0) and at[12] == pytest.approx(2.5)
    assert [i for t, i in got if 1.5 < t < 3.0] == [11, 12]
    # playing again at 3.0 from frame 12
    assert at[13] == pytest.approx(3.05)
    assert shown[-1][1].index == 40 and not result.quit
    assert any(s.paused for _, s in shown) and shown[0][1].paused


def test_step_while_playing_does_nothing():
    _, shown = play(keys=[(0.5, "step")])
    assert [t for t, _ in frames_at(shown)] == pytest.approx([k * PERIOD for k in range(41)])


def test_seek_forward_and_back_one_second():
    _, shown = play(keys=[(0.5, "forward"), (0.75, "back"), (0.8, "back")])
    got = frames_at(shown)
    at = [(t, i) for t, i in got]
    # at 0.5 s frame 10 -> 1.5 s (frame 30); 0.25 s later at frame 35 -> 0.75 s (frame 15)
    assert (0.5, 30) in at
    assert (0.75, 15) in at
    # at 0.8 s playback is at 0.8 s: back 1 s clamps to the start
    assert (0.8, 0) in at
    assert got[-1][1] == 40


def test_seek_while_paused_stays_paused():
    _, shown = play(keys=[(0.5, "pause"), (0.6, "forward"), (0.7, "back"), (0.7, "back"),
                          (1.0, "quit")])
    got = frames_at(shown)
    assert (0.6, 30) in got and (0.7, 0) in got
    assert shown[-1][1].paused and shown[-1][1].index == 0


def test_marks_jump_to_events_and_trials():
    src = Source(marks=[0.0, 0.6, 1.2])
    _, shown = play(keys=[(0.1, "next"), (0.2, "next"), (0.25, "previous"),
                          (0.3, "previous"), (0.35, "previous"), (0.4, "quit")], source=src)
    got = frames_at(shown)
    assert (0.1, 12) in got and (0.2, 24) in got  # 0.6 s, then 1.2 s
    assert (0.25, 12) in got  # just after 1.2 (within 0.5 s): not to 1.2 but to 0.6
    assert (0.3, 0) in got  # 0.65: to 0.0
    assert [i for t, i in got if 0.3 <= t < 0.4] == [0, 1]  # 0.05: nothing before, plays on


def test_window_start_until_and_loop():
    result, shown = play(start_at=0.52, until=1.0)
    got = frames_at(shown)
    assert [i for _, i in got] == list(range(10, 21))
    assert [t for t, _ in got] == pytest.approx([k * PERIOD for k in range(11)])
    result, shown = play(start_at=0.5, until=1.0, loop=True, keys=[(1.2, "quit")])
    got = frames_at(shown)
    assert result.quit and result.loops == 2
    assert [i for _, i in got][:13] == [*range(10, 21), 10, 11]
    assert got[11][0] == pytest.approx(0.5)  # frame 10 again right after frame 20


def test_hold_at_end_waits_for_q_and_space_plays_again():
    result, shown = play(until=0.2, hold_at_end=True, keys=[(1.0, "pause"), (5.0, "quit")])
    got = frames_at(shown)
    assert [i for _, i in got] == [0, 1, 2, 3, 4, 0, 1, 2, 3, 4]
    assert got[5][0] == pytest.approx(1.0) and result.quit
    assert any(s.ended for _, s in shown) and "ended" in shown[-1][1].label


def test_high_speed_decimates_but_ends_on_the_last_frame():
    _, shown = play(speed=8.0, max_fps=20)
    got = frames_at(shown)
    idx = [i for _, i in got]
    assert idx[0] == 0 and idx[-1] == 40
    assert all(b - a >= 8 for a, b in zip(idx[:-2], idx[1:-1], strict=True))  # 0.4 s apart


def test_bad_speed_and_start_after_the_end():
    with pytest.raises(ValueError):
        Player(Source(), print, speed=-1)
    with pytest.raises(LogFileError, match="after the log's last frame"):
        play(start_at=9.0)


def test_keys_decode_like_asciinema_and_rosbag():
    k = ReplayKeys()
    assert k.feed(b" .[]+-q") == ["pause", "step", "previous", "next", "faster", "slower",
                                  "quit"]
    assert k.feed(b"\x1b[C\x1b[D\x1b[A\x1b[Bpr") == ["forward", "back", "faster", "slower",
                                                  "pause", "restart"]
    assert k.feed(b"wasdm") == []  # steering keys mean nothing here
    assert k.feed(b"\x1b") == [] and k.feed(b"[") == [] and k.feed(b"C") == ["forward"]


def test_follow_plays_a_log_while_it_is_written(tmp_path):
    """A writer in another process records 1.5 s at 20 Hz; the player follows it (SWMR) and
    ends on its last frame once the writer closes the file."""
    log = tmp_path / "live.h5"
    proc = subprocess.Popen([sys.executable, str(WRITER), str(log), "10", "1.5"],
                            stdout=subprocess.PIPE, text=True)
    try:
        assert proc.stdout.readline().startswith("frame")
        deadline = time.monotonic() + 30
        reader = None
        while reader is None or reader.frames == 0:  # the first frames are flushed after 1 s
            assert time.monotonic() < deadline
            time.sleep(0.1)
            if reader is None:
                reader = LogReader(log)
            else:
                reader.refresh()
        assert reader.swmr and reader.state == "recording"
        first = reader.frames
        shown = []
        player = Player(LogSource(reader), lambda s: shown.append(s), follow=True, max_fps=0,
                        keys=lambda: [] if time.monotonic() < deadline else ["quit"])
        result = player.run()
        assert proc.wait(timeout=30) == 0
        assert not result.quit, "the player should end when the writer closes"
        assert reader.state == "closed" and reader.frames == 31 > first
        assert result.last_index == 30
        seen = [s.index for s in shown]
        assert seen == sorted(seen) and seen[0] == 0 and seen[-1] == 30
        # frames written after it started were played too, not jumped to (a loaded machine may
        # skip a frame that is overdue)
        assert len(set(seen) - set(range(first))) >= (31 - first) // 2
        assert any(s.waiting for s in shown)
        reader.close()
    finally:
        proc.kill()
        proc.stdout.close()
