"""The real-time loop with a fake clock: deadlines, overruns, trials and operator commands."""

from __future__ import annotations

import pytest

from swarmcli.device.inputs import Input
from swarmcli.replay.recording import LogRecording
from swarmcli.session.realtime import LiveSession
from swarmcli.session.settings import resolve
from swarmcli.session.setup import prepare_flow


class FakeClock:
    """Wall time that only moves when the loop sleeps or a step is made slow."""

    def __init__(self, start: float = 1000.0):
        self.now = start
        self.sleeps: list[float] = []

    def __call__(self) -> float:
        return self.now

    def sleep(self, dt: float) -> None:
        assert dt >= 0
        self.sleeps.append(dt)
        self.now += dt


def session(clock, *, step_hook=None, trials=1, interactive=False, source=None, **options):
    opts = dict(network="straight", flow_model="zero", particles=40, duration=10.0,
                input="constant:0,0")
    opts.update(options)
    settings = resolve(opts)
    raster, flow, params = prepare_flow(settings)
    if source is None:
        from swarmcli.device.scripted import parse_input

        source = parse_input(settings.input)
    return LiveSession(settings, source, raster=raster, flow=flow, params=params, trials=trials,
                       interactive=interactive, clock=clock, sleep=clock.sleep,
                       step_hook=step_hook)


def test_two_hundred_major_steps_hit_their_deadlines():
    clock = FakeClock()
    s = session(clock)
    result = s.run()
    assert result.stats.ticks == 200 and s.sim.major_steps == 200
    assert result.stats.overruns == 0
    assert max(abs(e) for e in result.stats.all_errors) < 1e-9
    assert clock.now == pytest.approx(1000.0 + 199 * 0.05)  # the last tick starts on time
    assert s.sim.time_s == pytest.approx(200 * 0.05)
    assert len(result.outcomes) == 1 and result.outcomes[0].in_network == 40


def test_a_slow_kernel_gives_counted_overruns_and_no_faster_simulation():
    """Ten steps take 120 ms of wall time each (2.4 periods): each is one overrun, the loop
    goes on at the next deadline still ahead, and simulated time stays 50 ms per step."""
    clock = FakeClock()

    def slow(sim):
        if 50 <= sim.major_steps < 60:
            clock.now += 0.12

    s = session(clock, step_hook=slow)
    result = s.run()
    stats = result.stats
    assert stats.overruns == 10
    assert s.sim.major_steps == 200 and s.sim.time_s == pytest.approx(200 * 0.05)
    # ticks after the slow ones start exactly on the deadline grid again
    late = [e for e in stats.all_errors if abs(e) > 1e-9]
    assert late == []
    # 10 slow steps skipped 2 periods each: the session took 20 periods longer
    assert clock.now == pytest.approx(1000.0 + (199 + 20) * 0.05)


class Keys(Input):
    """A scripted interactive input: commands delivered at given ticks."""

    kind = "keyboard"
    interactive = True

    def __init__(self, script: dict[int, list[str]], gradient=(0.0, 0.0)):
        self.script, self.gradient, self.ticks = script, gradient, 0

    def poll(self, trial_t_s):
        self.ticks += 1
        return self.gradient, self.script.get(self.ticks, [])


def test_interactive_trials_start_stop_pause_reset_and_quit():
    clock = FakeClock()
    keys = Keys({3: ["toggle"], 10: ["pause"], 15: ["pause"], 20: ["toggle"], 25: ["toggle"],
                 30: ["reset"], 40: ["quit"]})
    s = session(clock, interactive=True, trials=None, source=keys)
    result = s.run()
    assert result.quit and s.state == "quitting"
    assert len(result.outcomes) == 3  # stopped, reset, quit
    # trial 1 ran from tick 3 to tick 20 without the 5 paused ticks (10..14)
    assert result.outcomes[0].duration_s == pytest.approx((20 - 3 - 5) * 0.05)
    assert s.trial == 3


def test_trials_limit_ends_the_session_and_seeds_differ():
    clock = FakeClock()
    s = session(clock, trials=3, duration=0.5)
    result = s.run()
    assert len(result.outcomes) == 3 and [o.seed for o in result.outcomes] == [0, 1, 2]
    assert result.stats.ticks == 30
    assert not result.quit


class RecordingWriter:
    """Stands in for SessionWriter: records the calls the loop makes, in order."""

    path = "recording.h5"

    def __init__(self):
        self.calls: list[tuple] = []

    def begin_trial(self, number, t_s, text=""):
        self.calls.append(("begin", number, t_s))

    def end_trial(self, t_s, reason):
        self.calls.append(("end", t_s, reason))

    def frame(self, t_s, gradient, positions, status, exit_time=None, raw_input=None,
              inlet_speed_m_per_s=None):
        self.calls.append(("frame", t_s))

    def event(self, t_s, kind, text):
        self.calls.append(("event", kind))

    def flush(self):
        self.calls.append(("flush",))


def test_the_log_gets_session_time_trials_and_a_flush_when_frames_stop():
    """Frames carry session time (trial 2 starts one period after trial 1 ended); a pause
    and the end of a trial flush the log, since no frame follows to push the buffer out."""
    clock = FakeClock()
    keys = Keys({1: ["toggle"], 5: ["pause"], 8: ["pause"], 12: ["toggle"], 14: ["toggle"],
                 18: ["quit"]})
    s = session(clock, interactive=True, trials=None, source=keys)
    writer = RecordingWriter()
    s.log = LogRecording(writer)
    s.run()
    calls = writer.calls
    kinds = [c[0] for c in calls]
    pause = calls.index(("event", "pause"))
    assert calls[pause + 1] == ("flush",)
    end1 = kinds.index("end")
    assert calls[end1 + 1] == ("flush",)
    begins = [c for c in calls if c[0] == "begin"]
    assert begins[0] == ("begin", 1, 0.0)
    # trial 1: ticks 1-4 and 8-11 ran (8 steps): it ended at 0.4 s; trial 2 starts at 0.45 s
    assert calls[end1][1] == pytest.approx(0.4)
    assert begins[1][2] == pytest.approx(0.45)
    times = [c[1] for c in calls if c[0] == "frame"]
    assert all(b > a for a, b in zip(times, times[1:], strict=False))


def test_the_timing_errors_kept_for_benchmarks_are_bounded():
    """A week-long session must not grow: the stats keep the last hour's tick errors."""
    from swarmcli.session.realtime import KEEP_ERRORS, LoopStats

    stats = LoopStats(0.05)
    for k in range(KEEP_ERRORS + 500):
        stats.all_errors.append(float(k))
    assert len(stats.all_errors) == KEEP_ERRORS
    assert stats.all_errors[0] == 500.0 and stats.all_errors[-1] == KEEP_ERRORS + 499.0
