"""``swarm sweep --network NET3D --flow-field TABLE``: a 3-D sweep whose flow is a CFD table
(cfd-table-3d). Each trial is ``swarm steer --headless`` with the same table and seed, the
table is read once in a serial sweep (session.table3d keeps its field), and a trial's log
verifies against the table."""

from __future__ import annotations

import csv
import json
import sys
from pathlib import Path

import pytest
from typer.testing import CliRunner

from swarmcli.cli.app import app
from swarmcli.session import table3d

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "core" / "flow"))
from test_cfd_3d import comsol_text, tube_net  # noqa: E402

runner = CliRunner()
TRIAL = ["--network", "tube.json", "--flow-field", "tube.txt", "--particles", "25",
         "--duration", "1.5"]


@pytest.fixture()
def folder(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    (tmp_path / "tube.json").write_text(tube_net().text)
    (tmp_path / "tube.txt").write_text(comsol_text(h=0.1))
    return tmp_path


def test_a_table_sweep_is_steer_headless_with_its_seeds_and_reads_the_table_once(
        folder, monkeypatch):
    reads: list[str] = []
    parse = table3d.parse_table_3d

    def counted(text, source, *args):
        reads.append(source)
        return parse(text, source, *args)

    monkeypatch.setattr(table3d, "parse_table_3d", counted)
    monkeypatch.setattr(table3d, "_FIELDS", {})
    r = runner.invoke(app, ["sweep", *TRIAL, "--trials", "2", "--workers", "1", "--seed", "3",
                            "--out", "s"])
    assert r.exit_code == 0, r.output
    assert reads == ["tube.txt"]  # the check and both trials share one read
    with open(folder / "s" / "summary.csv", newline="") as f:
        rows = list(csv.DictReader(f))
    assert len(rows) == 2 and rows[0]["seed"] != rows[1]["seed"]
    outcomes = []
    for row in rows:
        steer = runner.invoke(app, ["steer", "--headless", "--no-log", "--json", *TRIAL,
                                    "--input", "autopilot:expert", "--seed", row["seed"]])
        assert steer.exit_code == 0, steer.output
        d = json.loads(steer.stdout)
        assert d["flow_model"] == "cfd-table-3d"
        got = (d["success_percent"], d["outlets"]["out"], d["inlet"], d["in_network"])
        want = (float(row["success_percent"]), int(row["outlet_out"]), int(row["inlet"]),
                int(row["in_network"]))
        assert got == want, row
        outcomes.append(got)
    assert sum(o[1] for o in outcomes) > 0  # the table's flow carried chains out
    log = folder / "s" / rows[1]["log"]
    r = runner.invoke(app, ["replay", str(log), "--verify", "--json"])
    assert r.exit_code == 0, r.output
    d = json.loads(r.stdout)
    assert d["ok"] and d["flow"].startswith("cfd-table-3d, from tube.txt")
