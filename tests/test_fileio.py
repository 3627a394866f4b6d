"""fileio: writes that land whole or not at all, their temporaries, the new-output check."""

from __future__ import annotations

import errno
import os
from pathlib import Path

import pytest

from swarmcli.errors import DiskFullError, LogFileError, ParameterError
from swarmcli.fileio import (
    HDF5_SIGNATURE,
    atomic_path,
    check_new_output,
    is_hdf5,
    temporaries,
    temporary_path,
    write_atomic,
)


def test_the_temporary_is_a_hidden_sibling_with_the_pid_and_the_suffix(tmp_path):
    tmp = temporary_path(tmp_path / "s.mp4")
    assert tmp.parent == tmp_path
    assert tmp.name == f".s.{os.getpid()}.tmp.mp4"
    assert temporary_path(tmp_path / "out-csv", pid=7).name == ".out-csv.7.tmp"


def test_a_block_that_ends_renames_the_temporary_into_place(tmp_path):
    target = tmp_path / "a.txt"
    with atomic_path(target) as tmp:
        tmp.write_text("new")
        assert not target.exists()  # nobody sees the file before it is whole
    assert target.read_text() == "new"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a.txt"]
    with atomic_path(target) as tmp:  # an existing target is replaced
        tmp.write_text("newer")
    assert target.read_text() == "newer"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a.txt"]


def test_a_block_that_raises_leaves_neither_a_temporary_nor_a_new_target(tmp_path):
    target = tmp_path / "a.txt"
    with pytest.raises(RuntimeError, match="boom"), atomic_path(target) as tmp:
        tmp.write_text("half")
        raise RuntimeError("boom")
    assert list(tmp_path.iterdir()) == []
    target.write_text("before")
    with pytest.raises(KeyboardInterrupt), atomic_path(target) as tmp:
        tmp.write_text("half")
        raise KeyboardInterrupt
    assert target.read_text() == "before"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a.txt"]


def test_a_folder_is_renamed_whole_or_removed_whole(tmp_path):
    target = tmp_path / "out-csv"
    with atomic_path(target) as tmp:
        tmp.mkdir()
        (tmp / "positions.csv").write_text("x\n")
    assert [p.name for p in target.iterdir()] == ["positions.csv"]
    other = tmp_path / "other-csv"
    with pytest.raises(ValueError), atomic_path(other) as tmp:
        tmp.mkdir()
        (tmp / "sub").mkdir()
        (tmp / "sub" / "inputs.csv").write_text("x\n")
        raise ValueError("bad frame")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out-csv"]


def test_an_oserror_is_one_line_of_the_callers_class_naming_the_target(tmp_path):
    target = tmp_path / "a.txt"
    with pytest.raises(ParameterError) as e, atomic_path(target, "the table a.txt"):
        raise OSError(errno.EACCES, os.strerror(errno.EACCES))
    assert str(e.value) == f"cannot write the table a.txt: {os.strerror(errno.EACCES)}"
    with pytest.raises(LogFileError) as e, atomic_path(target, error=LogFileError) as tmp:
        tmp.write_text("x")
        os.mkdir(target)
        (target / "keep").write_text("")  # the rename onto a full folder fails
    assert str(e.value).startswith(f"cannot write {target}: ")
    assert "\n" not in str(e.value) and ".tmp" not in str(e.value)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a.txt"]  # the folder, untouched
    assert [p.name for p in target.iterdir()] == ["keep"]


def test_a_missing_folder_is_one_line_too(tmp_path):
    with pytest.raises(ParameterError, match=r"^cannot write .*nodir/a\.txt: .*No such file"):
        write_atomic(tmp_path / "nodir" / "a.txt", "x")


def test_an_error_naming_the_temporary_names_the_target_instead(tmp_path):
    target = tmp_path / "x.h5"
    with pytest.raises(LogFileError) as e, atomic_path(target) as tmp:
        raise LogFileError(f"log {tmp} is truncated")
    assert str(e.value) == f"log {target} is truncated"


def test_a_leftover_at_the_temporary_path_is_removed_first(tmp_path):
    target = tmp_path / "x.h5"
    temporary_path(target).write_text("a dead process with this pid")
    with atomic_path(target) as tmp:
        assert not tmp.exists()  # a writer that refuses existing files can open it
        tmp.write_text("new")
    assert target.read_text() == "new"


def test_temporaries_finds_the_leftovers_of_any_process_and_nothing_else(tmp_path):
    logs = [tmp_path / "p0001-t00.h5", tmp_path / "p0002-t01.h5"]
    left = [temporary_path(logs[0], pid=12), temporary_path(logs[1], pid=345)]
    for p in [*logs, *left, tmp_path / ".p0001-t00.h5.bak", temporary_path(tmp_path / "x.npz")]:
        p.write_text("")
    assert temporaries(tmp_path, "p*-t*.h5") == sorted(left)
    assert temporaries(tmp_path, "p0001-t00.h5") == [left[0]]
    assert temporaries(tmp_path, "*.npz") == [temporary_path(tmp_path / "x.npz")]


def test_write_atomic_writes_the_text_as_given(tmp_path):
    path = write_atomic(tmp_path / "t.csv", "a,b\r\nü,2\r\n")
    assert path.read_bytes() == "a,b\r\nü,2\r\n".encode()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["t.csv"]


# -- check_new_output -------------------------------------------------------------------------

