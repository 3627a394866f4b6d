"""swarm steer --start-from EXP.h5[@T]: chains seeded from a tracked frame of a rendered video,
headless and live, recorded in the session log; bad input one line, exit 2, no log left."""

from __future__ import annotations

import io
import json
import shutil

import h5py
import numpy as np
import pytest
from typer.testing import CliRunner

from swarmcli.cli.app import app
from swarmcli.replay import format as fmt
from swarmcli.replay.experiment import read_experiment, sha256_of
from swarmcli.replay.meta import LogRequest
from swarmcli.replay.reader import LogReader
from tests.experiment.render import Scene, render, write_mp4

runner = CliRunner()
MM_PER_PX = 0.02
# pixel (col, row) -> network mm of "straight" (x 0..10, y -0.5..0.5): the cloud, which rests
# at (40, 40) px and moves along +col, lies in the vessel's middle, at x = 1.3 mm, y = 0
REGISTER = ";".join(f"{c},{r}:{(c + 0.5) * MM_PER_PX + 0.5:.6f},{(40 - r - 0.5) * MM_PER_PX:.6f}"
                    for c, r in ((0, 0), (150, 0), (0, 70)))
SCENE = Scene(width=160, height=80, frames=24, still=6, start=(40.0, 40.0), direction=(1.0, 0.0),
              speed_px=1.5, particles=120, spread_px=4.0, fps=25.0)
STEER = ["steer", "--headless", "--network", "straight", "--flow-model", "poiseuille", "--flow",
         "0.002", "--duration", "0.2", "--seed", "5"]


@pytest.fixture(scope="module")
def logs(tmp_path_factory):
    """The rendered video tracked three ways: registered with masks, registered without
    masks, and unregistered (a plain scale) with masks."""
    folder = tmp_path_factory.mktemp("start_from")
    frames, _ = render(SCENE)
    video = write_mp4(frames, SCENE.fps, folder / "trial.mp4")
    out = {}
    for name, args in (("mask", ["--register", REGISTER, "--save-masks"]),
                       ("ellipse", ["--register", REGISTER]),
                       ("plain", ["--mm-per-px", str(MM_PER_PX), "--save-masks"])):
        path = folder / f"{name}.h5"
        r = runner.invoke(app, ["track", str(video), "-o", str(path), "--start", "auto", *args])
        assert r.exit_code == 0, r.output
        out[name] = path
    out["folder"] = folder
    return out


def _first_frame(log) -> np.ndarray:
    """The positions (mm) of the log's first frame: the start positions, as the log keeps them."""
    with LogReader(log) as r:
        for _, b in r.blocks(0, 1, names=("positions",)):
            return fmt.decode_positions(b["positions"][0], r.offset_um) * 1e3
    raise AssertionError("no frame")


def _steer(args):
    r = runner.invoke(app, [*STEER, *args, "--json"])
    assert r.exit_code == 0, r.output
    return json.loads(r.stdout)


def test_headless_chains_start_on_the_tracked_mask_and_the_log_records_the_source(logs, tmp_path):
    exp = read_experiment(logs["mask"])
    k = int(np.argmin(np.abs(exp.frames["time"] - exp.summary["start_s"])))
    log = tmp_path / "s.h5"
    out = _steer(["--start-from", str(logs["mask"]), "--particles", "400", "--log", str(log)])
    sha = sha256_of(logs["mask"])
    assert out["start"] == f"experiment:{logs['mask']}@{exp.summary['start_s']!r}:darkness:{sha}"
    with LogReader(log) as r:
        assert r.attrs["start"] == out["start"]
    xy = _first_frame(log)
    assert len(xy) == 400 and (np.abs(xy[:, 1]) <= 0.5).all()  # all in the vessel
    # the darkness-weighted mask's centre of mass is the tracker's centroid of that frame
    assert np.hypot(*(xy.mean(axis=0) - exp.frames["centroid"][k])) < 0.02
    major, minor = exp.frames["spread"][k]
    assert np.sqrt(np.linalg.eigvalsh(np.cov(xy.T))) == pytest.approx([minor, major], rel=0.15)


def test_a_time_picks_the_nearest_frame_and_without_masks_the_spread_ellipse(logs, tmp_path):
    exp = read_experiment(logs["ellipse"])
    out = _steer(["--start-from", f"{logs['ellipse']}@0.9", "--particles", "600", "--log",
                  str(tmp_path / "e.h5")])
    assert out["start"].startswith(f"experiment:{logs['ellipse']}@0.9:ellipse:")
    k = int(np.argmin(np.abs(exp.frames["time"] - 0.9)))
    xy = _first_frame(tmp_path / "e.h5")
    assert np.hypot(*(xy.mean(axis=0) - exp.frames["centroid"][k])) < 0.02
    major, minor = exp.frames["spread"][k]
    assert np.sqrt(np.linalg.eigvalsh(np.cov(xy.T))) == pytest.approx([minor, major], rel=0.15)
    # the frame at 0.9 s is 16 frames on from where the motion began
    assert xy.mean(axis=0)[0] > _mean_at(logs["ellipse"], 0.3) + 0.3


def _mean_at(path, t: float) -> float:
    exp = read_experiment(path)
    return float(exp.frames["centroid"][int(np.argmin(np.abs(exp.frames["time"] - t))), 0])


