"""``swarm replay --verify`` of a 3-D session whose flow was a CFD table (``cfd-table-3d``):
the table is found where the log says (checked by its SHA-256) or given with --flow-field,
every frame is re-run and compared exactly; a missing or different table is one line, exit 2.
``swarm replay`` (piped) and ``swarm info`` of such a log work too."""

from __future__ import annotations

import json
import re
import shutil
import sys
from pathlib import Path

import h5py
import pytest
from typer.testing import CliRunner

from swarmcli.cli.app import app

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "core" / "flow"))
from test_cfd_3d import comsol_text, tube_net  # noqa: E402

runner = CliRunner()
HEX12 = re.compile(r"\b[0-9a-f]{12}\.\.\.")


@pytest.fixture()
def session(tmp_path, monkeypatch):
    """A table session recorded in run/ with the table named relatively (tube.txt), as an
    operator types it; the tests run from tmp_path, so the table is found beside the log."""
    run = tmp_path / "run"
    run.mkdir()
    (run / "tube.json").write_text(tube_net().text)
    (run / "tube.txt").write_text(comsol_text(h=0.1))
    monkeypatch.chdir(run)
    r = runner.invoke(app, ["steer", "--headless", "--network", "tube.json", "--flow-field",
                            "tube.txt", "--particles", "30", "--duration", "1.5", "--seed", "4",
                            "--input", "constant:0,200,150", "--log", "a.h5"])
    assert r.exit_code == 0, r.output
    monkeypatch.chdir(tmp_path)
    return run / "a.h5", run / "tube.txt"


def verify(log, *args):
    return runner.invoke(app, ["replay", str(log), "--verify", *args])


def one_line(r) -> str:
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1, r.stderr
    return lines[0]


def test_a_table_session_verifies_exactly(session):
    log, table = session
    r = verify(log)
    assert r.exit_code == 0, r.output
    assert "largest position difference 0 m" in r.stdout
    assert "OK: the re-run reproduces the recording exactly" in r.stdout
    d = json.loads(verify(log, "--json").stdout)
    assert d["ok"] and d["max_diff_m"] == 0.0 and [t["frames"] for t in d["trials"]] == [31]
    assert d["flow"].startswith(f"cfd-table-3d, from {table}")  # beside the log


def test_the_recorded_path_from_the_current_folder_is_tried_first(session, monkeypatch):
    log, table = session
    monkeypatch.chdir(table.parent)
    d = json.loads(verify(log, "--json").stdout)
    assert d["ok"] and d["flow"].startswith("cfd-table-3d, from tube.txt (the log's table")


def test_a_moved_table_is_refused_with_the_advice_then_verifies_from_flow_field(session):
    log, table = session
    moved = table.with_name("moved.txt")
    table.rename(moved)
    r = verify(log)
    assert r.exit_code == 2, r.output
    line = one_line(r)
    assert "tube.txt" in line and "not found" in line and "--flow-field TABLE" in line
    assert "Traceback" not in r.output
    r = verify(log, "--flow-field", str(moved), "--json")
    assert r.exit_code == 0, r.output
    d = json.loads(r.stdout)
    assert d["ok"] and d["max_diff_m"] == 0.0 and str(moved) in d["flow"]


def _one_value_changed(table: Path, out: Path) -> Path:
    lines = table.read_text().splitlines()
    k = next(i for i, s in enumerate(lines) if not s.startswith("%") and "NaN" not in s)
    cols = lines[k].split()
    cols[3] = repr(float(cols[3]) * 1.01)  # one u, 1% off
    lines[k] = "  ".join(cols)
    out.write_text("\n".join(lines) + "\n")
    return out


def test_a_different_table_is_refused_by_its_digest(session, tmp_path):
    log, table = session
    other = _one_value_changed(table, tmp_path / "other.txt")
    r = verify(log, "--flow-field", str(other))
    assert r.exit_code == 2, r.output
    line = one_line(r)
    assert "--flow-field" in line and "SHA-256" in line and len(HEX12.findall(line)) == 2
    assert len(set(HEX12.findall(line))) == 2  # its digest and the log's