def test_a_new_file_in_an_existing_folder_passes(tmp_path):
    check_new_output(tmp_path / "new.h5")
    (tmp_path / "old.npz").write_text("x")
    check_new_output(tmp_path / "old.npz", force=True)  # --force replaces a file


def test_a_folder_given_as_a_file_is_refused_even_with_force(tmp_path):
    with pytest.raises(LogFileError) as e:
        check_new_output(tmp_path, "--log", kind="a log file", example="session.h5",
                         error=LogFileError)
    assert str(e.value) == (f"--log {tmp_path} is a folder, not a log file; give a file name, "
                            f"e.g. {tmp_path / 'session.h5'}")
    with pytest.raises(ParameterError, match="is a folder, not a file; give a file name$"):
        check_new_output(tmp_path, force=True)


def test_an_existing_file_or_symlink_is_refused_with_what_to_do(tmp_path):
    taken = tmp_path / "f.npz"
    taken.write_text("x")
    with pytest.raises(ParameterError) as e:
        check_new_output(taken, "output", force=False)
    assert str(e.value) == (f"output {taken} exists already; use --force to replace it, or "
                            "choose another file")
    with pytest.raises(ParameterError) as e:  # a command without --force does not offer it
        check_new_output(taken)
    assert str(e.value) == f"{taken} exists already; choose another file"
    with pytest.raises(LogFileError) as e:
        check_new_output(taken, "log", hint="a recorded session is never overwritten: choose "
                         "another file", error=LogFileError)
    assert str(e.value) == (f"log {taken} exists already; a recorded session is never "
                            "overwritten: choose another file")
    dangling = tmp_path / "link.h5"
    dangling.symlink_to(tmp_path / "nowhere.h5")
    with pytest.raises(ParameterError, match="link.h5 exists already"):
        check_new_output(dangling)


def test_a_file_in_a_missing_folder_or_under_a_file_is_refused(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    with pytest.raises(ParameterError) as e:
        check_new_output(Path("nodir") / "x.npz")
    assert str(e.value) == f"cannot write {Path('nodir', 'x.npz')}: folder nodir does not exist"
    Path("afile").write_text("x")
    with pytest.raises(LogFileError) as e:
        check_new_output(Path("afile") / "x.h5", action="create log", error=LogFileError)
    assert str(e.value) == (f"cannot create log {Path('afile', 'x.h5')}: folder afile is not a "
                            "folder")


# -- is_hdf5 ----------------------------------------------------------------------------------

@pytest.mark.parametrize("userblock", [0, 512, 1024, 4096])
def test_is_hdf5_finds_the_signature_at_0_or_after_a_user_block(tmp_path, userblock):
    h5py = pytest.importorskip("h5py")
    path = tmp_path / "f.dat"
    with h5py.File(path, "w", userblock_size=userblock) as f:
        f["x"] = [1, 2, 3]
    if userblock:  # a user block holds what its owner puts there, never the signature
        with open(path, "r+b") as fh:
            fh.write(b"#!/bin/sh\n" + b"\0" * 100)
    assert is_hdf5(path) and is_hdf5(str(path))
    assert (path.read_bytes()[:8] == HDF5_SIGNATURE) == (userblock == 0)


def test_is_hdf5_is_false_for_everything_else(tmp_path):
    misplaced = tmp_path / "misplaced"  # the signature, but where no superblock may start
    misplaced.write_bytes(b"\0" * 100 + HDF5_SIGNATURE + b"\0" * 1000)
    short = tmp_path / "short"
    short.write_bytes(HDF5_SIGNATURE[:7])
    text = tmp_path / "t.h5"
    text.write_text("not a log\n")
    fifo = tmp_path / "fifo"
    os.mkfifo(fifo)  # opened, it would wait for a writer forever
    for path in (misplaced, short, text, tmp_path, tmp_path / "missing.h5", fifo):
        assert not is_hdf5(path), path
    at_1024 = tmp_path / "at1024"
    at_1024.write_bytes(b"\0" * 1024 + HDF5_SIGNATURE)
    assert is_hdf5(at_1024)


def test_a_name_the_system_refuses_is_one_line(tmp_path):
    """A name longer than the filesystem allows (ENAMETOOLONG on every stat) is refused with
    the system's reason, not an OSError."""
    for target in (tmp_path / ("a" * 300 + ".h5"), tmp_path / ("a" * 300) / "x.h5"):
        with pytest.raises(LogFileError) as e:
            check_new_output(target, action="create log", error=LogFileError)
        assert str(e.value) == f"cannot create log {target}: File name too long"


@pytest.mark.parametrize("code", [errno.ENOSPC, errno.EFBIG, errno.EDQUOT])
def test_no_room_is_a_disk_full_failure_with_the_room_left(tmp_path, code):
    """A full disk, a quota or the file-size limit is a failure (exit 1), not bad input (exit
    2), whichever class the caller names; the line says how much room there is."""
    target = tmp_path / "f.npz"
    target.write_bytes(b"the old field")
    with pytest.raises(DiskFullError) as e, atomic_path(target, f"flow field {target}",
                                                        error=LogFileError) as tmp:
        tmp.write_bytes(b"half")
        raise OSError(code, os.strerror(code))
    line = str(e.value)
    assert e.value.exit_code == 1 and "\n" not in line
    assert line.startswith(f"cannot write flow field {target}: {os.strerror(code)} (")
    assert "free on its disk" in line and ".tmp" not in line
    assert target.read_bytes() == b"the old field"
    assert [p.name for p in tmp_path.iterdir()] == ["f.npz"]
