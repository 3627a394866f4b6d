"""Compiling the kernels before a trial: the line on stderr, and the live loop waiting for it."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import threading
import time
from dataclasses import dataclass

import pytest

from swarmcli.device.inputs import Input
from swarmcli.session import warm
from swarmcli.session.realtime import LiveSession
from swarmcli.session.settings import resolve
from swarmcli.session.setup import prepare_flow


@dataclass(frozen=True)
class Report:
    compiled: int
    loaded: int = 0
    seconds: float = 0.0


def _slow(seconds: float, compiled: int):
    def warm_kernels(**options):
        time.sleep(seconds)
        return Report(compiled, 0 if compiled else 9, seconds)
    return warm_kernels


def _job(seconds: float, compiled: int, cold: bool = False) -> warm.KernelWarmup:
    return warm.KernelWarmup(resolve({}), warm=_slow(seconds, compiled), cold=lambda **_: cold)


def test_what_a_trial_needs_compiled():
    assert warm.needs(resolve({})) == {"backend": "cpu", "autopilot": False, "sort": False}
    big = resolve({"input": "autopilot:greedy", "particles": 20000})
    assert warm.needs(big) == {"backend": "cpu", "autopilot": True, "sort": True}
    assert warm.needs(resolve({"input": "mock"}), guide=True)["autopilot"]


def test_a_sweep_warms_what_any_of_its_points_needs():
    seen = []
    job = warm.KernelWarmup([resolve({}), resolve({"input": "autopilot", "particles": 20000})],
                            warm=lambda **options: seen.append(options) or Report(0))
    job.wait(5.0)
    assert seen == [{"backend": "cpu", "autopilot": True, "sort": True}]


def test_a_compile_on_a_terminal_is_one_line_with_its_time():
    out: list[str] = []
    report = warm.announce(_job(1.3, 7), out.append, terminal=True)
    assert report.compiled == 7
    line = "".join(out)
    assert line.startswith(warm.COMPILE_LINE) and line.endswith(" s\n")
    assert float(line[len(warm.COMPILE_LINE):].split()[0]) >= 1.3


def test_elsewhere_the_line_comes_whole_and_only_for_a_compile():
    out: list[str] = []
    warm.announce(_job(1.3, 3), out.append)
    assert len(out) == 1 and out[0].startswith(warm.COMPILE_LINE) and out[0].endswith(" s\n")
    out.clear()
    warm.announce(_job(1.2, 0), out.append)  # a slow cache load
    warm.announce(_job(0.0, 0), out.append)
    assert out == []


@pytest.mark.parametrize("terminal", [False, True])
def test_a_compile_over_before_it_is_waited_for_is_still_one_line(terminal):
    """A setup that outlasted the compile (numba's one lock: its own kernels waited for it)."""
    for job in (_job(0.0, 5), _job(0.0, 0, cold=True)):  # cold: compiled before it counted
        job.wait(5.0)
        out: list[str] = []
        warm.announce(job, out.append, terminal=terminal)
        assert len(out) == 1 and out[0].startswith(warm.COMPILE_LINE), out
        assert out[0].endswith(" s\n") and "none needed" not in out[0]


def test_a_cache_load_says_nothing_even_on_a_terminal():
    out: list[str] = []
    report = warm.announce(_job(0.0, 0), out.append, terminal=True)
    assert out == [] and report.loaded == 9


def test_a_failed_compile_is_raised_where_it_is_waited_for():
    def broken(**options):
        raise RuntimeError("no LLVM")

    job = warm.KernelWarmup(resolve({}), warm=broken)
    with pytest.raises(RuntimeError, match="no LLVM"):
        job.wait(5.0)


class FakeJob:
    """A compile that finishes after a given number of the loop's polls."""

    def __init__(self, polls: int, elapsed_s: float = 7.0):
        self.left, self.elapsed_s = polls, elapsed_s

    def done(self) -> bool:
        self.left -= 1
        return self.left < 0

    @property
    def compiling(self) -> bool:
        return True

    def wait(self, timeout_s=None):
        return Report(12)


class Keys(Input):
    """Scripted operator commands by tick; remembers the view's messages."""

    kind = "keyboard"
    interactive = True

    def __init__(self, script):
        self.script, self.ticks = script, 0

    def poll(self, trial_t_s):
        self.ticks += 1
        return (0.0, 0.0), self.script.get(self.ticks, [])


class Clock:
    def __init__(self):
        self.now = 0.0

    def __call__(self):
        return self.now

    def sleep(self, dt):
        self.now += dt


class Messages:
    """A view that keeps every message it is shown."""

    period_s = 0.0

    def __init__(self):
        self.seen: list[tuple[str, str]] = []

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        return None

    def update(self, state):
        self.seen.append((state.state, state.message))


def _live(source, job, view, duration=0.5):
    settings = resolve({"network": "straight", "flow_model": "zero", "particles": 20,
                        "duration": duration})
    raster, flow, params = prepare_flow(settings)
    clock = Clock()
    return LiveSession(settings, source, raster=raster, flow=flow, params=params,
                       trials=None if source.interactive else 1,
                       view=view, clock=clock, sleep=clock.sleep, kernels=job)


def test_space_during_the_compile_starts_the_trial_the_moment_it_is_done():
    view = Messages()
    keys = Keys({2: ["toggle"], 20: ["quit"]})
    s = _live(keys, FakeJob(polls=6), view, duration=5.0)
    result = s.run()
    compiling = [m for st, m in view.seen if "compiling the simulation kernels" in m]
    assert compiling and "first run only: 7 s" in compiling[0]
    assert any(m.endswith("; trial 1 starts when they are ready") for _, m in view.seen)
    assert s.trial == 1 and len(result.outcomes) == 1
    # the trial ran from the poll the compile ended at (the 7th) until the quit (the 20th)
    assert result.outcomes[0].duration_s == pytest.approx(13 * 0.05)
    # the loop's timing counts only the ticks after the compile
    assert result.stats.ticks == 20 - 7 and result.stats.overruns == 0


def test_quit_during_the_compile_ends_the_session_at_once():
    s = _live(Keys({3: ["quit"]}), FakeJob(polls=100), Messages())
    result = s.run()
    assert result.quit and result.outcomes == [] and s.trial == 0


def test_a_back_to_back_session_starts_its_first_trial_when_the_kernels_are_ready():
    class Push(Input):
        def gradient_at(self, t_s):
            return (0.0, 0.0)

    view = Messages()
    s = _live(Push(), FakeJob(polls=4), view)
    result = s.run()
    assert len(result.outcomes) == 1 and s.sim.major_steps == 10
    assert view.seen[0][0] == "waiting"


def test_the_background_compile_runs_beside_the_caller():
    release = threading.Event()

    def held(**options):
        release.wait(5.0)
        return Report(1)

    job = warm.KernelWarmup(resolve({}), warm=held)
    assert not job.done() and job.wait(0.05) is None
    release.set()
    assert job.wait(5.0).compiled == 1 and job.done()


def _steer(env: dict) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "swarmcli", "steer", "--headless", "--duration",
                           "0.5", "--no-log", "--json"], env=env, capture_output=True,
                          text=True, timeout=600)


