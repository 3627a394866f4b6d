"""swarm steer --camera SOURCE (issue 31 item 5): a rendered video tracked beside the simulation,
logged with it in one session log, --assimilate re-seeding the chains; headless runs
deterministic; dropped frames counted; bad input one line, exit 2, nothing left behind."""

from __future__ import annotations

import json
import math
import re
import threading
import time

import h5py
import numpy as np
import pytest
from typer.testing import CliRunner

from swarmcli.cli.app import app
from swarmcli.replay import format as fmt
from swarmcli.replay.reader import LogReader
from tests.experiment.render import Scene, render, write_mp4

runner = CliRunner()
MM_PER_PX = 0.02
# camera pixel (col, row) -> network mm of "straight" (x 0..10, y -0.5..0.5): the cloud rests
# at (40, 40) px, x = 1.3 mm, y = 0, and moves along +col (test_start_from's registration)
REGISTER = ";".join(f"{c},{r}:{(c + 0.5) * MM_PER_PX + 0.5:.6f},{(40 - r - 0.5) * MM_PER_PX:.6f}"
                    for c, r in ((0, 0), (150, 0), (0, 70)))
SCENE = Scene(width=160, height=80, frames=26, still=4, start=(40.0, 40.0), direction=(1.0, 0.0),
              speed_px=2.0, particles=120, spread_px=4.0, fps=25.0)
STEER = ["steer", "--headless", "--network", "straight", "--flow-model", "poiseuille", "--flow",
         "0.002", "--duration", "1.0", "--seed", "5", "--particles", "300"]
TOLERANCE_MM = 1.0 * MM_PER_PX  # the logged centroid against the rendered truth: one pixel


def _truth_mm(truth_px: np.ndarray) -> np.ndarray:
    """The renderer's (col, row) in the registration's mm (continuous image coordinates)."""
    return np.column_stack([truth_px[:, 0] * MM_PER_PX + 0.5, (40 - truth_px[:, 1]) * MM_PER_PX])


@pytest.fixture(scope="module")
def filmed(tmp_path_factory):
    folder = tmp_path_factory.mktemp("camera")
    frames, truth = render(SCENE)
    fast = Scene(**{**SCENE.__dict__, "frames": 100, "fps": 100.0, "speed_px": 0.5})
    fast_frames, _ = render(fast)
    return {"video": write_mp4(frames, SCENE.fps, folder / "trial.mp4"), "truth": truth,
            "fast": write_mp4(fast_frames, fast.fps, folder / "fast.mp4"), "folder": folder}


def _steer(*args: str) -> dict:
    r = runner.invoke(app, [*STEER, *args, "--json"])
    assert r.exit_code == 0, r.output
    return json.loads(r.stdout)


def _camera(log) -> dict[str, np.ndarray]:
    with h5py.File(log, "r") as f:
        out = {k: f[f"frames/{k}"][:] for k in (*fmt.CAMERA_NAMES, "time")}
        out["events"] = [(float(e["time"]), e["kind"].decode(), e["text"].decode())
                         for e in f["events"][:]]
        out["attrs"] = json.loads(f.attrs["camera"])
    return out


def _positions(log, k: int) -> np.ndarray:
    """The chains' positions (mm) in frame k."""
    with LogReader(log) as r:
        return r.frame(k).positions_m * 1e3


