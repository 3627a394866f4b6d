"""Reading session logs: lazy random access by frame or time, for closed, live and dead files.

``LogReader(path)`` checks the file's format and version and reads nothing else up front;
frames are read from the HDF5 datasets when asked for. A file whose writer is still running or
died is opened with the SWMR reader; its incomplete last frames (the writer's unflushed buffer)
are not counted. Every unreadable file raises ``LogFileError`` with one line naming it, and
so does a file whose attributes or frame datasets break the layout (``structure.py``), unless
it is opened with ``strict=False`` (``swarm check``, which reports ``defects``); a damaged
table (/exits, /events) raises only when it is read.

About 460 lines, as one class: ``LogReader`` is the single read path for every command (info,
check, recover, export, replay, report, verify), and its lazy caches of frames, spans and
exits are shared by its methods; the layout checks, trial spans, summaries and the large-swarm
extension live in ``structure``, ``trials``, ``summary`` and ``scale``.
"""

from __future__ import annotations

import json
import math
from collections.abc import Iterator
from pathlib import Path
from typing import NamedTuple

import numpy as np

from swarmcli._version import __version__
from swarmcli.errors import LogFileError
from swarmcli.replay import format as fmt
from swarmcli.replay import scale, structure, tubes_log
from swarmcli.replay import trials as trials_
from swarmcli.replay.logfile import open_file
from swarmcli.replay.meta import SessionMeta
from swarmcli.replay.summary import summarize, well_formed

TABLES = ("exits", "events", "summary", "state")


class Frame(NamedTuple):
    """One major-loop frame, decoded: SI units except the gradient (mT/m)."""

    index: int
    time_s: float
    gradient_mT_per_m: np.ndarray  # (2,); a 3-D session's (3,) (LogReader.dims)
    positions_m: np.ndarray  # (N, 2); a 3-D session's (N, 3)
    status: np.ndarray  # (N,) int16: 0 active, 1 inlet, 2 + j outlet j
    device_position_m: np.ndarray  # (3,), NaN without a device
    device_buttons: int
    device_force_N: np.ndarray  # (3,), NaN without a device
    wall_time_s: float
    trial: int  # 1-based number of the frame's trial


class CoilUse(NamedTuple):
    """A version-3 log's coils, per frame (log-v3.md)."""

    time_s: np.ndarray  # (frames,)
    trial: np.ndarray  # (frames,) int16
    currents_A: np.ndarray  # (frames, coils): the mean over the step that ended at the frame
    field_mT: np.ndarray  # (frames, 3): realised at the centroid of the chains in the network
    saturated: np.ndarray  # (frames,) int8: 1 a coil at the limit, 0 not, -1 not known


class Event(NamedTuple):
    time_s: float
    wall_time_s: float
    kind: str
    text: str


