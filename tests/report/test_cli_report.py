"""``swarm report``: files that open as images, tables that hold the plotted numbers, and
one-line errors with exit code 2 for bad input."""

from __future__ import annotations

import csv
import json
import shutil
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
import pytest
from PIL import Image
from typer.testing import CliRunner

from swarmcli.cli.app import app
from tests.report.conftest import HAND_FLOWS, HAND_STARTS, h5_summary, read_csv
from tests.report.test_figures import expected_success

runner = CliRunner()


def report(*args: str):
    return runner.invoke(app, ["report", *map(str, args)])


def test_png_svg_and_pdf_open_as_images(hand_sweep, tmp_path):
    for name in ("fig.png", "fig.svg", "fig.pdf", "FIG2.PNG"):
        out = tmp_path / name
        result = report(hand_sweep, "--out", out)
        assert result.exit_code == 0, result.output
        assert f"-> {out}" in result.stdout
    with Image.open(tmp_path / "fig.png") as im:
        im.verify()
        assert im.format == "PNG" and im.size[0] > 300
    with Image.open(tmp_path / "FIG2.PNG") as im:
        assert im.format == "PNG"
    root = ET.parse(tmp_path / "fig.svg").getroot()
    assert root.tag.endswith("svg")
    assert (tmp_path / "fig.pdf").read_bytes().startswith(b"%PDF")


def test_table_json_holds_the_plotted_numbers(hand_sweep, tmp_path):
    out = tmp_path / "fig7.png"
    result = report(hand_sweep, "--out", out, "--x", "flow", "--group", "start",
                    "--paper", "fig7", "--table", "json")
    assert result.exit_code == 0, result.output
    doc = json.loads((tmp_path / "fig7.json").read_text())
    assert doc["format"] == "swarm-report" and doc["kind"] == "success"
    assert doc["trials"] == 24
    panel = doc["panels"][0]
    assert panel["x_label"] == "inlet flow speed (m/s)" and panel["x"] == "flow"
    assert panel["group"] == "start"
    want = expected_success(read_csv(hand_sweep / "summary.csv"))
    mine = [r for r in panel["rows"] if r["source"] == "swarm"]
    assert len(mine) == len(HAND_STARTS) * len(HAND_FLOWS)
    for r in mine:
        xs, mean, sd = want[r["series"]]
        k = list(xs).index(r["flow"])
        assert r["success_mean_percent"] == pytest.approx(mean[k])
        assert r["success_sd_percent"] == pytest.approx(sd[k])
        assert r["trials"] == 4
    paper = [r for r in panel["rows"] if r["source"] == "paper fig7"]
    assert {(r["flow"], r["success_mean_percent"], r["success_sd_percent"]) for r in paper} \
        == {(0.005, 99.7, 0.8), (0.01, 95.2, 6.8), (0.055, 27.0, None), (0.06, 35.2, 12.7),
            (0.06, 58.9, None)}


def test_table_csv_goes_where_asked_and_matches_json(real_sweep, tmp_path):
    out = tmp_path / "o.svg"
    assert report(real_sweep, "--out", out, "--table", "json").exit_code == 0
    where = tmp_path / "elsewhere" / "numbers.csv"
    where.parent.mkdir()
    result = report(real_sweep, "--out", out, "--table-out", where, "--force")  # a new figure
    assert result.exit_code == 0, result.output
    assert f"numbers -> {where}" in result.stdout and not (tmp_path / "o.csv").exists()
    with where.open(newline="") as f:
        rows = list(csv.DictReader(f))
    js = json.loads((tmp_path / "o.json").read_text())["panels"][0]["rows"]
    assert len(rows) == len(js) == 4
    for c, j in zip(rows, js, strict=True):
        assert c["panel"] == "success" and c["series"] == j["series"]
        assert float(c["flow"]) == j["flow"]
        assert float(c["success_mean_percent"]) == pytest.approx(j["success_mean_percent"])
        sd = j["success_sd_percent"]
        assert (c["success_sd_percent"] == "") if sd is None else \
            float(c["success_sd_percent"]) == pytest.approx(sd)


def test_learning_curve_from_labelled_sessions(cohort, tmp_path):
    out = tmp_path / "learn.pdf"
    result = report(*cohort, "--by", "participant", "--out", out, "--table", "json")
    assert result.exit_code == 0, result.output
    assert out.read_bytes().startswith(b"%PDF")
    rows = json.loads(out.with_suffix(".json").read_text())["panels"][0]["rows"]
    p1 = [r for r in rows if r["participant"] == "P1"]
    assert [r["label"] for r in p1] == ["1", "2", "3"]
    assert [r["trial_number"] for r in p1] == [1, 2, 3]
    for r in p1:
        path = next(p for p in cohort if p.stem == f"P1-{r['label']}")
        assert r["success_percent"] == h5_summary(path)["success_percent"]
    mean = [r for r in rows if r["participant"] == "(mean)"]
    both = np.array([[r["success_percent"] for r in rows if r["participant"] == who]
                     for who in ("P1", "P2")])
    np.testing.assert_allclose([r["success_percent"] for r in mean], both.mean(axis=0))
    assert all(r["participants"] == 2 for r in mean)


def test_a_session_log_defaults_to_the_overview(cohort, tmp_path):
    result = report(cohort[0], "--out", tmp_path / "s.png", "--table", "csv")
    assert result.exit_code == 0, result.output
    assert "overview (density, outlets, input, time-to-goal)" in result.stdout
    panels = {r["panel"] for r in read_csv(tmp_path / "s.csv")}
    assert panels == {"density", "outlets", "input", "time-to-goal"}