def test_the_logged_centroid_is_the_rendered_truth_at_the_video_frame_of_each_trial_time(
        filmed, tmp_path):
    log = tmp_path / "s.h5"
    out = _steer("--camera", str(filmed["video"]), "--register", REGISTER, "--log", str(log))
    cam = _camera(log)
    t = cam["time"]
    assert len(t) == 21  # the start frame and 20 major steps
    # each major step took the video frame whose time is the latest at or before it
    want = np.minimum(np.floor(t * SCENE.fps + 1e-6).astype(int), SCENE.frames - 1)
    assert (cam["camera_frame"] == want).all()
    assert cam["camera_time"] == pytest.approx(want / SCENE.fps)
    err = np.hypot(*(cam["tracked_centroid"] - _truth_mm(filmed["truth"])[want]).T)
    assert err.max() < TOLERANCE_MM, err.max()
    assert (cam["tracked_blobs"] >= 1).all()
    assert (cam["tracked_spread"][:, 0] >= cam["tracked_spread"][:, 1]).all()
    assert cam["attrs"]["source"] == str(filmed["video"]) and cam["attrs"]["fps"] == 25.0
    # the frames the steps skipped are dropped: 26 decoded (to the video's end), 21 used
    assert out["camera"]["frames_received"] == SCENE.frames
    assert out["camera"]["frames_dropped"] == SCENE.frames - len(set(want))
    # the session's log is still a valid log that swarm info and check read
    for command in (["check", str(log)], ["info", str(log)]):
        r = runner.invoke(app, command)
        assert r.exit_code == 0, r.output


def test_the_live_tracker_measures_a_frame_as_swarm_track_does(filmed, tmp_path):
    """The same video tracked by swarm track: every logged centroid is its frame's there."""
    from swarmcli.replay.experiment import read_experiment

    exp = tmp_path / "exp.h5"
    r = runner.invoke(app, ["track", str(filmed["video"]), "-o", str(exp), "--register",
                            REGISTER])
    assert r.exit_code == 0, r.output
    tracked = read_experiment(exp).frames
    log = tmp_path / "s.h5"
    _steer("--camera", str(filmed["video"]), "--register", REGISTER, "--log", str(log))
    cam = _camera(log)
    k = cam["camera_frame"]
    np.testing.assert_allclose(cam["tracked_centroid"], tracked["centroid"][k], atol=1e-12)
    np.testing.assert_allclose(cam["tracked_spread"], tracked["spread"][k], atol=1e-12)
    assert (cam["tracked_blobs"] == tracked["blobs"][k]).all()


def test_assimilate_moves_the_chains_to_the_tracked_particles_at_its_times(filmed, tmp_path):
    log = tmp_path / "a.h5"
    out = _steer("--camera", str(filmed["video"]), "--register", REGISTER, "--assimilate",
                 "0.3", "--log", str(log))
    cam = _camera(log)
    done = [(t, text) for t, kind, text in cam["events"] if kind == "assimilate"]
    assert [t for t, _ in done] == pytest.approx([0.3, 0.6, 0.9])  # every 0.3 s of trial time
    assert out["camera"]["assimilations"] == 3
    plain = tmp_path / "p.h5"
    _steer("--camera", str(filmed["video"]), "--register", REGISTER, "--log", str(plain))
    for t, text in done:
        k = int(np.argmin(np.abs(cam["time"] - t)))
        assert f"camera frame {cam['camera_frame'][k]} " in text and "300 chains" in text
        seen = cam["tracked_centroid"][k]
        xy = _positions(log, k)
        # re-seeded on the tracked mask (its pixels weighed alike: within a pixel or two)
        assert np.hypot(*(xy.mean(axis=0) - seen)) < 2.5 * MM_PER_PX
        assert (np.abs(xy[:, 1]) <= 0.5).all()  # every chain in the vessel
        # the simulation left alone is elsewhere by then (its clump, carried by the flow)
        assert np.hypot(*(_positions(plain, k).mean(axis=0) - seen)) > 0.1
    # between assimilations the chains move as simulated (the frame before the first is
    # the plain run's)
    k0 = int(np.argmin(np.abs(cam["time"] - done[0][0]))) - 1
    np.testing.assert_array_equal(_positions(log, k0), _positions(plain, k0))


