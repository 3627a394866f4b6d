"""Power from simulated studies (issue 32, item 6): ``swarm study simulate STUDY --participants
4,6 --repeats R`` runs the protocol's cohorts in parallel (a real local process pool, and a
real Dask LocalCluster), one study folder per repeat, resumable; ``swarm study power OUT``
counts how often each size's cohorts find the effect with the mixed model of ``analyse``.

The protocol is small (3 conditions x 1 repetition, 3.5 s trials of 40 chains on the y
network with a uniform flow: about a tenth of a second a trial): ``low`` (100 mT/m), ``mid``
(150 mT/m, a real effect of some 9 pp) and ``twin`` (100 mT/m with the haptics off: a null
effect, the same trial for a headless operator)."""

from __future__ import annotations

import csv
import json
import math
import shutil

import numpy as np
import pytest
from typer.testing import CliRunner

from swarmcli.cli.app import app
from swarmcli.study import power, simulations

PROTOCOL = """\
format = 1
[study]
name = "limits"
seed = 2
counterbalance = "williams"
repetitions = 1
input = "keyboard"
[trial]
network = "y"
flow-model = "uniform"
duration = 3.5
particles = 40
[conditions.low]
gradient-limit = 100
[conditions.mid]
gradient-limit = 150
[conditions.twin]
gradient-limit = 100
haptics = "off"
"""
runner = CliRunner()


def swarm(*args: str):
    return runner.invoke(app, list(args))


def power_of(out, effect: str, *more: str) -> dict:
    """swarm study power OUT --effect EFFECT --json, its fits in this process (the pool's
    start would cost more than the fits of three small studies)."""
    done = swarm("study", "power", str(out), "--effect", effect, "--workers", "1", "--json",
                 *more)
    assert done.exit_code == 0, done.output
    return json.loads(done.stdout)


def new_study(folder):
    folder.mkdir(parents=True)
    (folder / "protocol.toml").write_text(PROTOCOL)
    return folder


def success(out):
    """Every simulated trial's success, by (repeat, participant, order)."""
    found = {}
    for path in sorted(out.glob("r*/participants/*/trials.csv")):
        for row in csv.DictReader(path.read_text().splitlines()):
            found[(path.parts[-4], row["participant"], row["order"])] = row["success_percent"]
    return found


@pytest.fixture(scope="module")
def simulated(tmp_path_factory):
    """3 simulated studies of 6 participants on two worker processes (a real pool)."""
    study = new_study(tmp_path_factory.mktemp("sim") / "limits")
    done = swarm("study", "simulate", str(study), "--participants", "4,6", "--repeats", "3",
                 "--workers", "2", "--json")
    assert done.exit_code == 0, done.output
    return study, json.loads(done.stdout), study / "simulations"


def test_each_repeat_is_a_study_folder_of_its_own_run_on_the_pool(simulated):
    study, doc, out = simulated
    assert doc["backend"] == "2 worker processes" and doc["finished"] == 3
    assert doc["participants_per_study"] == 6 and doc["sizes"] == [4, 6]
    assert sorted(d["repeat"] for d in doc["run"]) == [0, 1, 2]
    assert all(d["trials_run"] == 6 * 3 for d in doc["run"])
    manifest = json.loads((out / simulations.MANIFEST).read_text())
    assert manifest["conditions"] == ["low", "mid", "twin"]
    assert manifest["population"] == "built-in" and manifest["repeats"] == 3
    inputs = {}
    for r in range(3):
        folder = out / f"r{r:03d}"
        assert json.loads((folder / "repeat.json").read_text())["finished"]
        record = json.loads((folder / "study.json").read_text())
        assert list(record["participants"]) == [f"S{k:03d}" for k in range(1, 7)]
        rows = list(csv.DictReader((folder / "participants" / "S001" / "trials.csv")
                                   .read_text().splitlines()))
        assert len(rows) == 3
        inputs[r] = rows[0]["input"]
        # the study's own protocol (its seed: the same trials in every repeat), other people
        assert [x["seed"] for x in rows] == ["2", "3", "4"]
    assert len(set(inputs.values())) == 3, inputs
    assert not (study / "participants").exists()  # the study itself is left alone


