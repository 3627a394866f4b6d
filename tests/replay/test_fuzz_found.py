"""Log commands on the inputs the command-line fuzz of issue 29 found mishandled: JSON attributes
nested too deeply or holding NaN, an output name too long, an export into an existing folder,
replay values beyond what the player does. Each is one line and exit 2 (check: 1, invalid)."""

from __future__ import annotations

import shutil
from pathlib import Path

import h5py
import pytest
from typer.testing import CliRunner

from swarmcli.cli.app import app

GOLDEN = Path(__file__).resolve().parents[1] / "data" / "golden-v1.h5"
runner = CliRunner()


def _log(tmp_path: Path, name: str, edit=None) -> Path:
    path = tmp_path / name
    shutil.copy(GOLDEN, path)
    if edit is not None:
        with h5py.File(path, "r+") as f:
            edit(f)
    return path


def _deep(f):
    f.attrs["network"] = "[" * 50000 + "]" * 50000


def _nan(f):
    f.attrs["parameters"] = f.attrs["parameters"].replace('"field": 3.0', '"field": NaN')


def _one_error(result, code: int = 2) -> str:
    assert result.exit_code == code, result.output
    assert isinstance(result.exception, SystemExit), result.exception  # not a traceback
    lines = [ln for ln in result.output.splitlines() if ln.startswith("swarm: error:")]
    assert len(lines) == 1, result.output
    return lines[0]


def test_check_calls_a_log_with_a_nan_parameter_invalid(tmp_path):
    """schemas/log-v1.md: the parameters are a JSON text; JSON has no NaN."""
    log = _log(tmp_path, "nan.h5", _nan)
    result = runner.invoke(app, ["check", str(log)])
    assert result.exit_code == 1, result.output
    assert "INVALID" in result.output and "parameters" in result.output


def test_recover_refuses_a_nan_parameter_in_one_line(tmp_path):
    log = _log(tmp_path, "nan.h5", _nan)
    line = _one_error(runner.invoke(app, ["recover", str(log), "-o", str(tmp_path / "r.h5")]))
    assert "parameters" in line
    assert not (tmp_path / "r.h5").exists()


@pytest.mark.parametrize("command", ["check", "recover"])
def test_a_network_attribute_nested_too_deeply_is_not_a_recursion_error(tmp_path, command):
    log = _log(tmp_path, "deep.h5", _deep)
    argv = [command, str(log)] + (["-o", str(tmp_path / "r.h5")] if command == "recover" else [])
    result = runner.invoke(app, argv)
    assert result.exit_code == 1, result.output  # invalid: the network attribute is not JSON
    assert not isinstance(result.exception, RecursionError)
    assert "network is not a JSON object" in result.output


def test_recover_to_a_name_too_long_is_one_line(tmp_path):
    log = _log(tmp_path, "run.h5")
    line = _one_error(runner.invoke(app, ["recover", str(log), "-o", str(tmp_path / ("x" * 300))]))
    assert "File name too long" in line


def test_export_into_an_existing_folder_needs_force(tmp_path):
    log = _log(tmp_path, "run.h5")
    folder = tmp_path / "existing"
    folder.mkdir()
    (folder / "keep.txt").write_text("keep\n")
    line = _one_error(runner.invoke(app, ["export", str(log), "-o", str(folder)]))
    assert "--force" in line and str(folder) in line
    assert sorted(p.name for p in folder.iterdir()) == ["keep.txt"]
    result = runner.invoke(app, ["export", str(log), "-o", str(folder), "--force"])
    assert result.exit_code == 0, result.output
    assert (folder / "positions.csv").is_file() and (folder / "keep.txt").read_text() == "keep\n"


@pytest.mark.parametrize(("args", "says"), [
    (["--speed", "1e308"], "--speed 1e+308; allowed: a number > 0, from 0.015625 to 64"),
    (["--start-at", "1e308"], "after the log's last frame"),
])
def test_replay_refuses_values_the_player_cannot_play(tmp_path, args, says):
    log = _log(tmp_path, "run.h5")
    line = _one_error(runner.invoke(app, ["replay", str(log), *args]))
    assert says in line