def test_a_headless_run_is_deterministic(filmed, tmp_path):
    logs = [tmp_path / f"{k}.h5" for k in range(2)]
    for log in logs:
        _steer("--camera", str(filmed["video"]), "--register", REGISTER, "--assimilate", "0.25",
               "--log", str(log))
    a, b = (_camera(log) for log in logs)
    for name in fmt.CAMERA_NAMES:
        np.testing.assert_array_equal(a[name], b[name])
    assert [e[1:] for e in a["events"]] == [e[1:] for e in b["events"]]
    with h5py.File(logs[0]) as fa, h5py.File(logs[1]) as fb:
        np.testing.assert_array_equal(fa["frames/positions"][:], fb["frames/positions"][:])


def test_a_camera_faster_than_the_loop_has_its_extra_frames_dropped_and_counted(filmed,
                                                                               tmp_path):
    """A 100 frames/s video against 20 major steps a second: headless, exactly the frames no
    step took; live (a worker process, the video played at its rate), about as many."""
    out = _steer("--camera", str(filmed["fast"]), "--register", REGISTER, "--no-log")
    # steps at 0.05 k s take frames 0, 5, ..., 95 and, at 1.0 s (past the end), 99
    assert out["camera"]["frames_received"] == 100
    assert out["camera"]["frames_dropped"] == 100 - 21
    r = runner.invoke(app, [*STEER, "--real-time", "--camera", str(filmed["fast"]), "--register",
                            REGISTER, "--duration", "0.6", "--json", "--no-log"])
    assert r.exit_code == 0, r.output
    live = json.loads(r.stdout)["camera"]
    assert live["fps"] == pytest.approx(100.0, rel=0.25)
    assert 40 <= live["frames_received"] <= 100
    used = live["frames_received"] - live["frames_dropped"]
    assert 0 < used <= 13  # about one per major step (12 of them), never more than asked


def test_the_newest_frame_hand_over_counts_every_frame_it_did_not_hand_over():
    """The worker's reader (``live._read``) against a fake 200 frames/s source, taken at 20 Hz:
    received = handed over + dropped (+ the one waiting)."""
    from swarmcli.experiment.live_feed import _Newest, _read

    images = (np.zeros((2, 2), np.uint8) for _ in range(60))
    newest, stop = _Newest(), threading.Event()
    newest.t0 = time.monotonic()
    reader = threading.Thread(target=_read, args=(newest, images, 200.0, True, stop))
    reader.start()
    taken = []
    while not newest.ended:
        time.sleep(0.05)
        got, fresh = newest.take()
        if fresh:
            taken.append(got[0])
    reader.join()
    waiting = 0 if newest.take()[1] is False else 1
    assert newest.received == 60
    assert newest.received == len(taken) + newest.dropped + waiting
    assert newest.dropped >= 60 - 10 and taken == sorted(set(taken))


def test_the_view_draws_the_tracked_swarm_and_the_camera_line():
    from swarmcli.core.network.vessels import load_network
    from swarmcli.view import canvas as cv
    from swarmcli.view.state import ViewState
    from swarmcli.view.terminal import compose, status_line

    net = load_network("straight")
    line = "camera 30.0 fps, frame 12, dropped 5: 3 blobs at (4.00, 0.00) mm"
    state = ViewState(network=net, positions=np.zeros((0, 2)), status=np.zeros(0, np.int16),
                      goal=net.goal, next_junction=None, gradient_mT_per_m=(0.0, 0.0),
                      limit_mT_per_m=500.0, outlet_counts={}, inlet=0, in_network=0,
                      particles=10, trial_time_s=0.0, duration_s=1.0, trial_number=1,
                      trials_planned=1, state="running", loop_rate_hz=20.0, jitter_ms=0.1,
                      overruns=0, kernel_ms=0.1, input_name="none", log_path=None,
                      camera=((4e-3, 0.0), (0.2e-3, 0.1e-3), 0.0, line))
    screen = compose(state, 120, 30)
    assert (screen.canvas.layers == cv.TRACKED).any()
    for part in ("camera 30.0 fps, frame 12, dropped 5", "3 blobs at (4.00, 0.00) mm"):
        assert any(part in t.plain for t in screen.lines), part
    assert line in status_line(state)
    nothing = ViewState(**{**state.__dict__, "camera": ((math.nan,) * 2, (math.nan,) * 2,
                                                       math.nan, "camera x: nothing seen")})
    assert not (compose(nothing, 120, 30).canvas.layers == cv.TRACKED).any()


