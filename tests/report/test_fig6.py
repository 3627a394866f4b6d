"""swarm validate: engine times in free space against the formula, experiment deviations, the
fit, and bad experiment files."""

from __future__ import annotations

import csv
import json
import math
import os
import subprocess
import sys

import pytest
from PIL import Image
from typer.testing import CliRunner

from swarmcli.cli.app import app
from swarmcli.core.model.params import Params
from swarmcli.errors import ParameterError
from swarmcli.report import fig6 as v
from swarmcli.report.paper import FIG6_MEAN_DEVIATION_PERCENT

runner = CliRunner()
FAST = ["--particles", "40"]


@pytest.fixture(scope="module")
def space():
    return v.free_space()


def drift_time(field_mT: float, gradient_mT_per_m: float, chain_length: int = 12_000,
               d: float = 75e-9) -> float:
    """1 mm / drift speed, from the paper's equations written out here (design.md 3)."""
    m = 1 + 19 * (10 * field_mT) ** 0.16  # eq. 5, emu/g = A m^2/kg
    d_eq = d * (3 * chain_length) ** (1 / 3)  # eq. 3
    v_eq = 4 / 3 * math.pi * (d_eq / 2) ** 3  # eq. 4
    force = v_eq * m * 4800 * gradient_mT_per_m * 1e-3  # eq. 2, grad B in T/m
    return 1e-3 / (force / (3 * math.pi * 1e-3 * d))  # eq. 6, drag on d


def write_csv(path, text: str):
    path.write_text(text)
    return path


# -- engine against the formula --------------------------------------------------------------


def test_engine_times_match_the_formula_within_half_a_percent(space):
    points = v.simulate(Params(particles=40), v.DEFAULT_FIELDS_MT, v.DEFAULT_GRADIENTS_MT_PER_M,
                        space)
    assert [(p.field_mT, p.gradient_mT_per_m) for p in points] == [
        (b, g) for b in (2.0, 3.0) for g in range(100, 1001, 100)]
    for p in points:
        expected = drift_time(p.field_mT, p.gradient_mT_per_m)
        assert p.simulated_s == pytest.approx(expected, rel=5e-3)
        assert p.formula_s == pytest.approx(expected, rel=1e-9)
        assert abs(p.difference_percent) < 0.5
    at = {(p.field_mT, p.gradient_mT_per_m): p.simulated_s for p in points}
    assert at[3.0, 1000.0] == pytest.approx(0.549, abs=5e-4)  # design.md 3, worked numbers
    assert at[3.0, 500.0] == pytest.approx(1.098, abs=5e-4)
    assert at[3.0, 100.0] == pytest.approx(5.49, abs=5e-3)
    assert at[2.0, 1000.0] == pytest.approx(1 / 1.711, rel=1e-3)


def test_the_engine_measures_what_it_runs(space):
    """A longer distance takes proportionally longer, a start far from the walls is not
    needed by the formula: the time comes from the particles' motion."""
    p = v.point_params(Params(particles=40, seed=3), 3.0, 400.0)
    one = v.travel_time(p, 400.0, space, 1e-3)
    two = v.travel_time(p, 400.0, space, 2e-3)
    assert two == pytest.approx(2 * one, rel=1e-6)
    slow = v.point_params(Params(particles=40, viscosity_Pa_s=2e-3), 3.0, 400.0)
    assert v.travel_time(slow, 400.0, space) == pytest.approx(2 * one, rel=1e-6)
    short = v.point_params(Params(particles=40, duration_s=0.5), 3.0, 400.0)
    assert math.isnan(v.travel_time(short, 400.0, space))  # 1.37 s needed, 0.5 s allowed


def test_cli_table_json_and_plot(tmp_path):
    table, plot = tmp_path / "t.csv", tmp_path / "f.png"
    result = runner.invoke(app, ["validate", "--json", "--fields", "2,3", "--gradients",
                                 "200:600:200", "--table", str(table), "--plot", str(plot),
                                 *FAST])
    assert result.exit_code == 0, result.output
    report = json.loads(result.stdout)
    pts = report["points"]
    assert [(p["field_mT"], p["gradient_mT_per_m"]) for p in pts] == [
        (2.0, 200.0), (2.0, 400.0), (2.0, 600.0), (3.0, 200.0), (3.0, 400.0), (3.0, 600.0)]
    assert report["max_difference_percent"] < 0.5
    assert report["mean_deviation_percent"] is None
    assert report["paper_mean_deviation_percent"] == FIG6_MEAN_DEVIATION_PERCENT
    with open(table, newline="") as fh:
        rows = list(csv.DictReader(fh))
    assert list(rows[0]) == list(v.TABLE_COLUMNS)
    for row, p in zip(rows, pts, strict=True):
        assert float(row["simulated_s"]) == pytest.approx(p["simulated_s"], rel=1e-5)
        assert row["experiment_s"] == ""
    with Image.open(plot) as im:
        assert im.format == "PNG" and im.size[0] > 300
    text = runner.invoke(app, ["validate", "--gradients", "500", *FAST])
    assert text.exit_code == 0
    assert "1.0977" in text.stdout and "1.1689" in text.stdout  # 3 mT and 2 mT at 500 mT/m


