"""Brownian motion (--brownian) and a pulsatile inflow (--pulse): their closed forms, their
reproducibility, and the paper's model unchanged without them."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from swarmcli.core.engine import swarm as swarm_module
from swarmcli.core.engine.simulation import Pulse, Simulation, brownian_kicks
from swarmcli.core.model.params import BOLTZMANN_J_PER_K, Params
from swarmcli.errors import FlowFieldError


def _centre(raster) -> np.ndarray:
    """The middle of straight's vessel (m): 10 mm along x from (0, 0), 1 mm wide."""
    assert raster.network.name == "straight"
    return np.array([5e-3, 0.0])


def _from_centre(params, raster, flow, **kw):
    at = np.tile(_centre(raster), (params.particles, 1))
    return Simulation(params, raster, flow, positions=at, **kw)


def test_mean_squared_displacement_is_2_d_t_over_10000_chains(rasters, flows):
    raster, flow = rasters("straight"), flows("straight", "zero", 0.0)
    params = Params(particles=10_000, brownian="on", duration_s=1.0, seed=5)
    d = BOLTZMANN_J_PER_K * 293.15 / (3 * math.pi * 1e-3 * 75e-9)  # Stokes-Einstein, eq. 6
    assert params.derived.diffusivity_m2_per_s == pytest.approx(d, rel=1e-12)
    sim = _from_centre(params, raster, flow)
    sim.run(lambda t: (0.0, 0.0))
    assert sim.active == 10_000  # 3.4 um rms: none reached a wall or a cap
    step = sim.positions - _centre(raster)
    for axis in (0, 1):  # 2 D t per axis, within 5%
        assert np.mean(step[:, axis] ** 2) == pytest.approx(2 * d * sim.time_s, rel=0.05)
    assert abs(np.mean(step[:, 0] * step[:, 1])) < 0.05 * 2 * d * sim.time_s


def test_a_rod_diffuses_along_its_axis_with_its_own_drag(rasters, flows):
    raster, flow = rasters("straight"), flows("straight", "zero", 0.0)
    params = Params(particles=10_000, brownian="on", mobility="rod", field_angle_deg=30.0,
                    duration_s=1.0, seed=6)
    sim = _from_centre(params, raster, flow)
    sim.run(lambda t: (0.0, 0.0))
    a = math.radians(30.0)
    step = sim.positions - _centre(raster)
    along = step @ np.array([math.cos(a), math.sin(a)])
    across = step @ np.array([-math.sin(a), math.cos(a)])
    kt, t = BOLTZMANN_J_PER_K * 293.15, sim.time_s
    drv = params.derived
    assert np.mean(along**2) == pytest.approx(2 * kt / drv.drag_coefficient_N_s_per_m * t,
                                              rel=0.05)
    assert np.mean(across**2) == pytest.approx(2 * kt / drv.drag_across_N_s_per_m * t, rel=0.05)


def test_brownian_trials_repeat_exactly_alone_in_a_batch_and_sorted(rasters, flows):
    raster, flow = rasters("tree5"), flows("tree5", "poiseuille", 0.005)
    params = Params(particles=300, brownian="on", duration_s=1.0, seed=3)

    def ran(p):
        s = Simulation(p, raster, flow)
        s.run(lambda t: (0.3, 0.1))
        return s.positions.copy(), s.status.copy()

    first, again = ran(params), ran(params)
    assert np.array_equal(first[0], again[0]) and np.array_equal(first[1], again[1])
    plain = ran(replace(params, brownian="off"))
    assert not np.array_equal(first[0], plain[0])  # the motion did something
    sims = Simulation.batch(params, raster, flow, [3, 4])
    while not all(s.finished for s in sims):
        Simulation.step_batch(sims, [(0.3, 0.1)] * 2)
    assert np.array_equal(sims[0].positions, first[0])
    assert np.array_equal(sims[1].positions, ran(replace(params, seed=4))[0])


def test_a_sorted_swarm_gets_each_chain_its_own_kicks(rasters, flows, monkeypatch):
    raster, flow = rasters("tree5"), flows("tree5", "poiseuille", 0.005)
    params = Params(particles=2000, brownian="on", duration_s=0.5, seed=8)

    def ran():
        s = Simulation(params, raster, flow)
        s.run(lambda t: (0.2, 0.0))
        return s.positions.copy()

    unsorted = ran()
    monkeypatch.setattr(swarm_module, "SORT_MIN_PARTICLES", 100)
    assert np.array_equal(ran(), unsorted)


def test_kicks_have_the_variance_of_a_minor_step():
    p = Params(brownian="on")
    k = brownian_kicks(p.derived, 1, 0, 25, 4000, p.dt_s, (0.0, 0.0))
    assert k.shape == (25, 4000, 2)
    dx = k * p.dt_s  # a step's displacement: variance 2 D dt
    assert np.var(dx) == pytest.approx(2 * p.derived.diffusivity_m2_per_s * p.dt_s, rel=0.02)
    assert not np.array_equal(k, brownian_kicks(p.derived, 1, 1, 25, 4000, p.dt_s, (0, 0)))


def _pulse_integral(v, a, f, t):
    w = 2 * math.pi * f
    return v * (t + a * (1 - math.cos(w * t)) / w)