def test_reseat_moves_the_chains_of_a_large_sorted_swarm():
    """Above swarm.SORT_MIN_PARTICLES the host swarm keeps its chains sorted by cell: the new
    positions land on the right chains, and exited chains stay where they left."""
    from swarmcli.core.engine.swarm import SORT_MIN_PARTICLES
    from swarmcli.session.camera import reseat
    from swarmcli.session.settings import resolve
    from swarmcli.session.setup import build_simulation

    n = SORT_MIN_PARTICLES + 100
    settings = resolve({"network": "straight", "flow_model": "poiseuille", "particles": n,
                        "flow": 0.002, "seed": 1})
    sim = build_simulation(settings, use_cache=False)
    sim.major_step((0.0, 0.0))  # the first step sorts the slots
    assert sim._swarm._perm is not None
    rng = np.random.default_rng(0)
    active = np.flatnonzero(sim.status == 0)
    new = np.column_stack([rng.uniform(2e-3, 8e-3, len(active)),
                           rng.uniform(-4e-4, 4e-4, len(active))])
    assert reseat(sim, new) == len(active)
    np.testing.assert_array_equal(sim.positions[active], new)
    sim.major_step((0.0, 0.0))  # and the engine steps them from there
    assert np.abs(sim.positions[active] - new).max() < 1e-3


@pytest.mark.parametrize("args, words", [
    (["--camera", "nosuch.mp4", "--register", REGISTER], "nosuch.mp4"),
    (["--camera", "7", "--register", REGISTER], "no camera 7"),
    (["--assimilate", "1"], "--assimilate needs --camera"),
    (["--threshold", "20"], "--threshold needs --camera"),
    (["--camera", "VIDEO", "--register", REGISTER, "--assimilate", "0"], "--assimilate 0"),
    (["--camera", "VIDEO", "--register", REGISTER, "--assimilate", "-2"], "--assimilate -2"),
    (["--camera", "VIDEO", "--register", REGISTER, "--assimilate", "nan"], "--assimilate nan"),
    (["--camera", "VIDEO"], "needs the camera's scale"),
    (["--camera", "VIDEO", "--mm-per-px", "0.02"], "a plain scale"),
    (["--camera", "VIDEO", "--register", REGISTER, "--threshold", "300"], "--threshold 300"),
    (["--camera", "VIDEO", "--register", REGISTER, "--roi", "0,0,999,10"], "--roi"),
    (["--camera", "NOTVIDEO", "--register", REGISTER], "not a video"),
    (["--camera", "rtsp://127.0.0.1:9/none", "--register", REGISTER], "--camera rtsp://"),
])
def test_bad_camera_input_is_one_line_exit_2_and_leaves_no_log(filmed, tmp_path, args, words):
    text = tmp_path / "notes.txt"
    text.write_text("not a video\n")
    args = [str(filmed["video"]) if a == "VIDEO" else str(text) if a == "NOTVIDEO" else a
            for a in args]
    log = tmp_path / "s.h5"
    r = runner.invoke(app, [*STEER, *args, "--log", str(log)])
    assert r.exit_code == 2, r.output
    errors = [line for line in r.output.splitlines() if line.startswith("swarm: error:")]
    assert len(errors) == 1 and words in errors[0], r.output
    assert "Traceback" not in r.output
    assert not log.exists()


