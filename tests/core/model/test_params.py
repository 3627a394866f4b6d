"""Parameters: Table 1 defaults, eqs. 3-5 and the drag balance, validation of every field."""

from __future__ import annotations

import dataclasses
import math

import pytest

from swarmcli.core.model.params import SPECS, Params, magnetization_eq5
from swarmcli.errors import ParameterError


def test_table1_defaults_and_derived_values():
    p = Params()
    d = p.derived
    assert p.field_T == 3e-3 and p.particles == 500 and p.chain_length == 12_000
    assert p.particle_diameter_m == 75e-9 and p.particle_density_kg_m3 == 4800
    assert p.viscosity_Pa_s == 1e-3 and p.flow_m_per_s == 0.005
    assert p.gradient_limit_T_per_m == 0.5 and p.dt_s == 2e-3 and p.minor_steps == 25
    assert p.major_period_s == pytest.approx(0.05)
    # Table 1 / design.md 3: D_eq = 2.476 um, V_eq = 7.952e-18 m^3, M_m = 33.74 emu/g
    assert d.equivalent_diameter_m == pytest.approx(2.476e-6, rel=2e-4)
    assert d.equivalent_volume_m3 == pytest.approx(7.952e-18, rel=2e-4)
    assert d.magnetization_A_m2_per_kg == pytest.approx(33.74, rel=1e-4)
    # Worked numbers: 1000 mT/m at 3 mT gives 1.288e-12 N and 1.822 mm/s.
    assert d.force_per_gradient_N_per_T_per_m * 1.0 == pytest.approx(1.288e-12, rel=5e-4)
    assert d.drift_speed_m_per_s(1.0) == pytest.approx(1.822e-3, rel=5e-4)
    assert d.drift_speed_m_per_s(0.5) == pytest.approx(0.911e-3, rel=5e-4)
    assert d.drift_speed_m_per_s(0.1) == pytest.approx(0.1822e-3, rel=5e-4)


def test_eq5_and_field_dependence():
    assert magnetization_eq5(3e-3) == pytest.approx(33.74, rel=1e-4)
    assert magnetization_eq5(2e-3) == pytest.approx(31.68, rel=2e-4)
    p2 = Params(field_T=2e-3)
    assert p2.derived.drift_speed_m_per_s(1.0) == pytest.approx(1.711e-3, rel=5e-4)


def test_overrides_change_the_derived_values():
    p = Params(magnetization_A_m2_per_kg=10.0)
    assert p.derived.magnetization_A_m2_per_kg == 10.0
    eq = Params(drag_diameter="equivalent")
    ratio = eq.derived.drag_coefficient_N_s_per_m / Params().derived.drag_coefficient_N_s_per_m
    assert ratio == pytest.approx(eq.derived.equivalent_diameter_m / 75e-9)


def test_params_are_frozen():
    with pytest.raises(dataclasses.FrozenInstanceError):
        Params().particles = 3  # type: ignore[misc]


def test_user_units_round_trip():
    p = Params.from_user({"field": 2, "gradient-limit": 300, "particle-diameter": 50,
                          "dt": 1, "grid-spacing": 10, "particles": 7})
    assert p.field_T == pytest.approx(2e-3) and p.gradient_limit_T_per_m == pytest.approx(0.3)
    assert p.particle_diameter_m == pytest.approx(50e-9) and p.dt_s == pytest.approx(1e-3)
    assert p.grid_spacing_m == pytest.approx(10e-6) and p.particles == 7
    user = p.to_user()
    assert user["field"] == 2 and user["gradient-limit"] == 300 and user["dt"] == 1
    assert Params.from_user({k: v for k, v in user.items() if v is not None}) == p


BAD = [
    ("field", math.nan, "not finite"),
    ("field", math.inf, "not finite"),
    ("field", 0, "0 < field <= 100 mT"),
    ("field", -3, "0 < field <= 100 mT"),
    ("gradient-limit", 1500, "0 < gradient-limit <= 1000 mT/m"),
    ("flow", -0.01, "0 <= flow <= 0.2 m/s"),
    ("particles", 0, "1 <= particles <= 100000000"),
    ("particles", 2.5, "not a whole number"),
    ("duration", -1, "0 < duration <= 86400 s"),
    ("friction", -0.1, "0 <= friction <= 10"),
    ("viscosity", 0, "0 < viscosity"),
    ("chain-length", 0, "1 <= chain-length"),
    ("dt", 100, "0.01 <= dt <= 50 ms"),
    ("dt", 1e-300, "0.01 <= dt <= 50 ms"),
    ("grid-spacing", 1, "2 <= grid-spacing <= 100 um"),
    ("seed", -1, "0 <= seed"),
    ("seed", 2**63, "seed <= 9223372036854775807"),
    ("particle-density", "heavy", "not a number"),
]


@pytest.mark.parametrize(("key", "value", "allowed"), BAD)
def test_bad_values_are_rejected_with_name_value_and_range(key, value, allowed):
    with pytest.raises(ParameterError) as info:
        Params.from_user({key: value})
    message = str(info.value)
    assert message.startswith(f"{key} = ")
    assert allowed in message


@pytest.mark.parametrize("spec", SPECS, ids=lambda s: s.key)
def test_every_parameter_rejects_nan_and_values_above_its_range(spec):
    if not spec.integer:
        with pytest.raises(ParameterError, match=spec.key):
            Params.from_user({spec.key: math.nan})
    with pytest.raises(ParameterError, match=spec.key):
        Params.from_user({spec.key: spec.hi * 2 + 1})


def test_si_constructor_is_validated_too():
    with pytest.raises(ParameterError, match=r"gradient-limit = 2000 mT/m"):
        Params(gradient_limit_T_per_m=2.0)
    with pytest.raises(ParameterError, match="drag-diameter"):
        Params(drag_diameter="huge")
    with pytest.raises(ParameterError, match="unknown parameter 'speed'"):
        Params.from_user({"speed": 1})


def test_absurdly_many_major_steps_are_refused():
    with pytest.raises(ParameterError, match="major steps; allowed: at most 1e"):
        Params.from_user({"dt": 0.01, "minor-steps": 1, "duration": 86_400})


def test_user_units_round_trip_exactly_to_the_defaults():
    """A parameter given in user units (or read back from a log) is the same double as its
    default: 20 um is 2e-05 m, not 1.9999999999999998e-05 (which is another grid)."""
    from dataclasses import asdict

    p = Params()
    back = Params.from_user({k: v for k, v in p.to_user().items() if v is not None})
    assert asdict(back) == asdict(p)
    assert Params.from_user({"grid-spacing": 20}).grid_spacing_m == 2e-05
    assert Params.from_user({"particle-diameter": 75}).particle_diameter_m == 7.5e-08
    assert Params.from_user({"field": 3}).field_T == 0.003