def test_another_file_at_the_recorded_path_is_refused_by_its_digest(session, tmp_path):
    log, table = session
    _one_value_changed(table, table)  # re-exported in place: another file, same name
    r = verify(log)
    assert r.exit_code == 2, r.output
    line = one_line(r)
    assert "holds another file" in line and "--flow-field TABLE" in line
    assert len(set(HEX12.findall(line))) == 2


def test_an_altered_position_fails_with_exit_1(session, tmp_path):
    log, _ = session
    bad = log.with_name("altered.h5")
    shutil.copy(log, bad)
    with h5py.File(bad, "r+") as f:
        f["frames/positions"][12, 3, 1] += 4  # chain 3's y at frame 12, 4 um off
    r = verify(bad)
    assert r.exit_code == 1, r.output
    fails = [s for s in r.stdout.splitlines() if s.startswith("FAILED")]
    assert fails == ["FAILED: largest position difference 4e-06 m in trial 1, frame 12 "
                     "(t = 0.600 s), chain 3"]


def test_a_pulsed_table_session_verifies(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    (tmp_path / "tube.json").write_text(tube_net().text)
    (tmp_path / "tube.txt").write_text(comsol_text(h=0.1))
    r = runner.invoke(app, ["steer", "--headless", "--network", "tube.json", "--flow-field",
                            "tube.txt", "--particles", "20", "--duration", "1", "--seed", "9",
                            "--pulse", "1.2:0.4", "--log", "p.h5"])
    assert r.exit_code == 0, r.output
    r = verify(tmp_path / "p.h5")
    assert r.exit_code == 0, r.output
    assert "difference 0 m" in r.stdout


def test_piped_replay_and_info_of_a_table_session(session):
    log, _ = session
    r = runner.invoke(app, ["replay", str(log)])
    assert r.exit_code == 0, r.output
    assert "\x1b" not in r.stdout
    assert "trial-start" in r.stdout and "trial 1:" in r.stdout and "through out" in r.stdout
    r = runner.invoke(app, ["info", str(log)])
    assert r.exit_code == 0, r.output
    assert "cfd-table-3d" in r.stdout and "3-D" in r.stdout


def test_a_thinned_sweep_log_is_refused_not_failed(tmp_path, monkeypatch):
    """swarm sweep --log-every 3 keeps every third frame: the gradients between are gone."""
    monkeypatch.chdir(tmp_path)
    (tmp_path / "tube.json").write_text(tube_net().text)
    (tmp_path / "tube.txt").write_text(comsol_text(h=0.1))
    r = runner.invoke(app, ["sweep", "--network", "tube.json", "--flow-field", "tube.txt",
                            "--particles", "10", "--duration", "1", "--trials", "1",
                            "--workers", "1", "--log-every", "3", "--out", "s"])
    assert r.exit_code == 0, r.output
    r = verify(tmp_path / "s" / "logs" / "p0000-t000.h5")
    assert r.exit_code == 2, r.output
    line = one_line(r)
    assert "3 major steps apart" in line and "--log-every 1" in line


@pytest.mark.parametrize(("kind", "words"), [("folder", "is a folder"),
                                             ("fifo", "not a regular file"),
                                             ("missing", "does not exist")])
def test_a_flow_field_that_is_no_table_file_is_one_line(session, tmp_path, kind, words):
    import os

    log, _ = session
    bad = tmp_path / kind
    if kind == "folder":
        bad.mkdir()
    elif kind == "fifo":
        os.mkfifo(bad)
    r = verify(log, "--flow-field", str(bad))
    assert r.exit_code == 2, r.output
    line = one_line(r)
    assert words in line and "--flow-field" in line
