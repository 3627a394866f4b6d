"""Session logs: write, validate and read back; compact positions; buffering; the golden file."""

from __future__ import annotations

import json
import subprocess
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from swarmcli.errors import LogFileError
from swarmcli.replay import format as fmt
from swarmcli.replay.check import check_log
from swarmcli.replay.logfile import SessionWriter
from swarmcli.replay.reader import LogReader
from swarmcli.replay.summary import differences
from tests.replay.conftest import write_session
from tests.replay.paced_writer import meta

GOLDEN = Path(__file__).parents[1] / "data" / "golden-v1.h5"


def test_round_trip_validates_and_reads_back_equal(written):
    result = check_log(written.path)
    assert result.ok, result.text()
    with LogReader(written.path) as log:
        assert log.frames == len(written.times) and log.particles == 100
        assert log.closed_cleanly and log.state == "closed"
        np.testing.assert_array_equal(log.times, written.times)
        for i in (0, 7, len(written.times) - 1):
            f = log.frame(i)
            assert f.index == i and f.time_s == written.times[i]
            np.testing.assert_array_equal(f.gradient_mT_per_m, written.gradients[i])
            np.testing.assert_array_equal(f.status, written.statuses[i])
            # positions are stored as whole micrometres
            assert np.abs(f.positions_m - written.positions[i]).max() <= 0.5e-6 + 1e-12
            assert np.isnan(f.device_position_m).all() and f.device_buttons == 0
        assert log.frame(-1).index == log.frames - 1
        assert [(e.time_s, e.kind, e.text) for e in log.events()][:2] == written.events
        assert log.events()[-1].kind == "close" and log.events()[-1].text == "finished"
        exits = log.exits()
        sim = written.sim
        left = np.flatnonzero(sim.status)
        assert 0 < len(left) < 100 and sorted(exits["particle"]) == sorted(left)
        np.testing.assert_array_equal(exits["time"], sim.exit_time[exits["particle"]])
        assert log.attrs["participant"] == "P7" and log.attrs["note"] == "round trip"
        assert log.attrs["network"] == sim.network.text
        assert log.parameters == sim.params.to_user()


def test_the_summary_matches_the_engine_and_the_frames(written):
    outcome = written.sim.outcome().to_dict()
    with LogReader(written.path) as log:
        stored = log.stored_summary
        assert stored == log.summary
        assert stored["frames"] == len(written.times)
        for key in ("duration_s", "success_percent", "outlets", "inlet", "in_network",
                    "particles", "goal"):
            assert stored[key] == pytest.approx(outcome[key]), key
        assert stored["close_reason"] == "finished"
        assert differences(stored, log.computed_summary()) == []


def test_random_access_by_time(written):
    with LogReader(written.path) as log:
        assert log.at_time(0.0).index == 0
        assert log.at_time(0.35).index == 7  # the frame at 0.35 s is in force from 0.35 s
        assert log.at_time(0.399).index == 7
        assert log.at_time(-5).index == 0 and log.at_time(1e9).index == log.frames - 1
        assert log.rate_hz == pytest.approx(20.0)
        with pytest.raises(IndexError, match="outside the log's"):
            log.frame(log.frames)


def test_a_60_s_session_of_500_moving_chains_fits_in_2_5_MB(tmp_path):
    w = write_session(tmp_path / "60s.h5", particles=500, seconds=60.0, flow=0.001)
    assert len(w.times) == 1201
    assert np.count_nonzero(w.statuses[-1]) < 100  # most chains kept moving for 60 s
    moved = np.abs(np.diff(w.positions, axis=0)).sum(axis=(0, 2))
    assert np.median(moved) > 0.01  # a median chain travelled more than 10 mm
    size = (tmp_path / "60s.h5").stat().st_size
    assert size <= 2.5e6, size
    with LogReader(tmp_path / "60s.h5") as log:
        assert log.dataset("positions").dtype == np.int16


def test_frames_wait_at_most_a_chunk_or_one_second(tmp_path):
    now = [0.0]
    pos, status = np.zeros((4, 2)), np.zeros(4, dtype=np.int16)
    with SessionWriter(tmp_path / "b.h5", meta(4), 4, clock=lambda: now[0]) as w:
        for k in range(19):  # fast frames: written when the chunk of 20 is full
            w.frame(k * 0.05, (0, 0), pos, status)
        assert w.written_frames == 0
        w.frame(19 * 0.05, (0, 0), pos, status)
        assert w.written_frames == 20
        w.frame(1.0, (0, 0), pos, status)
        now[0] = 0.99
        w.frame(1.05, (0, 0), pos, status)
        assert w.written_frames == 20
        now[0] = 1.0  # one second after the oldest waiting frame: a partial chunk is written
        w.frame(1.1, (0, 0), pos, status)
        assert w.written_frames == 23
        now[0] = 2.5
        w.event(1.1, "marker", "late")  # an event is subject to the same bound
        assert w.written_frames == 23
    with LogReader(tmp_path / "b.h5") as log:
        assert log.frames == 23 and [e.kind for e in log.events()] == ["marker", "close"]


