"""``swarm steer --network NET3D --flow-field TABLE`` (issue 33 item 2): a 3-D CFD table is
the trial's flow, the log records it (flow model cfd-table-3d, the file's name and SHA-256),
and a bad table is one line on stderr, exit 2, no log left."""

from __future__ import annotations

import hashlib
import json
import sys
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from swarmcli.cli.app import app
from swarmcli.core.engine.tubes import TubeTrial
from swarmcli.core.model.params import Params
from swarmcli.core.network.tubes import parse_tubes
from swarmcli.replay.reader import LogReader
from swarmcli.session.table3d import table_field

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "core" / "flow"))
from test_cfd_3d import comsol_text, nan_on_axis, tube_net  # noqa: E402

runner = CliRunner()


@pytest.fixture()
def files(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    net = tmp_path / "tube.json"
    net.write_text(tube_net().text)
    table = tmp_path / "tube.txt"
    table.write_text(comsol_text(h=0.1))
    return net, table


def steer(net, table, *args):
    return runner.invoke(app, ["steer", "--headless", "--network", str(net), "--flow-field",
                               str(table), "--particles", "30", "--duration", "1.5",
                               "--seed", "4", *args])


def test_the_tables_field_moves_the_chains_and_the_log_records_the_file(files, tmp_path):
    net, table = files
    log = tmp_path / "a.h5"
    r = steer(net, table, "--json", "--log", str(log))
    assert r.exit_code == 0, r.output
    d = json.loads(r.stdout)
    assert d["flow_model"] == "cfd-table-3d" and d["dimensions"] == 3
    network = parse_tubes(net.read_text(), str(net))
    field = table_field(table, network)
    p = Params(particles=30, duration_s=1.5, seed=4, flow_m_per_s=field.inlet_speed_m_per_s)
    trial = TubeTrial(p, network, field=field)
    trial.run(lambda t: (0.0, 0.0, 0.0))
    assert d["outlets"] == trial.outcome().to_dict()["outlets"]
    assert sum(d["outlets"].values()) > 0  # the flow carried some out
    with LogReader(log) as reader:
        attrs = reader.attrs
        np.testing.assert_allclose(reader.frame(-1).positions_m, trial.positions, atol=1e-6)
    info = json.loads(attrs["flow_info"])
    assert attrs["flow_model"] == "cfd-table-3d"
    assert info["source"] == str(table)
    assert info["sha256"] == hashlib.sha256(table.read_bytes()).hexdigest()
    assert attrs["flow_key"] == f"cfd-table-3d-{info['sha256'][:32]}"
    assert info["dialect"] == "comsol" and info["regular"] is True


def test_the_poiseuille_trial_is_unchanged_without_a_table(files):
    net, _ = files
    r = runner.invoke(app, ["steer", "--headless", "--network", str(net), "--particles", "5",
                            "--duration", "0.2", "--json", "--no-log"])
    assert r.exit_code == 0, r.output
    assert json.loads(r.stdout)["flow_model"] == "poiseuille-tubes"


def _bad(tmp_path, name, text):
    path = tmp_path / name
    path.write_text(text)
    return path


@pytest.mark.parametrize(("case", "words"), [
    ("no-z", "no column z in the header"),
    ("nan", "NaN velocity at"),
    ("short", "do not cover the lumen"),
    ("flow", "within 1% of it"),
    ("cuda", "cuda"),  # no GPU here; with one: the 3-D trial's cpu only
    ("tree", "inside the lumen of network 'tree5-3d'"),  # the tube is its inlet vessel
    ("unit", "lie outside network 'tube'"),
    ("missing", "does not exist"),
])
def test_a_bad_table_is_one_line_exit_2_and_no_log(files, tmp_path, case, words):
    net, table = files
    args: list[str] = []
    if case == "no-z":
        table = _bad(tmp_path, "flat.txt", comsol_text(h=0.1, z_column=False, w_column=False))
    elif case == "nan":
        table = _bad(tmp_path, "nan.txt", nan_on_axis(comsol_text(h=0.1))[0])
    elif case == "short":
        table = _bad(tmp_path, "short.txt", comsol_text(h=0.1, x_to=2.0))
    elif case == "flow":
        args = ["--flow", "0.01"]
    elif case == "cuda":
        args = ["--backend", "cuda"]
    elif case == "unit":
        table = _bad(tmp_path, "m.txt", comsol_text(h=0.1).replace(
            "% Length unit:        mm", "% Length unit:        m"))
    elif case == "tree":
        net = "tree5-3d"
    elif case == "missing":
        table = tmp_path / "nosuch.txt"
    log = tmp_path / "bad.h5"
    r = steer(net, table, "--log", str(log), *args)
    assert r.exit_code == 2, r.output
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and words in lines[0], r.stderr
    assert not log.exists()