class LogReader:
    """A session log opened for reading; a context manager. Nothing is loaded up front."""

    def __init__(self, path: str | Path, *, strict: bool = True):
        self.path = Path(path)
        self.h5, self.swmr = open_file(self.path)
        try:
            self._load(strict)
        except LogFileError:
            self.h5.close()
            raise
        except (OSError, RuntimeError, KeyError, ValueError, TypeError) as e:
            self.h5.close()
            raise LogFileError(f"log {self.path} is corrupt ({_short(e)})") from None

    def _load(self, strict: bool) -> None:
        try:
            raw = {k: self.h5.attrs[k] for k in self.h5.attrs.keys()}  # noqa: SIM118
        except (KeyError, OSError, RuntimeError) as e:
            raise LogFileError(f"log {self.path} is corrupt: its root attributes cannot be read "
                               f"({_short(e)})") from None
        name = structure.plain(raw.get("format"))
        if name != fmt.FORMAT_NAME:
            if name is None and _swarm_layout(self.h5):
                raise LogFileError(f"log {self.path} is corrupt: it has the layout of a swarm "
                                   "session log but no 'format' attribute")
            got = "no 'format' attribute" if name is None else f"format {name!r}"
            raise LogFileError(f"log {self.path} is not a swarm session log ({got})")
        version = structure.plain(raw.get("format_version"))
        if version not in fmt.SESSION_VERSIONS:
            raise LogFileError(f"log {self.path} has format version {version!r}; swarm "
                               f"{__version__} reads version {fmt.FORMAT_VERSION} (and "
                               f"{fmt.RIG_VERSION}, steered through a rig, and "
                               f"{fmt.TUBES_VERSION}, a 3-D network)")
        self.version = int(version)
        self.dims = tubes_log.dims_of(self.version)  # 3: positions (x, y, z), log-v4.md
        missing = [k for k in fmt.ROOT_ATTRS if k not in raw]
        missing += [f"/frames/{k}" for k in fmt.FRAME_NAMES if f"frames/{k}" not in self.h5]
        missing += [f"/{k}" for k in TABLES if k not in self.h5]
        if missing:
            raise LogFileError(f"log {self.path} is not a complete swarm-log "
                               f"v{self.version} file: "
                               f"{', '.join(missing)} missing")
        self.attrs = a = {k: structure.plain(v) for k, v in raw.items()}
        self.defects = structure.defects(self.h5, a, raw)
        if self.dims == 3:  # positions and gradients by the version-4 layout
            self.defects = tubes_log.v4_defects(self.h5, self.defects, a.get("particles"))
        fatal = [d for d in self.defects if d.part in structure.FATAL]
        if strict and fatal:
            more = f" (and {len(fatal) - 1} more)" if len(fatal) > 1 else ""
            raise LogFileError(f"log {self.path} is not a valid swarm-log v1 file: "
                               f"{fatal[0].message}{more}; `swarm check` lists what is wrong")
        # (part, name) -> what is wrong; parts: attributes, frames, exits, events, state
        self._broken = {(d.part, d.name): d.message for d in self.defects if d.part != "text"}

        def ok(part: str, name: str) -> bool:
            return (part, name) not in self._broken

        self.parameters = (structure.json_object(a["parameters"])
                           if ok("attributes", "parameters") else {})
        self.particles = int(a["particles"]) if ok("attributes", "particles") else 0
        self.outlets = tuple(a["outlets"]) if ok("attributes", "outlets") else ()
        self.goal = str(a["goal"])
        # Large swarms (scale.py): a sample's positions and statuses, counts, density
        self.sample = structure.sample_of(self.h5)
        self._names = fmt.FRAME_NAMES + tuple(
            k for k in scale.NAMES if self.sample is not None and f"frames/{k}" in self.h5
        ) + tuple(k for k in fmt.OPTIONAL_FRAME_NAMES if f"frames/{k}" in self.h5)
        self._ds = {k: self.h5[f"frames/{k}"] for k in self._names}
        self._ds.update({k: self.h5[k] for k in TABLES})
        self._rows: tuple[np.ndarray, np.ndarray] | None = None
        pos = self._ds["positions"]
        self.offset_um = (tuple(int(v) for v in pos.attrs["offset_um"])
                          if ok("frames", "positions") else (0,) * self.dims)
        self._count()

    def _count(self) -> None:
        broken = ("state", "state") in self._broken
        self.state = "" if broken else structure.plain(self._ds["state"][()])
        usable = [k for k in self._names if ("frames", k) not in self._broken]
        n = min((self._ds[k].shape[0] for k in usable), default=0)
        if (self.swmr or self.state == "recording") and len(usable) == len(self._names):
            n = self._complete(n)
        self.frames = n
        self._times: np.ndarray | None = None
        self._numbers: np.ndarray | None = None
        self._spans: list[trials_.Span] | None = None
        self._trials: list[dict] | None = None
        self._rows = None

    def _complete(self, n: int) -> int:
        """Frames of a file its writer did not close: the last ones may not be written."""
        chunk = self._chunk()
        missing = fmt.POSITION_MISSING[self._ds["positions"].dtype.name]
        while n > 0:
            i0 = (n - 1) // chunk * chunk
            try:
                t = self._ds["time"][i0:n]
                ok = np.isfinite(t)
                ok &= (self._ds["status"][i0:n] != fmt.STATUS_MISSING).all(axis=1)
                ok &= (self._ds["positions"][i0:n] != missing).all(axis=(1, 2))
                ok &= self._ds["trial"][i0:n] != fmt.TRIAL_MISSING
            except OSError:  # an unreadable chunk: drop the block
                n = i0
                continue
            bad = np.flatnonzero(~ok)
            if bad.size == 0:
                return n
            n = i0 + int(bad[0])
            if bad[0] > 0:
                return n
        return 0

    def refresh(self) -> None:
        """See what the writer of a live session has flushed since (SWMR only)."""
        if self.swmr:
            for ds in self._ds.values():
                ds.refresh()
        self._count()

    # -- frames -----------------------------------------------------------------------------

    @property
    def times(self) -> np.ndarray:
        """Simulated time of every frame (s); read once."""
        if self._times is None:
            self._times = self._read("time", slice(0, self.frames))
        return self._times

    @property
    def duration_s(self) -> float:
        t = self.times
        return float(t[-1] - t[0]) if len(t) else 0.0

    @property
    def rate_hz(self) -> float:
        """Frames per second of simulated time, from the first to the last frame."""
        d = self.duration_s
        return (self.frames - 1) / d if d > 0 else math.nan

    def frame(self, i: int) -> Frame:
        """Frame i (negative: from the end)."""
        n = self.frames
        j = i + n if i < 0 else i
        if not 0 <= j < n:
            raise IndexError(f"frame {i} is outside the log's {n} frames")
        r = {k: self._read(k, j) for k in fmt.FRAME_NAMES}
        return Frame(j, float(r["time"]), r["gradient"],
                     fmt.decode_positions(r["positions"], self.offset_um), r["status"],
                     r["device_position"], int(r["device_buttons"]), r["device_force"],
                     float(r["wall_time"]), int(r["trial"]))

    # -- large swarms (scale.py) ------------------------------------------------------------

    @property
    def subsampled(self) -> bool:
        """Whether frames hold a sample of the chains (``sample``: their indices), with
        every chain's counts (``counts``) and a density grid (``density``, ``grid``)."""
        return self.sample is not None

    @property
    def columns(self) -> int:
        """Chains per frame in /frames/positions and /frames/status: N, or the sample's."""
        return self.particles if self.sample is None else len(self.sample)

    @property
    def frame_names(self) -> tuple[str, ...]:
        """The frame datasets of this log: the v1 ones, and counts and density if any."""
        return self._names

    @property
    def rig(self) -> dict | None:
        """A version-3 log's rig (its ``rig`` attribute, JSON), or None."""
        text = self.attrs.get("rig")
        if not isinstance(text, str):
            return None
        try:
            value = json.loads(text)
        except ValueError:
            return None
        return value if isinstance(value, dict) else None

    def coil_currents(self) -> CoilUse | None:
        """A version-3 log's coil currents per frame (``CoilUse``); None without a rig."""
        if not all(k in self._names for k in fmt.RIG_NAMES):
            return None
        n = self.frames
        return CoilUse(self.times, self._read("trial", slice(0, n)),
                       self._read(fmt.COIL_CURRENTS, slice(0, n)),
                       self._read(fmt.RIG_FIELD, slice(0, n)),
                       self._read(fmt.RIG_SATURATED, slice(0, n)))

    @property
    def chain_ids(self) -> np.ndarray:
        """The chain index of each column of the frames' positions and statuses."""
        if self.sample is None:
            return np.arange(self.particles, dtype=np.int32)
        return self.sample

    def _exit_rows(self) -> tuple[np.ndarray, np.ndarray]:
        if self._rows is None:
            rows = self.exits()
            self._rows = rows, trials_.exit_frames(self.times, rows["time"])
        return self._rows

    def full_status(self, i: int) -> np.ndarray:
        """Every chain's status (N,) at frame i: stored, or (subsampled) from /exits."""
        if self.sample is None:
            return self._read("status", i)
        rows, at = self._exit_rows()
        first = next(s.first_frame for s in self.spans() if s.first_frame <= i < s.end)
        return scale.status_at(rows, at, first, i, self.particles)

    def counts(self, start: int = 0, stop: int | None = None) -> np.ndarray:
        """Every chain's status counts (frames, 2 + outlets): active, inlet, outlet j."""
        stop = self.frames if stop is None else min(stop, self.frames)
        codes = fmt.FIRST_OUTLET + len(self.outlets)
        if "counts" in self._ds:
            return self._read("counts", slice(start, stop)).astype(np.int64)
        out = [np.zeros((0, codes), dtype=np.int64)]
        for _, b in self.blocks(start, stop, ("status",)):
            s = b["status"].astype(np.int64).clip(0, codes - 1)
            out.append(np.stack([np.bincount(r, minlength=codes) for r in s]))
        return np.concatenate(out)

    @property
    def grid(self) -> scale.DensityGrid | None:
        """The density grid of a subsampled log, else None."""
        return scale.grid_of(self._ds["density"]) if "density" in self._ds else None

    def density(self, i) -> np.ndarray:
        """Active chains per bin at frame i ((ny, nx)), or frames i (a slice)."""
        if "density" not in self._ds:
            raise LogFileError(f"log {self.path} has no density grid (it is not subsampled)")
        return self._read("density", i)

    @property
    def trial_numbers(self) -> np.ndarray:
        """The trial number of every frame; read once."""
        if self._numbers is None:
            self._numbers = self._read("trial", slice(0, self.frames))
        return self._numbers

    def spans(self) -> list[trials_.Span]:
        """The frames of each trial (runs of equal trial numbers)."""
        if self._spans is None:
            self._spans = trials_.runs(self.trial_numbers, self.times)
        return self._spans

    @property
    def trials(self) -> list[dict]:
        """One object per trial, as the summary's ``trials`` (schemas/log-v1.md): number, first
        frame, frames, start time, own duration, outcome of its last frame, stop reason."""
        if self._trials is None:
            spans = self.spans()
            statuses = [self.full_status(s.end - 1) for s in spans]
            self._trials = trials_.entries(spans, statuses, self.events_array(), self.outlets,
                                           self.goal, self.particles)
        return self._trials

    def trial_frames(self, number: int) -> range:
        """The frame indices of trial ``number``."""
        for s in self.spans():
            if s.trial == number:
                return range(s.first_frame, s.end)
        have = ", ".join(str(s.trial) for s in self.spans()) or "none"
        raise IndexError(f"log {self.path} has no trial {number!r}; its trials: {have}")

    def trial_exits(self, number: int | None = None) -> np.ndarray:
        """The exits table's rows of trial ``number`` (None: the last trial)."""
        rows, spans = self.exits(), self.spans()
        if not spans:
            return rows[:0]
        frames = self.trial_frames(spans[-1].trial if number is None else number)
        k = trials_.exit_frames(self.times, rows["time"])
        return rows[(k >= frames.start) & (k < frames.stop)]

    def index_at(self, t_s: float) -> int:
        """The frame in force at time t_s: the last one at or before it (clamped to the log)."""
        if self.frames == 0:
            raise IndexError(f"log {self.path} has no frames")
        k = int(np.searchsorted(self.times, t_s + 1e-9, side="right")) - 1
        return min(max(k, 0), self.frames - 1)

    def at_time(self, t_s: float) -> Frame:
        return self.frame(self.index_at(t_s))

    def blocks(self, start: int = 0, stop: int | None = None,
               names=None) -> Iterator[tuple[int, dict[str, np.ndarray]]]:
        """(first index, {dataset: rows}) for chunk-aligned blocks of frames, raw as stored
        (names: every frame dataset the log has, by default)."""
        names = self._names if names is None else names
        stop = self.frames if stop is None else min(stop, self.frames)
        chunk = self._chunk()
        i = start
        while i < stop:
            j = min(stop, (i // chunk + 1) * chunk)
            yield i, {k: self._read(k, slice(i, j)) for k in names}
            i = j

    def _chunk(self) -> int:
        return (self._ds["time"].chunks or (fmt.CHUNK_FRAMES,))[0]

    def _read(self, name: str, where):
        if ("frames", name) in self._broken:
            raise LogFileError(f"log {self.path}: {self._broken['frames', name]}")
        try:
            return self._ds[name][where]
        except OSError as e:
            raise LogFileError(f"log {self.path}: /frames/{name}[{_where(where)}] cannot be "
                               f"read ({_short(e)})") from None

    # -- tables and summary -----------------------------------------------------------------

    def exits(self, lost: list | None = None) -> np.ndarray:
        """The exits table (particle, time s, outlet; -1 the inlet), up to the last frame.
        lost: a list to salvage an unreadable table into: the readable chunks are returned and
        the (first, end) rows of each unreadable one appended to it, instead of an error."""
        rows = self._table("exits", lost)
        ok = (rows["particle"] >= 0) & np.isfinite(rows["time"])
        if self.frames and self.state == "recording":
            ok &= rows["time"] <= self.times[-1] + 1e-9
        return rows[ok]

    def events_array(self, lost: list | None = None) -> np.ndarray:
        rows = self._table("events", lost)
        return rows[(rows["kind"] != b"") & np.isfinite(rows["time"])]

    def events(self) -> list[Event]:
        return [Event(float(r["time"]), float(r["wall_time"]), _utf8(r["kind"]),
                      _utf8(r["text"])) for r in self.events_array()]

    def _table(self, name: str, lost: list | None = None) -> np.ndarray:
        if (name, name) in self._broken:
            raise LogFileError(f"log {self.path}: {self._broken[name, name]}")
        ds = self._ds[name]
        if lost is None:
            try:
                return ds[:]
            except OSError as e:
                raise LogFileError(f"log {self.path}: /{name} cannot be read "
                                   f"({_short(e)})") from None
        step, parts = (ds.chunks or (fmt.TABLE_CHUNK,))[0], []
        for i in range(0, ds.shape[0], step):
            try:
                parts.append(ds[i:i + step])
            except OSError:
                lost.append((i, min(i + step, ds.shape[0])))
        return np.concatenate(parts) if parts else np.zeros(0, dtype=ds.dtype)

    @property
    def stored_summary(self) -> dict | None:
        """The summary the writer stored at close, or None (writer died, or it is unreadable or
        not a JSON object)."""
        try:
            data = self._ds["summary"][:].tobytes()
            value = json.loads(data) if data else None
        except (OSError, ValueError, TypeError, AttributeError):
            return None
        return value if isinstance(value, dict) else None

    @property
    def usable_summary(self) -> dict | None:
        """The stored summary of a log that is not being recorded, if it has every key (of the
        right type) that info reads; else None."""
        stored = self.stored_summary if self.state != "recording" else None
        return stored if well_formed(stored) else None

    def computed_summary(self) -> dict:
        """The summary computed from the datasets (schemas/log-v1.md, Summary)."""
        n = self.frames
        t, wall = self.times, self._read("wall_time", slice(0, n))
        grads = self._read("gradient", slice(0, n))
        limit = float(self.parameters.get("gradient-limit", math.inf))
        size = (np.hypot(grads[:, 0], grads[:, 1]) if self.dims == 2
                else np.linalg.norm(grads, axis=1)) if n else grads
        clipped = int(np.count_nonzero(size > limit * (1 + 1e-9))) if n else 0
        return summarize(frames=n, t_first=t[0] if n else 0.0, t_last=t[-1] if n else 0.0,
                         wall_first=wall[0] if n else 0.0, wall_last=wall[-1] if n else 0.0,
                         clipped_frames=clipped,
                         last_status=self.full_status(n - 1) if n else None,
                         exits=self.trial_exits(), events=self.events_array(),
                         outlets=self.outlets, goal=self.goal, particles=self.particles,
                         trials=self.trials)

    @property
    def summary(self) -> dict:
        """The stored summary of a cleanly closed log, else one computed from the datasets."""
        stored = self.usable_summary
        return stored if stored is not None else self.computed_summary()

    @property
    def closed_cleanly(self) -> bool:
        return self.state == "closed" and self.usable_summary is not None

    def meta(self) -> SessionMeta:
        return SessionMeta.from_attributes(self.attrs, bounds_m=(0.0, 0.0, 0.0, 0.0))

    @property
    def encoding(self) -> tuple[str, tuple[int, int]]:
        return self._ds["positions"].dtype.name, self.offset_um

    def dataset(self, name: str):
        """The HDF5 dataset (frames: by their name; exits, events, summary, state)."""
        return self._ds[name]

    def close(self) -> None:
        self.h5.close()

    def __enter__(self) -> LogReader:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def _utf8(raw: bytes) -> str:
    return raw.decode("utf-8", errors="replace")


def _swarm_layout(h5) -> bool:
    """Whether a file without a readable 'format' attribute is laid out as a swarm log."""
    try:
        return all(k in h5 for k in ("frames", "state", "summary"))
    except (KeyError, OSError, RuntimeError):
        return False


def _where(where) -> str:
    if isinstance(where, slice):
        return f"{where.start}:{where.stop}"
    return str(where)


def _short(e: BaseException) -> str:
    """HDF5's reason, e.g. 'bad object header version number', in at most 160 characters."""
    text = " ".join(str(e.args[0] if isinstance(e, KeyError) and e.args else e).split())
    if "(" in text and text.endswith(")"):
        text = text[text.rindex("(") + 1:-1]
    return text if len(text) <= 160 else text[:157] + "..."
