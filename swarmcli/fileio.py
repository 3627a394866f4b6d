"""Output files written whole or not at all: a temporary beside the target, then a rename.

Every writer goes through ``atomic_path``. Its temporary is hidden, in the target's folder (so
the rename never crosses file systems), carries the process id (so two processes writing the
same target never share one) and keeps the target's suffix (ffmpeg picks its muxer by it):
``.{stem}.{pid}.tmp{suffix}``, e.g. ``.p0001-t00.4321.tmp.h5``. ``temporaries`` finds those a
killed process left behind. ``check_new_output`` is the one "may this be written?" check,
``refuse_input_as_output`` the one "is this output one of the inputs?" check (``same_file``);
``is_hdf5`` the one "is this an HDF5 file (a session log?)" test, for outputs that must never
replace one and inputs that must be one.
"""

from __future__ import annotations

import os
import shutil
from collections.abc import Iterable, Iterator
from contextlib import contextmanager
from pathlib import Path

from swarmcli.errors import DiskFullError, ParameterError, SwarmError

TEMPORARY_MARK = ".tmp"
HDF5_SIGNATURE = b"\x89HDF\r\n\x1a\n"
# The HDF5 spec puts the superblock at 0 or, after a user block, at 512, 1024, 2048, ...
USER_BLOCK_MIN = 512


def temporary_path(path: Path, pid: int | None = None) -> Path:
    """The temporary that process ``pid`` (default: this one) writes before renaming to path."""
    pid = os.getpid() if pid is None else pid
    return path.with_name(f".{path.stem}.{pid}{TEMPORARY_MARK}{path.suffix}")


def temporaries(folder: Path, names: str = "*") -> list[Path]:
    """The temporaries in ``folder`` of targets matching the glob ``names`` (e.g. "*.npz"),
    left by any process; a process killed before its rename leaves one."""
    pattern = Path(names)
    return sorted(folder.glob(f".{pattern.stem}.[0-9]*{TEMPORARY_MARK}{pattern.suffix}"))


def is_hdf5(path: str | Path) -> bool:
    """Whether ``path`` is a file with the HDF5 signature where a superblock may start: at
    byte 0, or after a user block (h5py's ``userblock_size``) at 512 * 2**k. False for a
    folder, a missing or unreadable file, or anything else that is not a plain file."""
    if not os.path.isfile(path):  # opening a FIFO would wait for a writer
        return False
    try:
        with open(path, "rb") as fh:
            size, offset = os.fstat(fh.fileno()).st_size, 0
            while offset + len(HDF5_SIGNATURE) <= size:
                fh.seek(offset)
                if fh.read(len(HDF5_SIGNATURE)) == HDF5_SIGNATURE:
                    return True
                offset = USER_BLOCK_MIN if offset == 0 else offset * 2
    except OSError:  # a folder (IsADirectoryError), gone, or not ours to read
        return False
    return False


def same_file(a: str | Path, b: str | Path) -> bool:
    """Whether ``a`` and ``b`` name one file: by ``os.path.samefile`` where both exist (so
    ``./a.png`` and ``a.png``, a symlink and its target, two hard links are one), else by
    their resolved paths (two outputs not written yet). False for a name the system refuses
    (too long, ...): check_new_output says what is wrong with it."""
    try:
        if os.path.exists(a) and os.path.exists(b):
            return os.path.samefile(a, b)
        return os.path.realpath(a) == os.path.realpath(b)
    except (OSError, ValueError):
        return False


def refuse_input_as_output(out: Path, inputs: Iterable[str | Path | None], name: str = "",
                           *, owned: Iterable[str | Path] = (),
                           error: type[SwarmError] = ParameterError) -> None:
    """Refuse, in one line and --force or not, an output that is one of the command's inputs
    (``same_file``; an input that does not exist is none), or one of the files ``owned`` by
    an input, there or not yet (a sweep folder's summary.csv). ``name``: the output's option
    ("--plot"), said before the path."""
    label = f"{name} {out}" if name else f"output {out}"
    for source in inputs:
        if source is not None and os.path.exists(source) and same_file(out, source):
            shown = "" if os.fspath(source) == os.fspath(out) else f" ({source})"
            raise error(f"{label} is an input of this command{shown}; an output never "
                        "replaces an input, --force or not: choose another file")
    for source in owned:
        if same_file(out, source):
            raise error(f"{label} is {source}, a file of this command's input; an output "
                        "never replaces one, --force or not: choose another file")


def refuse_log_as_output(source: Path, out: Path, what: str, instead: str, *,
                         error: type[SwarmError] = ParameterError) -> None:
    """Refuse, in one line, an output that is the log being read (``source``) or any HDF5
    file (a session log, with a user block or not), --force or not. ``what`` says who writes
    ("an export"), ``instead`` what to do ("choose another output"). A name the system refuses
    (too long, ...) passes here: check_new_output says what is wrong with it."""
    if os.path.exists(source) and os.path.exists(out) and same_file(out, source):
        raise error(f"{out} is the log being exported; {what} never writes over its input: "
                    f"{instead}")
    refuse_hdf5_as_output(out, what, instead, error=error)


