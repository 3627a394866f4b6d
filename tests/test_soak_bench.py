"""The pure parts of bench/soak.py: its gradient script, the periods read from a real live log,
the windows and the verdicts (no subprocess: the soak itself is a benchmark, not a test)."""

from __future__ import annotations

import importlib.util
import math
import os
from pathlib import Path

import numpy as np
import pytest

from swarmcli.device.scripted import load_script

SOAK = Path(__file__).resolve().parents[1] / "bench" / "soak.py"
_spec = importlib.util.spec_from_file_location("soak_bench", SOAK)
soak = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(soak)


def test_the_script_keeps_steering_at_500_mT_per_m_for_the_whole_trial(tmp_path):
    script = load_script(str(soak.write_script(tmp_path / "s.csv", 60.0)))
    assert script.times[0] == 0.0 and script.times[-1] == pytest.approx(60.0)
    assert np.allclose(np.diff(script.times), soak.PERIOD_S)
    sizes = [math.hypot(*g) for g in script.gradients]
    assert np.allclose(sizes, 0.5, rtol=1e-5)  # T/m
    # it turns 90 degrees per second: the gradient one second later is the first turned by 90
    one_s = round(1.0 / soak.PERIOD_S)
    for k in (0, 100, 700):
        g0, g1 = np.array(script.gradients[k]), np.array(script.gradients[k + one_s])
        assert np.dot(g0, g1) == pytest.approx(0.0, abs=1e-5)
        assert g0[0] * g1[1] - g0[1] * g1[0] > 0  # anticlockwise


class FakeTime:
    """Wall time that passes only by sleeps and by each major step's kernel time."""

    def __init__(self, kernel_s: float = 0.002):
        self.t, self.kernel_s, self.steps, self.slow = 1000.0, kernel_s, 0, {}

    def clock(self) -> float:
        return self.t

    def sleep(self, d: float) -> None:
        self.t += d

    def step(self, sim) -> None:
        self.steps += 1
        self.t += self.kernel_s + self.slow.get(self.steps, 0.0)


def live_log(path, fake: FakeTime, trials: int = 3):
    """A real live session (LiveSession, the real writer), 0.5 s trials back to back, on a
    fake clock shared by the loop and the writer."""
    from swarmcli.replay.logfile import SessionWriter
    from swarmcli.replay.meta import from_simulation
    from swarmcli.session.realtime import LiveSession
    from swarmcli.session.settings import resolve
    from swarmcli.session.setup import prepare_flow, trial_simulation

    script = load_script(str(soak.write_script(path.with_suffix(".csv"), 0.5)))
    settings = resolve({"network": "tree5", "particles": 30, "flow": 0.001,
                        "flow-model": "poiseuille", "duration": 0.5, "input": "script:x"})
    raster, flow, params = prepare_flow(settings)
    first = trial_simulation(settings, raster, flow, params)
    meta = from_simulation(first, "script:x", "script", mode="live")
    with SessionWriter(path, meta, 30, clock=fake.clock) as writer:
        LiveSession(settings, script, raster=raster, flow=flow, params=params, trials=trials,
                    writer=writer, clock=fake.clock, sleep=fake.sleep, step_hook=fake.step,
                    first=first).run()
    return soak.read_log(path)


def test_the_periods_of_a_live_log_leave_out_each_trial_start_frame(tmp_path):
    data = live_log(tmp_path / "live.h5", FakeTime())
    assert data["trials"] == 3 and data["closed"]
    t, periods = soak.step_periods(data["wall"], data["trial"])
    # every frame but the three start frames is a major step; between them, one period each
    assert len(periods) == len(data["wall"]) - 3 - 1
    np.testing.assert_allclose(periods, soak.PERIOD_S, atol=1e-9)
    assert len(data["overruns"]) == 0
    rows = soak.window_table(float(data["wall"][-1]), 0.5, t, periods, [], [])
    assert all(r["jitter_max_ms"] == pytest.approx(0.0, abs=1e-6) for r in rows)


