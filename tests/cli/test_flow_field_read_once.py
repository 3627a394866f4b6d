"""A user's flow-field file (--flow-field) is read once per run: for its network and its field."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from typer.testing import CliRunner

from swarmcli.cli.app import app
from swarmcli.session import flowstore
from swarmcli.session.settings import resolve
from swarmcli.session.setup import prepare_flow

runner = CliRunner()


@pytest.fixture(autouse=True)
def own_cache(monkeypatch, tmp_path):
    monkeypatch.setenv("SWARM_CACHE_DIR", str(tmp_path / "cache"))
    monkeypatch.chdir(tmp_path)


@pytest.fixture
def field_file(tmp_path) -> Path:
    raster, flow, _ = prepare_flow(resolve({"network": "straight", "flow_model": "poiseuille",
                                            "flow": 0.01}))
    path = tmp_path / "mine.npz"
    flowstore.save_field(path, flow, raster.network)
    return path


@pytest.fixture
def reads(monkeypatch, field_file) -> list[Path]:
    """Every read of the field file, counted where the files are parsed."""
    seen: list[Path] = []
    real = flowstore.read_field

    def counted(path):
        if Path(path).resolve() == field_file.resolve():
            seen.append(Path(path))
        return real(path)

    monkeypatch.setattr(flowstore, "read_field", counted)
    return seen


@pytest.mark.parametrize("network", [[], ["--network", "straight"]])
def test_steer_headless_reads_the_field_file_once(field_file, reads, network):
    done = runner.invoke(app, ["steer", "--headless", "--json", "--no-log", "--flow-field",
                               str(field_file), "--particles", "20", "--duration", "0.2",
                               *network])
    assert done.exit_code == 0, done.stderr
    assert json.loads(done.stdout)["flow_model"] == "poiseuille"
    assert len(reads) == 1


def test_a_sweep_whose_points_share_the_field_file_reads_it_once(field_file, reads, tmp_path):
    done = runner.invoke(app, ["sweep", "--flow-field", str(field_file), "--vary",
                               "gradient-limit=300,600", "--trials", "1", "--particles", "20",
                               "--duration", "0.2", "--workers", "1", "--no-logs",
                               "--out", str(tmp_path / "out"), "--json"])
    assert done.exit_code == 0, done.stderr
    assert len(json.loads(done.stdout)["points"]) == 2
    assert len(reads) == 1