def refuse_hdf5_as_output(out: Path, what: str, instead: str, *,
                          error: type[SwarmError] = ParameterError) -> None:
    """Refuse, in one line and --force or not, an output that is an HDF5 file (a session
    log, with a user block or not); ``what`` and ``instead`` as for refuse_log_as_output."""
    if is_hdf5(out):
        raise error(f"{out} is an HDF5 file (a session log?); {what} never replaces one, "
                    f"--force or not: {instead}")


def _remove(path: Path) -> None:
    if path.is_dir() and not path.is_symlink():
        shutil.rmtree(path)
    else:
        path.unlink(missing_ok=True)


def _remove_quietly(path: Path) -> None:
    try:
        _remove(path)
    except OSError:  # the first error is the one to report
        pass


@contextmanager
def atomic_path(path: Path, what: str = "", *, error: type[SwarmError] = ParameterError
                ) -> Iterator[Path]:
    """Yield the temporary sibling of ``path`` to write (a file, or a folder the block makes);
    renamed to ``path`` when the block ends without an exception, removed when it raises.

    An OSError while writing or renaming becomes ``error`` with one line naming ``what`` (or
    the path), or a ``DiskFullError`` (exit 1, with the room left) where the disk, a quota or
    the file-size limit had no room for it; a swarm error that names the temporary is raised
    again naming the target, which is the name the user gave. A leftover at the temporary path
    (from a dead process that had this process id) is removed first: a writer such as an HDF5
    log refuses an existing file.
    """
    path = Path(path)
    tmp = temporary_path(path)
    try:
        _remove(tmp)
        yield tmp
        os.replace(tmp, path)
    except OSError as e:
        _remove_quietly(tmp)
        why = str(e.strerror or e).replace(str(tmp), str(path))
        if DiskFullError.matches(e):
            raise DiskFullError(f"cannot write {what or path}: {why} "
                                f"({DiskFullError.room(path)})") from None
        raise error(f"cannot write {what or path}: {why}") from None
    except SwarmError as e:
        _remove_quietly(tmp)
        if str(tmp) not in str(e):
            raise
        raise type(e)(str(e).replace(str(tmp), str(path))) from None
    except BaseException:  # Ctrl-C, a signal, a bug: nothing half-written stays behind
        _remove_quietly(tmp)
        raise


def write_atomic(path: Path, text: str, what: str = "", *,
                 error: type[SwarmError] = ParameterError) -> Path:
    """Write ``text`` to ``path`` (UTF-8, line ends as given) whole, so a reader never sees
    half a file; a failure is one line naming ``what`` (or the path)."""
    with atomic_path(path, what, error=error) as tmp, \
            open(tmp, "w", encoding="utf-8", newline="") as fh:
        fh.write(text)
    return path


def check_new_output(path: Path, name: str = "", *, kind: str = "a file", example: str = "",
                     force: bool | None = None, hint: str = "", action: str = "write",
                     error: type[SwarmError] = ParameterError) -> None:
    """Refuse, each with one line naming the path and what is allowed: a folder given as the
    file, an existing file or symlink (unless ``force``), and a file in a folder that does not
    exist (or is not a folder).

    name: how the command calls the value ("--log", "output"), said before the path.
    kind: what the file is ("a log file"); example: a file name to suggest inside the folder.
    force: None where the command has no --force (a taken name is always refused), else
    whether --force was given. hint: what to do instead of replacing a taken file (default:
    choose another file, or use --force where there is one). action: what cannot be done
    without the folder ("write", "create log"). error: the caller's error class.
    """
    path = Path(path)
    label = f"{name} {path}" if name else str(path)
    try:
        _check_new_output(path, label, kind, example, force, hint, action, error)
    except OSError as e:  # a name too long, a loop of symlinks, a folder not ours to look in
        raise error(f"cannot {action} {path}: {e.strerror or e}") from None


def _check_new_output(path: Path, label: str, kind: str, example: str, force: bool | None,
                      hint: str, action: str, error: type[SwarmError]) -> None:
    if path.is_dir():
        eg = f", e.g. {path / example}" if example else ""
        raise error(f"{label} is a folder, not {kind}; give a file name{eg}")
    if (path.exists() or path.is_symlink()) and not force:
        if not hint:
            hint = ("choose another file" if force is None else
                    "use --force to replace it, or choose another file")
        raise error(f"{label} exists already; {hint}")
    folder = path.parent
    if not folder.is_dir():
        why = "is not a folder" if folder.exists() else "does not exist"
        raise error(f"cannot {action} {path}: folder {folder} {why}")


def refuse_special_file(path: str | Path, name: str = "", *, allowed: str = "a file",
                        error: type[SwarmError] = ParameterError) -> None:
    """Refuse, in one line and before anything opens it, an input that exists and is neither
    a regular file nor a folder: a FIFO (opening one to read waits for a writer, for ever), a
    socket or a device. ``name``: the option ("--config"), said before the path; ``allowed``:
    what the input should be. A missing file, a folder or a name the system refuses pass here:
    the opener says what is wrong with them."""
    import stat

    try:
        mode = os.stat(path).st_mode
    except (OSError, ValueError):
        return
    if not (stat.S_ISREG(mode) or stat.S_ISDIR(mode)):
        label = f"{name} {path}" if name else str(path)
        raise error(f"{label} is not a regular file (a FIFO, socket or device); "
                    f"allowed: {allowed}")
