"""Replay transforms as pure functions over synthetic frame sequences."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from swarmcli.replay import transforms as tf

TIMES = [0.05 * k for k in range(21)]  # 1 s at 20 Hz


def frames(times=TIMES):
    return list(tf.ticks(times))


def idx(items):
    return [f.index for f in items]


def test_ticks_are_index_and_time_and_lazy():
    got = tf.ticks(np.array(TIMES), start=3, stop=6)
    assert list(got) == [tf.Tick(3, TIMES[3]), tf.Tick(4, TIMES[4]), tf.Tick(5, TIMES[5])]
    assert list(tf.ticks(TIMES, start=19, stop=99)) == [tf.Tick(19, TIMES[19]),
                                                       tf.Tick(20, TIMES[20])]


def test_window_starts_at_the_frame_in_force_and_ends_at_until():
    assert idx(tf.window(frames(), start_at=0.12, until=0.4)) == [2, 3, 4, 5, 6, 7, 8]
    assert idx(tf.window(frames(), start_at=0.1)) == list(range(2, 21))  # exactly a frame
    assert idx(tf.window(frames(), until=0.1)) == [0, 1, 2]
    assert idx(tf.window(frames())) == list(range(21))
    assert idx(tf.window(frames(), start_at=5.0)) == [20]  # after the end: the last frame
    assert idx(tf.window(frames(), start_at=0.3, until=0.3)) == [6]


def test_window_is_lazy_on_an_endless_source():
    def endless():
        k = 0
        while True:
            yield tf.Tick(k, 0.05 * k)
            k += 1

    assert idx(tf.window(endless(), start_at=0.5, until=0.6)) == [10, 11, 12]


def test_seek_is_the_window_from_a_time():
    assert idx(tf.seek(frames(), 0.51)) == list(range(10, 21))
    assert idx(tf.seek(frames()[5:], 0.0)) == list(range(5, 21))  # before the first: all


def test_decimate_keeps_first_and_last_and_spacing():
    kept = list(tf.decimate(frames(), 0.2))
    assert idx(kept) == [0, 4, 8, 12, 16, 20]
    kept = list(tf.decimate(frames(), 0.3))
    assert idx(kept) == [0, 6, 12, 18, 20]  # the last frame always comes
    assert idx(tf.decimate(frames(), 0.0)) == list(range(21))
    assert idx(tf.decimate([], 1.0)) == []
    assert idx(tf.decimate(frames()[1:], 0.2, shown_s=0.0)) == [4, 8, 12, 16, 20]


def test_speed_scales_recorded_times():
    due = list(tf.speed(frames()[4:8], 2.0))
    assert [d for d, _ in due] == pytest.approx([0.0, 0.025, 0.05, 0.075])
    assert idx(f for _, f in due) == [4, 5, 6, 7]
    due = list(tf.speed(frames()[4:6], 0.5, origin_s=0.1))
    assert [d for d, _ in due] == pytest.approx([0.2, 0.3])
    with pytest.raises(ValueError):
        list(tf.speed(frames(), 0.0))


def test_marks_next_and_previous():
    m = tf.marks([0.0, 1.05], [(0.5, "marker"), (0.7, "overrun"), (1.0, "trial-stop"),
                               (1.05, "trial-start"), (1.8, "close")])
    assert m == [0.0, 0.5, 1.0, 1.05]
    assert tf.next_mark(m, 0.0) == 0.5
    assert tf.next_mark(m, 0.6) == 1.0
    assert tf.next_mark(m, 1.05) is None
    assert tf.previous_mark(m, 0.5) == 0.0  # at a mark: the one before
    assert tf.previous_mark(m, 0.8) == 0.5
    assert tf.previous_mark(m, 0.0) is None


def test_index_at_clamps():
    assert tf.index_at(TIMES, -1) == 0
    assert tf.index_at(TIMES, 0.074) == 1
    assert tf.index_at(TIMES, 0.1) == 2
    assert tf.index_at(TIMES, 9) == 20


@given(st.lists(st.floats(0, 100), min_size=1, max_size=40, unique=True),
       st.floats(0, 100), st.floats(0, 100), st.floats(0.01, 10))
def test_chains_keep_order_and_stay_in_the_window(raw, a, b, every):
    times = sorted(raw)
    lo, hi = min(a, b), max(a, b)
    out = list(tf.decimate(tf.window(tf.ticks(times), lo, hi), every))
    got = idx(out)
    assert got == sorted(got) and len(set(got)) == len(got)
    start = tf.index_at(times, lo)  # the frame in force at lo (the first if none is)
    expected = [i for i in range(start, len(times)) if times[i] <= hi + tf.EPS_S]
    assert set(got) <= set(expected)
    if expected:
        assert got[0] == expected[0] and got[-1] == expected[-1]
    else:
        assert got == []
