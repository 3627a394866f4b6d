"""Structurally damaged logs, made with h5py from a real closed log: no command shows a
traceback; check reports them INVALID (exit 1) or, where a chunk cannot be read, says so in one
line (exit 2); info and export go on where they can, else one line and exit 2; recover writes a
copy that checks clean wherever the frames allow, and says what it dropped and rebuilt."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import h5py
import numpy as np
import pytest

from swarmcli.replay.check import check_log
from swarmcli.replay.reader import LogReader
from tests.replay.damage import edit, garbage, invoke, one_line

GOLDEN = Path(__file__).parents[1] / "data" / "golden-v1.h5"


def _replace(f, name: str, data) -> None:
    del f[name]
    f.create_dataset(name, data=data, maxshape=(None,), chunks=True)


def _left(f) -> tuple[int, int]:
    """(frame, chain) of the first exit that has two frames of its trial after it."""
    status = f["frames/status"][:]
    trial = f["frames/trial"][:]
    for k in range(1, len(status) - 2):
        gone = np.flatnonzero((status[k - 1] == 0) & (status[k] != 0))
        if gone.size and trial[k + 2] == trial[k]:
            return k, int(gone[0])
    raise AssertionError("no chain leaves")


def _status_changes_after_leaving(f) -> None:
    k, p = _left(f)
    ds = f["frames/status"]
    row = ds[k + 1]
    row[p] = 1 if row[p] != 1 else 2  # left, then "left" somewhere else in the next frame
    ds[k + 1] = row


def _status_77(f) -> None:
    ds = f["frames/status"]
    row = ds[10]
    row[3] = 77
    ds[10] = row


def _nan_time(f) -> None:
    f["frames/time"][5] = np.nan


DAMAGE = {  # name -> change of the file (h5py, r+) or of the path (bytes)
    "nan time": lambda p: edit(p, _nan_time),
    "exits float": lambda p: edit(p, lambda f: _replace(f, "exits", np.arange(5.0))),
    "gradient 1-D": lambda p: edit(p, lambda f: _replace(
        f, "frames/gradient", np.zeros(f["frames/gradient"].shape[0]))),
    "outlets string": lambda p: edit(p, lambda f: f.attrs.__setitem__("outlets", "o1")),
    "units list": lambda p: edit(p, lambda f: f.attrs.__setitem__("parameter_units", "[]")),
    "status 77": lambda p: edit(p, _status_77),
    "status after leaving": lambda p: edit(p, _status_changes_after_leaving),
    "events chunk": lambda p: garbage(p, "events"),
    "exits chunk": lambda p: garbage(p, "exits"),
    "summary chunk": lambda p: garbage(p, "summary"),
}

# name -> {command: (exit code, what it says)}; check's 1 is on stdout, 2 is one line on stderr.
# recover 1: damaged data dropped, the copy checks clean; 0: nothing lost, the copy is clean.
EXPECTED = {
    "nan time": {"info": (0, ""), "check": (1, "1 times that are not finite"),
                 "export": (0, ""), "recover": (1, "1 frame that breaks the spec: 1 with a "
                                                   "time that is not finite")},
    "exits float": {"info": (0, ""), "check": (1, "/exits is float64 (5,), not a table"),
                    "export": (2, "/exits is float64 (5,), not a table"),
                    "recover": (1, "every exit derived again from the statuses")},
    "gradient 1-D": {"info": (2, "/frames/gradient has shape"),
                     "check": (1, "/frames/gradient has shape"),
                     "export": (2, "/frames/gradient has shape"),
                     "recover": (2, "/frames/gradient has shape")},
    "outlets string": {"info": (2, "root attribute outlets is the string 'o1'"),
                       "check": (1, "root attribute outlets is the string 'o1'"),
                       "export": (2, "root attribute outlets is the string 'o1'"),
                       "recover": (2, "root attribute outlets is the string 'o1'")},
    "units list": {"info": (2, "root attribute parameter_units is not a JSON object"),
                   "check": (1, "root attribute parameter_units is not a JSON object"),
                   "export": (2, "root attribute parameter_units is not a JSON object"),
                   "recover": (2, "root attribute parameter_units is not a JSON object")},
    "status 77": {"info": (0, ""), "check": (1, "1 statuses outside 0..2"), "export": (0, ""),
                  "recover": (1, "1 with a status outside 0..2")},
    "status after leaving": {"info": (0, ""),
                             "check": (1, "particles that change status after leaving"),
                             "export": (0, ""),
                             "recover": (1, "1 in which a chain that had left changes its "
                                            "status")},
    "events chunk": {"info": (0, ""), "check": (2, "/events cannot be read"),
                     "export": (2, "/events cannot be read"),
                     "recover": (1, "rows (0-3) of /events in unreadable chunks")},
    "exits chunk": {"info": (0, ""), "check": (2, "/exits cannot be read"),
                    "export": (2, "/exits cannot be read"),
                    "recover": (1, "of /exits in unreadable chunks: those exits derived again")},
    "summary chunk": {"info": (0, "closed, but its summary is unreadable (recomputed from the "
                                  "frames)"),
                      "check": (1, "/summary is empty, unreadable or not a JSON object"),
                      "export": (0, ""),
                      "recover": (0, "rebuilt: the summary, from the frames")},
}


@pytest.fixture
def damaged(written, tmp_path):
    def make(name: str) -> Path:
        path = tmp_path / "damaged.h5"
        shutil.copy(written.path, path)
        return DAMAGE[name](path)

    return make


@pytest.mark.parametrize("command", ["info", "check", "export", "recover"])
@pytest.mark.parametrize("name", sorted(DAMAGE))
def test_damaged_logs_get_a_report_or_one_line_never_a_traceback(damaged, tmp_path, name,
                                                                 command):
    path = damaged(name)
    before = path.read_bytes()
    code, says = EXPECTED[name][command]
    out = tmp_path / "out"
    args = {"info": [], "check": [], "export": ["--format", "npz", "-o", out.with_suffix(".npz")],
            "recover": ["-o", out.with_suffix(".h5")]}[command]
    result = invoke(command, path, *args)
    assert result.exit_code == code, (result.stdout, result.stderr)
    assert path.read_bytes() == before  # read-only, whatever happens
    if code == 2:
        line = one_line(result)
        assert str(path) in line and says in line, line
        assert result.stdout == ""
        assert not out.with_suffix(".h5").exists() and not out.with_suffix(".npz").exists()
        assert [p.name for p in tmp_path.iterdir()] == ["damaged.h5"]  # no partial file
        return
    assert result.stderr == "" and says in result.stdout, result.stdout
    if command == "check":
        assert "INVALID" in result.stdout.splitlines()[0]
    if command == "recover":
        copy = out.with_suffix(".h5")
        assert f"{copy}: checks clean" in result.stdout
        assert check_log(copy).ok
        assert invoke("check", copy).exit_code == 0


def test_recover_drops_only_the_frames_that_break_the_spec(written, tmp_path):
    path = tmp_path / "d.h5"
    shutil.copy(written.path, path)
    edit(path, _nan_time)
    edit(path, _status_77)
    with h5py.File(path, "r") as f:
        frames = f["frames/time"].shape[0]
    result = invoke("recover", path, "-o", tmp_path / "r.h5")
    assert result.exit_code == 1
    assert ("dropped: 2 frames that break the spec: 1 with a time that is not finite, 1 with "
            "a status outside 0..2") in result.stdout
    with LogReader(tmp_path / "r.h5") as log:
        assert log.frames == frames - 2
        kept = np.round(log.times, 6).tolist()
        assert kept == [t for i, t in enumerate(np.round(written.times, 6).tolist())
                        if i not in (5, 10)]
        # the exits of the dropped steps are kept, at their recorded times
        assert len(log.exits()) == int(np.count_nonzero(written.statuses[-1]))


def test_recover_rebuilds_a_lost_trial_start_event(tmp_path):
    """Two trials, /events unreadable: trial 2 needs its trial-start event to check clean."""
    path = garbage(Path(shutil.copy(GOLDEN, tmp_path / "g.h5")), "events")
    result = invoke("recover", path, "-o", tmp_path / "r.h5")
    assert result.exit_code == 1, result.output
    assert "6 rows (0-5) of /events in unreadable chunks" in result.stdout
    assert "rebuilt: the trial-start events of trial 2, from the frames" in result.stdout
    with LogReader(tmp_path / "r.h5") as log:
        assert [t["trial"] for t in log.trials] == [1, 2] and log.frames == 37
        starts = [(e.time_s, e.text) for e in log.events() if e.kind == "trial-start"]
        assert starts == [(pytest.approx(1.05), "trial 2: rebuilt by swarm recover")]
    assert check_log(tmp_path / "r.h5").ok


def test_recover_stops_where_a_trial_would_not_follow_the_last_kept_frame(tmp_path):
    """The start frame of trial 2 has a NaN time: trial 2 would start two periods late."""
    path = Path(shutil.copy(GOLDEN, tmp_path / "g.h5"))
    edit(path, lambda f: f["frames/time"].__setitem__(21, np.nan))
    result = invoke("recover", path, "-o", tmp_path / "r.h5")
    assert result.exit_code == 1, result.output
    assert ("the 15 frames from 22 on: trial 2 would start 0.1 s after the last kept frame of "
            "trial 1, not one major period (0.05 s)") in result.stdout
    assert "1 frame that breaks the spec: 1 with a time that is not finite" in result.stdout
    assert check_log(tmp_path / "r.h5").ok
    with LogReader(tmp_path / "r.h5") as log:
        assert log.frames == 21 and [t["trial"] for t in log.trials] == [1]


def test_a_closed_log_with_an_unreadable_summary_is_not_called_unclosed(damaged):
    path = damaged("summary chunk")
    d = json.loads(invoke("info", "--json", path).stdout)
    assert d["state"] == "closed" and d["summary_source"] == "computed"
    assert d["closed_cleanly"] is False and d["summary_unreadable"] is True
    text = invoke("info", path).stdout
    assert "NOT closed" not in text
    assert "state      closed, but its summary is unreadable (recomputed from the frames)" in text


def test_flipped_bytes_in_the_root_attributes_are_corrupt_not_a_foreign_file(written,
                                                                             tmp_path):
    data = bytearray(written.path.read_bytes())
    at = data.find(b"format_version")  # the attribute names' heap block, not the file's start
    assert at > 1000
    data[at:at + 40] = bytes(255 - b for b in data[at:at + 40])
    path = tmp_path / "flipped.h5"
    path.write_bytes(bytes(data))
    for command in ("info", "check", "export"):
        result = invoke(command, path)
        assert result.exit_code == 2
        line = one_line(result)
        assert f"log {path} is corrupt" in line and "not a swarm session log" not in line


def test_attribute_text_that_is_not_utf8_is_invalid_not_a_crash(written, tmp_path):
    path = Path(shutil.copy(written.path, tmp_path / "t.h5"))
    edit(path, lambda f: f.attrs.create("note", b"bad \xff\xfe note",
                                         dtype=h5py.string_dtype("utf-8")))
    result = invoke("check", path)
    assert result.exit_code == 1 and "root attribute note is not valid UTF-8" in result.stdout
    info = invoke("info", path)
    assert info.exit_code == 0 and "note 'bad \ufffd\ufffd note'" in info.stdout
