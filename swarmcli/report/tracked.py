"""``swarm validate --experiments``: a lab's tracked videos as Figure 6's measured points.

The table is the tidy one ``swarm track TABLE.csv -o DIR`` writes (``DIR/tracks.csv``; the
folder itself may be given): one row per video with its ``field_mT``, ``gradient_mT_per_m``,
``time_per_mm_s`` (the paper's measure: centres of mass of the start and end frames) or
``fit_time_per_mm_s`` (the line fit), and ``error`` (a video that failed, left out). Per field
and gradient the repeats give the mean and the sample SD (``experiment.batch.repeats``, the
same grouping as ``DIR/fig6.csv``); a setting where no video's swarm moved is stationary (the
paper's 2 mT at 100 mT/m), left out of the deviations with a note.
"""

from __future__ import annotations

import csv
import math
from dataclasses import dataclass
from pathlib import Path

from swarmcli.errors import ParameterError
from swarmcli.experiment.batch import TRACKS, Setting, repeats
from swarmcli.fileio import refuse_special_file
from swarmcli.report.fig6 import Measured, _number

MEASURES = {"paper": "time_per_mm_s", "fit": "fit_time_per_mm_s"}
NEEDED = ("field_mT", "gradient_mT_per_m", "error")


@dataclass(frozen=True)
class Tracked:
    """The measured points of a tracked batch, with what they came from."""

    path: Path  # the tracks.csv read
    measure: str  # a key of MEASURES
    points: list[Measured]
    settings: list[Setting]
    videos: int  # rows of the table
    failed: int  # rows with an error, left out

    def to_dict(self) -> dict:
        return {"table": str(self.path), "measure": MEASURES[self.measure],
                "videos": self.videos, "failed": self.failed,
                "settings": [{"field_mT": s.field_mT, "gradient_mT_per_m": s.gradient_mT_per_m,
                              "mean_s": s.mean_s, "sd_s": s.sd_s, "moved": s.moved,
                              "videos": s.videos, "values_s": list(s.values_s)}
                             for s in self.settings]}


def table_path(path: Path) -> Path:
    """The tidy table itself, or ``DIR/tracks.csv`` of a batch folder."""
    if path.is_dir():
        inner = path / TRACKS
        if not inner.is_file():
            raise ParameterError(f"--experiments {path}: a folder without {TRACKS}; allowed: "
                                 f"the folder of swarm track TABLE.csv -o DIR, or its {TRACKS}")
        return inner
    if not path.exists():
        raise ParameterError(f"--experiments {path} does not exist; allowed: the tidy table "
                             f"(DIR/{TRACKS}) of swarm track TABLE.csv -o DIR, or DIR")
    return path


def read_tracked(path: Path, measure: str = "paper") -> Tracked:
    """The tracked batch at ``path`` (module text); any problem is one ParameterError naming
    the table and the line."""
    if measure not in MEASURES:
        raise ParameterError(f"--measure {measure!r}; allowed: {', '.join(MEASURES)}")
    column = MEASURES[measure]
    path = table_path(Path(path))
    refuse_special_file(path, "the tracks table", allowed=f"a CSV file ({TRACKS})")
    try:
        text = path.read_text(encoding="utf-8-sig")
    except (OSError, UnicodeDecodeError) as e:
        raise ParameterError(f"--experiments {path}: cannot be read ({e})") from None
    reader = csv.DictReader(text.splitlines())
    names = reader.fieldnames or []
    missing = [c for c in (*NEEDED, column) if c not in names]
    if missing:
        raise ParameterError(f"--experiments {path}: no column {', '.join(missing)}; allowed: "
                             f"the tidy table of swarm track TABLE.csv -o DIR ({TRACKS})")
    tidy: list[dict] = []
    for line, rec in enumerate(reader, start=2):
        where = f"--experiments {path}, line {line}"
        error = (rec.get("error") or "").strip()
        row: dict = {"error": error}
        if not error:
            row["field_mT"] = _number(rec.get("field_mT") or "", where, "field_mT", 0.0, 100.0)
            row["gradient_mT_per_m"] = _number(rec.get("gradient_mT_per_m") or "", where,
                                               "gradient_mT_per_m", 0.0, 1000.0)
            t = _number(rec.get(column) or "", where, column, 0.0, empty_nan=True)
            row[column] = None if math.isnan(t) else t  # empty: the swarm did not move
        tidy.append(row)
    if not tidy:
        raise ParameterError(f"--experiments {path} has a header but no videos")
    settings = repeats(tidy, column)
    failed = sum(1 for r in tidy if r["error"])
    if not settings:
        raise ParameterError(f"--experiments {path}: none of its {len(tidy)} videos was "
                             "tracked (every row has an error)")
    points = [Measured(s.field_mT, s.gradient_mT_per_m,
                       math.nan if s.mean_s is None else s.mean_s, s.sd_s, k + 2, s.moved)
              for k, s in enumerate(settings)]
    return Tracked(path, measure, points, settings, len(tidy), failed)
