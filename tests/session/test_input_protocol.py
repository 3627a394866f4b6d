"""A new input is one class: toy inputs written against the protocol alone run headless and live.

``Pulse`` implements exactly the members of ``device.inputs.LiveInput`` and inherits nothing;
``Pedal`` subclasses the ``Input`` base and overrides only what an interactive device must.
The live trials run on a zero-second clock.
"""

from __future__ import annotations

import numpy as np
import pytest

from swarmcli.device.inputs import GradientSource, Input, LiveInput, RawInput
from swarmcli.device.scripted import ConstantInput
from swarmcli.replay.meta import LogRequest
from swarmcli.replay.reader import LogReader
from swarmcli.session.headless import run_headless
from swarmcli.session.realtime import LiveSession
from swarmcli.session.settings import resolve
from swarmcli.session.setup import open_log, prepare_flow

PUSH_T_PER_M = (0.4, 0.0)
RAW = RawInput((0.001, -0.002, 0.003), 5, (0.25, 0.0, -0.5))


class Pulse:
    """A toy device: a constant push along the channel, with a raw reading for the log."""

    kind = "pulse"
    interactive = False
    default_trials = 2
    start_hint = "pulse: starts by itself"
    keys_help = ""

    def __init__(self) -> None:
        self.observed = 0
        self.polls: list[float] = []
        self.entered = self.exited = False

    def gradient_at(self, t_s: float) -> tuple[float, float]:
        return PUSH_T_PER_M

    def observe(self, sim) -> None:
        self.observed += 1

    def preflight(self, find=None) -> None:
        return None

    def __enter__(self) -> Pulse:
        self.entered = True
        return self

    def __exit__(self, *exc: object) -> None:
        self.exited = True

    def describe(self) -> str:
        return "a toy pulse"

    def poll(self, trial_t_s: float) -> tuple[tuple[float, float], list[str]]:
        self.polls.append(trial_t_s)
        return self.gradient_at(trial_t_s), []

    def raw_input(self) -> RawInput | None:
        return RAW


class Pedal(Input):
    """A toy interactive device: pressed at the third tick, released at the tenth, then quit."""

    kind = "pedal"
    interactive = True
    default_trials = None

    def __init__(self) -> None:
        self.ticks = 0

    def poll(self, trial_t_s: float) -> tuple[tuple[float, float], list[str]]:
        self.ticks += 1
        commands = {3: ["toggle"], 10: ["toggle"], 12: ["quit"]}.get(self.ticks, [])
        return PUSH_T_PER_M, commands


class ZeroClock:
    """Wall time that moves only when the loop sleeps: a live session in zero seconds."""

    def __init__(self) -> None:
        self.now = 0.0

    def __call__(self) -> float:
        return self.now

    def sleep(self, dt: float) -> None:
        self.now += dt


def _settings(**extra):
    options = dict(network="straight", flow_model="zero", particles=30, duration=0.5,
                   input="constant:400,0")
    return resolve({**options, **extra})


def test_the_toy_is_an_input_by_its_members_alone():
    toy = Pulse()
    assert not isinstance(toy, Input)
    assert isinstance(toy, LiveInput) and isinstance(toy, GradientSource)
    assert not isinstance(object(), GradientSource)


def test_a_toy_input_runs_a_headless_trial_like_the_builtin_input():
    toy = Pulse()
    settings = _settings()
    result = run_headless(settings, toy)
    same = run_headless(settings, ConstantInput(*PUSH_T_PER_M))
    assert result.major_steps == 10 and toy.observed == 10
    assert result.outcome == same.outcome
    assert result.outcome.in_network == 30  # 0.5 s at 0.73 mm/s: still in the 10 mm vessel


def test_a_toy_input_runs_live_trials_and_its_raw_reading_is_logged(tmp_path):
    toy = Pulse()
    settings = _settings()
    raster, flow, params = prepare_flow(settings)
    clock = ZeroClock()
    trials = toy.default_trials
    with toy:
        from swarmcli.core.engine.simulation import Simulation

        probe = Simulation(params, raster, flow, start=settings.start, goal=settings.goal)
        request = LogRequest(tmp_path / "toy.h5")
        with open_log(probe, settings, toy, request, "live") as writer:
            session = LiveSession(settings, toy, raster=raster, flow=flow, params=params,
                                  trials=trials, writer=writer, clock=clock, sleep=clock.sleep)
            result = session.run()
    assert toy.entered and toy.exited
    assert len(result.outcomes) == 2 and result.stats.ticks == 20
    assert clock.now == pytest.approx(19 * params.major_period_s)
    # each trial's poll sees its own trial time, from 0
    assert toy.polls[0] == 0.0 and toy.polls[10] == 0.0
    assert toy.polls[9] == pytest.approx(9 * params.major_period_s)
    with LogReader(tmp_path / "toy.h5") as log:
        assert log.attrs["input_kind"] == "pulse" and log.closed_cleanly
        assert [t["trial"] for t in log.trials] == [1, 2]
        last = log.frame(-1)
        np.testing.assert_allclose(last.device_position_m, RAW.position_m, rtol=1e-6)
        assert last.device_buttons == RAW.buttons
        np.testing.assert_allclose(last.gradient_mT_per_m, (400.0, 0.0))


def test_an_interactive_toy_overriding_only_poll_starts_stops_and_quits():
    pedal = Pedal()
    settings = _settings(duration=10.0)
    raster, flow, params = prepare_flow(settings)
    clock = ZeroClock()
    session = LiveSession(settings, pedal, raster=raster, flow=flow, params=params,
                          trials=pedal.default_trials, clock=clock, sleep=clock.sleep)
    result = session.run()
    assert result.quit and len(result.outcomes) == 1
    # started at tick 3, stopped at tick 10: seven major steps ran
    assert session.sim.major_steps == 7
    assert result.outcomes[0].duration_s == pytest.approx(7 * params.major_period_s)