@pytest.mark.parametrize("model", ["stokes", "uniform"])
def test_a_pulsed_inflow_moves_chains_by_the_integral_of_its_speed(model, rasters, flows,
                                                                   fems):
    """No gradient, straight: a chain on a streamline moves by u(y) times the integral of
    (1 + A sin 2 pi f t), against the same chain in steady flow."""
    raster = rasters("straight")
    flow = (fems if model == "stokes" else flows)("straight", model, 0.005)
    steady_p = Params(particles=1, duration_s=0.4)
    pulsed_p = replace(steady_p, pulse_frequency_Hz=1.2, pulse_amplitude=0.5)
    at = _centre(raster) - np.array([1.5e-3, 0.0])
    ends = []
    for p in (steady_p, pulsed_p):
        sim = Simulation(p, raster, flow, positions=at[None, :])
        sim.run(lambda t: (0.0, 0.0))
        assert sim.active == 1
        ends.append(sim.positions[0] - at)
    t = 0.4
    ratio = ends[1][0] / ends[0][0]
    assert ratio == pytest.approx(_pulse_integral(1.0, 0.5, 1.2, t) / t, rel=1e-6)
    assert ends[1][0] > ends[0][0]  # the first half-period runs faster


def test_the_logged_speed_is_the_pulse_at_each_frame(rasters, flows):
    raster, flow = rasters("straight"), flows("straight", "uniform", 0.005)
    p = Params(particles=5, duration_s=0.5, pulse_frequency_Hz=2.0, pulse_amplitude=0.3)
    sim = Simulation(p, raster, flow)
    speeds = []
    sim.run(lambda t: (0.0, 0.0), on_step=lambda s: speeds.append(s.inlet_speed_m_per_s))
    times = np.arange(1, len(speeds) + 1) * p.major_period_s
    assert speeds == pytest.approx(0.005 * (1 + 0.3 * np.sin(2 * np.pi * 2.0 * times)))
    assert Simulation(replace(p, pulse_amplitude=0.0), raster, flow).inlet_speed_m_per_s == 0.005


def test_navier_stokes_pulse_interpolates_between_its_solved_speeds(fems):
    base, lo, hi = (fems("straight", "stokes", v) for v in (0.005, 0.0025, 0.0075))
    nav = replace(base, model="navier-stokes", at_speeds=(lo, hi))
    p = Params(pulse_frequency_Hz=1.0, pulse_amplitude=0.5)
    pulse = Pulse.of(p, nav)
    assert pulse.speeds == (0.0025, 0.005, 0.0075)
    t = 0.25 - 0.025  # a major step centred on the peak: its mean speed is below 7.5 mm/s
    v = pulse.mean_speed(t, 0.05)
    w = (v - 0.005) / 0.0025
    expected = (1 - w) * base.velocity + w * hi.velocity
    assert np.allclose(pulse.velocity(t, 0.05), expected, rtol=0, atol=1e-15)
    with pytest.raises(FlowFieldError, match="needs the fields at 0.00375 and 0.00625"):
        Pulse.of(replace(p, pulse_amplitude=0.25), nav)  # fields of another amplitude
    alone = Pulse.of(p, replace(nav, at_speeds=()))  # a field file: scaled
    assert np.array_equal(alone.velocity(t, 0.05), base.velocity * (v / 0.005))


def test_a_pulsed_brownian_session_is_logged_verified_recovered_and_drawn(tmp_path):
    """Through the CLI, with a Navier-Stokes flow (three solves: v_f and v_f (1 -+ A)): the
    log holds the inlet speed of every frame, replay --verify reproduces the random motion,
    recover keeps the speeds, and report --kind input draws them."""
    import h5py
    from typer.testing import CliRunner

    from swarmcli.cli.app import app

    runner = CliRunner()
    log = tmp_path / "pulse.h5"
    r = runner.invoke(app, ["steer", "--headless", "--network", "straight", "--particles", "60",
                            "--pulse", "1.2:0.5", "--brownian", "--temperature", "310",
                            "--input", "constant:100,0", "--duration", "1", "--log", str(log),
                            "--json"])
    assert r.exit_code == 0, r.output
    out = __import__("json").loads(r.stdout.strip().splitlines()[-1])
    assert out["physics"] == {"brownian": "on", "temperature": 310, "pulse-frequency": 1.2,
                              "pulse-amplitude": 0.5}
    with h5py.File(log) as f:
        t = f["frames/time"][:]
        v = f["frames/inlet_speed"][:]
    assert v == pytest.approx(0.005 * (1 + 0.5 * np.sin(2 * np.pi * 1.2 * t)))
    again = runner.invoke(app, ["replay", str(log), "--verify"])
    assert again.exit_code == 0 and "OK" in again.output, again.output
    fixed = tmp_path / "fixed.h5"
    rec = runner.invoke(app, ["recover", str(log), "-o", str(fixed)])
    assert rec.exit_code == 0, rec.output
    with h5py.File(fixed) as f:
        assert np.array_equal(f["frames/inlet_speed"][:], v)
    from swarmcli.report import panels
    from swarmcli.report.collect import collect

    panel = panels.inputs(collect([log]), stacked=True)
    assert panel.data["pulsed"] and np.array_equal(panel.data["traces"][0]["inlet"], v)
    png = tmp_path / "input.png"
    drawn = runner.invoke(app, ["report", str(log), "--kind", "input", "-o", str(png)])
    assert drawn.exit_code == 0 and png.stat().st_size > 0, drawn.output


def test_a_navier_stokes_field_file_with_a_pulse_is_scaled_with_a_warning(tmp_path, fems):
    from typer.testing import CliRunner

    from swarmcli.cli.app import app
    from swarmcli.core.network.vessels import load_network
    from swarmcli.session.flowstore import save_field

    flow = fems("straight", "navier-stokes", 0.005)
    path = tmp_path / "ns.npz"
    save_field(path, flow, load_network("straight"))
    r = CliRunner().invoke(app, ["steer", "--headless", "--no-log", "--flow-field", str(path),
                                 "--pulse", "1:0.5", "--particles", "20", "--duration", "1"])
    assert r.exit_code == 0, r.output
    assert "is a Navier-Stokes field at one speed: the pulse scales it" in r.stderr
