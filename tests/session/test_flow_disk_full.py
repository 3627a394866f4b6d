"""No room for a solved flow field (issue 29, item 1): the cache that cannot keep it says so
once and the trial runs all the same; a field file the user asked for is a failure (exit 1)
with the room left, and the file that was there stays. Real subprocesses, a real file-size
limit and a real full file system."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from swarmcli.fileio import temporaries

SWARM = [sys.executable, "-c", "from swarmcli.cli.app import main; main()"]
STOKES = ["--flow-model", "stokes", "--network", "y", "--mesh-size", "0.2"]


def _swarm(args: list[str], cache: Path, limit: int | None = None
           ) -> subprocess.CompletedProcess:
    def fsize() -> None:
        import resource

        resource.setrlimit(resource.RLIMIT_FSIZE, (limit, limit))

    env = {**os.environ, "SWARM_CACHE_DIR": str(cache)}
    return subprocess.run([*SWARM, *args], capture_output=True, text=True, timeout=300,
                          env=env, preexec_fn=fsize if limit else None)


def _only_warning(stderr: str, field_dir: Path, reason: str) -> None:
    assert "Traceback" not in stderr, stderr[-2000:]
    warnings = [ln for ln in stderr.splitlines() if "not cached" in ln]
    assert len(warnings) == 1, stderr
    assert warnings[0].startswith("swarm: warning: the solved field is not cached: cannot "
                                  f"write flow field {field_dir}"), warnings[0]
    assert f": {reason} (" in warnings[0] and "free on its disk" in warnings[0]
    assert not list(field_dir.glob("*.npz")) and not temporaries(field_dir, "*.npz")


@pytest.mark.skipif(sys.platform == "win32", reason="RLIMIT_FSIZE is POSIX")
def test_a_trial_runs_when_the_cache_has_no_room_for_its_field(tmp_path):
    cache = tmp_path / "cache"
    proc = _swarm(["steer", "--headless", "--duration", "0.5", "--input", "none", "--no-log",
                   "--json", *STOKES], cache, limit=60 << 10)
    assert proc.returncode == 0, proc.stderr[-2000:]
    _only_warning(proc.stderr, cache / "flow", "File too large")
    result = json.loads(proc.stdout)
    assert result["particles"] > 0 and result["duration_s"] == pytest.approx(0.5)


@pytest.mark.skipif(sys.platform == "win32", reason="RLIMIT_FSIZE is POSIX")
def test_a_field_file_without_room_fails_with_the_room_and_keeps_the_old_one(tmp_path):
    cache, out = tmp_path / "cache", tmp_path / "field.npz"
    out.write_bytes(b"the old field")
    proc = _swarm(["flow", "solve", *STOKES, "-o", str(out), "--force"], cache,
                  limit=60 << 10)
    assert proc.returncode == 1, proc.stderr[-2000:]
    _only_warning(proc.stderr, cache / "flow", "File too large")
    last = proc.stderr.strip().splitlines()[-1]
    assert last.startswith(f"swarm: error: cannot write flow field {out}: File too large ("), \
        proc.stderr
    assert "the file-size limit (ulimit -f) is 61.4 kB" in last
    assert out.read_bytes() == b"the old field"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["cache", "field.npz"]


def test_a_full_disk_under_the_cache_does_not_stop_the_trial(small_disk, tmp_path):
    disk, mount = small_disk
    assert mount(64 << 10, again=True).returncode == 0  # a 64 kB disk
    proc = _swarm(["steer", "--headless", "--duration", "0.5", "--input", "none", "--no-log",
                   "--json", *STOKES], disk)
    assert proc.returncode == 0, proc.stderr[-2000:]
    _only_warning(proc.stderr, disk / "flow", "No space left on device")
    assert json.loads(proc.stdout)["particles"] > 0
