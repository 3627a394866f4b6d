"""Headless trials: build network, grid, flow and engine from settings, and run one trial.

This is the wiring between the settings, the core and an input; the CLI prints what it returns.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass

from swarmcli.core.engine import Outcome, Simulation
from swarmcli.core.flow import analytic_flow
from swarmcli.core.grid import rasterise
from swarmcli.core.network import load_network
from swarmcli.settings import TrialSettings


@dataclass(frozen=True)
class HeadlessResult:
    outcome: Outcome
    wall_s: float  # wall time of the trial loop, without setup
    setup_s: float  # network raster, flow field and start positions
    major_steps: int
    clipped_steps: int


def build_simulation(settings: TrialSettings) -> Simulation:
    """Load the network, rasterise it, build the flow field and place the particles."""
    network = load_network(settings.network)
    goal = network.check_goal(network.goal if settings.goal is None else settings.goal)
    network.start_plan(settings.start)  # an unknown start fails before the raster is built
    params = settings.params
    raster = rasterise(network, params.grid_spacing_m)
    flow = analytic_flow(raster, settings.flow_model, params.flow_m_per_s)
    return Simulation(params, raster, flow, start=settings.start, goal=goal)


def run_headless(settings: TrialSettings, source,
                 on_step: Callable[[Simulation], None] | None = None,
                 clock: Callable[[], float] = time.perf_counter) -> HeadlessResult:
    """Run one trial as fast as the machine allows; ``source`` has ``gradient_at(t)`` (T/m)."""
    t0 = clock()
    sim = build_simulation(settings)
    t1 = clock()
    outcome = sim.run(source.gradient_at, on_step)
    t2 = clock()
    return HeadlessResult(outcome, t2 - t1, t1 - t0, sim.major_steps, sim.clipped_steps)
