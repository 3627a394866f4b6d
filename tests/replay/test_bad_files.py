"""Files that are not readable logs: each gets one line naming it and what is wrong, exit 2."""

from __future__ import annotations

import shutil

import h5py
import numpy as np
import pytest
from typer.testing import CliRunner

from swarmcli.cli.app import app
from swarmcli.errors import LogFileError
from swarmcli.replay.reader import LogReader

runner = CliRunner()


def _copy(written, tmp_path, name="copy.h5"):
    path = tmp_path / name
    shutil.copy(written.path, path)
    return path


def _edit(path, change):
    with h5py.File(path, "r+") as f:
        change(f)
    return path


def _write_bytes(path, data: bytes):
    path.write_bytes(data)
    return path


CASES = {
    "missing": (lambda w, d: d / "nowhere.h5", "does not exist"),
    "folder": (lambda w, d: d, "is a folder, not a log file"),
    "empty": (lambda w, d: _write_bytes(d / "empty.h5", b""), "is empty (0 bytes)"),
    "not hdf5": (lambda w, d: _write_bytes(d / "notes.h5", b"t_s,x\n0,1\n"),
                 "is not an HDF5 file (no HDF5 signature)"),
    "other hdf5": (lambda w, d: _edit(d / "other.h5", lambda f: f.create_dataset("x", data=[1])),
                   "is not a swarm session log (no 'format' attribute)"),
    "wrong format": (lambda w, d: _edit(_copy(w, d), lambda f: f.attrs.__setitem__(
        "format", "asciicast")), "is not a swarm session log (format 'asciicast')"),
    "unknown version": (lambda w, d: _edit(_copy(w, d), lambda f: f.attrs.__setitem__(
        "format_version", 9)), "has format version 9; swarm"),
    "missing dataset": (lambda w, d: _edit(_copy(w, d), lambda f: f.__delitem__(
        "frames/status")), "is not a complete swarm-log v1 file: /frames/status missing"),
    "truncated": (lambda w, d: _write_bytes(d / "cut.h5", w.path.read_bytes()[:20_000]),
                  "is truncated: 20000 of its"),
    "corrupt": (lambda w, d: _corrupt(_copy(w, d)), "is corrupt"),
}


def _corrupt(path):
    """Overwrite the root group's object header (just after the superblock)."""
    data = bytearray(path.read_bytes())
    data[48:96] = b"\x00" * 48
    path.write_bytes(bytes(data))
    return path


@pytest.fixture
def bad(written, tmp_path):
    h5py.File(tmp_path / "other.h5", "w").close()

    def make(case):
        return CASES[case][0](written, tmp_path)

    return make


@pytest.mark.parametrize("case", sorted(CASES))
def test_bad_files_are_refused_with_one_line(bad, case):
    path = bad(case)
    expected = CASES[case][1]
    with pytest.raises(LogFileError, match=expected.replace("(", r"\(").replace(")", r"\)")):
        LogReader(path)
    for command in ("info", "check", "export"):
        result = runner.invoke(app, [command, str(path)])
        assert result.exit_code == 2, (command, result.output)
        lines = result.stderr.strip().splitlines()
        assert len(lines) == 1 and lines[0].startswith("swarm: error: "), result.stderr
        assert str(path) in lines[0] and expected in lines[0]
        assert result.stdout == ""


def test_a_truncated_file_cannot_be_recovered(bad, tmp_path):
    result = runner.invoke(app, ["recover", str(bad("truncated")), "-o", str(tmp_path / "r.h5")])
    assert result.exit_code == 2 and "is truncated" in result.stderr
    assert not (tmp_path / "r.h5").exists()


def test_an_unreadable_frame_is_one_line_too(written, tmp_path):
    """A chunk of positions overwritten with garbage: opening works, reading that frame not."""
    path = _copy(written, tmp_path)
    with h5py.File(path, "r") as f:
        info = f["frames/positions"].id.get_chunk_info(1)
    data = bytearray(path.read_bytes())
    data[info.byte_offset:info.byte_offset + info.size] = np.random.default_rng(0).bytes(
        info.size)
    path.write_bytes(bytes(data))
    with LogReader(path) as log:
        assert log.frame(0).index == 0
        with pytest.raises(LogFileError, match=r"/frames/positions\[20\] cannot be read"):
            log.frame(20)
    result = runner.invoke(app, ["check", str(path)])
    assert result.exit_code == 2 and "cannot be read" in result.stderr
    out = tmp_path / "fixed.h5"
    result = runner.invoke(app, ["recover", str(path), "-o", str(out)])
    assert result.exit_code == 1, result.output  # partial: frames after the bad chunk dropped
    assert "frames from 20 on" in result.stdout and f"{out}: checks clean" in result.stdout
    with LogReader(out) as log:
        assert log.frames == 20 and log.state == "recovered"
