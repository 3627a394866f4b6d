"""A sweep whose disk fills or whose file-size limit is hit (issue 29, item 1): one line, exit 1,
every finished trial's row kept whole, and the same command, once there is room, resumes and
ends with the rows of a run never stopped. Real subprocesses, real files, a real tmpfs."""

from __future__ import annotations

import csv
import json
import subprocess
import sys
from pathlib import Path

import pytest

from tests.sweep.conftest import CONTROLLER

SWARM = [sys.executable, "-c", "from swarmcli.cli.app import main; main()"]
SMALL = ["sweep", "--network", "y", "--particles", "40", "--flow-model", "poiseuille",
         "--controller", CONTROLLER, "--workers", "1"]
# short trials at point 0, long ones at point 1: their logs are the larger
LOGGED = [*SMALL, "--vary", "duration=1,8", "--trials", "2"]
UNLOGGED = [*SMALL, "--duration", "0.5", "--trials", "40", "--no-logs"]
posix = pytest.mark.skipif(sys.platform == "win32", reason="RLIMIT_FSIZE is POSIX")
pytestmark = pytest.mark.slow  # a few sweeps in subprocesses each


def _sweep(args: list[str], out: Path, limit: int | None = None) -> subprocess.CompletedProcess:
    def fsize() -> None:
        import resource

        resource.setrlimit(resource.RLIMIT_FSIZE, (limit, limit))

    return subprocess.run([*SWARM, *args, "--out", str(out)], capture_output=True, text=True,
                          timeout=300, preexec_fn=fsize if limit else None)


def _rows(out: Path) -> list[dict]:
    """summary.csv's rows without their wall times (which differ from run to run)."""
    with open(out / "summary.csv", newline="") as f:
        return [{k: v for k, v in r.items() if k != "wall_s"} for r in csv.DictReader(f)]


def _reference(args: list[str], tmp_path: Path) -> Path:
    """The sweep run to its end with room enough (it also fills the solve cache)."""
    ref = tmp_path / "reference"
    proc = _sweep(args, ref)
    assert proc.returncode == 0, proc.stderr[-2000:]
    return ref


def _stopped_line(proc: subprocess.CompletedProcess, path: Path, reason: str) -> str:
    """The one error line of a sweep stopped for want of room, exit 1, no traceback."""
    assert proc.returncode == 1, (proc.returncode, proc.stderr[-2000:])
    assert "Traceback" not in proc.stderr, proc.stderr[-2000:]
    errors = [ln for ln in proc.stderr.splitlines() if ln.startswith("swarm: error:")]
    assert len(errors) == 1, proc.stderr
    line = errors[0]
    assert f"cannot write {path}: {reason} (" in line, line
    assert "free some room and run the same command again" in line, line
    assert "recover" not in line, line  # a sweep's unfinished log is not kept
    return line


def _check_kept(out: Path, ref_rows: list[dict], line: str, total: int) -> int:
    """summary.csv holds whole rows, the first ones of the reference; summary.json, if there,
    says as much. Returns how many."""
    raw = (out / "summary.csv").read_bytes()
    assert raw.endswith(b"\n"), raw[-200:]  # never half a row
    rows = _rows(out)
    k = len(rows)
    assert 0 < k < total and rows == ref_rows[:k]
    assert f"{k} of {total} trials are done and kept in {out / 'summary.csv'}" in line, line
    summary = out / "summary.json"
    if summary.exists():
        doc = json.loads(summary.read_text())
        assert doc["trials"] == {"planned": total, "done": k} and not doc["complete"]
    return k


def _resume(args: list[str], out: Path, ref: Path, before: bytes) -> None:
    """The same command with room again: it completes, the rows kept as they were."""
    proc = _sweep(args, out)
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert (out / "summary.csv").read_bytes().startswith(before)
    assert _rows(out) == _rows(ref)
    doc = json.loads((out / "summary.json").read_text())
    assert doc["complete"] and doc["last_run"]["trials_skipped"] == before.count(b"\n") - 1


@pytest.fixture(scope="module")
def logged_ref(tmp_path_factory) -> Path:
    """LOGGED run to its end, once for the tests of this module."""
    return _reference(LOGGED, tmp_path_factory.mktemp("logged"))


def key(row: dict) -> tuple[str, str]:
    return row["point"], row["trial"]


def _logs(out: Path) -> list[str]:
    return sorted(p.name for p in (out / "logs").iterdir())


@posix
def test_a_file_size_limit_stops_a_logged_sweep_that_resumes_after(tmp_path, logged_ref):
    ref = logged_ref
    sizes = {p.name: p.stat().st_size for p in (ref / "logs").iterdir()}
    short = max(v for k, v in sizes.items() if k.startswith("p0000"))
    long = min(v for k, v in sizes.items() if k.startswith("p0001"))
    assert long - short > 8000  # the limit fits between them
    # a log asks for 64 kB of room besides its size before each write (replay.logfile)
    limit = short + (64 << 10) + (long - short) // 2
    out = tmp_path / "s"
    proc = _sweep(LOGGED, out, limit)
    log = (out / "logs" / "p0001-t000.h5").resolve()
    line = _stopped_line(proc, Path(f"log {log}"), "File too large")
    assert "the file-size limit (ulimit -f) is" in line
    assert "trial 0 of point 1 is not kept (it runs again on resume)" in line
    assert _check_kept(out, _rows(ref), line, 4) == 2
    assert _logs(out) == ["p0000-t000.h5", "p0000-t001.h5"]  # no unfinished log left
    _resume(LOGGED, out, ref, (out / "summary.csv").read_bytes())
    assert _logs(out) == _logs(ref)