# -- experiment comparison -------------------------------------------------------------------


def test_deviations_from_an_experiment(tmp_path):
    exp = {(2.0, 100.0): None, (2.0, 300.0): 2.3, (2.0, 700.0): 0.74, (3.0, 300.0): 1.7,
           (3.0, 450.0): 1.3, (3.0, 1000.0): 0.6}  # 3 mT, 450 mT/m: not on the grid
    lines = ["field_mT,gradient_mT_per_m,seconds,sd"]
    lines += [f"{b:g},{g:g},{'' if s is None else s},0.1" for (b, g), s in exp.items()]
    path = write_csv(tmp_path / "exp.csv", "\n".join(lines) + "\n")
    result = runner.invoke(app, ["validate", "--json", "--experiment", str(path), *FAST])
    assert result.exit_code == 0, result.output
    report = json.loads(result.stdout)
    by_key = {(p["field_mT"], p["gradient_mT_per_m"]): p for p in report["points"]}
    assert len(by_key) == 21  # the grid and the extra point
    devs: dict[str, list[float]] = {"2 mT": [], "3 mT": []}
    for (b, g), s in exp.items():
        p = by_key[b, g]
        if s is None:
            assert p["stationary"] and p["deviation_percent"] is None
            continue
        expected = 100 * abs(drift_time(b, g) - s) / s
        assert p["experiment_s"] == s and p["sd_s"] == 0.1
        assert p["deviation_percent"] == pytest.approx(expected, rel=1e-3)
        devs[f"{b:g} mT"].append(expected)
    means = report["mean_deviation_percent"]
    assert means["2 mT"] == pytest.approx(sum(devs["2 mT"]) / 2, rel=1e-3)
    assert means["3 mT"] == pytest.approx(sum(devs["3 mT"]) / 3, rel=1e-3)
    assert means["all"] == pytest.approx(sum(devs["2 mT"] + devs["3 mT"]) / 5, rel=1e-3)
    assert report["stationary"] == [{"field_mT": 2.0, "gradient_mT_per_m": 100.0}]
    text = runner.invoke(app, ["validate", "--experiment", str(path), *FAST]).stdout
    assert "(paper 10.4%)" in text and "(paper 5.9%)" in text and "(paper 8%)" in text
    assert "2 mT, 100 mT/m: the particles stayed stationary" in text


def test_fit_recovers_a_known_chain_length(tmp_path, space):
    true = 9_000
    lines = ["field_mT,gradient_mT_per_m,seconds"]
    lines += [f"{b},{g},{drift_time(b, g, chain_length=true):.9g}"
              for b in (2, 3) for g in (200, 600, 1000)]
    path = write_csv(tmp_path / "exp.csv", "\n".join(lines) + "\n")
    fit = v.fit_parameter(Params(particles=20), "chain-length", v.read_experiment(path), space)
    assert fit.value == true and fit.start_value == 12_000
    assert fit.before["all"] == pytest.approx(100 * (12_000 / true - 1) / (12_000 / true),
                                              rel=1e-3)  # |t12000 - t9000| / t9000
    assert fit.after["all"] < 0.01
    result = runner.invoke(app, ["validate", "--json", "--experiment", str(path), "--fit",
                                 "particle-diameter", "--gradients", "600", *FAST])
    assert result.exit_code == 0, result.output
    f = json.loads(result.stdout)["fit"]
    # drift ~ d^2 with drag on d: the diameter that gives n = 9000's times is 75 nm * sqrt(3/4)
    assert f["value"] == pytest.approx(75 * math.sqrt(true / 12_000), rel=1e-4)
    assert f["mean_deviation_after_percent"]["all"] < 0.01


# -- bad input -------------------------------------------------------------------------------