def test_a_slow_major_step_shows_as_jitter_and_an_overrun_in_its_window(tmp_path):
    fake = FakeTime()
    fake.slow = {15: 0.080}  # the 15th major step (trial 2) takes 80 ms more
    data = live_log(tmp_path / "slow.h5", fake)
    t, periods = soak.step_periods(data["wall"], data["trial"])
    jitter_ms = np.abs(periods - soak.PERIOD_S) * 1e3
    assert jitter_ms.max() == pytest.approx(80.0, abs=1e-6)
    # the loop goes on at the next deadline still ahead: the period after it is short
    k = int(np.argmax(jitter_ms))
    assert periods[k + 1] == pytest.approx(2 * soak.PERIOD_S - 0.080, abs=1e-9)
    assert len(data["overruns"]) == 1
    rows = soak.window_table(float(data["wall"][-1]), 0.5, t, periods, [], [],
                             data["overruns"])
    slow = [r for r in rows if r["start_s"] <= t[k] < r["end_s"]]
    assert len(slow) == 1 and slow[0]["overruns"] == 1
    assert slow[0]["jitter_max_ms"] == pytest.approx(80.0, abs=1e-6)
    assert sum(r["overruns"] for r in rows) == 1


def test_windows_memory_growth_and_the_verdicts():
    rng = np.random.default_rng(3)
    n = 3600  # three minutes of periods
    t = np.arange(1, n + 1) * soak.PERIOD_S
    periods = soak.PERIOD_S + rng.normal(0, 0.0005, n)
    rss_t = np.arange(0, t[-1], 2.0)
    flat = np.where(rss_t < 60, 200e6, 300e6)  # warm-up, then flat
    rows = soak.window_table(float(t[-1]), 60.0, t, periods, rss_t, flat)
    assert [r["periods"] for r in rows] == [
        int(np.count_nonzero((t >= a) & (t < b))) for a, b in ((0, 60), (60, 120),
                                                               (120, math.inf))]
    assert soak.memory_growth(rows) == pytest.approx(0.0)  # the warm-up window left out
    growing = 300e6 * (1 + 0.001 * rss_t)  # 0.1 % a second: 6 % a minute
    grown = soak.memory_growth(soak.window_table(float(t[-1]), 60.0, t, periods, rss_t,
                                                 growing))
    assert grown == pytest.approx(np.median(growing[rss_t >= 120])
                                  / np.median(growing[(rss_t >= 60) & (rss_t < 120)]) - 1)

    # 0.3 MB a second after warm-up (2^20 bytes a MB), flat before
    assert soak.rss_slope_mb_per_min(rss_t, flat, 60.0) == pytest.approx(0.0, abs=1e-9)
    ramp = np.where(rss_t < 60, 100e6, 300e6 + 0.3 * 2**20 * rss_t)
    assert soak.rss_slope_mb_per_min(rss_t, ramp, 60.0) == pytest.approx(18.0)

    drift = soak.jitter_drift_ms(t, periods, 0.0, float(t[-1]))
    worse = periods.copy()
    worse[t > 2 * t[-1] / 3] += 0.004  # 4 ms late in the last third
    drifted = soak.jitter_drift_ms(t, worse, 0.0, float(t[-1]))
    assert drifted[0] == pytest.approx(drift[0]) and drifted[1] > drift[1] + 3

    def check(**kw):
        args = dict(first_s=0.0, last_s=float(t[-1]), signal_s=float(t[-1]) + 0.02,
                    periods=periods, growth=0.0, drift=drift, drift_limit_ms=1.0,
                    closed=True, exit_code=143)
        return {k: ok for k, (ok, _) in soak.verdicts(**{**args, **kw}).items()}

    assert all(check().values())
    assert check(growth=grown) == {"length": True, "memory": False, "jitter drift": True,
                                   "exit": True}
    assert not check(drift=drifted)["jitter drift"]
    assert not check(signal_s=float(t[-1]) + 5)["length"]  # the loop stopped 5 s early
    assert not check(periods=periods * 1.05)["length"]  # 19 Hz
    assert not check(exit_code=0)["exit"] and not check(closed=False)["exit"]
    assert not check(growth=math.nan)["memory"]


def test_vmrss_reads_this_process_as_psutil_does():
    psutil = pytest.importorskip("psutil")
    mine = soak.vmrss_bytes(os.getpid())
    assert mine == pytest.approx(psutil.Process().memory_info().rss, rel=0.05)
    assert soak.vmrss_bytes(2**22 + 12345) is None  # above any pid_max: no such process


def test_the_json_report_is_strict_json():
    import json

    out = soak.finite_json({"a": [math.nan, np.float64(1.5), np.int64(2)], "b": math.inf})
    assert json.loads(json.dumps(out, allow_nan=False)) == {"a": [None, 1.5, 2], "b": None}
