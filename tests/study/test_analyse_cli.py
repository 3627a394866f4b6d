"""``swarm study analyse`` and ``swarm study power`` on a study run headless by simulated
participants (issue 32, items 4 and 6): the tables, the figures, the report, the power table,
and their bad input."""

from __future__ import annotations

import json

import pytest
from typer.testing import CliRunner

from swarmcli.cli.app import app

PROTOCOL = """\
format = 1
[study]
name = "limits"
seed = 2
counterbalance = "williams"
repetitions = 2
input = "keyboard"
[trial]
network = "y"
flow-model = "poiseuille"
duration = 3.5
particles = 40
[conditions.low]
gradient-limit = 100
[conditions.high]
gradient-limit = 1000
[questionnaires]
after_block = ["nasa-tlx"]
"""
runner = CliRunner()


def swarm(*args: str):
    return runner.invoke(app, list(args))


@pytest.fixture(scope="module")
def study(tmp_path_factory):
    folder = tmp_path_factory.mktemp("study") / "limits"
    folder.mkdir()
    (folder / "protocol.toml").write_text(PROTOCOL)
    for who in ("P01", "P02", "P03"):
        done = swarm("study", "run", str(folder), "--participant", who, "--headless")
        assert done.exit_code == 0, done.output
    return folder


def test_analyse_tells_conditions_learning_and_the_model(study, tmp_path):
    plots, report = tmp_path / "plots", tmp_path / "plots" / "report.html"
    done = swarm("study", "analyse", str(study), "--plots", str(plots), "--report", str(report))
    assert done.exit_code == 0, done.output
    assert "12 trials of 3 participants" in done.output
    assert "Mixed model: success_percent ~ C(condition) + trial_index" in done.output
    for name in ("learning-curves.png", "conditions.png", "nasa-tlx.png"):
        assert (plots / name).read_bytes()[:4] == b"\x89PNG"
    page = report.read_text()
    assert "<table>" in page and 'src="learning-curves.png"' in page
    doc = json.loads(swarm("study", "analyse", str(study), "--json").stdout)
    rows = {r["condition"]: r for r in doc["conditions"]}
    assert rows["low"]["trials"] == rows["high"]["trials"] == 6
    assert rows["high"]["participants"] == 3
    assert {t["term"] for t in doc["mixed_model"]["terms"]} == {
        "Intercept", "C(condition)[T.low]", "trial_index"}
    assert {r["condition"] for r in doc["tlx"]} == {"low", "high"}
    again = swarm("study", "analyse", str(study), "--plots", str(plots))
    assert again.exit_code == 2 and "--force" in again.output


def test_novices_against_an_experts_folder(study):
    doc = json.loads(swarm("study", "analyse", str(study), "--json", "--expert",
                           str(study / "participants" / "P01")).stdout)
    assert {r["condition"] for r in doc["expert"]} == {"low", "high"}
    assert all(r["expert_trials"] == 2 for r in doc["expert"])


def test_power_gives_one_row_per_cohort_size(study):
    done = swarm("study", "power", str(study), "--effect", "low vs high: 20 pp",
                 "--participants", "4,8", "--repeats", "30", "--json")
    assert done.exit_code == 0, done.output
    doc = json.loads(done.stdout)
    assert [r["participants"] for r in doc["sizes"]] == [4, 8]
    assert all(0 <= r["ci95_low"] <= r["power"] <= r["ci95_high"] <= 1 for r in doc["sizes"])
    assert doc["model"]["designs"] == 3 and doc["effect"]["points"] == 20


@pytest.mark.parametrize("args,needle", [
    (["power", "{s}", "--effect", "low vs medium: 5 pp"], "condition 'medium' is not in"),
    (["power", "{s}", "--effect", "low vs high: 5 pp", "--participants", "1"],
     "--participants '1'"),
    (["power", "{s}", "--effect", "low vs high: 5 pp", "--repeats", "0"], "--repeats 0"),
    (["power", "{s}", "--effect", "low vs high: 5 pp", "--alpha", "2"], "--alpha 2"),
    (["analyse", "{s}", "--report", "r.pdf", "--plots", "p"], "ending in .md or .html"),
    (["analyse", "{s}", "--report", "r.md"], "needs --plots"),
])
def test_bad_input_is_one_line(study, tmp_path, args, needle):
    done = swarm("study", *[a.replace("{s}", str(study)) for a in args])
    assert done.exit_code == 2, done.output
    assert needle in done.output and len(done.output.strip().splitlines()) == 1, done.output


def test_the_export_writes_parquet_with_the_csvs_rows_and_typed_columns(study, tmp_path):
    import pandas as pd

    done = swarm("study", "export", str(study), "--out", str(tmp_path / "export"))
    assert done.exit_code == 0, done.output
    table = pd.read_parquet(tmp_path / "export" / "trials.parquet")
    csv = pd.read_csv(tmp_path / "export" / "trials.csv")
    assert table.shape == csv.shape == (12, len(csv.columns))
    assert list(table.columns) == list(csv.columns)
    assert table["order"].dtype.kind == "i" and table["success_percent"].dtype.kind == "f"
    assert (table["success_percent"].to_numpy() == csv["success_percent"].to_numpy()).all()


