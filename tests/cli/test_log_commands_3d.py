"""Every command that reads session logs, on a 3-D session's log (version 4): each one works
(exit 0) or refuses in one line (exit 2) — never a traceback. ``swarm recover`` of a 3-D log
once wrote its frames as 2-D and ended in a ValueError; this table is where such a seam shows
first."""

from __future__ import annotations

import numpy as np
import pytest
from typer.testing import CliRunner

from swarmcli.cli.app import app
from tests.replay.experiment_logs import track_log

runner = CliRunner()


@pytest.fixture(scope="module")
def logs(tmp_path_factory):
    folder = tmp_path_factory.mktemp("logs3d")
    three = folder / "three.h5"
    r = runner.invoke(app, ["steer", "--headless", "--network", "tree5-3d", "--particles",
                            "30", "--duration", "1.5", "--input", "autopilot", "--log",
                            str(three)])
    assert r.exit_code == 0, r.output
    return {"three": three, "exp": track_log(folder), "folder": folder}


WORKS = [
    ("info", "{three}"), ("info", "{three}", "--json"), ("check", "{three}"),
    ("check", "{three}", "--json"), ("recover", "{three}", "-o", "{out}/fixed.h5"),
    ("export", "{three}", "-o", "{out}/csv"), ("export", "{three}", "--format", "npz", "-o",
                                                "{out}/npz"),
    ("replay", "{three}"), ("replay", "{three}", "--json"), ("replay", "{three}", "--verify"),
    ("replay", "{three}", "--verify", "--json"), ("replay", "{three}", "--start-at", "0.5",
                                                   "--until", "1"),
    ("report", "{three}", "-o", "{out}/o.png"),
    ("export", "{three}", "--video", "{out}/v.gif", "--every", "5"),
    *[("report", "{three}", "-o", f"{{out}}/{k}.png", "--kind", k, "--table", "json")
      for k in ("outlets", "density", "input", "time-to-goal")],
]
# (a registered video beside a 3-D session, compared in its top projection:
# tests/cli/test_compare.py)
REFUSED = [
    ("report", "{three}", "-o", "{out}/c.png", "--kind", "currents"),  # no rig in 3-D
    ("report", "{three}", "-o", "{out}/l.png", "--by", "participant"),
    # an unregistered video (mm of its own frame) beside a network not made from that frame
    ("compare", "{exp}", "{three}"),
    ("replay", "{three}", "--verify", "--flow-field", "{three}"),
]


def _argv(args, logs, tmp_path):
    return [a.format(three=logs["three"], exp=logs["exp"], out=tmp_path) for a in args]


@pytest.mark.parametrize("args", WORKS, ids=lambda a: " ".join(a[:1] + a[2:])[:60])
def test_works_on_a_3d_log(args, logs, tmp_path):
    r = runner.invoke(app, _argv(args, logs, tmp_path))
    assert r.exception is None or isinstance(r.exception, SystemExit), r.exception
    assert r.exit_code == 0, r.output


@pytest.mark.parametrize("args", REFUSED, ids=lambda a: " ".join(a[:1] + a[2:])[:60])
def test_refused_in_one_line_on_a_3d_log(args, logs, tmp_path):
    r = runner.invoke(app, _argv(args, logs, tmp_path))
    assert r.exception is None or isinstance(r.exception, SystemExit), r.exception
    assert r.exit_code == 2, r.output
    assert len(r.output.strip().splitlines()) == 1, r.output
    assert "Traceback" not in r.output


def test_the_video_of_a_3d_log_draws_its_three_projections(logs, tmp_path):
    import imageio.v3 as iio

    from swarmcli.replay.reader import LogReader

    out = tmp_path / "v.gif"
    r = runner.invoke(app, ["export", str(logs["three"]), "--video", str(out), "--every", "3",
                            "--width", "900"])
    assert r.exit_code == 0, r.output
    frames = iio.imread(out, index=None)
    with LogReader(logs["three"]) as log:
        assert len(frames) == len(range(0, log.frames, 3))
    assert frames.shape[2] == 900
    # three panels of the projected lumen: dark outline pixels in each third of the width
    last = frames[-1][..., :3].min(axis=2)
    thirds = np.array_split(last[40:], 3, axis=1)
    assert all((t < 60).sum() > 200 for t in thirds)
    # and chains (blue) drawn in the top view: blue pixels (b high, r low)
    rgb = frames[1][..., :3].astype(int)
    blue = (rgb[..., 2] > 150) & (rgb[..., 0] < 100)
    assert blue.sum() > 20
