"""Export and recover never destroy a log and leave nothing half-written; the exported
metadata reads in one level (JSON attributes decoded) and the npz holds what the CSV holds."""

from __future__ import annotations

import csv
import hashlib
import json
import os
import shutil
from pathlib import Path

import h5py
import numpy as np
import pytest

from tests.replay.damage import garbage, invoke, one_line


def _digest(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


@pytest.fixture
def log(written, tmp_path) -> Path:
    path = tmp_path / "real.h5"
    shutil.copy(written.path, path)
    return path


@pytest.mark.parametrize("kind", ["npz", "csv"])
@pytest.mark.parametrize("how", ["same path", "other spelling", "symlink"])
def test_export_refuses_to_write_over_its_input(log, tmp_path, monkeypatch, how, kind):
    monkeypatch.chdir(tmp_path)
    (tmp_path / "sub").mkdir()
    target = {"same path": log, "other spelling": Path("sub") / ".." / "real.h5",
              "symlink": tmp_path / "link.h5"}[how]
    if how == "symlink":
        target.symlink_to(log)
    before = _digest(log)
    result = invoke("export", log, "--format", kind, "-o", target, "--force")
    assert result.exit_code == 2
    line = one_line(result)
    assert str(target) in line and "never writes over its input" in line
    assert _digest(log) == before and invoke("check", log).exit_code == 0
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted(
        ["real.h5", "sub"] + (["link.h5"] if how == "symlink" else []))


def test_export_never_replaces_an_hdf5_file_even_with_force(log, written, tmp_path):
    other = tmp_path / "other.h5"
    shutil.copy(written.path, other)
    before = _digest(other)
    result = invoke("export", log, "--format", "npz", "-o", other, "--force")
    assert result.exit_code == 2
    assert "is an HDF5 file (a session log?); an export never replaces one" in one_line(result)
    assert _digest(other) == before
    plain = tmp_path / "old.npz"  # any other file: --force replaces it, as it says
    plain.write_text("old")
    assert invoke("export", log, "--format", "npz", "-o", plain, "--force").exit_code == 0
    assert np.load(plain)["time_s"].size > 0


@pytest.mark.parametrize("userblock", [512, 4096])
@pytest.mark.parametrize("kind", ["npz", "csv"])
def test_export_never_replaces_an_hdf5_file_with_a_user_block(log, tmp_path, kind, userblock):
    """The superblock after a user block (h5py's userblock_size): byte 0 is not the signature,
    the file is HDF5 all the same; as the npz, or as one of the files of a CSV folder."""
    target = tmp_path / "out.npz" if kind == "npz" else tmp_path / "out" / "inputs.csv"
    target.parent.mkdir(exist_ok=True)
    with h5py.File(target, "w", userblock_size=userblock) as f:
        f["x"] = np.arange(4)
    with open(target, "r+b") as fh:
        fh.write(b"a user block\n")
    before = _digest(target)
    out = target if kind == "npz" else target.parent
    result = invoke("export", log, "--format", kind, "-o", out, "--force")
    assert result.exit_code == 2
    assert one_line(result) == (f"swarm: error: {target} is an HDF5 file (a session log?); an "
                                "export never replaces one, --force or not: choose another "
                                "output")
    assert _digest(target) == before
    assert sorted(p.name for p in tmp_path.rglob("*")) == sorted(
        ["real.h5", target.name, *(["out"] if kind == "csv" else [])])


@pytest.mark.parametrize("kind", ["npz", "csv"])
def test_export_into_a_missing_folder_is_one_line(log, tmp_path, monkeypatch, kind):
    monkeypatch.chdir(tmp_path)
    target = Path("nodir") / ("x.npz" if kind == "npz" else "x")
    result = invoke("export", log, "--format", kind, "-o", target)
    assert result.exit_code == 2
    assert one_line(result) == (f"swarm: error: cannot write {target}: folder nodir does not "
                                "exist")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["real.h5"]


def test_a_failed_csv_export_leaves_no_partial_folder(log, tmp_path):
    garbage(log, "frames/positions", chunk=1)  # frames 20-39 cannot be read
    out = tmp_path / "out"
    result = invoke("export", log, "--format", "csv", "-o", out)
    assert result.exit_code == 2 and "/frames/positions[20:40] cannot be read" in one_line(result)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["real.h5"]
    out.mkdir()  # --force into an existing folder: a failure leaves its files as they were
    (out / "positions.csv").write_text("before\n")
    (out / "mine.txt").write_text("keep\n")
    result = invoke("export", log, "--format", "csv", "-o", out, "--force")
    assert result.exit_code == 2
    assert sorted(p.name for p in out.iterdir()) == ["mine.txt", "positions.csv"]
    assert (out / "positions.csv").read_text() == "before\n"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out", "real.h5"]
    result = invoke("export", log, "--format", "npz", "-o", tmp_path / "x.npz")
    assert result.exit_code == 2 and sorted(p.name for p in tmp_path.iterdir()) == [
        "out", "real.h5"]


def test_csv_export_with_force_replaces_only_its_own_files(log, tmp_path):
    out = tmp_path / "out"
    out.mkdir()
    (out / "positions.csv").write_text("before\n")
    (out / "mine.txt").write_text("keep\n")
    assert invoke("export", log, "-o", out, "--force").exit_code == 0
    assert (out / "mine.txt").read_text() == "keep\n"
    assert (out / "positions.csv").read_text().startswith("frame,time_s,")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out", "real.h5"]


def test_recover_into_a_missing_folder_names_the_target(log, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    target = Path("nodir") / "x.h5"
    result = invoke("recover", log, "-o", target)
    assert result.exit_code == 2
    line = one_line(result)
    assert line == f"swarm: error: cannot write {target}: folder nodir does not exist"
    assert ".tmp" not in line  # the temporary's name is never shown
    result = invoke("recover", log, "-o", tmp_path)
    assert result.exit_code == 2 and "is a folder" in one_line(result)


def test_exported_metadata_reads_in_one_level_and_npz_has_event_wall_times(log, tmp_path):
    assert invoke("export", log, "-o", tmp_path / "csv").exit_code == 0
    assert invoke("export", log, "--format", "npz", "-o", tmp_path / "x.npz").exit_code == 0
    meta = json.loads((tmp_path / "csv" / "meta.json").read_text())
    data = np.load(tmp_path / "x.npz", allow_pickle=False)
    assert json.loads(str(data["meta_json"])) == meta
    attrs = meta["attributes"]
    assert attrs["parameters"]["particles"] == 100 and attrs["parameters"]["flow"] == 0.005
    assert attrs["parameter_units"]["field"] == "mT"
    assert isinstance(attrs["flow_info"], dict)
    with h5py.File(log, "r") as f:
        assert attrs["network"] == f.attrs["network"]  # the network file's text, verbatim
        assert json.loads(attrs["network"])["name"] == "straight"
    with open(tmp_path / "csv" / "events.csv", newline="") as fh:
        rows = list(csv.DictReader(fh))
    assert [r["kind"] for r in rows] == data["events_kind"].tolist()
    assert data["events_wall_time_s"].shape == data["events_time_s"].shape == (len(rows),)
    assert np.allclose(data["events_wall_time_s"], [float(r["wall_time_s"]) for r in rows],
                       atol=1e-6)
    assert os.listdir(tmp_path / "csv") and not any(
        p.name.startswith(".") for p in tmp_path.iterdir())


@pytest.mark.parametrize("kind", ["mp4", "gif"])
def test_a_video_name_too_long_is_one_line(log, tmp_path, kind):
    target = tmp_path / ("v" * 300 + f".{kind}")
    result = invoke("export", log, "--video", target)
    assert result.exit_code == 2
    assert one_line(result) == f"swarm: error: cannot write {target}: File name too long"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["real.h5"]


@pytest.mark.parametrize("kind", ["npz", "csv"])
def test_an_export_name_too_long_is_one_line(log, tmp_path, kind):
    target = tmp_path / ("x" * 300 + (".npz" if kind == "npz" else ""))
    result = invoke("export", log, "--format", kind, "-o", target)
    assert result.exit_code == 2
    assert one_line(result).endswith(": File name too long")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["real.h5"]