@pytest.mark.slow
def test_a_first_run_says_it_compiled_and_a_warm_one_does_not(tmp_path):
    """A fresh numba cache in a new process, stderr a pipe: the compile line, whether or not
    the setup (a Navier-Stokes solve, on a cold flow cache too) outlasted the compile; then
    with both caches warm, no such line."""
    if os.environ.get("NUMBA_DISABLE_JIT") == "1":
        pytest.skip("numba compiles nothing")
    env = {k: v for k, v in os.environ.items() if k != "NUMBA_ENABLE_CUDASIM"}
    env.update(NUMBA_CACHE_DIR=str(tmp_path / "numba"), SWARM_CACHE_DIR=str(tmp_path / "swarm"))
    cold, hot = _steer(env), _steer(env)
    assert cold.returncode == 0 and hot.returncode == 0, cold.stderr + hot.stderr
    first, second = json.loads(cold.stdout), json.loads(hot.stdout)
    assert first["kernels_compiled"] > 0 and second["kernels_compiled"] == 0
    lines = [line for line in cold.stderr.splitlines() if warm.COMPILE_LINE in line]
    assert len(lines) == 1 and lines[0].startswith(warm.COMPILE_LINE), cold.stderr
    assert warm.COMPILE_LINE not in hot.stderr
    assert "compiling" not in hot.stderr


def test_warming_says_whether_a_warm_up_still_runs():
    release = threading.Event()

    def warm_kernels(**options):
        release.wait(10.0)
        return Report(0)

    job = warm.KernelWarmup(resolve({}), warm=warm_kernels, cold=lambda **_: False)
    assert warm.warming()  # the entry point must then not let the interpreter finalise
    release.set()
    job.wait(10.0)
    job._thread.join(10.0)
    assert not warm.warming()


def test_a_process_ended_during_a_warm_up_exits_with_its_code_at_once(tmp_path):
    # the warm-up would run for a minute; the entry point's exit ends the process at once,
    # with the command's code and its last line flushed
    code = ("import sys, time\n"
            "from swarmcli.session import warm\n"
            "from swarmcli.session.settings import resolve\n"
            "from swarmcli.cli.app import _exit\n"
            "warm.KernelWarmup(resolve({}), warm=lambda **o: time.sleep(60), "
            "cold=lambda **_: False)\n"
            "sys.stderr.write('swarm: error: the line\\n')\n"
            "_exit(2)\n")
    t0 = time.monotonic()
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                          timeout=60)
    assert done.returncode == 2 and done.stderr == "swarm: error: the line\n"
    assert time.monotonic() - t0 < 30
