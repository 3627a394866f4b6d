"""Crash safety: a live session killed with SIGKILL keeps all but its last second; SIGTERM,
SIGINT and SIGHUP close the log cleanly with the reason recorded."""

from __future__ import annotations

import hashlib
import json
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import h5py
import pytest
from typer.testing import CliRunner

from swarmcli.cli.app import app
from swarmcli.replay.reader import LogReader

runner = CliRunner()
WRITER = Path(__file__).with_name("paced_writer.py")


def _default_signals() -> None:
    """In the child: SIGINT and SIGHUP as a terminal would deliver them (not ignored)."""
    for s in (signal.SIGINT, signal.SIGHUP):
        signal.signal(s, signal.SIG_DFL)


def _digest(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def test_sigkill_loses_at_most_the_last_second(tmp_path):
    log_path = tmp_path / "live.h5"
    proc = subprocess.Popen([sys.executable, str(WRITER), str(log_path), "500", "60"],
                            stdout=subprocess.PIPE, text=True, preexec_fn=_default_signals)
    written, live = [], None
    try:
        for line in proc.stdout:
            written.append(float(line.split()[1]))
            if written[-1] >= 2.0 and live is None:  # follow the live session (SWMR)
                live = LogReader(log_path)
                seen_live = live.frames
            if written[-1] >= 3.0:
                break
        proc.kill()
        proc.wait(timeout=10)
        written += [float(line.split()[1]) for line in proc.stdout]
    finally:
        proc.kill()
        proc.stdout.close()
    assert live is not None and live.swmr and 20 <= seen_live <= len(written)
    live.refresh()
    assert live.frames >= seen_live
    live.close()
    with LogReader(log_path) as log:
        assert log.state == "recording" and not log.closed_cleanly
        assert log.times[-1] >= written[-1] - 1.0 - 1e-9, (log.times[-1], written[-1])
        assert log.times.round(3).tolist() == written[:log.frames]  # every frame up to there
        frames = log.frames

    before = _digest(log_path)
    info = runner.invoke(app, ["info", "--json", str(log_path)])
    assert info.exit_code == 0, info.output
    d = json.loads(info.stdout)
    assert d["frames"] == frames and d["closed_cleanly"] is False and d["particles"] == 500
    assert d["summary_source"] == "computed"
    check = runner.invoke(app, ["check", str(log_path)])
    assert check.exit_code == 1 and "not closed" in check.stdout
    fixed = tmp_path / "fixed.h5"
    result = runner.invoke(app, ["recover", str(log_path), "-o", str(fixed)])
    assert result.exit_code == 0, result.output
    assert f"{frames} frames" in result.stdout and "never closed" in result.stdout
    assert runner.invoke(app, ["check", str(fixed)]).exit_code == 0
    with LogReader(fixed) as log:
        assert log.frames == frames and log.state == "recovered"
        assert log.summary["frames"] == frames and log.attrs["recovered_from"] == str(log_path)
        assert [e.kind for e in log.events()] == ["trial-start", "recovered", "close"]
    assert _digest(log_path) == before  # info, check and recover never modify their input
    again = runner.invoke(app, ["recover", str(log_path), "-o", str(fixed)])
    assert again.exit_code == 2 and "exists already" in again.stderr
    same = runner.invoke(app, ["recover", str(log_path), "-o", str(log_path)])
    assert same.exit_code == 2 and "never writes in place" in same.stderr


@pytest.mark.parametrize(("signum", "code"), [(signal.SIGTERM, 143), (signal.SIGINT, 130),
                                              (signal.SIGHUP, 129)])
def test_signals_close_the_log_cleanly(tmp_path, signum, code):
    log_path = tmp_path / "s.h5"
    proc = subprocess.Popen(
        [sys.executable, "-m", "swarmcli", "steer", "--headless", "--real-time", "--network",
         "straight", "--particles", "50", "--flow", "0", "--flow-model", "poiseuille",
         "--input", "constant:100,0", "--duration", "30", "--log", str(log_path)],
        stderr=subprocess.PIPE, stdout=subprocess.PIPE, text=True, preexec_fn=_default_signals)
    try:
        first = proc.stderr.readline()
        assert first.strip() == f"swarm: logging to {log_path}", first
        time.sleep(1.2)
        proc.send_signal(signum)
        out, err = proc.communicate(timeout=20)
    finally:
        proc.kill()
    assert proc.returncode == code, err
    assert f"swarm: log closed: {log_path}" in err and out == ""
    name = signal.Signals(signum).name
    with LogReader(log_path) as log:
        assert log.closed_cleanly and log.stored_summary["close_reason"] == name
        assert log.events()[-1].kind == "close" and log.events()[-1].text == name
        assert log.frames >= 15  # about 1.2 s at 20 Hz: every frame, none lost
        assert log.attrs["mode"] == "real-time"
    assert runner.invoke(app, ["check", str(log_path)]).exit_code == 0


def test_recover_trims_frames_the_writer_had_not_finished(written, tmp_path):
    """A writer killed in the middle of a flush: some datasets grown, their rows unwritten."""
    path = tmp_path / "torn.h5"
    shutil.copy(written.path, path)
    with h5py.File(path, "r+") as f:
        n = f["frames/time"].shape[0]
        for name in ("positions", "status", "gradient"):
            f["frames/" + name].resize(n + 5, axis=0)  # rows left at their fill values
        f["frames/time"].resize(n + 3, axis=0)
        f["state"][()] = b"recording"
        f["summary"].resize((0,))
    with LogReader(path) as log:
        assert log.frames == n and not log.closed_cleanly
        assert log.summary["frames"] == n  # computed from the frames
    check = runner.invoke(app, ["check", str(path)])
    assert check.exit_code == 1 and "not closed" in check.stdout
    fixed = tmp_path / "fixed.h5"
    result = runner.invoke(app, ["recover", str(path), "-o", str(fixed)])
    assert result.exit_code == 0, result.output
    assert "dropped: 5 incomplete frames" in result.stdout
    with LogReader(fixed) as log:
        assert log.frames == n and log.closed_cleanly is False and log.state == "recovered"
        assert len(log.exits()) == len(written.sim.status.nonzero()[0])
        assert log.events()[-2].kind == "recovered" and "5 incomplete" in log.events()[-2].text