BAD = {
    "missing column": ("field_mT,seconds\n3,1.0\n", "line 1: missing column(s) "
                       "gradient_mT_per_m"),
    "not a number": ("field_mT,gradient_mT_per_m,seconds\n3,500,fast\n",
                     "line 2: seconds = 'fast' is not a number"),
    "negative time": ("field_mT,gradient_mT_per_m,seconds\n3,500,1\n3,600,-1\n",
                      "line 3: seconds = -1; allowed: > 0"),
    "zero time": ("field_mT,gradient_mT_per_m,seconds\n3,500,0\n", "line 2: seconds = 0"),
    "empty": ("", "is empty"),
    "header only": ("field_mT,gradient_mT_per_m,seconds\n", "has a header but no points"),
    "duplicate": ("field_mT,gradient_mT_per_m,seconds\n3,500,1\n2,500,1.2\n3,500.0,1.1\n",
                  "line 4: the point 3 mT, 500 mT/m is given twice (first on line 2)"),
    "short row": ("field_mT,gradient_mT_per_m,seconds\n3,500\n", "line 2: 2 fields"),
    "gradient too big": ("field_mT,gradient_mT_per_m,seconds\n3,2000,1\n",
                         "line 2: gradient_mT_per_m = 2000; allowed: > 0 and <= 1000"),
    "negative sd": ("field_mT,gradient_mT_per_m,seconds,sd\n3,500,1,-0.1\n",
                    "line 2: sd = -0.1; allowed: >= 0"),
}


@pytest.mark.parametrize("case", sorted(BAD))
def test_bad_experiment_files_are_rejected_with_one_line(tmp_path, case):
    text, expected = BAD[case]
    path = write_csv(tmp_path / "bad.csv", text)
    with pytest.raises(ParameterError) as err:
        v.read_experiment(path)
    assert str(path) in str(err.value) and expected in str(err.value)
    result = runner.invoke(app, ["validate", "--experiment", str(path), *FAST])
    assert result.exit_code == 2 and result.stdout == ""
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("swarm: error: experiment file ")
    assert expected in lines[0]


def test_comments_blank_lines_bom_and_nan_are_accepted(tmp_path):
    path = tmp_path / "ok.csv"
    path.write_bytes("\ufeff# Fig. 6\nField_mT, gradient_mT_per_m ,seconds,sd,note\n\n"
                     "2,100,nan,,still\n3,500,1.1,,\n".encode())
    rows = v.read_experiment(path)
    assert [(m.field_mT, m.gradient_mT_per_m, m.sd, m.line) for m in rows] == [
        (2.0, 100.0, None, 4), (3.0, 500.0, None, 5)]
    assert math.isnan(rows[0].seconds) and rows[1].seconds == 1.1


@pytest.mark.parametrize(("args", "expected"), [
    (["--fit", "chain-length"], "--fit needs --experiment"),
    (["--fields", "0,3"], "--fields '0,3' gives 0"),
    (["--gradients", "100:50:10"], "--gradients '100:50:10' is not a list"),
    (["--gradients", "500,1500"], "gives 1500; allowed: values > 0 and <= 1000"),
    (["--fields", "1,,2"], "--fields '1,,2' is not a list a,b,c"),
    (["--fields", "2,3,"], "--fields '2,3,' is not a list a,b,c"),
    (["--plot", "fig.jpg"], "unknown figure type '.jpg'"),
    (["--table", "t.txt"], "ending in .csv"),
    (["--distance", "5"], "--distance 5 mm; allowed"),
    (["--chain-length", "0"], "chain-length = 0 particles is out of range"),
    (["--duration", "1", *FAST], "at 2 mT and 100 mT/m the swarm does not travel 1 mm within "
     "duration = 1 s"),
    (["--dt", "50", "--minor-steps", "100", *FAST], "mm per major step at 300 mT/m"),
])
def test_bad_options_exit_2_with_one_line(args, expected, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    result = runner.invoke(app, ["validate", *args])
    assert result.exit_code == 2
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and expected in lines[0], lines


def test_fit_of_an_unknown_parameter(tmp_path):
    path = write_csv(tmp_path / "e.csv", "field_mT,gradient_mT_per_m,seconds\n3,500,1\n")
    result = runner.invoke(app, ["validate", "--experiment", str(path), "--fit", "friction"])
    assert result.exit_code == 2
    assert "allowed: chain-length, particle-diameter" in result.stderr


def test_parse_values():
    assert v.parse_values("100:1000:100", "g", 0, 1000) == tuple(range(100, 1001, 100))
    assert v.parse_values("3, 2,3", "f", 0, 100) == (2.0, 3.0)
    assert v.parse_values("0.1:0.3:0.1", "f", 0, 100) == (0.1, 0.2, 0.3)


def test_experiment_fifo_is_one_line_not_a_hang(tmp_path):
    """In a real process with a time limit: reading a FIFO waited for a writer for ever."""
    fifo = tmp_path / "exp.csv"
    os.mkfifo(fifo)
    done = subprocess.run([sys.executable, "-m", "swarmcli", "validate", "--experiment",
                           str(fifo)], capture_output=True, text=True, timeout=60)
    assert done.returncode == 2, (done.stdout, done.stderr)
    lines = done.stderr.strip().splitlines()
    assert len(lines) == 1 and f"experiment file {fifo} is not a regular file" in lines[0]