def test_a_rerun_skips_finished_repeats_and_resumes_a_broken_one(simulated, tmp_path):
    _, _, out = simulated
    copy = tmp_path / "limits"
    shutil.copytree(out.parent, copy)
    sims = copy / "simulations"
    before = success(sims)
    again = swarm("study", "simulate", str(copy), "--participants", "4,6", "--repeats", "3",
                  "--json")
    doc = json.loads(again.stdout)
    assert again.exit_code == 0 and doc["run"] == [] and doc["skipped"] == 3, again.output
    # repeat 1 stopped in the middle of participant S005: its last trial and what followed lost
    broken = sims / "r001"
    (broken / "repeat.json").unlink()
    shutil.rmtree(broken / "participants" / "S006")
    table = broken / "participants" / "S005" / "trials.csv"
    table.write_text("".join(table.read_text().splitlines(keepends=True)[:3]))
    again = swarm("study", "simulate", str(copy), "--participants", "4,6", "--repeats", "3",
                  "--workers", "1", "--json")
    doc = json.loads(again.stdout)
    assert again.exit_code == 0, again.output
    assert [d["repeat"] for d in doc["run"]] == [1] and doc["run"][0]["trials_run"] == 1 + 3
    assert success(sims) == before  # the same trials, the same people: the same results


def test_power_rises_with_cohort_size_and_a_null_is_rarely_found(simulated):
    _, _, out = simulated
    as_simulated = power_of(out, "low vs mid")
    sizes = {r["participants"]: r for r in as_simulated["sizes"]}
    assert as_simulated["source"] == "simulated studies" and set(sizes) == {4, 6}
    assert all(r["repeats"] == 3 and r["unfitted"] == 0 for r in sizes.values())
    assert sizes[6]["mean_se"] < sizes[4]["mean_se"]
    truth = as_simulated["simulated_difference"]
    assert truth["studies"] == 3 and 3 < truth["estimate"] < 20, truth
    assert sizes[6]["power"] >= sizes[4]["power"]
    big = power_of(out, "low vs mid: 20 pp")
    assert [r["power"] for r in big["sizes"]] == [1.0, 1.0]  # several SE: always found
    # a stated effect between the two sizes' reach (1.96 SE at 4 and at 6 people): found
    # more often with 6 than with 4
    stated = 1.96 * math.sqrt(sizes[4]["mean_se"] * sizes[6]["mean_se"])
    doc = power_of(out, f"low vs mid: {stated:.3f} pp")
    rows = {r["participants"]: r for r in doc["sizes"]}
    assert doc["shift"] == pytest.approx(stated - truth["estimate"], abs=1e-3)
    assert rows[6]["power"] > rows[4]["power"], rows
    # a null: twin is low with the haptics off (nothing a headless operator feels), and the
    # same null stated as 0 pp on mid. With 3 repeats a rate cannot be told to 5 %: at most
    # one of 3 (two or more has a chance of 0.7 % at a true 5 %); the model's SE here is
    # several times the estimates' spread over repeats, so none is found in fact
    for effect in ("low vs twin", "low vs twin: 0 pp", "low vs mid: 0 pp"):
        doc = power_of(out, effect)
        assert all(r["significant"] <= 1 for r in doc["sizes"]), (effect, doc["sizes"])
    twin = power_of(out, "low vs twin")["simulated_difference"]
    assert abs(twin["estimate"]) < 2.0, twin


def test_the_power_table_in_text_and_fits_on_a_pool(simulated):
    _, _, out = simulated
    done = swarm("study", "power", str(out), "--effect", "low vs mid: 5 pp", "--workers", "2",
                 "--participants", "6", "--repeats", "2")
    assert done.exit_code == 0, done.output
    assert "the mixed model on 2 simulated studies, on 2 worker processes" in done.stderr
    assert "power to find mid +5 pp against low" in done.stdout
    assert "shifted by" in done.stdout and "people  studies   power" in done.stdout
    table = done.stdout.strip().splitlines()[-1].split()
    assert table[:2] == ["6", "2"]
    one = power_of(out, "low vs mid", "--repeats", "1")["simulated_difference"]
    assert one["studies"] == 1 and one["ci95_low"] is None  # no interval from one study