def test_the_recorded_start_draws_the_same_positions_again_and_a_changed_log_is_refused(
        logs, tmp_path):
    """What replay --verify needs: the log's start attribute gives back its first frame."""
    from swarmcli.core.grid.raster import rasterise
    from swarmcli.core.network.vessels import load_network
    from swarmcli.errors import ParameterError
    from swarmcli.experiment.seed import from_label

    log = tmp_path / "s.h5"
    _steer(["--start-from", str(logs["mask"]), "--particles", "50", "--log", str(log)])
    with LogReader(log) as r:
        label = str(r.attrs["start"])
        offset, dtype = r.offset_um, r.encoding[0]
    raster = rasterise(load_network("straight"))
    again = from_label(label).draw(raster, 50, 5)
    encoded = np.empty((50, 2), dtype)
    fmt.encode_positions(again, offset, dtype, encoded)
    with LogReader(log) as r:
        for _, b in r.blocks(0, 1, names=("positions",)):
            assert np.array_equal(encoded, b["positions"][0])
    changed = tmp_path / "changed.h5"
    shutil.copy(logs["mask"], changed)
    with h5py.File(changed, "a") as f:
        f.attrs["note"] = "touched"
    with pytest.raises(ParameterError, match="SHA-256 differs"):
        from_label(label.replace(str(logs["mask"]), str(changed)))


def test_a_start_from_session_verifies(logs, tmp_path):
    log = tmp_path / "s.h5"
    _steer(["--start-from", str(logs["mask"]), "--particles", "30", "--log", str(log)])
    r = runner.invoke(app, ["replay", str(log), "--verify"])
    assert r.exit_code == 0 and "OK" in r.output, r.output


def test_live_trials_each_start_from_the_frame_with_their_own_seed(logs, tmp_path):
    from rich.console import Console

    from swarmcli.experiment.seed import seeded_start
    from swarmcli.session.settings import resolve
    from swarmcli.session.steering import run_live

    settings = resolve({"network": "straight", "particles": 60, "duration": 0.2, "seed": 2,
                        "flow-model": "poiseuille", "flow": 0.002, "input": "constant:100,0"})
    from dataclasses import replace

    settings = replace(settings, start_from=seeded_start(str(logs["mask"])))
    t = [0.0]

    def sleep(dt):
        t[0] += max(dt, 0.0)

    log = tmp_path / "live.h5"
    result = run_live(settings, trials=2, log=LogRequest(log), console=Console(
        file=io.StringIO()), stdin_is_terminal=False, clock=lambda: t[0], sleep=sleep,
        say=lambda s: None)
    assert len(result.outcomes) == 2
    assert all(o.start.startswith(f"experiment:{logs['mask']}@") for o in result.outcomes)
    with LogReader(log) as r:
        spans = list(r.spans())
        starts = []
        for s in spans:
            for _, b in r.blocks(s.first_frame, s.first_frame + 1, names=("positions",)):
                starts.append(fmt.decode_positions(b["positions"][0], r.offset_um) * 1e3)
    a, b = starts
    assert not np.array_equal(a, b)  # seeds 2 and 3
    centre = read_experiment(logs["mask"]).summary["start_xy_mm"]
    for xy in starts:
        assert np.hypot(*(xy.mean(axis=0) - centre)) < 0.05 and (np.abs(xy[:, 1]) <= 0.5).all()


def _shifted_straight(tmp_path, dy: float, description: str | None = None):
    from swarmcli.core.network.vessels import load_network

    doc = json.loads(load_network("straight").text)
    for k, (x, y) in doc["nodes"].items():
        doc["nodes"][k] = [x, y + dy]
    for region in doc.get("start_regions", {}).values():
        region["center"] = [region["center"][0], region["center"][1] + dy]
    if description is not None:
        doc["description"] = description
    path = tmp_path / f"net{dy:g}.json"
    path.write_text(json.dumps(doc))
    return path


def test_an_unregistered_log_needs_a_network_made_from_a_frame_at_its_scale(logs, tmp_path):
    # unregistered: mm from the frame's bottom-left corner; the cloud at (0.8, 0.8) mm
    made = _shifted_straight(tmp_path, 0.8, "imported by swarm network from-image from "
                             f"frame0.png ({MM_PER_PX * 1000:g} um per pixel, bright vessels)")
    out = _steer(["--start-from", str(logs["plain"]), "--network", str(made), "--particles",
                  "40"])
    assert out["start"].startswith(f"experiment:{logs['plain']}@")


def _refused(tmp_path, args, match):
    log = tmp_path / "refused.h5"
    r = runner.invoke(app, [*STEER, *args, "--log", str(log)])
    err = r.stderr
    assert r.exit_code == 2, r.output
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("swarm: error:") and match in lines[0], err
    assert not log.exists()


def test_bad_starts_are_one_line_exit_2_and_leave_no_log(logs, tmp_path):
    session = tmp_path / "session.h5"
    _steer(["--particles", "10", "--log", str(session)])
    _refused(tmp_path, ["--start-from", str(session)], "not an experiment log")
    _refused(tmp_path, ["--start-from", str(tmp_path / "none.h5")], "no such file")
    _refused(tmp_path, ["--start-from", f"{logs['mask']}@5"], "outside the tracked video")
    _refused(tmp_path, ["--start-from", f"{logs['mask']}@x"], "allowed: EXP.h5 or EXP.h5@T")
    _refused(tmp_path, ["--start-from", str(logs["mask"]), "--start", "clump"],
             "--start-from and --start")
    _refused(tmp_path, ["--start-from", str(logs["mask"]), "--network",
                        str(_shifted_straight(tmp_path, 3.0))], "inside network")
    _refused(tmp_path, ["--start-from", str(logs["plain"])], "not registered")
    blind = tmp_path / "blind.h5"  # a frame in which nothing was found
    shutil.copy(logs["mask"], blind)
    with h5py.File(blind, "a") as f:
        f["frames/detected"][3] = 0
    t = float(read_experiment(blind).frames["time"][3])
    _refused(tmp_path, ["--start-from", f"{blind}@{t}"], "no particles")