@posix
def test_a_file_size_limit_on_summary_csv_keeps_whole_rows_and_resumes(tmp_path):
    ref = _reference(UNLOGGED, tmp_path)
    raw = (ref / "summary.csv").read_bytes()
    ends = [i + 1 for i, b in enumerate(raw) if b == ord("\n")]  # header, then each row
    manifest = (ref / "sweep.json").stat().st_size
    # the limit falls in the middle of a row, past the manifest (written first, whole)
    k = next(i for i in range(1, len(ends) - 1) if ends[i] > manifest + 100)
    limit = (ends[k] + ends[k + 1]) // 2
    out = tmp_path / "s"
    proc = _sweep(UNLOGGED, out, limit)
    line = _stopped_line(proc, Path(f"summary {out / 'summary.csv'}"), "File too large")
    kept = _check_kept(out, _rows(ref), line, 40)
    assert abs(kept - k) <= 2  # about there: the wall times' digits differ from run to run
    before = (out / "summary.csv").read_bytes()
    # the next row did not fit: not even part of it is there
    assert len(before) <= limit and before.count(b"\n") == 1 + kept
    if (ref / "summary.json").stat().st_size > limit + 100:  # it cannot be brought up to date
        assert not (out / "summary.json").exists()
    _resume(UNLOGGED, out, ref, before)


def test_a_full_disk_stops_a_logged_sweep_that_resumes_after(small_disk, logged_ref):
    disk, mount = small_disk
    ref = logged_ref
    sizes = {p.name: p.stat().st_size for p in (ref / "logs").iterdir()}
    short = sum(v for k, v in sizes.items() if k.startswith("p0000"))
    long = min(v for k, v in sizes.items() if k.startswith("p0001"))
    # room for the manifest, summary.csv and point 0's logs with 64 kB to spare, and half
    # of a log of point 1: it stops there
    size = -(-(short + (64 << 10) + long // 2 + (16 << 10)) // 4096) * 4096
    assert mount(size, again=True).returncode == 0
    out = disk / "s"
    proc = _sweep(LOGGED, out)
    log = (out / "logs" / "p0001-t000.h5").resolve()
    line = _stopped_line(proc, Path(f"log {log}"), "No space left on device")
    assert "free on its disk" in line
    assert _check_kept(out, _rows(ref), line, 4) == 2
    assert _logs(out) == ["p0000-t000.h5", "p0000-t001.h5"]
    before = (out / "summary.csv").read_bytes()
    assert mount(4 << 20, again=True).returncode == 0  # room again
    _resume(LOGGED, out, ref, before)
    assert _logs(out) == _logs(ref)


@posix
def test_a_file_size_limit_on_two_workers_keeps_their_rows_and_no_unfinished_log(
        tmp_path, logged_ref):
    """The error comes back from a worker process; the logs the others had begun are removed
    (they take room), and the rows kept are whole rows of the reference, in any order."""
    ref = logged_ref
    sizes = {p.name: p.stat().st_size for p in (ref / "logs").iterdir()}
    short = max(v for k, v in sizes.items() if k.startswith("p0000"))
    long = min(v for k, v in sizes.items() if k.startswith("p0001"))
    limit = short + (64 << 10) + (long - short) // 2
    at = LOGGED.index("--workers") + 1
    args = [*LOGGED[:at], "2", *LOGGED[at + 1:]]
    out = tmp_path / "s"
    proc = _sweep(args, out, limit)
    assert proc.returncode == 1 and "Traceback" not in proc.stderr, proc.stderr[-2000:]
    errors = [ln for ln in proc.stderr.splitlines() if ln.startswith("swarm: error:")]
    assert len(errors) == 1 and "File too large" in errors[0], proc.stderr
    assert "of point 1 is not kept (it runs again on resume)" in errors[0]
    kept = sorted(_rows(out), key=key)
    assert (out / "summary.csv").read_bytes().endswith(b"\n")
    assert kept == [r for r in _rows(ref) if key(r) in {key(k) for k in kept}]
    assert all(r["point"] == "0" for r in kept)
    logs = _logs(out)  # a trial done as the others stopped may have its log and no row
    assert {r["log"].removeprefix("logs/") for r in kept} <= set(logs)
    assert all(name.startswith("p0000-") for name in logs)  # no unfinished log, no temporary
    proc = _sweep(args, out)
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert sorted(_rows(out), key=key) == _rows(ref) and _logs(out) == _logs(ref)
