"""Experiment logs the tests make: a small rendered filmed trial (PNG frames, so no ffmpeg is
needed) tracked by ``swarm track``, with the scene that rendered it."""

from __future__ import annotations

import shutil
from pathlib import Path

import pytest

from swarmcli.cli.app import main
from tests.experiment.render import Scene, render, write_pngs

MM_PER_PX = 0.01
SCENE = Scene(width=160, height=120, frames=30, still=6, particles=150, start=(40.0, 70.0),
              spread_px=6.0, speed_px=1.5)


def track_log(folder: Path, *extra: str, name: str = "exp.h5") -> Path:
    """Render SCENE as PNG frames in ``folder``/frames and track them into ``folder``/name
    (``extra``: more options of swarm track; MM_PER_PX unless ``--register`` is one)."""
    frames = folder / "frames"
    if not frames.exists():
        write_pngs(render(SCENE)[0], frames)
    out = folder / name
    scale = [] if "--register" in extra else ["--mm-per-px", str(MM_PER_PX)]
    with pytest.raises(SystemExit) as done:
        main(["track", str(frames), "-o", str(out), "--fps", "30", *scale, "--start", "auto",
              *extra])
    assert done.value.code == 0
    return out


def copy_log(log: Path, folder: Path, name: str = "copy.h5") -> Path:
    """A copy of the log in another folder (without its video beside it)."""
    folder.mkdir(parents=True, exist_ok=True)
    return Path(shutil.copy(log, folder / name))
