"""Fixtures of the figure and video tests: one short session recorded by the real command."""

from __future__ import annotations

import subprocess
import sys

import pytest

from swarmcli.replay.reader import LogReader


@pytest.fixture(scope="session")
def session(tmp_path_factory):
    """A 1 s session of 50 chains steered up and right, recorded by the real command: the
    log's path and its number of frames."""
    folder = tmp_path_factory.mktemp("video")
    log = folder / "session.h5"
    subprocess.run([sys.executable, "-m", "swarmcli", "steer", "--headless", "--log", str(log),
                    "--flow-model", "poiseuille", "--particles", "50", "--duration", "1",
                    "--input", "constant:300,100"], check=True, capture_output=True,
                   timeout=300)
    with LogReader(log) as reader:
        frames = reader.frames
    assert frames == 21  # the start frame and 20 major steps of 50 ms
    return log, frames
