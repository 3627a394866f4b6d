"""Helpers of the damaged-log tests: run swarm without tracebacks, damage a copy of a log."""

from __future__ import annotations

from pathlib import Path

import h5py
import numpy as np
from typer.testing import CliRunner

from swarmcli.cli.app import app

runner = CliRunner()


def invoke(*args) -> object:
    """Run swarm; no traceback, whatever the file."""
    result = runner.invoke(app, [str(a) for a in args])
    assert result.exception is None or isinstance(result.exception, SystemExit), (
        args, repr(result.exception))
    assert "Traceback" not in result.output, result.output
    return result


def one_line(result) -> str:
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("swarm: error: "), result.stderr
    return lines[0]


def edit(path: Path, change) -> Path:
    with h5py.File(path, "r+") as f:
        change(f)
    return path


def garbage(path: Path, name: str, chunk: int = 0) -> Path:
    """Random bytes over one chunk of a dataset, in the file itself (HDF5 cannot tell)."""
    with h5py.File(path, "r") as f:
        info = f[name].id.get_chunk_info(chunk)
    data = bytearray(path.read_bytes())
    data[info.byte_offset:info.byte_offset + info.size] = np.random.default_rng(1).bytes(
        info.size)
    path.write_bytes(bytes(data))
    return path
