"""A full disk or a file-size limit during a logged session: one line, exit 1, and every frame
flushed before it recovered (issue 29, item 1). Real subprocesses, real HDF5 files."""

from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path

import pytest

from swarmcli.replay.check import check_log
from swarmcli.replay.reader import LogReader
from swarmcli.replay.recover import recover_log

SWARM = [sys.executable, "-c", "from swarmcli.cli.app import main; main()"]
STEER = ["steer", "--headless", "--duration", "60", "--flow-model", "zero", "--input", "none"]


def _steer(log: Path, limit: int | None = None) -> subprocess.CompletedProcess:
    def fsize() -> None:
        import resource

        resource.setrlimit(resource.RLIMIT_FSIZE, (limit, limit))

    return subprocess.run([*SWARM, *STEER, "--log", str(log)], capture_output=True, text=True,
                          timeout=300, preexec_fn=fsize if limit else None)


def _check_stopped(proc: subprocess.CompletedProcess, log: Path, reason: str,
                   tmp_path: Path) -> int:
    """One error line naming the log and the room, exit 1; recover gets every frame it
    says were written. Returns that count."""
    assert proc.returncode == 1, (proc.returncode, proc.stderr[-2000:])
    assert "Traceback" not in proc.stderr, proc.stderr[-2000:]
    errors = [ln for ln in proc.stderr.splitlines() if ln.startswith("swarm: error:")]
    assert len(errors) == 1, proc.stderr
    line = errors[0]
    assert f"cannot write log {log}: {reason}" in line and "free on its disk" in line, line
    kept = int(re.search(r"the (\d+) frames? written before are kept", line)[1])
    assert kept > 0
    fixed = tmp_path / "fixed.h5"
    report = recover_log(log, fixed)
    assert report.frames == kept, (report.text(), line)
    assert check_log(fixed).ok
    with LogReader(fixed) as r:
        assert r.frames == kept
    return kept


@pytest.mark.skipif(sys.platform == "win32", reason="RLIMIT_FSIZE is POSIX")
def test_a_file_size_limit_stops_the_trial_with_one_line_and_keeps_the_frames(tmp_path):
    log = tmp_path / "run.h5"
    proc = _steer(log, limit=150 * 1024)
    _check_stopped(proc, log, "File too large", tmp_path)
    assert "the file-size limit (ulimit -f) is 153.6 kB" in proc.stderr


@pytest.mark.skipif(sys.platform == "win32", reason="RLIMIT_FSIZE is POSIX")
def test_a_limit_too_small_for_the_log_leaves_no_file_and_one_line(tmp_path):
    log = tmp_path / "run.h5"
    proc = _steer(log, limit=40 * 1024)
    assert proc.returncode == 1 and "Traceback" not in proc.stderr, proc.stderr[-2000:]
    assert proc.stderr.strip().splitlines()[-1].startswith(
        f"swarm: error: cannot write log {log}: File too large")
    assert "nothing was recorded" in proc.stderr and not log.exists()


def test_a_full_disk_stops_the_trial_with_one_line_and_keeps_the_frames(small_disk, tmp_path):
    disk, mount = small_disk
    assert mount(300 << 10, again=True).returncode == 0  # a 300 kB disk
    (disk / "filler").write_bytes(bytes(180_000))  # mostly full already
    log = disk / "run.h5"
    proc = _steer(log)
    _check_stopped(proc, log, "No space left on device", tmp_path)
