"""Sweep grids: --vary specs, presets and their conflicts, grid points, trial seeds."""

from __future__ import annotations

import math

import pytest
from hypothesis import given
from hypothesis import strategies as st

from swarmcli.errors import ParameterError
from swarmcli.sweep import grid


def test_a_range_is_inclusive_and_free_of_binary_noise():
    axis = grid.parse_vary("flow=0.005:0.06:0.005")
    assert axis.key == "flow"
    assert len(axis.values) == 12
    # each value is the decimal the user means, not 0.005 * k with its rounding error
    assert axis.values == tuple(float(f"{0.005 * k:.3f}") for k in range(1, 13))
    assert axis.values[-1] == 0.06


def test_a_range_that_does_not_hit_its_end_stops_before_it():
    assert grid.parse_vary("friction=0:1:0.3").values == (0.0, 0.3, 0.6, 0.9)


def test_a_range_of_one_value_and_integer_ranges():
    assert grid.parse_vary("field=3:3:1").values == (3.0,)
    values = grid.parse_vary("particles=100:500:200").values
    assert values == (100, 300, 500) and all(isinstance(v, int) for v in values)


def test_lists_and_names_with_underscores_or_dashes():
    a = grid.parse_vary("gradient_limit=100,500,1000")
    b = grid.parse_vary("gradient-limit=100, 500 ,1000")
    assert a == b and a.key == "gradient-limit" and a.values == (100.0, 500.0, 1000.0)
    assert grid.parse_vary("start=clump,split").values == ("clump", "split")
    assert grid.parse_vary("flow-model=poiseuille,uniform").key == "flow-model"
    assert grid.parse_vary("controller=none").values == ("none",)


@given(lo=st.integers(0, 1000), steps=st.integers(0, 60), step=st.integers(1, 500))
def test_ranges_hold_every_step_from_lo_to_hi(lo, steps, step):
    # in thousandths of a mm/s-like unit: lo, step in 0.001 m/s... kept inside flow's range
    scale = 1e-5
    hi = lo + steps * step
    if hi * scale > 0.2:
        return
    axis = grid.parse_vary(f"flow={lo * scale!r}:{hi * scale!r}:{step * scale!r}")
    assert len(axis.values) == steps + 1
    assert axis.values[0] == pytest.approx(lo * scale)
    assert axis.values[-1] == pytest.approx(hi * scale)
    gaps = [b - a for a, b in zip(axis.values, axis.values[1:], strict=False)]
    assert all(math.isclose(g, step * scale, rel_tol=1e-9) for g in gaps)


@pytest.mark.parametrize("spec, words", [
    ("speed=1,2", ["unknown parameter 'speed'", "allowed:", "gradient-limit"]),
    ("flow=0.06:0.005:0.005", ["empty", "0.06 > 0.005"]),
    ("flow=0.005:0.06:0", ["step is 0", "above 0"]),
    ("flow=0.005:0.06:-0.005", ["negative"]),
    ("flow=0.1,0.3", ["flow = 0.3 m/s is out of range", "0 <= flow <= 0.2 m/s"]),
    ("gradient-limit=0:1000:100", ["gradient-limit = 0 mT/m is out of range"]),
    ("flow", ["expected NAME=VALUES"]),
    ("flow=", ["expected NAME=VALUES"]),
    ("=1,2", ["expected NAME=VALUES"]),
    ("flow=0.01:0.02", ["three numbers"]),
    ("flow=a,b", ["'a' is not a number"]),
    ("flow=0.01,,0.02", ["empty value"]),
    ("flow=0.01,0.01", ["given twice"]),
    ("particles=10.5,20", ["not a whole number"]),
    ("start=a:b:c", ["text setting", "a,b,c"]),
    ("seed=1,2", ["cannot be varied", "--seed"]),
    ("input=none", ["cannot be varied", "--controller"]),
    ("controller=psychic", ["autopilot 'psychic' is unknown", "none"]),
    ("flow-model=lattice", ["'lattice' is not known", "poiseuille"]),
    ("drag-diameter=huge", ["'huge' is not allowed", "equivalent"]),
    ("flow=0:0.2:1e-7", ["values; allowed: at most"]),
])
def test_bad_specs_name_the_value_and_what_is_allowed(spec, words):
    with pytest.raises(ParameterError) as e:
        grid.parse_vary(spec)
    message = str(e.value)
    assert message.startswith(f"--vary {spec}") and "\n" not in message
    for w in words:
        assert w in message


def test_the_presets_are_the_papers_studies():
    fig7 = grid.preset_of(["fig7"])
    assert [a.key for a in fig7.axes] == ["start", "flow"]
    assert fig7.fixed == {"gradient-limit": 500.0, "field": 3.0, "particles": 500}
    assert len(grid.points(fig7.axes)) == 24 and fig7.trials == 10
    fig8 = grid.preset_of(["FIG8"])
    assert [a.key for a in fig8.axes] == ["gradient-limit"]
    assert fig8.axes[0].values == tuple(float(v) for v in range(100, 1001, 100))
    assert fig8.fixed["flow"] == 0.02 and fig8.fixed["start"] == "clump"
    assert 10 * len(grid.points(fig7.axes)) + 10 * len(grid.points(fig8.axes)) == 340


