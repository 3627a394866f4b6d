"""A logged session builds each trial's Simulation once: trial 1's describes the log, then runs."""

from __future__ import annotations

import io
import json

import h5py
import numpy as np
import pytest
from rich.console import Console

from swarmcli.core.engine import simulation
from swarmcli.core.engine.simulation import Simulation
from swarmcli.device.chooser import make_input
from swarmcli.replay.meta import LogRequest
from swarmcli.session.headless import run_headless
from swarmcli.session.realtime import LiveSession
from swarmcli.session.settings import resolve
from swarmcli.session.setup import open_log, prepare_flow
from swarmcli.session.steering import run_live
from tests.session.test_realtime import FakeClock

OPTIONS = {"network": "y", "particles": 30, "duration": 0.4, "seed": 5,
           "flow-model": "poiseuille", "flow": 0.001, "input": "constant:300,-80"}


@pytest.fixture
def built(monkeypatch) -> list[int]:
    """The seeds of the Simulations constructed on the sessions' network (Simulation.__init__,
    counted; the kernels' warm-up builds its own tiny trial of another network)."""
    seeds: list[int] = []
    real = Simulation.__init__

    def counted(self, params, raster, *args, **kwargs):
        if raster.network.name == OPTIONS["network"]:
            seeds.append(int(params.seed))
        real(self, params, raster, *args, **kwargs)

    monkeypatch.setattr(simulation.Simulation, "__init__", counted)
    return seeds


def live(path, trials: int):
    clock = FakeClock()
    return run_live(resolve(OPTIONS), trials=trials, log=LogRequest(path),
                    console=Console(file=io.StringIO()), stdin_is_terminal=False,
                    clock=clock, sleep=clock.sleep, say=lambda s: None)


@pytest.mark.parametrize("trials", [1, 2])
def test_a_logged_live_session_builds_one_simulation_per_trial(tmp_path, built, trials):
    result = live(tmp_path / "live.h5", trials)
    assert len(result.outcomes) == trials
    assert built == [5 + k for k in range(trials)]  # seed + trial - 1, each once


def test_a_logged_real_time_headless_trial_builds_one_simulation(tmp_path, built):
    settings = resolve(OPTIONS)
    clock = FakeClock()
    source = make_input(settings.input, settings.params.gradient_limit_T_per_m, None,
                        keys_on_terminal=False)
    result = run_headless(settings, source, clock=clock, sleep=clock.sleep, real_time=True,
                          log=LogRequest(tmp_path / "rt.h5"))
    assert result.major_steps == 8 and built == [5]


def _content(path) -> dict:
    """Every attribute and dataset of a log, but the wall-clock times it was written at."""
    out: dict = {}

    def visit(name, obj):
        for key, value in obj.attrs.items():
            if not key.endswith("_utc"):
                out[f"{name}@{key}"] = value
        if isinstance(obj, h5py.Dataset) and not name.endswith("wall_time"):
            data = obj[()]
            if data.dtype.names and "wall_time" in data.dtype.names:
                data = data[[n for n in data.dtype.names if n != "wall_time"]]
            if name == "summary":  # JSON bytes, with the wall time the session took
                data = json.loads(bytes(data))
                data.pop("wall_s")
                data = np.array(json.dumps(data, sort_keys=True))
            out[name] = data

    with h5py.File(path, "r") as f:
        visit("/", f)
        f.visititems(visit)
    return out


def test_the_log_is_the_one_a_separate_probe_described(tmp_path):
    """The log as before: described from a Simulation built for it alone (the old probe),
    the trials then built by the session."""
    live(tmp_path / "once.h5", 2)
    settings = resolve(OPTIONS)
    raster, flow, params = prepare_flow(settings, check_start=True)
    source = make_input(settings.input, params.gradient_limit_T_per_m, None,
                        keys_on_terminal=False)
    probe = Simulation(params, raster, flow, start=settings.start, goal=settings.goal)
    clock = FakeClock()
    with source, open_log(probe, settings, source, LogRequest(tmp_path / "probe.h5"),
                          "live") as writer:
        LiveSession(settings, source, raster=raster, flow=flow, params=params, trials=2,
                    writer=writer, clock=clock, sleep=clock.sleep).run()
    once, before = _content(tmp_path / "once.h5"), _content(tmp_path / "probe.h5")
    assert sorted(once) == sorted(before)
    for key, value in before.items():
        a, b = np.asarray(once[key]), np.asarray(value)
        assert np.array_equal(a, b, equal_nan=a.dtype.kind == "f"), key
