"""Session logs in HDF5 (schemas/log-v1.md): the crash-safe writer, and the file opener.

This is the only module that imports h5py, which is why the writer is one module of about 470
lines: its buffering, SWMR switch and close are one state machine over the same datasets, and
splitting it would spread h5py over several modules. The writer creates every dataset up front, then
switches the file to SWMR mode, so that a reader can follow a live session and a writer that
dies leaves a file that opens. Frames are buffered and written in chunk-aligned blocks (gzip and
shuffle), at most ``max_delay_s`` of wall time apart, so a crash loses at most that much.
Before each write the writer checks that the disk and the file-size limit leave room for it
(``_Room``); where they do not, or a write fails for want of room anyway, the log stops at its
last flush, which ``swarm recover`` copies, and the session with a ``DiskFullError``.
"""

from __future__ import annotations

import errno
import json
import math
import os
import re
import time
from collections.abc import Callable
from pathlib import Path

import h5py
import numpy as np

from swarmcli.device.inputs import RawInput
from swarmcli.errors import DiskFullError, LogFileError
from swarmcli.fileio import refuse_special_file
from swarmcli.replay import format as fmt
from swarmcli.replay import trials
from swarmcli.replay.chunks import ChunkCompressor
from swarmcli.replay.meta import SessionMeta
from swarmcli.replay.scale import Plan, write_layout
from swarmcli.replay.scale import frame_fields as scale_fields
from swarmcli.replay.summary import summarize
from swarmcli.signals import deferred

READ_CACHE_BYTES = 32 << 20  # per dataset: one time-row of chunks at N = 1e5 fits
BACKGROUND_BYTES = 1 << 20  # positions of one time-chunk: compress in a worker thread above this


