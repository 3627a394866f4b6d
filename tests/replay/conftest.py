"""Fixtures of the log tests: sessions written from real simulations, with what was written."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import pytest

from swarmcli.replay.logfile import SessionWriter
from swarmcli.replay.meta import from_simulation
from swarmcli.session.settings import resolve
from swarmcli.session.setup import build_simulation


@dataclass
class Written:
    """A session log and every value handed to its writer."""

    path: object
    sim: object
    times: np.ndarray
    gradients: np.ndarray  # mT/m
    positions: np.ndarray  # m
    statuses: np.ndarray
    events: list


def turning(t: float) -> tuple[float, float]:
    """500 mT/m, turning once every 4 s (T/m)."""
    a = 2 * math.pi * t / 4.0
    return (0.5 * math.cos(a), 0.5 * math.sin(a))


def write_session(path, network="tree5", particles=100, seconds=3.0, flow=0.005,
                  gradient_at=turning, **labels) -> Written:
    settings = resolve({"network": network, "particles": particles, "flow": flow,
                        "flow-model": "poiseuille", "duration": seconds, "seed": 2})
    sim = build_simulation(settings)
    times, grads, pos, stats = [0.0], [(0.0, 0.0)], [sim.positions.copy()], [sim.status.copy()]
    events = [(0.0, "trial-start", "trial 1: test")]
    with SessionWriter(path, from_simulation(sim, "turning", "script", **labels),
                       particles) as w:
        w.begin_trial(1, 0.0, "test")
        w.frame(0.0, (0.0, 0.0), sim.positions, sim.status)
        while not sim.finished:
            g = gradient_at(sim.time_s)
            sim.major_step(g)
            gm = (g[0] * 1e3, g[1] * 1e3)
            w.frame(sim.time_s, gm, sim.positions, sim.status, exit_time=sim.exit_time)
            times.append(sim.time_s)
            grads.append(gm)
            pos.append(sim.positions.copy())
            stats.append(sim.status.copy())
            if sim.major_steps == 7:
                events.append((sim.time_s, "marker", "seven ü"))
                w.event(*events[-1])
        w.end_trial(sim.time_s, "time limit reached")
    return Written(path, sim, np.array(times), np.array(grads), np.array(pos),
                   np.array(stats), events)


@pytest.fixture(scope="module")
def written(tmp_path_factory) -> Written:
    """straight, 100 chains, 4 s with a turning gradient: about half leave."""
    return write_session(tmp_path_factory.mktemp("log") / "s.h5", network="straight",
                         seconds=4.0, participant="P7", trial="3", note="round trip")
