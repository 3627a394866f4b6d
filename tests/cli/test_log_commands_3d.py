"""Every command that reads session logs, on a 3-D session's log (version 4): each one works
(exit 0) or refuses in one line (exit 2) — never a traceback. ``swarm recover`` of a 3-D log
once wrote its frames as 2-D and ended in a ValueError; this table is where such a seam shows
first."""

from __future__ import annotations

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
    *[("report", "{three}", "-o", f"{{out}}/{k}.png", "--kind", k, "--table", "json")
      for k in ("outlets", "density", "input", "time-to-goal")],
]
# (a registered video beside a 3-D session, compared in its top projection:
# tests/cli/test_compare.py)
REFUSED = [
    ("export", "{three}", "--video", "{out}/v.mp4"),  # the video is drawn in 2-D only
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