def test_the_shift_is_the_refit_of_shifted_trials(simulated):
    """Adding c to B's trials moves the mixed model's B coefficient by c and leaves its SE:
    the stated effect needs no refit."""
    import pandas as pd

    from swarmcli.study import analysis
    from swarmcli.study.analysis_report import study_trials

    _, _, out = simulated
    df = analysis.prepared(study_trials(out / "r000"))
    df = df.assign(condition=pd.Categorical(df["condition"], ["low", "mid", "twin"]))
    fit = simulations.fit_repeat(simulations.FitJob(str(out / "r000"), 0, (6,), "low", "mid"))
    row = fit["fits"][0]
    shifted = df.assign(success_percent=df["success_percent"]
                        + np.where(df["condition"] == "mid", -4.0, 0.0))
    term = next(r for r in analysis.mixed_model(shifted).rows if r["term"].endswith("[T.mid]"))
    assert term["estimate"] == pytest.approx(row["estimate"] - 4.0, abs=1e-3)
    assert term["se"] == pytest.approx(row["se"], rel=1e-3)


def test_dask_local_cluster_gives_the_serial_studies(tmp_path):
    """The same seeds give the same trials serially and on a real Dask LocalCluster."""
    runs = {}
    for name, how in (("serial", ["--workers", "1"]), ("dask", ["--dask", "local",
                                                                "--workers", "2"])):
        study = new_study(tmp_path / name)
        done = swarm("study", "simulate", str(study), "--participants", "2,3", "--repeats", "2",
                     *how, "--json")
        assert done.exit_code == 0, done.output
        doc = json.loads(done.stdout)
        assert doc["finished"] == 2
        runs[name] = (success(study / "simulations"), doc["backend"])
        power_doc = json.loads(swarm("study", "power", str(study / "simulations"), "--effect",
                                     "low vs mid: 5 pp", *how, "--json").stdout)
        runs[name] += (power_doc["sizes"],)
    assert runs["dask"][1] == "a local Dask cluster of 2 workers"
    assert runs["serial"][1] == "1 worker (in this process)"
    assert runs["dask"][0] == runs["serial"][0] and len(runs["serial"][0]) == 2 * 3 * 3
    assert runs["dask"][2] == runs["serial"][2]


def test_a_fitted_population_draws_each_repeats_people(tmp_path):
    study = new_study(tmp_path / "fitted")
    fit = tmp_path / "operator-fit.json"
    fit.write_text(json.dumps({"population": {"reaction": {"mean": 0.15, "sd": 0.05},
                                              "direction-sd": {"mean": 15, "sd": 5}}}))
    done = swarm("study", "simulate", str(study), "--participants", "2", "--repeats", "2",
                 "--population", str(fit), "--out", str(tmp_path / "sims"), "--json")
    assert done.exit_code == 0, done.output
    first = [list(csv.DictReader((tmp_path / "sims" / r / "participants" / "S001" /
                                  "trials.csv").read_text().splitlines()))[0]["input"]
             for r in ("r000", "r001")]
    assert all(i.startswith("autopilot:operator:direction-sd=") for i in first)
    assert first[0] != first[1]
    # other settings into the same folder: refused, --force starts over
    bad = swarm("study", "simulate", str(study), "--participants", "2", "--repeats", "2",
                "--out", str(tmp_path / "sims"), "--json")
    assert bad.exit_code == 2 and "other settings (population differ)" in bad.output
    again = swarm("study", "simulate", str(study), "--participants", "2", "--repeats", "1",
                  "--out", str(tmp_path / "sims"), "--force", "--json")
    assert again.exit_code == 0, again.output
    assert sorted(p.name for p in (tmp_path / "sims").iterdir()) == ["r000", "simulation.json"]