def test_the_fit_finds_the_grid_point_people_were_drawn_from():
    """fit() on a simulated grid whose success per condition is known: people made from one
    point (plus noise) are fitted to it, and the held-out error is the noise's size."""
    import numpy as np
    import pandas as pd

    from swarmcli.study import fit_operator as fo

    simulated = [{"point": {"reaction": r, "direction-sd": d},
                  "success": {"low": 60 - 100 * r - d, "high": 90 - 100 * r - 0.5 * d}}
                 for r in (0.1, 0.2, 0.3) for d in (5.0, 15.0, 30.0)]
    truth = simulated[4]  # reaction 0.2, direction-sd 15
    rng = np.random.default_rng(0)
    rows = [{"participant": f"P{i}", "condition": c, "trial_index": t,
             "success_percent": truth["success"][c] + rng.normal(0, 1.0)}
            for i in range(5) for t, c in enumerate(["low", "high"] * 3, 1)]
    doc = fo.fit(pd.DataFrame(rows), simulated)
    assert all(p["fit"] == truth["point"] for p in doc["participants"].values())
    assert doc["population"]["reaction"] == {"mean": 0.2, "sd": 0.0}
    assert all(e < 1.5 for e in doc["held_out"]["mean_abs_error_pp"].values())
    assert doc["input"] == "autopilot:operator:reaction=0.2,direction-sd=15"
    assert not any(p["at_grid_edge"] for p in doc["participants"].values())


def test_fit_operator_writes_the_fit_and_its_input_steers(study):
    done = swarm("study", "fit-operator", str(study), "--grid", "reaction=0.1,0.2",
                 "--grid", "direction-sd=10", "--seeds", "1", "--json")
    assert done.exit_code == 0, done.output
    doc = json.loads(done.stdout)
    assert set(doc["participants"]) == {"P01", "P02", "P03"} and doc["grid_points"] == 2
    assert json.loads((study / "operator-fit.json").read_text())["input"] == doc["input"]
    run = swarm("steer", "--headless", "--no-log", "--network", "y", "--duration", "0.5",
                "--input", doc["input"])
    assert run.exit_code == 0, run.output
    bad = swarm("study", "fit-operator", str(study), "--grid", "nosuch=1,2")
    assert bad.exit_code == 2 and len(bad.output.strip().splitlines()) == 1, bad.output


def test_simulate_runs_a_cohort_from_a_fitted_population(study, tmp_path):
    fitted = swarm("study", "fit-operator", str(study), "--grid", "reaction=0.1,0.2",
                   "--grid", "direction-sd=10,20", "--seeds", "1")
    assert fitted.exit_code == 0, fitted.output
    cohort = tmp_path / "dry"
    cohort.mkdir()
    (cohort / "protocol.toml").write_text(PROTOCOL)
    done = swarm("study", "simulate", str(cohort), "--participants", "2", "--population",
                 str(study), "--json")
    assert done.exit_code == 0, done.output
    doc = json.loads(done.stdout.strip().splitlines()[-1])
    assert [d["participant"] for d in doc["participants"]] == ["S001", "S002"]
    assert all(d["trials"] == 4 and d["finished"] for d in doc["participants"])
    import csv

    text = (cohort / "participants" / "S002" / "trials.csv").read_text()
    rows = list(csv.DictReader(text.splitlines()))
    assert len(rows) == 4 and rows[0]["input"].startswith("autopilot:operator:")
    assert rows[0]["input"] == doc["participants"][1]["input"]
    again = json.loads(swarm("study", "simulate", str(cohort), "--participants", "2",
                             "--population", str(study), "--json").stdout.splitlines()[-1])
    assert all(d["trials"] == 0 for d in again["participants"])  # complete: left as they are
    for args, needle in ((["--participants", "0"], "--participants 0"),
                         (["--prefix", "1x"], "--prefix '1x'"),
                         (["--population", str(tmp_path / "none.json")], "does not exist")):
        bad = swarm("study", "simulate", str(cohort), *args)
        assert bad.exit_code == 2 and needle in bad.output, bad.output


def test_an_experts_session_logs_are_matched_to_the_conditions(study, tmp_path):
    logs = tmp_path / "expert"
    logs.mkdir()
    trial = ["steer", "--headless", "--network", "y", "--flow-model", "poiseuille",
             "--duration", "3.5", "--particles", "40", "--input", "autopilot:expert"]
    for name, limit in (("a", "100"), ("b", "1000"), ("c", "1000"), ("d", "500")):
        done = swarm(*trial, "--gradient-limit", limit, "--log", str(logs / f"{name}.h5"))
        assert done.exit_code == 0, done.output
    doc = json.loads(swarm("study", "analyse", str(study), "--json", "--expert",
                           str(logs)).stdout)
    rows = {r["condition"]: r for r in doc["expert"]}
    # d (500 mT/m) is no condition of the protocol: left out
    assert rows["low"]["expert_trials"] == 1 and rows["high"]["expert_trials"] == 2
    empty = tmp_path / "none"
    empty.mkdir()
    swarm(*trial, "--gradient-limit", "500", "--log", str(empty / "x.h5"))
    bad = swarm("study", "analyse", str(study), "--expert", str(empty))
    assert bad.exit_code == 2 and "no session log there matches" in bad.output