@pytest.mark.parametrize("presets, vary, fixed, words", [
    (["fig7", "fig8"], [], set(), ["presets conflict", "one --preset"]),
    (["fig9"], [], set(), ["--preset 'fig9' is unknown", "fig7, fig8"]),
    (["fig7"], ["flow=0.01,0.02"], set(), ["--preset fig7 varies flow"]),
    (["fig8"], ["gradient_limit=100"], set(), ["--preset fig8 varies gradient-limit"]),
    ([], ["flow=0.01", "flow=0.02"], set(), ["varies flow already"]),
    (["fig7"], [], {"start"}, ["--start conflicts with --preset fig7"]),
    ([], ["particles=10,20"], {"particles"}, ["--particles conflicts with --vary"]),
])
def test_conflicts_are_one_line(presets, vary, fixed, words):
    with pytest.raises(ParameterError) as e:
        grid.axes_of(vary, grid.preset_of(presets), fixed)
    for w in words:
        assert w in str(e.value)


def test_a_preset_keeps_its_fixed_settings_overridable_and_more_axes_can_be_added():
    fig8 = grid.preset_of(["fig8"])
    axes = grid.axes_of(["flow=0.01,0.02"], fig8, {"particles"})  # fig8 fixes flow, varies not
    assert [a.key for a in axes] == ["gradient-limit", "flow"]


def test_points_are_the_product_with_the_first_axis_slowest():
    axes = (grid.parse_vary("start=clump,split"), grid.parse_vary("flow=0.01,0.02,0.03"))
    pts = grid.points(axes)
    assert [p.index for p in pts] == list(range(6))
    assert pts[0].values == {"start": "clump", "flow": 0.01}
    assert pts[2].values == {"start": "clump", "flow": 0.03}
    assert pts[3].values == {"start": "split", "flow": 0.01}
    assert pts[4].label == "start=split flow=0.02"
    assert grid.points(()) == [grid.Point(0, ())]


def test_a_grid_too_large_is_refused():
    axes = (grid.parse_vary("flow=0:0.2:0.00001"), grid.parse_vary("field=1:100:1"))
    with pytest.raises(ParameterError, match="allowed: at most"):
        grid.points(axes, trials=10)


def test_trial_seeds_depend_on_seed_point_and_trial_only():
    a = {"flow": 0.01, "start": "clump"}
    seed = grid.trial_seed(7, a, 3)
    assert seed == grid.trial_seed(7, {"start": "clump", "flow": 0.01}, 3)  # order-free
    others = {grid.trial_seed(8, a, 3), grid.trial_seed(7, a, 4),
              grid.trial_seed(7, {**a, "flow": 0.02}, 3), grid.trial_seed(7, a, 2)}
    assert seed not in others and len(others) == 4
    seeds = [grid.trial_seed(0, a, i) for i in range(1000)]
    assert len(set(seeds)) == 1000 and all(0 <= s < 2**63 for s in seeds)


def test_physics_options_are_sweep_axes():
    """--vary takes the physics options (README, Physics options): words checked against
    their allowed values, numbers against their ranges."""
    assert grid.parse_vary("mobility=paper,rod").values == ("paper", "rod")
    assert grid.parse_vary("magnetization-law=eq5,langevin").values == ("eq5", "langevin")
    assert grid.parse_vary("floor-friction=0:0.4:0.2").values == (0.0, 0.2, 0.4)
    with pytest.raises(ParameterError, match="mobility 'cylinder' is not allowed; allowed: paper"):
        grid.parse_vary("mobility=paper,cylinder")
    with pytest.raises(ParameterError, match="floor-friction = 11 is out of range"):
        grid.parse_vary("floor-friction=1,11")
    assert grid.parse_vary("brownian=off,on").values == ("off", "on")
    assert grid.parse_vary("pulse-amplitude=0:0.5:0.25").values == (0.0, 0.25, 0.5)
    with pytest.raises(ParameterError, match="pulse-amplitude = 1.5 is out of range"):
        grid.parse_vary("pulse-amplitude=0.5,1.5")


def test_a_pulsed_navier_stokes_sweep_solves_its_speeds_before_the_trials():
    """The fields at v_f (1 -+ A) of a pulsatile point are planned with the sweep's own."""
    from swarmcli.sweep.flows import pulse_companions
    from swarmcli.sweep.plan import make_plan

    plan = make_plan({"network": "straight", "flow": 0.01}, vary=["pulse-amplitude=0,0.5"],
                     trials=1, logs=False)
    twins = pulse_companions(plan.points)
    assert [t.settings.params.flow_m_per_s for t in twins] == [0.005, 0.015]
    assert all(t.settings.params.pulse_amplitude == 0 for t in twins)