def test_positions_use_int32_when_the_network_is_too_large_for_int16(tmp_path):
    big = replace(meta(2), bounds_m=(0.0, 0.0, 0.2, 0.01))
    pos = np.array([[0.0, 0.0], [0.2, 0.01]])
    with SessionWriter(tmp_path / "big.h5", big, 2) as w:
        w.frame(0.0, (0, 0), pos, np.zeros(2, np.int16))
    with LogReader(tmp_path / "big.h5") as log:
        assert log.dataset("positions").dtype == np.int32
        np.testing.assert_allclose(log.frame(0).positions_m, pos, atol=0.5e-6)


def test_writer_refuses_bad_frames_and_never_overwrites(tmp_path):
    path = tmp_path / "w.h5"
    pos, status = np.zeros((3, 2)), np.zeros(3, dtype=np.int16)
    with SessionWriter(path, meta(3), 3) as w:
        w.frame(0.0, (0, 0), pos, status)
        with pytest.raises(ValueError, match="does not follow"):
            w.frame(0.0, (0, 0), pos, status)
        with pytest.raises(ValueError, match=r"\(3, 2\) positions"):
            w.frame(0.1, (0, 0), np.zeros((2, 2)), status)
        with pytest.raises(ValueError, match="lower-case word"):
            w.event(0.1, "Bad Kind")
    with pytest.raises(LogFileError, match="exists already; a recorded session is never"):
        SessionWriter(path, meta(3), 3)
    with pytest.raises(LogFileError, match="folder .* does not exist"):
        SessionWriter(tmp_path / "no" / "w.h5", meta(3), 3)


def test_an_exception_closes_the_log_and_records_it(tmp_path):
    path = tmp_path / "e.h5"
    with pytest.raises(RuntimeError), SessionWriter(path, meta(2), 2) as w:
        w.frame(0.0, (0, 0), np.zeros((2, 2)), np.zeros(2, np.int16))
        raise RuntimeError("device unplugged")
    with LogReader(path) as log:
        assert log.closed_cleanly
        assert log.events()[-1].text == "error: RuntimeError: device unplugged"


def test_the_golden_v1_file_still_reads():
    assert check_log(GOLDEN).ok
    with LogReader(GOLDEN) as log:
        assert (log.frames, log.particles, log.attrs["created_utc"]) == (37, 16,
                                                                         "2026-01-01T00:00:00Z")
        assert log.attrs["format_version"] == fmt.FORMAT_VERSION
        assert log.attrs["participant"] == "P01" and log.attrs["trial"] == "golden"
        assert [e.kind for e in log.events()] == ["trial-start", "marker", "trial-stop",
                                                  "trial-start", "trial-stop", "close"]
        f = log.frame(10)
        assert f.time_s == pytest.approx(0.5) and f.device_buttons == 1 and f.trial == 1
        np.testing.assert_allclose(f.device_position_m, [-0.01, 0.0, -0.002], rtol=1e-6)
        np.testing.assert_allclose(f.device_force_N, [-0.5, 0.0, 0.0])
        raw = log.dataset("positions")[:]
        assert raw.shape == (37, 16, 2) and int(raw.astype(np.int64).sum()) == GOLDEN_SUM
        # two trials; the second starts one major period after the first one's last frame
        assert log.trial_numbers.tolist() == [1] * 21 + [2] * 16
        assert (log.trial_frames(1), log.trial_frames(2)) == (range(0, 21), range(21, 37))
        assert log.times[21] == pytest.approx(1.05) and log.times[-1] == pytest.approx(1.8)
        assert log.frame(21).trial == 2 and not log.frame(21).status.any()  # a fresh start
        t1, t2 = log.trials
        assert (t1["frames"], t1["inlet"], t1["stop_reason"]) == (
            21, 16, "no particle left in the network")
        assert (t2["first_frame"], t2["frames"], t2["inlet"], t2["in_network"]) == (21, 16, 3, 13)
        assert t2["start_time_s"] == pytest.approx(1.05)
        assert t2["duration_s"] == pytest.approx(0.75)
        assert t2["stop_reason"] == "stopped by the operator"
        assert log.events()[2].text.startswith('no particle left in the network {"trial":1,')
        # trial 1, 1000 mT/m towards the inlet in still fluid: 1.822 mm/s, from 1.1-1.9 mm away
        exits = log.exits()
        first = exits[exits["time"] < 1.05]
        assert sorted(first["particle"]) == list(range(16)) and set(exits["outlet"]) == {-1}
        x0 = log.frame(0).positions_m[first["particle"], 0]
        np.testing.assert_allclose(first["time"], x0 / 1.822e-3, atol=2e-3)
        # trial 2 repeats trial 1's start: the nearest chains leave again, 1.05 s later
        again = exits[exits["time"] >= 1.05]
        assert len(again) == 3
        np.testing.assert_allclose(again["time"] - 1.05,
                                   first["time"][np.isin(first["particle"], again["particle"])])
        s = log.summary
        assert s == log.computed_summary() and s["trials"] == log.trials
        assert s["inlet"] == 3 and s["in_network"] == 13 and s["success_percent"] == 0.0
        assert s["frames"] == 37 and s["duration_s"] == pytest.approx(1.8)
    assert GOLDEN.stat().st_size < 100_000


