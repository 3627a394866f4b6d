"""swarm sensitivity: one assumption changed at a time on common seeds, Morris screening,
resume, and the tornado chart of swarm report --kind sensitivity."""

from __future__ import annotations

import csv
import json
import statistics

import pytest
from typer.testing import CliRunner

from swarmcli.cli.app import app
from swarmcli.errors import ParameterError
from swarmcli.sweep.sensitivity import ASSUMPTIONS, make_sensitivity_plan, sites_of

BASE = ["--network", "straight", "--particles", "30", "--duration", "1.5", "--workers", "1"]


def _rows(folder):
    with open(folder / "summary.csv", newline="") as f:
        return list(csv.DictReader(f))


def test_a_study_measures_each_change_against_the_baseline_on_the_same_seeds(tmp_path):
    out = tmp_path / "s"
    args = ["sensitivity", *BASE, "--at", "start=clump,flow=0.01", "--assumption",
            "friction,mobility", "--trials", "3", "--out", str(out), "--json",
            "--flow-model", "poiseuille"]
    r = CliRunner().invoke(app, args)
    assert r.exit_code == 0, r.output
    study = json.loads(r.stdout.strip().splitlines()[-1])
    rows = _rows(out)
    assert len(rows) == 5 * 3  # baseline + 2 friction + 2 mobility values, 3 trials each
    seeds = {}
    for row in rows:  # common random numbers: every point of the site runs the same seeds
        seeds.setdefault(row["trial"], set()).add(row["seed"])
    assert all(len(s) == 1 for s in seeds.values())
    success = {}
    for row in rows:
        success.setdefault((row["assumption"], row["value"]), {})[row["trial"]] = float(
            row["success_percent"])
    base = success[("baseline", "as given")]
    (site,) = study["sites"]
    assert site["baseline"]["mean"] == pytest.approx(statistics.fmean(base.values()))
    for a in site["assumptions"]:
        for v in a["variants"]:
            mine = success[(a["name"], v["value"])]
            deltas = [mine[t] - base[t] for t in base]
            assert v["change"]["mean"] == pytest.approx(statistics.fmean(deltas))
            assert v["change"]["sd"] == pytest.approx(statistics.stdev(deltas))
    sphere = next(v for a in site["assumptions"] if a["name"] == "mobility"
                  for v in a["variants"] if v["value"] == "sphere")
    assert sphere["changes"] == {"mobility": "sphere"}
    assert sphere["change"]["mean"] < 0  # 50 times slower than the paper's drift
    again = CliRunner().invoke(app, args)  # resumes: nothing left to run
    assert again.exit_code == 0 and "0 trials run" in again.output, again.output
    png = tmp_path / "tornado.png"
    drawn = CliRunner().invoke(app, ["report", str(out), "--kind", "sensitivity", "-o",
                                     str(png), "--table", "json"])
    assert drawn.exit_code == 0 and png.stat().st_size > 0, drawn.output
    table = json.loads(png.with_suffix(".json").read_text())
    changes = {(r["assumption"], r["value"]): r["change_points"]
               for r in table["panels"][0]["rows"]}
    assert changes[("mobility", "sphere")] == pytest.approx(sphere["change"]["mean"])


def test_the_tornado_draws_one_bar_per_value_in_order_of_effect(tmp_path):
    out = tmp_path / "s"
    r = CliRunner().invoke(app, ["sensitivity", *BASE, "--at", "flow=0.01", "--assumption",
                                 "mobility,friction", "--trials", "2", "--out", str(out),
                                 "--flow-model", "poiseuille"])
    assert r.exit_code == 0, r.output
    from swarmcli.plots.report import draw
    from swarmcli.report import make_report

    report = make_report([out], kind="sensitivity")
    fig = draw(report)
    bars = {p.get_gid(): p.get_width() for p in fig.axes[0].patches if p.get_gid()}
    data = json.loads((out / "sensitivity.json").read_text())["sites"][0]
    for a in data["assumptions"]:
        for v in a["variants"]:
            assert bars[f"bar:{a['name']}:{v['value']}"] == pytest.approx(v["change"]["mean"])
    order = report.panels[0].data["order"]
    assert order[0] == "mobility"  # the largest change heads the chart


def test_morris_screening_runs_salib_over_its_samples(tmp_path):
    out = tmp_path / "m"
    r = CliRunner().invoke(app, ["sensitivity", *BASE, "--at", "flow=0.01", "--assumption",
                                 "friction", "--morris", "2", "--levels", "4", "--trials", "1",
                                 "--out", str(out), "--flow-model", "poiseuille", "--json"])
    assert r.exit_code == 0, r.output
    study = json.loads(r.stdout.strip().splitlines()[-1])
    morris = study["sites"][0]["morris"]
    assert set(morris) == {"friction", "floor-friction", "dt", "chain-length",
                           "pulse-amplitude", "brownian"}
    assert all(m["mu_star"] >= 0 and m["sigma"] >= 0 for m in morris.values())
    rows = _rows(out)
    assert sum(r["assumption"] == "morris" for r in rows) == 2 * (6 + 1)  # R (k + 1) samples


def test_default_sites_are_the_papers_points_and_bad_input_is_refused():
    sites = sites_of(None)
    assert len(sites) == 24 + 10  # fig7: 2 starts x 12 flows; fig8: 10 gradient limits
    assert sites[0].settings["gradient-limit"] == 500.0 and sites[-1].settings["flow"] == 0.02
    plan = make_sensitivity_plan({}, at=["start=clump,flow=0.06"], trials=1)
    assert len(plan.points) == 1 + sum(len(a.variants) for a in ASSUMPTIONS)
    for bad, message in ((["flow"], "is not KEY=VALUE"), (["flow=0.01:0.02:0.01"], "one value"),
                         (["fig9"], "not KEY=VALUE")):
        with pytest.raises(ParameterError, match=message):
            sites_of(bad)
    r = CliRunner().invoke(app, ["sensitivity", "--assumption", "gravity", "--at", "flow=0.01"])
    assert r.exit_code == 2 and "--assumption 'gravity' is unknown" in r.output
    r = CliRunner().invoke(app, ["sensitivity", "--morris", "3", "--levels", "3", "--at",
                                 "flow=0.01"])
    assert r.exit_code == 2 and "even number of levels" in r.output


def test_a_study_on_a_dask_cluster_gives_the_serial_rows(tmp_path):
    """The sweep machinery's Dask backend (a real LocalCluster) runs a study's design with the
    same seeds and outcomes as one worker in this process."""
    args = ["sensitivity", "--network", "straight", "--particles", "30", "--duration", "1.5",
            "--at", "flow=0.01", "--assumption", "dt", "--trials", "2", "--flow-model",
            "poiseuille", "--json"]
    runs = {}
    for name, how in (("serial", ["--workers", "1"]), ("dask", ["--dask", "local",
                                                                 "--workers", "2"])):
        r = CliRunner().invoke(app, [*args, *how, "--out", str(tmp_path / name)])
        assert r.exit_code == 0, r.output
        runs[name] = sorted((row["point"], row["trial"], row["seed"], row["success_percent"],
                             row["outlet_out"]) for row in _rows(tmp_path / name))
    assert runs["dask"] == runs["serial"] and len(runs["serial"]) == 3 * 2