def test_a_live_session_logs_draws_and_assimilates_what_its_camera_sees(filmed, tmp_path):
    """``run_live`` (the live loop with the view) and the camera's worker process: the frames
    are logged with the camera's (newest tracked) frame, the view's lines name the camera, and
    --assimilate re-seeds the chains from a mask the worker sent."""
    import io

    from rich.console import Console

    from swarmcli.experiment.live import CameraSpec
    from swarmcli.experiment.live_feed import LiveFeed
    from swarmcli.replay.meta import LogRequest
    from swarmcli.session.settings import resolve
    from swarmcli.session.steering import run_live

    settings = resolve({"network": "straight", "flow_model": "poiseuille", "flow": 0.002,
                        "duration": 0.8, "particles": 200, "input": "none"})
    out = io.StringIO()
    log = tmp_path / "live.h5"
    with LiveFeed(CameraSpec(str(filmed["video"]), register=REGISTER)) as feed:
        result = run_live(settings, trials=1, log=LogRequest(log), console=Console(file=out),
                          stdin_is_terminal=False, camera=feed, assimilate_s=0.3,
                          say=lambda line: None)
    assert result.camera["frames_received"] > 0 and result.camera["assimilations"] >= 1
    cam = _camera(log)
    seen = cam["camera_frame"] >= 0
    assert seen.sum() >= 8 and (np.diff(cam["camera_frame"][seen]) >= 0).all()
    k = cam["camera_frame"][seen]
    err = np.hypot(*(cam["tracked_centroid"][seen] - _truth_mm(filmed["truth"])[k]).T)
    assert err.max() < TOLERANCE_MM
    done = [t for t, kind, _ in cam["events"] if kind == "assimilate"]
    assert done and min(done) >= 0.3 - 1e-9
    assert cam["attrs"]["feed"] == "newest frame (live)" and cam["attrs"]["assimilate_s"] == 0.3
    # the view's camera line, before the first frame (naming the camera) or after it (a
    # frame arrives before the first drawing when the reader is quick: either may be shown)
    shown = out.getvalue()
    assert (f"camera {filmed['video']}: no frame yet" in shown
            or re.search(r"camera \d+\.\d fps, frame \d+, dropped \d+", shown)), shown


def test_the_camera_log_is_open_logs_writer_with_the_camera(tmp_path):
    """open_camera_log is setup.open_log(camera=...): the same writer, the camera's datasets
    and its attribute (the feed's description and the assimilation period)."""
    from swarmcli.replay.meta import LogRequest
    from swarmcli.session.camera import open_camera_log
    from swarmcli.session.settings import resolve
    from swarmcli.session.setup import build_simulation, open_log

    class Feed:
        def describe(self):
            return {"source": "cam.mp4", "kind": "file"}

    settings = resolve({"network": "straight", "flow_model": "poiseuille", "particles": 20,
                        "flow": 0.002, "seed": 1})
    sim = build_simulation(settings, use_cache=False)
    source = type("Source", (), {"kind": "keyboard"})()
    with open_camera_log(sim, settings, source, LogRequest(path=tmp_path / "a.h5"), "headless",
                         Feed(), 0.5):  # type: ignore[arg-type]
        pass
    with open_log(sim, settings, source, LogRequest(path=tmp_path / "b.h5"), "headless",
                  camera={"source": "cam.mp4", "kind": "file", "assimilate_s": 0.5}):
        pass
    with open_log(sim, settings, source, LogRequest(path=tmp_path / "c.h5"), "headless"):
        pass
    with h5py.File(tmp_path / "a.h5") as a, h5py.File(tmp_path / "b.h5") as b, \
            h5py.File(tmp_path / "c.h5") as c:
        assert json.loads(a.attrs["camera"]) == {"source": "cam.mp4", "kind": "file",
                                                 "assimilate_s": 0.5}
        assert a.attrs["camera"] == b.attrs["camera"] and "camera" not in c.attrs
        assert sorted(a["frames"]) == sorted(b["frames"])
        assert set(a["frames"]) - set(c["frames"])  # the camera's datasets
