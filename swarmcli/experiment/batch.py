"""A lab's tests in one go: every video a CSV table names, tracked into one tidy table.

The table (``swarm track TABLE.csv -o DIR``) has a ``video`` column (paths relative to the
table's folder), ``field_mT`` and ``gradient_mT_per_m`` (the conditions of each test), and
optionally ``mm_per_px`` and ``fps`` per video (else the command line's apply to all); any
other column is kept as a label. Each video is tracked into ``DIR/<row>-<video stem>.h5`` in
its own worker process (the rows in parallel on the local cores), and ``DIR/tracks.csv``
gets one row per video: its labels, then the summary (``experiment.track.summary``). A video
that fails is a row with its ``error`` and no numbers; the batch goes on, and exits 1 at the
end if any failed. ``DIR/fig6.csv`` holds the same tests as ``swarm validate --experiment``
reads them: per field and gradient, the mean and SD of the time per mm over the videos.
"""

from __future__ import annotations

import csv
import math
import os
from collections.abc import Callable
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import dataclass
from pathlib import Path

from swarmcli.errors import SwarmError, TrackError
from swarmcli.experiment.track import TrackOptions

REQUIRED = ("video", "field_mT", "gradient_mT_per_m")
PER_VIDEO = ("mm_per_px", "fps")
SUMMARY_COLUMNS = ("frames", "fps", "detected_frames", "start_s", "end_s", "distance_mm",
                   "duration_s", "speed_mm_s", "time_per_mm_s", "fit_speed_mm_s",
                   "fit_time_per_mm_s", "fit_r2", "fit_speed_se_mm_s", "success_percent")
TRACKS = "tracks.csv"
FIG6 = "fig6.csv"  # swarm validate --experiment's table of the same tests
MAX_ROWS = 10_000


@dataclass(frozen=True)
class Row:
    """One test of the table: its video, its conditions and labels, its own scale or rate."""

    number: int  # 1-based row of the table (its data rows)
    video: Path
    labels: dict[str, str]
    field_mT: float
    gradient_mT_per_m: float
    mm_per_px: float | None
    fps: float | None


def read_table(path: Path) -> list[Row]:
    """The rows of a batch table, each checked (one line naming the row and the column)."""
    from swarmcli.fileio import refuse_special_file

    refuse_special_file(path, "the batch table", allowed="a CSV table of videos",
                        error=TrackError)  # a FIFO would block the read
    try:
        text = path.read_text(encoding="utf-8-sig")
    except (OSError, UnicodeDecodeError) as e:
        raise TrackError(f"cannot read the batch table {path}: {e}") from None
    reader = csv.DictReader(text.splitlines())
    columns = reader.fieldnames or []
    missing = [c for c in REQUIRED if c not in columns]
    if missing:
        raise TrackError(f"{path}: no column {', '.join(missing)}; allowed: a CSV with the "
                         f"columns {', '.join(REQUIRED)} (and mm_per_px, fps, labels)")
    rows: list[Row] = []
    for n, rec in enumerate(reader, 1):
        if n > MAX_ROWS:
            raise TrackError(f"{path}: more than {MAX_ROWS} rows")
        where = f"{path} row {n}"
        name = (rec.get("video") or "").strip()
        if not name:
            raise TrackError(f"{where}: an empty video; allowed: a path relative to the table")

        def number(col: str, optional: bool = False, rec=rec, where=where) -> float | None:
            raw = (rec.get(col) or "").strip()
            if not raw and optional:
                return None
            try:
                v = float(raw)
            except ValueError:
                raise TrackError(f"{where}: {col} {raw!r}; allowed: a number") from None
            if not math.isfinite(v) or (optional and v <= 0):
                raise TrackError(f"{where}: {col} {raw!r}; allowed: a finite number"
                                 + (" above 0" if optional else ""))
            return v

        field, gradient = number("field_mT"), number("gradient_mT_per_m")
        assert field is not None and gradient is not None
        labels = {k: (v or "") for k, v in rec.items()
                  if k is not None and k not in REQUIRED and k not in PER_VIDEO}
        rows.append(Row(n, (path.parent / name), labels, field, gradient,
                        number("mm_per_px", True), number("fps", True)))
    if not rows:
        raise TrackError(f"{path}: no rows")
    return rows


def _out_name(row: Row) -> str:
    return f"{row.number:03d}-{row.video.stem}.h5"


def _track_one(row: Row, out: Path, options: TrackOptions, scale: dict) -> dict:
    """In a worker: one row tracked into its log; its summary, or its error."""
    from swarmcli.experiment.run import track_video

    kw = dict(scale)  # mm_per_px, scale_bar, register, register_model, fps, network, goal
    if row.mm_per_px is not None:
        if kw.get("network") is not None:
            return {"row": row.number, "log": "", "error": (
                f"row {row.number}: mm_per_px {row.mm_per_px:g} replaces --register, which "
                "--network needs; leave mm_per_px empty for a registered video")}
        kw.update(mm_per_px=row.mm_per_px, scale_bar=None, register=None)
    if row.fps is not None:
        kw["fps"] = row.fps
    try:
        _, info = track_video(row.video, out, options, **kw)
        return {"row": row.number, "log": out.name, **info, "error": ""}
    except SwarmError as e:
        return {"row": row.number, "log": "", "error": str(e)}