GOLDEN_SUM = -2537217  # of the committed file's stored positions (um relative to offset_um)


PLAIN_READER = r"""
import json, sys
import h5py, numpy as np
with h5py.File(sys.argv[1], "r") as f:
    assert f.attrs["format"] == "swarm-log" and f.attrs["format_version"] == 1
    pos = f["frames/positions"]
    xy_m = (pos[:].astype(float) + pos.attrs["offset_um"]) * 1e-6
    summary = json.loads(f["summary"][:].tobytes())
    print(json.dumps({
        "modules": sorted(m for m in sys.modules if m.startswith("swarmcli")),
        "state": f["state"][()].decode(), "time": f["frames/time"][:].tolist(),
        "last_xy": xy_m[-1].tolist(), "status": f["frames/status"][-1].tolist(),
        "gradient_units": f["frames/gradient"].attrs["units"],
        "exits": f["exits"]["particle"].tolist(), "summary": summary,
        "parameters": json.loads(f.attrs["parameters"]),
        "units": {k: f["frames/" + k].attrs["units"] for k in f["frames"]},
    }))
"""


def test_readable_with_plain_h5py_and_no_swarm_code(written):
    out = subprocess.run([sys.executable, "-I", "-c", PLAIN_READER, str(written.path)],
                         capture_output=True, text=True, check=True, cwd="/")
    d = json.loads(out.stdout)
    assert d["modules"] == [] and d["state"] == "closed"
    assert d["time"] == written.times.tolist()
    assert np.abs(np.array(d["last_xy"]) - written.positions[-1]).max() <= 0.5e-6 + 1e-12
    assert d["status"] == written.statuses[-1].tolist()
    assert sorted(d["exits"]) == sorted(np.flatnonzero(written.statuses[-1]).tolist())
    assert d["summary"]["frames"] == len(written.times) and d["gradient_units"] == "mT/m"
    assert d["parameters"]["particles"] == 100
    assert d["units"]["positions"] == "um" and d["units"]["time"] == "s"


def test_background_compression_writes_the_same_file_content(tmp_path, written):
    """Large swarms compress whole chunks in a worker thread (direct chunk writes): forced on
    here for a small one, the datasets read back exactly as with HDF5's own filters."""
    with LogReader(written.path) as src:
        frames = [src.frame(i) for i in range(src.frames)]
    logs = {}
    for background in (False, True):
        path = tmp_path / f"bg-{background}.h5"
        now = iter(0.01 * k for k in range(100_000))
        with SessionWriter(path, meta(100), 100, background=background,
                           clock=lambda it=now: next(it)) as w:
            for k, f in enumerate(frames):
                w.frame(f.time_s, f.gradient_mT_per_m, f.positions_m, f.status)
                if k == 45:
                    w.flush()  # a partial chunk in between: written synchronously
        assert check_log(path).ok
        with LogReader(path) as log:
            logs[background] = {k: log.dataset(k)[:] for k in fmt.FRAME_NAMES + ("exits",)}
    for name, data in logs[False].items():
        np.testing.assert_array_equal(logs[True][name], data, err_msg=name)
    assert len(logs[True]["time"]) == len(frames) > 60
