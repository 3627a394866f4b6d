"""Study input the command-line fuzz of issue 29 found accepted, or refused only after a
progress line: each is now one line (exit 2) and nothing else, before any trial runs."""

from __future__ import annotations

import pytest
from typer.testing import CliRunner

from swarmcli.cli.app import app

runner = CliRunner()
CHEAP = ["--network", "straight", "--flow-model", "zero", "--duration", "0.1", "--particles",
         "4", "--trials", "1", "--workers", "1", "--no-logs"]
SENS = ["--at", "flow=0.005", "--assumption", "friction", "--trials", "1", "--workers", "1",
        "--network", "straight", "--flow-model", "zero", "--duration", "0.1", "--particles", "4"]


def _only_the_error(result) -> str:
    assert result.exit_code == 2, result.output
    lines = [ln for ln in result.output.splitlines() if ln.strip()]
    assert len(lines) == 1 and lines[0].startswith("swarm: error:"), result.output
    return lines[0]


@pytest.mark.parametrize(("args", "says"), [
    (["--out", ""], "--out '' is empty"),
    (["--out", "sw", "--controller", ""], "--controller '' is empty"),
    (["--out", "sw", "--vary", "start=nosuch"], "start 'nosuch' is not defined"),
    (["--out", "sw", "--flow-model", "nosuch"], "flow model 'nosuch' is not known"),
    (["--out", "taken.csv"], "is a file"),
])
def test_sweep_refuses_before_its_plan_line(tmp_path, monkeypatch, args, says):
    monkeypatch.chdir(tmp_path)
    (tmp_path / "taken.csv").write_text("precious\n")
    line = _only_the_error(runner.invoke(app, ["sweep", *CHEAP, *args]))
    assert says in line
    assert sorted(p.name for p in tmp_path.iterdir()) == ["taken.csv"]  # nothing written


def test_sweep_refuses_a_flow_field_that_is_not_one_before_any_line(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    (tmp_path / "garbage.npz").write_bytes(b"\x01" * 300)
    line = _only_the_error(runner.invoke(app, ["sweep", "--duration", "0.1", "--particles",
                                               "4", "--trials", "1", "--workers", "1",
                                               "--no-logs", "--out", "sw", "--flow-field",
                                               "garbage.npz"]))
    assert "garbage.npz is not a swarm flow-field file" in line


@pytest.mark.parametrize(("args", "says"), [
    (["--out", "se", "--levels", "3"], "--levels 3 sets the Morris grid"),
    (["--out", "se", "--levels", "1000000001"], "with --morris"),
    (["--out", "se", "--flow-model", "nosuch"], "flow model 'nosuch' is not known"),
    (["--out", ""], "--out '' is empty"),
])
def test_sensitivity_refuses_before_its_plan_line(tmp_path, monkeypatch, args, says):
    monkeypatch.chdir(tmp_path)
    line = _only_the_error(runner.invoke(app, ["sensitivity", *SENS, *args]))
    assert says in line
    assert list(tmp_path.iterdir()) == []