@pytest.mark.parametrize(("args", "message"), [
    (["--x", "flw"], "--x 'flw' is not a numeric parameter of these trials; allowed: "
     "flow, duration, field, gradient-limit, particles (varied: flow)"),
    (["--x", "start"], "--x 'start' is not a numeric parameter"),
    (["--group", "colour"], "--group 'colour' is not a parameter of these trials; allowed: "
     "start, flow"),
    (["--kind", "pie"], "--kind 'pie' is not known; allowed: success, outlets"),
    (["--kind", "input"], "--kind input needs session logs, not sweep folders"),
    (["--kind", "time-to-goal"], "needs the trials' session logs"),
    (["--kind", "density"], "needs the trials' session logs"),
    (["--paper", "fig7", "--kind", "outlets"], "--paper overlays the success curve"),
    (["--paper", "fig9"], "--paper 'fig9' is not known; allowed: fig7, fig8"),
    (["--x", "controller"], "--x 'controller' is not a numeric parameter"),
    (["--paper", "fig7", "--x", "field"], "--paper fig7 is success against flow, not --x "
     "field"),
    (["--by", "participant"], "--by participant needs session logs"),
    (["--by", "age"], "--by 'age' is not known; allowed: participant"),
    (["--table", "xls"], "--table 'xls' is not known; allowed: csv, json"),
])
def test_bad_options_are_one_line_and_exit_2(hand_sweep, tmp_path, args, message):
    result = report(hand_sweep, "--out", tmp_path / "f.png", *args)
    assert result.exit_code == 2, result.output
    assert result.output.count("\n") == 1 and "Traceback" not in result.output
    assert result.output.startswith("swarm: error: ") and message in result.output
    assert not (tmp_path / "f.png").exists()


def test_bad_inputs_are_one_line_and_exit_2(hand_sweep, cohort, tmp_path):
    (tmp_path / "notes.txt").write_text("not a log")
    (tmp_path / "folder").mkdir()
    empty = tmp_path / "empty"
    empty.mkdir()
    (empty / "sweep.json").write_text((hand_sweep / "sweep.json").read_text())
    (empty / "summary.csv").write_text((hand_sweep / "summary.csv").read_text()
                                       .splitlines()[0] + "\n")
    cases = [
        ([hand_sweep, "--out", tmp_path / "f.jpg"], "unknown extension '.jpg'; allowed: "
         ".png, .svg, .pdf"),
        ([hand_sweep, "--out", tmp_path / "f"], "unknown extension '(none)'"),
        ([tmp_path / "notes.txt", "--out", tmp_path / "f.png"], "is neither a sweep folder "
         "nor a session log"),
        ([tmp_path / "folder", "--out", tmp_path / "f.png"], "is a folder without sweep.json"),
        ([hand_sweep, cohort[0], "--out", tmp_path / "f.png"], "cannot mix sweep folders"),
        ([empty, "--out", tmp_path / "f.png"], "no trials in"),
        ([cohort[0], "--out", tmp_path / "f.png", "--kind", "success"],
         "no numeric parameter varies over these trials; give --x NAME"),
    ]
    for args, message in cases:
        result = report(*args)
        assert result.exit_code == 2, (args, result.output)
        assert result.output.count("\n") == 1 and message in result.output, result.output


def test_learning_curves_need_participant_labels(tmp_path):
    from tests.report.conftest import FAST, invoke

    log = tmp_path / "anon.h5"
    invoke("steer", "--headless", *FAST, "--input", "none", "--log", str(log))
    result = report(log, "--by", "participant", "--out", tmp_path / "f.png")
    assert result.exit_code == 2
    assert f"{log} has none (swarm steer --participant NAME)" in result.output


def test_density_and_time_to_goal_of_a_sweep_read_its_logs(real_sweep, tmp_path):
    for kind in ("density", "time-to-goal"):
        out = tmp_path / f"{kind}.png"
        result = report(real_sweep, "--kind", kind, "--group", "flow", "--out", out,
                        "--table", "json")
        assert result.exit_code == 0, result.output
        panel = json.loads(out.with_suffix(".json").read_text())["panels"][0]
        assert panel["kind"] == kind
        if kind == "density":
            assert len(panel["logs"]) == 12 and panel["bin_mm"] == 0.1
            assert sum(r["share_percent"] for r in panel["rows"]) == pytest.approx(100)
        else:
            chains = sum(int(r["outlet_up"]) for r in read_csv(real_sweep / "summary.csv"))
            assert sum(r["count"] for r in panel["rows"]) == chains
            assert {r["series"] for r in panel["rows"]} == {"0.004", "0.008"}


def test_logs_of_two_networks_have_no_common_density(cohort, tmp_path):
    golden = tmp_path / "golden.h5"
    shutil.copy(Path(__file__).parents[1] / "data" / "golden-v1.h5", golden)
    result = report(cohort[0], golden, "--kind", "density", "--out", tmp_path / "d.png")
    assert result.exit_code == 2 and "is on another network than" in result.output
    # ... but their outlet shares can be compared, one bar per trial
    result = report(cohort[0], golden, "--kind", "outlets", "--out", tmp_path / "o.png",
                    "--table", "json")
    assert result.exit_code == 0, result.output
    rows = json.loads((tmp_path / "o.json").read_text())["panels"][0]["rows"]
    assert {r["category"] for r in rows} == {"P1 2", "P01 golden #1", "P01 golden #2"}