def test_simulated_power_counts_as_the_normal_law_says():
    """The aggregation alone, on fits drawn from a normal law: a null is found 5 % of the
    time (within its Wilson interval), a stated effect of 2.8 SE (5.6 pp at an SE of 2)
    about 80 % (the normal power), and a cohort the model could not fit counts as not
    found."""
    rng = np.random.default_rng(7)
    fits = [{"repeat": r, "fits": [
        {"participants": 4, "estimate": 9.0 + 2.0 * rng.standard_normal(), "se": 2.0, "p": 0},
        {"participants": 8, "estimate": 9.0 + 1.0 * rng.standard_normal(), "se": 1.0, "p": 0}]}
        for r in range(2000)]
    null = power.simulated_power(fits, power.Effect("a", "b", 0.0), [4, 8])
    for row in null["sizes"]:
        assert row["ci95_low"] <= 0.05 <= row["ci95_high"], row
    stated = power.simulated_power(fits, power.Effect("a", "b", 5.6), [4])["sizes"][0]
    assert stated["ci95_low"] - 0.01 <= 0.80 <= stated["ci95_high"] + 0.01, stated
    fits[0]["fits"][0] = {"participants": 4, "error": "the success does not vary"}
    row = power.simulated_power(fits, power.Effect("a", "b", None), [4])["sizes"][0]
    assert row["unfitted"] == 1 and row["repeats"] == 2000 and row["power"] > 0.99


def test_a_protocol_played_by_one_autopilot_is_refused(tmp_path):
    """input = autopilot:expert plays everyone alike: every simulated study would be the
    same (with --population, the fitted people play instead)."""
    study = tmp_path / "expert"
    study.mkdir()
    (study / "protocol.toml").write_text(PROTOCOL.replace('"keyboard"', '"autopilot:expert"'))
    done = swarm("study", "simulate", str(study), "--participants", "2,3", "--repeats", "2")
    assert done.exit_code == 2 and "plays every participant alike" in done.output, done.output
    assert sorted(p.name for p in study.iterdir()) == ["protocol.toml"]


@pytest.mark.parametrize("args,needle", [
    (["simulate", "{s}", "--participants", "4,x"], "--participants '4,x'"),
    (["simulate", "{s}", "--participants", "4,1"], "cohort sizes from 2"),
    (["simulate", "{s}", "--participants", "4", "--repeats", "0"], "--repeats 0"),
    (["simulate", "{s}", "--participants", "4", "--workers", "2"], "--workers: one cohort"),
    (["simulate", "{s}", "--participants", "4", "--out", "x"], "--out: one cohort"),
    (["simulate", "{s}", "--participants", "4,6", "--prefix", "P"], "--prefix 'P'"),
    (["simulate", "{s}", "--participants", "4,6", "--dask", "remote"], "--dask 'remote'"),
    (["simulate", "{s}", "--participants", "4,6", "--out", "{s}"], "is an input"),
    (["simulate", "{s}", "--participants", "4,6", "--out", "{s}/protocol.toml"],
     "is an input"),
    (["simulate", "{s}", "--participants", "4,6", "--out", "{t}/other"], "holds no simulated"),
    (["simulate", "{s}", "--participants", "4,6", "--out", "{t}/no/such"], "does not exist"),
    (["simulate", "{s}", "--participants", "4,6", "--out", "{t}/new", "--scheduler",
      "tcp://127.0.0.1:9"], "cannot connect"),
    (["power", "{o}", "--effect", "low vs mid: 5 pp", "--seed", "3"], "--seed 3"),
    (["power", "{o}", "--effect", "low vs mid: 5 pp", "--participants", "12"],
     "have 6 participants"),
    (["power", "{o}", "--effect", "low vs high"], "condition 'high' is not in"),
    (["power", "{o}", "--effect", "low vs mid: 5 pp", "--repeats", "0"], "--repeats 0"),
    (["power", "{o}", "--effect", "low vs mid: 5 pp", "--alpha", "1"], "--alpha 1"),
    (["power", "{s}", "--effect", "low vs mid: 5 pp", "--workers", "2"],
     "a study's bootstrap runs in this process"),
])
def test_bad_input_is_one_line_and_writes_nothing(simulated, tmp_path, args, needle):
    study, _, out = simulated
    (tmp_path / "other").mkdir()
    (tmp_path / "other" / "notes.txt").write_text("mine")
    before = sorted(p.name for p in out.iterdir())
    argv = [a.replace("{s}", str(study)).replace("{o}", str(out)).replace("{t}", str(tmp_path))
            for a in args]
    done = swarm("study", *argv)
    assert done.exit_code == 2, done.output
    assert needle in done.output and len(done.output.strip().splitlines()) == 1, done.output
    assert sorted(p.name for p in out.iterdir()) == before
    assert not (study / "participants").exists()
    assert sorted(p.name for p in (tmp_path / "other").iterdir()) == ["notes.txt"]
    assert not (tmp_path / "new").exists()