class SessionWriter:
    """Write one session to a new HDF5 file; use as a context manager or call close().

    ``frame()`` takes positions (m) and statuses as the engine holds them; exits are found
    from status changes, at the engine's interpolated ``exit_time`` when it is given. A session
    holds trials one after another (``begin_trial``, ``end_trial``); without ``begin_trial``
    every frame belongs to trial 1. Times are the session's simulated time throughout.
    """

    def __init__(self, path: str | Path, meta: SessionMeta, particles: int, *,
                 chunk_frames: int = fmt.CHUNK_FRAMES, max_delay_s: float = fmt.MAX_DELAY_S,
                 compression: int = fmt.GZIP_LEVEL, clock: Callable[[], float] = time.monotonic,
                 fsync: bool = False, encoding: tuple[str, tuple[int, int]] | None = None,
                 attributes: dict[str, str] | None = None, background: bool | None = None,
                 scale: Plan | None = None, inlet_speed: bool = False, coils: int = 0,
                 camera: bool = False, dims: int = 2):
        self.path = Path(path)
        self.particles = n = int(particles)
        self.meta = meta
        self._chunk, self._delay, self._clock, self._fsync = chunk_frames, max_delay_s, clock, fsync
        self._level = compression
        self._dtype, self._offset = encoding or fmt.position_dtype(meta.bounds_m)
        # Large swarms (scale.py): positions and statuses of a sample, counts, density
        self._scale = scale
        self._cols = n if scale is None else scale.size
        # 3: a session in a 3-D network, a version-4 log (positions (N, 3), gradients (3,))
        self._dims = int(dims)
        if self._dims not in (2, 3) or (self._dims == 3 and (scale is not None or coils)):
            raise ValueError(f"dims {dims!r}: a log is 2-D, or 3-D without a rig or a sample")
        self._fields = fmt.frame_fields(self._dtype, self._dims)
        if scale is not None:
            codes = fmt.FIRST_OUTLET + len(meta.outlets)
            self._fields = (*self._fields[:-1], *scale_fields(scale, codes, n),
                            self._fields[-1])
            self._counts = np.zeros(codes, dtype=np.int64)
        self._inlet = inlet_speed  # frames also hold the inlet speed (fmt.INLET_SPEED)
        if inlet_speed:
            self._fields = (*self._fields[:-1], fmt.INLET_SPEED, self._fields[-1])
        self._coils = int(coils)  # a rig's coils: a version-3 log (fmt.rig_fields)
        if self._coils:
            self._fields = (*self._fields[:-1], *fmt.rig_fields(self._coils), self._fields[-1])
        # a camera beside the session (fmt.camera_fields): what it saw, per frame
        self._camera = bool(camera)
        if self._camera:
            self._fields = (*self._fields[:-1], *fmt.camera_fields(), self._fields[-1])
        self._seen: tuple | None = None  # the camera's values for the next frame (note_camera)
        extra = dict(attributes or {})
        if self._coils and "rig" not in extra:
            raise ValueError("a log of a rig's coils needs the rig attribute")
        unknown = set(extra) - set(fmt.OPTIONAL_ROOT_ATTRS)
        if unknown:
            raise ValueError(f"attributes {sorted(unknown)} are not in the log format")
        self._failed: DiskFullError | None = None  # the log stopped here: no room
        self._f = _create(self.path)
        try:
            self._room = _Room(self.path, self._f.id.get_vfd_handle())
            self._room.check()
            self._layout(meta, n, compression)
            self._f.attrs.update(extra)
            if self._coils:
                self._f.attrs["format_version"] = fmt.RIG_VERSION
            if self._dims == 3:
                self._f.attrs["format_version"] = fmt.TUBES_VERSION
            self._f.swmr_mode = True
        except BaseException as e:
            if DiskFullError.matches(e) or _errno(e) is not None:
                _abandon(self._f)
            self._f.close()
            self.path.unlink(missing_ok=True)
            if isinstance(e, OSError | RuntimeError) and DiskFullError.matches(_os_error(e)):
                raise DiskFullError.of("log", self.path, _os_error(e),
                                       "nothing was recorded") from None
            raise
        self._frame_bytes = sum(b[0].nbytes for b in self._buf.values())
        self._t0 = clock()
        self._exits = trials.ExitTable(n)
        self._book = trials.TrialBook(meta.major_period_s)
        self._events: list[tuple] = []
        self._total = 0  # frames accepted
        self._done = (0, 0, 0)  # frames, events, exits on disk
        self._start = 0  # the frame in slot 0 of the buffer
        self._oldest = math.inf  # wall time of the oldest item not yet on disk
        # Large swarms: full chunks are compressed in a worker thread (chunks.py), one at a time
        chunk_bytes = self._chunk * self._cols * 2 * np.dtype(self._dtype).itemsize
        if scale is not None:
            chunk_bytes += self._chunk * self._buf["density"][0].nbytes
        if background if background is not None else chunk_bytes >= BACKGROUND_BYTES:
            self._compressor = ChunkCompressor()
            self._spare = {k: v.copy() for k, v in self._buf.items()}
        else:
            self._compressor = None
        self._job = None  # (first frame, end frame, future) of the chunk being compressed
        self._agg = {"t": [math.nan, math.nan], "wall": [math.nan, math.nan], "clipped": 0}
        self._limit = float(meta.parameters.get("gradient-limit", math.inf))
        self.closed = False

    def _layout(self, meta: SessionMeta, n: int, level: int) -> None:
        f = self._f
        for key, value in meta.root_attributes().items():
            f.attrs[key] = value
        f.attrs["particles"] = n
        group = f.create_group("frames")
        self._buf, self._ds, self._chunks = {}, {}, {}
        for fld in self._fields:
            shape = fld.frame_shape(self._cols)
            row = int(np.prod(shape[1:], dtype=np.int64)) * np.dtype(fld.dtype).itemsize
            across = ()
            if shape:  # split a large swarm (or grid) over chunks of at most MAX_CHUNK_BYTES
                across = (max(1, min(shape[0], fmt.MAX_CHUNK_BYTES // (self._chunk * row))),)
            chunks = (self._chunk, *across, *shape[len(across):])
            ds = group.create_dataset(
                fld.name, shape=(0, *shape), maxshape=(None, *shape), dtype=fld.dtype,
                chunks=chunks, fillvalue=fld.fill, compression="gzip", compression_opts=level,
                shuffle=True)
            self._chunks[fld.name] = (chunks, fld.fill)
            ds.attrs["units"] = fld.units
            ds.attrs["description"] = fld.doc
            self._ds[fld.name] = ds
            self._buf[fld.name] = np.full((self._chunk, *shape), fld.fill, dtype=fld.dtype)
        pos = self._ds["positions"]
        pos.attrs["offset_um"] = np.asarray(self._offset, dtype=np.int64)
        pos.attrs["encoding"] = "position_m = (value + offset_um) * 1e-6"
        self._ds["status"].attrs["labels"] = fmt.status_labels(meta.outlets)
        if self._scale is not None:
            write_layout(f, self._ds, self._scale, meta.outlets)
        for name, dtype, fill, units, doc in (
                ("exits", fmt.EXIT_DTYPE, (-1, math.nan, -32768), "time: s",
                 "one row per particle that left: particle, time, outlet (-1: the inlet)"),
                ("events", fmt.EVENT_DTYPE, (math.nan, math.nan, b"", b""),
                 "time: s, wall_time: s", "time, wall_time, kind, text (UTF-8)")):
            ds = f.create_dataset(name, shape=(0,), maxshape=(None,), dtype=dtype,
                                  chunks=(fmt.TABLE_CHUNK,), fillvalue=np.array(fill, dtype),
                                  compression="gzip", compression_opts=level, shuffle=True)
            ds.attrs["units"], ds.attrs["description"] = units, doc
            self._ds[name] = ds
        ds = f.create_dataset("summary", shape=(0,), maxshape=(None,), dtype="u1",
                              chunks=(fmt.SUMMARY_CHUNK,), compression="gzip")
        ds.attrs["units"], ds.attrs["description"] = "", "UTF-8 JSON, written at close"
        self._ds["summary"] = ds
        ds = f.create_dataset("state", data=np.bytes_("recording"), dtype=fmt.STATE_DTYPE)
        ds.attrs["units"], ds.attrs["description"] = "", "recording | closed | recovered"
        self._ds["state"] = ds

    # -- writing ----------------------------------------------------------------------------

    def frame(self, t_s: float, gradient_mT_per_m, positions_m: np.ndarray, status: np.ndarray,
              raw_input: RawInput | None = None, exit_time: np.ndarray | None = None,
              wall_time_s: float | None = None, density: np.ndarray | None = None,
              inlet_speed_m_per_s: float | None = None,
              coil_currents_A: np.ndarray | None = None,
              rig_field_T: np.ndarray | None = None, rig_saturated: bool | None = None
              ) -> None:
        """Add one major-loop frame: the state at simulated time t_s (s), the gradient of the
        step that led to it; wall_time_s (s since the writer opened) is the writer's clock
        unless given (when copying a log). A subsampled log (``scale``) takes every chain's
        statuses and either every chain's positions, or (copying a log) the sample's with the
        frame's density grid. A writer made with ``inlet_speed`` also takes the inlet speed
        at t_s (m/s; None: not known, NaN); one made with ``coils`` the step's coil currents
        (A), the realised field at the swarm's centroid (T, stored in mT; None: NaN) and
        whether the request drove a coil to the limit (None: not known)."""
        self._check_open()
        t = float(t_s)
        positions_m, status = np.asarray(positions_m, dtype=np.float64), np.asarray(status)
        if not math.isfinite(t) or t <= self._agg["t"][1]:
            raise ValueError(f"frame time {t!r} s does not follow {self._agg['t'][1]!r} s")
        sc, n = self._scale, self.particles
        rows = (n,) if sc is None or density is None else (sc.size,)
        dims = self._dims
        if positions_m.shape not in [(r, dims) for r in rows] or status.shape != (n,):
            raise ValueError(f"a frame needs ({rows[0]}, {dims}) positions and ({n},) "
                             "statuses")
        gradient = tuple(float(g) for g in gradient_mT_per_m)
        if len(gradient) != dims:
            raise ValueError(f"a frame needs a gradient of {dims} components")
        self._book.check_frame(t)
        new, when = self._exits.find(status, exit_time, t,
                                     self._agg["t"][1] if self._total else -math.inf)
        now = self._clock()
        wall = now - self._t0 if wall_time_s is None else float(wall_time_s)
        with deferred():
            k = self._total - self._start
            b = self._buf
            b["time"][k], b["wall_time"][k] = t, wall
            b["gradient"][k] = gradient
            if sc is None:
                fmt.encode_positions(positions_m, self._offset, self._dtype, b["positions"][k])
                b["status"][k] = status
            else:
                b["density"][k] = (sc.grid.histogram(positions_m, status) if density is None
                                   else density)
                mine = positions_m[sc.sample] if density is None else positions_m
                fmt.encode_positions(mine, self._offset, self._dtype, b["positions"][k])
                b["status"][k] = status[sc.sample]
            b["trial"][k] = self._book.number
            if self._inlet:
                b["inlet_speed"][k] = (math.nan if inlet_speed_m_per_s is None
                                       else float(inlet_speed_m_per_s))
            if self._coils:
                b[fmt.COIL_CURRENTS][k] = (math.nan if coil_currents_A is None
                                           else np.asarray(coil_currents_A, dtype=np.float64))
                b[fmt.RIG_FIELD][k] = (math.nan if rig_field_T is None
                                       else np.asarray(rig_field_T, dtype=np.float64) * 1e3)
                b[fmt.RIG_SATURATED][k] = -1 if rig_saturated is None else int(rig_saturated)
            if self._camera:
                self._put_camera(b, k)
            if raw_input is None:
                b["device_position"][k], b["device_buttons"][k] = math.nan, 0
                b["device_force"][k] = math.nan
            else:
                b["device_position"][k] = raw_input.position_m
                b["device_buttons"][k] = raw_input.buttons
                b["device_force"][k] = raw_input.force_N
            x0 = self._exits.count
            self._exits.add(new, when, status)
            if sc is not None:  # every chain's counts, from the exits so far this trial
                c = self._counts
                if new.size:
                    c += np.bincount(status[new].astype(np.intp), minlength=len(c))[:len(c)]
                c[fmt.ACTIVE] = n - c[1:].sum()
                b["counts"][k] = c
            self._book.add_frame(self._total, t, x0, self._exits.count)
            agg = self._agg
            if self._total == 0:
                agg["t"][0], agg["wall"][0] = t, wall
            agg["t"][1], agg["wall"][1] = t, wall
            agg["clipped"] += math.hypot(*gradient) > self._limit * (1 + 1e-9)
            self._oldest = min(self._oldest, now)
            self._total += 1
            full = self._total % self._chunk == 0
            late = now - self._oldest >= self._delay  # a chunk being compressed is on its way
            self._finish_job(wait=full)
            if full and self._compressor is not None and self._start % self._chunk == 0:
                self._submit()
            elif full or late:
                self.flush()

    def note_camera(self, index: int, time_s: float, centroid_mm, spread_mm,
                    blobs: int) -> None:
        """What the camera saw for the next frame (a writer made with ``camera``): the camera
        frame's index and time, the tracked centroid and spread (mm; NaN: nothing seen) and
        the particles found. Used by the next ``frame`` only; a frame without a note holds
        the fill values (no camera frame)."""
        self._seen = (int(index), float(time_s), centroid_mm, spread_mm, int(blobs))

    def _put_camera(self, b: dict, k: int) -> None:
        seen, self._seen = self._seen, None
        if seen is None:
            for fld in fmt.camera_fields():
                b[fld.name][k] = fld.fill
            return
        index, t, centroid, spread, blobs = seen
        b[fmt.CAMERA_FRAME][k], b[fmt.CAMERA_TIME][k] = index, t
        b[fmt.TRACKED_CENTROID][k], b[fmt.TRACKED_SPREAD][k] = centroid, spread
        b[fmt.TRACKED_BLOBS][k] = blobs

    # -- trials -----------------------------------------------------------------------------

    def begin_trial(self, number: int, t_s: float, text: str = "") -> None:
        """Start trial ``number`` (1, 2, ...; each larger than the last) at session time t_s:
        a trial-start event (text ``trial N: ...``), then the following frames carry this
        number, starting with its start state at t_s, and exits are detected afresh (statuses
        start again from 0). The first trial starts at 0, a later one one major period after
        the last frame (``next_trial_start_s``)."""
        self._check_open()
        t = float(t_s)
        self._book.check_begin(number, t, self._agg["t"][1] if self._total else None)
        with deferred():
            self.switch_trial(number, t)
            self.event(t, "trial-start", trials.start_text(number, text))

    def switch_trial(self, number: int, start_s: float | None = None) -> None:
        """Make the following frames carry trial ``number`` and detect exits afresh, without
        an event or checks (for copying a log, whose events are copied as they are)."""
        self._check_open()
        cur = self._book.current
        last = self._exits.reset()
        if self._scale is not None:
            self._counts[:] = 0
        if cur is not None:
            cur.last_status = last
        self._book.switch(number, start_s)

    def end_trial(self, t_s: float, reason: str) -> None:
        """End the current trial at its last frame's time t_s: a trial-stop event whose text is
        the reason and the trial's outcome (from its last frame) as compact JSON."""
        self._check_open()
        span = self._book.check_end(float(t_s))
        m = self.meta
        result = trials.outcome(self._exits.status, m.outlets, m.goal, self.particles)
        self.event(float(t_s), "trial-stop", trials.stop_text(reason, span.trial, result))
        self._book.stopped = True

    @property
    def trial(self) -> int:
        """The trial that the next frame belongs to."""
        return self._book.number

    @property
    def next_trial_start_s(self) -> float:
        """When a trial begun now starts: one major period after the last frame (else 0)."""
        return self._book.next_start(self._agg["t"][1] if self._total else None)

    def event(self, t_s: float, kind: str, text: str = "", wall_time_s: float | None = None
              ) -> None:
        """Record an event (kind: a lower-case word such as marker, pause, overrun)."""
        self._check_open()
        if not fmt.KIND_PATTERN.match(kind) or len(kind) > fmt.KIND_LEN:
            raise ValueError(f"event kind {kind!r} is not a lower-case word of at most "
                             f"{fmt.KIND_LEN} characters")
        now = self._clock()
        with deferred():
            wall = now - self._t0 if wall_time_s is None else float(wall_time_s)
            self._events.append((float(t_s), wall, kind.encode(),
                                 fmt.clean_text(text, fmt.TEXT_LEN)))
            self._oldest = min(self._oldest, now)
            if now - self._oldest >= self._delay:
                self.flush()

    def _submit(self) -> None:
        """Hand the full chunk in the buffer to the compressor; fill the spare buffer next."""
        future = self._compressor.submit(self._buf, self._chunks, self._level)
        self._job = (self._start, self._total, future)
        self._buf, self._spare = self._spare, self._buf
        self._start, self._oldest = self._total, math.inf

    def _finish_job(self, wait: bool) -> None:
        """Store a compressed chunk (direct chunk writes) and flush, once it is ready."""
        if self._job is None or not (wait or self._job[2].done()):
            return
        n0, n1, future = self._job
        encoded = future.result()
        try:
            self._room.check(exact=sum(len(d) for chunks in encoded.values() for _, d in chunks))
            for fld in self._fields:  # time last: it marks a frame
                ds = self._ds[fld.name]
                if ds.shape[0] < n1:
                    ds.resize(n1, axis=0)
                for offset, data in encoded[fld.name]:
                    ds.id.write_direct_chunk((n0 + offset[0], *offset[1:]), data)
        except (OSError, RuntimeError) as e:
            raise self._write_error(e) from None
        self._write(n1, 0)
        self._job = None

    def flush(self) -> None:
        """Write what is buffered and flush the file (idempotent if interrupted)."""
        self._check_open()
        with deferred():
            self._finish_job(wait=True)
            self._write(self._total, self._total - self._start)
            self._start, self._oldest = self._total, math.inf

    def _write(self, n1: int, k: int) -> None:
        """Write the last k frames before frame n1 from the buffer, the new table rows, flush."""
        with deferred():
            n0, e0, x0 = self._done
            e1, x1 = len(self._events), self._exits.count
            try:
                self._room.check(k * self._frame_bytes)
                if k:
                    for fld in self._fields:  # time last: it marks a frame
                        _put(self._ds[fld.name], n1 - k, self._buf[fld.name][:k])
                if e1 > e0:
                    _put(self._ds["events"], e0, np.array(self._events[e0:e1],
                                                          dtype=fmt.EVENT_DTYPE))
                if x1 > x0:
                    _put(self._ds["exits"], x0, self._exits.rows[x0:x1])
                self._f.flush()
                if self._fsync:
                    os.fsync(self._f.id.get_vfd_handle())
            except (OSError, RuntimeError) as e:
                raise self._write_error(e) from None
            self._done = (n1, e1, x1)

    def _write_error(self, e: BaseException) -> LogFileError | DiskFullError:
        """The error of a failed write; a full disk (or file-size limit) stops the log for
        good: its file stays as the last flush left it."""
        if self._failed is not None:
            return self._failed
        failure = _os_error(e)
        if not DiskFullError.matches(failure):
            return LogFileError(f"cannot write log {self.path}: {_reason(e)}")
        _abandon(self._f)  # HDF5 cannot write its close either: it goes nowhere
        frames = self._done[0]
        self._failed = DiskFullError.of(
            "log", self.path, failure,
            f"the session stopped; the {frames} frame{'' if frames == 1 else 's'} written "
            f"before are kept: swarm recover {self.path} -o COPY.h5 makes a closed copy "
            "of them")
        return self._failed

    def close(self, reason: str = "finished", state: str = "closed") -> None:
        """Record why the session ended, write the summary, mark the file closed."""
        if self.closed:
            return
        if self._failed is not None:  # no room: the file stays as its last flush left it
            self._release()
            return
        with deferred():
            try:
                t_end = self._agg["t"][1] if self._total else 0.0
                self.event(t_end, "close", reason)
                self.flush()
                self._room.check()
                data = json.dumps(self.summary(), allow_nan=False).encode()
                self._ds["summary"].resize((len(data),))
                self._ds["summary"][:] = np.frombuffer(data, dtype=np.uint8)
                self._ds["state"][()] = np.bytes_(state)
                self._f.flush()
            except (OSError, RuntimeError) as e:
                if self._failed is not None or DiskFullError.matches(e):
                    raise self._write_error(e) from None
                raise LogFileError(f"cannot close log {self.path}: {_reason(e)}") from e
            finally:
                self._release()

    def _release(self) -> None:
        """Close the file (after a failure HDF5's last writes go nowhere: ``_abandon``), stop
        the compressor."""
        self.closed = True
        try:
            self._f.close()
        finally:
            if self._compressor is not None:
                self._compressor.shutdown()

    def summary(self) -> dict:
        """The summary of what has been accepted so far (schemas/log-v1.md, Summary)."""
        agg = self._agg
        spans = self._book.spans
        events = np.array(self._events, dtype=fmt.EVENT_DTYPE)
        statuses = [self._exits.status if s.last_status is None else s.last_status
                    for s in spans]
        table = trials.entries(spans, statuses, events, self.meta.outlets, self.meta.goal,
                               self.particles)
        x0, x1 = (spans[-1].exit0, spans[-1].exit1) if spans else (0, 0)
        return summarize(frames=self._total, t_first=agg["t"][0], t_last=agg["t"][1],
                         wall_first=agg["wall"][0], wall_last=agg["wall"][1],
                         clipped_frames=agg["clipped"],
                         last_status=statuses[-1] if spans else None,
                         exits=self._exits.rows[x0:x1], events=events, outlets=self.meta.outlets,
                         goal=self.meta.goal, particles=self.particles, trials=table)

    @property
    def frames(self) -> int:
        """Frames accepted so far (written or buffered)."""
        return self._total

    @property
    def written_frames(self) -> int:
        """Frames written and flushed to the file (what a crash would keep)."""
        return self._done[0]

    @property
    def exit_count(self) -> int:
        """Exits so far, of every trial (rows of the exits table)."""
        return self._exits.count

    def _check_open(self) -> None:
        if self._failed is not None:
            raise self._failed
        if self.closed:
            raise ValueError(f"log {self.path} is closed")

    def __enter__(self) -> SessionWriter:
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        from swarmcli.signals import reason_of

        if exc is None:
            self.close()
            return
        try:
            self.close(reason_of(exc))
        except Exception:  # noqa: S110 - the first error is the one to report
            pass


def _create(path: Path):
    from swarmcli.fileio import check_new_output

    check_new_output(path, "log", kind="a log file", error=LogFileError, action="create log",
                     hint="a recorded session is never overwritten: choose another file")
    try:
        return h5py.File(path, "w-", libver="latest")
    except OSError as e:
        if DiskFullError.matches(_os_error(e)):
            path.unlink(missing_ok=True)
            raise DiskFullError.of("log", path, _os_error(e), "nothing was recorded") from None
        raise LogFileError(f"cannot create log {path}: {_reason(e)}") from e


ROOM_BYTES = 64 << 10  # free bytes a write needs at least, besides its frames (metadata)


class _Room:
    """Whether the disk and the file-size limit leave room for the next write of a log.

    HDF5 leaves a file that opens only at the end of a flush: a write that fails half way (a
    full disk, ENOSPC; a file-size limit, EFBIG) leaves a file whose end its own header says
    is missing. So before each write the writer asks for the room it may need: ROOM_BYTES (or
    twice the most the file grew between two checks, or a quarter of the frames' bytes
    uncompressed, if more) and the bytes of chunks compressed already; ``check`` raises the
    OSError the write would have met, and the file stays as the last flush left it.
    """

    def __init__(self, path: Path, fd: int):
        self.path, self.fd = path, fd
        self.folder = path.parent
        self._size = os.fstat(fd).st_size
        self._grew = 0

    def check(self, data_bytes: int = 0, exact: int = 0) -> None:
        import shutil

        size = os.fstat(self.fd).st_size
        self._grew, self._size = max(self._grew, size - self._size), size
        need = max(ROOM_BYTES, 2 * self._grew, int(data_bytes) // 4) + int(exact)
        if shutil.disk_usage(self.folder).free < need:
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC), str(self.path))
        limit = _file_size_limit()
        if limit is not None and size + need > limit:
            raise OSError(errno.EFBIG, os.strerror(errno.EFBIG), str(self.path))


def _file_size_limit() -> int | None:
    """The soft RLIMIT_FSIZE in bytes (None: none, or not POSIX)."""
    try:
        import resource

        soft = resource.getrlimit(resource.RLIMIT_FSIZE)[0]
    except (ImportError, AttributeError, OSError, ValueError):
        return None
    return None if soft == resource.RLIM_INFINITY else int(soft)


def _errno(e: BaseException) -> int | None:
    """The errno of an OSError, or the one HDF5 names in its message ('errno = 28')."""
    if isinstance(e, OSError) and e.errno is not None:
        return e.errno
    m = re.search(r"errno = (\d+)", str(e))
    return int(m[1]) if m else None


def _os_error(e: BaseException) -> OSError:
    """``e`` as an OSError with its errno (h5py raises RuntimeError for a failed flush)."""
    if isinstance(e, OSError) and e.errno is not None:
        return e
    code = _errno(e)
    return OSError(code, os.strerror(code)) if code is not None else OSError(str(e))


def _abandon(f) -> None:
    """Send whatever HDF5 still reads and writes of this file (its close) to a copy in memory:
    after a write failed for want of room, HDF5's close would fail too and leave the library
    to crash the process at exit; the file on disk stays as the last flush left it."""
    try:
        fd = f.id.get_vfd_handle()
        copy = os.memfd_create("swarm-log") if hasattr(os, "memfd_create") else None
    except (OSError, RuntimeError, ValueError):
        return
    if copy is None:  # not Linux: HDF5's close may fail and is reported as it is
        return
    try:
        size, at = os.fstat(fd).st_size, 0
        while at < size:
            block = os.pread(fd, min(1 << 24, size - at), at)
            if not block:
                break
            at += os.pwrite(copy, block, at)
        os.dup2(copy, fd)
    except OSError:
        pass
    finally:
        os.close(copy)


def _put(ds, start: int, rows: np.ndarray) -> None:
    end = start + len(rows)
    if ds.shape[0] != end:
        ds.resize(end, axis=0)
    ds[start:end] = rows


def _reason(e: BaseException) -> str:
    text = str(e)
    if "(" in text and text.endswith(")"):
        text = text[text.rindex("(") + 1:-1]
    return text or type(e).__name__


def open_file(path: str | Path):
    """Open a log's HDF5 file for reading: (h5py.File, opened_with_swmr).

    A file whose writer is still running, or died, is opened with the SWMR reader. Anything
    that is not a readable HDF5 file raises LogFileError with one line saying why.
    """
    p = Path(path)
    try:
        refuse_special_file(p, "log", allowed="a session log file (.h5)",
                            error=LogFileError)  # opening a FIFO blocks
        with open(p, "rb") as raw:
            empty = raw.read(1) == b""
    except FileNotFoundError:
        raise LogFileError(f"log {p} does not exist") from None
    except IsADirectoryError:
        raise LogFileError(f"log {p} is a folder, not a log file") from None
    except OSError as e:
        raise LogFileError(f"log {p} cannot be read: {e.strerror or e}") from None
    if empty:
        raise LogFileError(f"log {p} is empty (0 bytes), not an HDF5 file")
    if not h5py.is_hdf5(p):
        raise LogFileError(f"log {p} is not an HDF5 file (no HDF5 signature)")
    cache = {"rdcc_nbytes": READ_CACHE_BYTES, "rdcc_nslots": 4099}
    try:
        return h5py.File(p, "r", **cache), False
    except OSError as e:
        message = str(e)
    if "truncated file" in message:
        m = re.search(r"eof = (\d+).*stored_eof = (\d+)", message)
        held = f": {m[1]} of its {m[2]} bytes are there" if m else ""
        raise LogFileError(f"log {p} is truncated{held}; it cannot be repaired, copy it again")
    if "already open for write" in message or "consistency flags" in message:
        try:  # the writer is running or died: SWMR files stay readable
            return h5py.File(p, "r", libver="latest", swmr=True, **cache), True
        except OSError as e:
            message = str(e)
    raise LogFileError(f"log {p} is corrupt ({_reason(OSError(message))})")