def track_table(table: Path, folder: Path, options: TrackOptions, scale: dict, *,
                workers: int | None = None, force: bool = False,
                said: Callable[[str], None] | None = None) -> tuple[Path, list[dict]]:
    """Track every row of ``table`` into ``folder`` (see the module); returns the path of
    tracks.csv and its rows in table order."""
    from swarmcli.fileio import check_new_output, write_atomic

    rows = read_table(table)
    if folder.exists() and not folder.is_dir():
        raise TrackError(f"-o {folder} is a file; a batch writes a folder")
    folder.mkdir(parents=True, exist_ok=True)
    for row in rows:
        check_new_output(folder / _out_name(row), "", kind="an experiment log", force=force,
                         error=TrackError)
    for name in (TRACKS, FIG6):
        check_new_output(folder / name, "", kind="a table", force=force, error=TrackError)
    workers = max(1, min(workers or os.cpu_count() or 1, len(rows)))
    results: dict[int, dict] = {}
    done = 0
    if workers == 1:
        for row in rows:
            results[row.number] = r = _track_one(row, folder / _out_name(row), options, scale)
            done += 1
            if said is not None:
                said(_line(done, len(rows), row, r))
    else:
        with ProcessPoolExecutor(workers) as pool:
            futures = {pool.submit(_track_one, row, folder / _out_name(row), options, scale):
                       row for row in rows}
            for fut in as_completed(futures):
                row = futures[fut]
                results[row.number] = r = fut.result()
                done += 1
                if said is not None:
                    said(_line(done, len(rows), row, r))
    label_cols = list(dict.fromkeys(k for row in rows for k in row.labels))
    header = ["row", "video", "field_mT", "gradient_mT_per_m", *label_cols, "log",
              *SUMMARY_COLUMNS, "error"]
    tidy = []
    for row in rows:
        r = results[row.number]
        rec = {"row": row.number, "video": str(row.video.relative_to(table.parent))
               if row.video.is_relative_to(table.parent) else str(row.video),
               "field_mT": row.field_mT, "gradient_mT_per_m": row.gradient_mT_per_m,
               **row.labels, "log": r.get("log", ""), "error": r.get("error", "")}
        rec.update({k: r.get(k) for k in SUMMARY_COLUMNS})
        tidy.append(rec)
    lines = [",".join(header)]
    for rec in tidy:
        lines.append(",".join(_cell(rec.get(k)) for k in header))
    out = write_atomic(folder / TRACKS, "\n".join(lines) + "\n", error=TrackError)
    write_atomic(folder / FIG6, fig6_table(tidy), error=TrackError)
    return out, tidy


def fig6_table(tidy: list[dict]) -> str:
    """The tracked tests as ``swarm validate --experiment``'s CSV: per field and gradient,
    the mean time per mm over its videos (the paper's measure, averaged over its repeats),
    the sample SD and the number of videos; empty seconds where none moved."""
    lines = ["field_mT,gradient_mT_per_m,seconds,sd,n"]
    for r in repeats(tidy):
        lines.append(f"{r.field_mT:g},{r.gradient_mT_per_m:g},{_cell(r.mean_s)},"
                     f"{_cell(r.sd_s)},{r.moved}")
    return "\n".join(lines) + "\n"


@dataclass(frozen=True)
class Setting:
    """The repeats of one field and gradient: the mean and sample SD of a measure over the
    videos in which the swarm moved (None: none moved; SD None below two)."""

    field_mT: float
    gradient_mT_per_m: float
    mean_s: float | None
    sd_s: float | None
    moved: int  # videos whose swarm moved (their measure is a number)
    videos: int  # videos tracked at this setting
    values_s: tuple[float, ...]


def repeats(tidy: list[dict], measure: str = "time_per_mm_s") -> list[Setting]:
    """The tidy rows (failed ones left out) grouped by field and gradient, sorted: the mean and
    SD of ``measure`` over each group's repeats (the paper averaged 4 tests per setting)."""
    import statistics

    groups: dict[tuple[float, float], list[float | None]] = {}
    for rec in tidy:
        if rec.get("error"):
            continue
        groups.setdefault((rec["field_mT"], rec["gradient_mT_per_m"]), []).append(
            rec.get(measure))
    out = []
    for (b, g), times in sorted(groups.items()):
        moved = tuple(float(t) for t in times if t is not None)
        out.append(Setting(b, g, statistics.fmean(moved) if moved else None,
                           statistics.stdev(moved) if len(moved) > 1 else None, len(moved),
                           len(times), moved))
    return out


def _cell(v) -> str:
    if v is None:
        return ""
    if isinstance(v, float):
        return f"{v:.9g}" if math.isfinite(v) else ""
    s = str(v)
    return f'"{s.replace(chr(34), chr(34) * 2)}"' if any(c in s for c in ',"\n') else s


def _line(done: int, total: int, row: Row, r: dict) -> str:
    head = f"track: {done}/{total} videos: row {row.number} {row.video.name}"
    if r.get("error"):
        return f"{head}: failed: {r['error']}"
    tpm = r.get("time_per_mm_s")
    return head + (f": {tpm:.3f} s per mm" if tpm else ": no motion")
