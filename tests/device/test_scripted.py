"""Inputs without hardware: none, constant, and gradient scripts."""

from __future__ import annotations

import pytest

from swarmcli.device.scripted import ConstantInput, NoInput, ScriptInput, parse_input
from swarmcli.errors import InputSpecError


def test_none_and_constant():
    assert isinstance(parse_input("none"), NoInput)
    assert parse_input("none").gradient_at(3.0) == (0.0, 0.0)
    c = parse_input("constant:300,-400")
    assert isinstance(c, ConstantInput)
    assert c.gradient_at(0.0) == pytest.approx((0.3, -0.4))
    assert c.peak_T_per_m == pytest.approx(0.5)


def test_script_rows_hold_until_the_next(tmp_path):
    path = tmp_path / "s.csv"
    path.write_text("t_s,gx_mT_per_m,gy_mT_per_m\n# warm up\n0.5,100,0\n\n1.0,0,200\n")
    s = parse_input(f"script:{path}")
    assert isinstance(s, ScriptInput)
    assert s.gradient_at(0.0) == (0.0, 0.0)  # zero before the first row
    assert s.gradient_at(0.5) == pytest.approx((0.1, 0.0))
    assert s.gradient_at(0.99) == pytest.approx((0.1, 0.0))
    assert s.gradient_at(1.0) == pytest.approx((0.0, 0.2))
    assert s.gradient_at(100.0) == pytest.approx((0.0, 0.2))
    assert s.peak_T_per_m == pytest.approx(0.2)


@pytest.mark.parametrize(("text", "expected"), [
    ("0,1\n", "line 1: 2 columns; allowed: 3"),
    ("0,1,2\nx,1,2\n", "line 2: ['x', '1', '2'] is not three numbers"),
    ("0,1,2\n0,3,4\n", "line 2: t_s = 0; allowed: >= 0 and greater than the previous"),
    ("-1,0,0\n", "line 1: t_s = -1"),
    ("0,nan,0\n", "line 1: values must be finite"),
    ("t_s,gx_mT_per_m,gy_mT_per_m\n", "no rows"),
    ("0," + "9" * 200_000 + ",0\n", "line 1: not CSV"),
])
def test_bad_scripts_name_the_line(tmp_path, text, expected):
    path = tmp_path / "bad.csv"
    path.write_text(text)
    with pytest.raises(InputSpecError) as info:
        parse_input(f"script:{path}")
    assert expected in str(info.value)


@pytest.mark.parametrize(("spec", "expected"), [
    ("constant:1", "constant needs two numbers"),
    ("constant:a,b", "constant needs two numbers"),
    ("constant:inf,0", "must be finite"),
    ("keyboard", "allowed: none, constant:GX,GY (mT/m), script:FILE"),
    ("script:/no/such/file.csv", "cannot be read"),
])
def test_bad_input_specs(spec, expected):
    with pytest.raises(InputSpecError, match=expected.replace("(", r"\(").replace(")", r"\)")):
        parse_input(spec)
