"""The real-time loop with a fake clock: deadlines, overruns, trials and operator commands."""

from __future__ import annotations

import pytest

from swarmcli.headless import prepare_flow
from swarmcli.live import LiveSession
from swarmcli.settings import resolve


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


class Keys:
    """A scripted interactive input: commands delivered at given ticks."""

    kind = "keyboard"

    def __init__(self, script: dict[int, list[str]], gradient=(0.0, 0.0)):
        self.script, self.gradient, self.ticks = script, gradient, 0

    def poll(self, now=None):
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
