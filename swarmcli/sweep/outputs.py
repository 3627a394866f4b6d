"""A sweep's folder (schemas/sweep-v1.md): the manifest, summary.csv, summary.json, resume.

``sweep.json`` (the manifest) records the settings the folder was made with; a rerun with the
same settings resumes it (the trials that have a row in summary.csv are skipped), other
settings are refused unless ``force``, which starts the folder over. Rows are appended one
line per write as each trial finishes, so an interrupted or crashed sweep keeps every row it
completed; a torn last line (a crash in mid-write) is dropped on resume. A write that finds
no room (a full disk, a quota, a file-size limit) is a ``DiskFullError``: an append that fails
leaves summary.csv as it was (never half a row), and the sweep can resume once there is room.
"""

from __future__ import annotations

import csv
import io
import json
import math
import os
import shlex
import statistics
from pathlib import Path
from typing import Any

from swarmcli._version import __version__
from swarmcli.errors import DiskFullError, ParameterError, SwarmError
from swarmcli.fileio import atomic_path, temporaries

FORMAT, VERSION = "swarm-sweep", 1
MANIFEST, CSV_NAME, JSON_NAME, LOG_DIR = "sweep.json", "summary.csv", "summary.json", "logs"
INT_COLUMNS = ("point", "trial", "seed", "inlet", "in_network")


def columns(axis_keys: list[str], outlets: list[str]) -> list[str]:
    """The columns of summary.csv: the point, its values, the trial and its outcome."""
    cols = ["point", *axis_keys, "trial", "seed"]
    if "goal" not in axis_keys:
        cols.append("goal")
    return [*cols, "success_percent", *(f"outlet_{o}" for o in outlets), "inlet",
            "in_network", "duration_s", "wall_s", "log"]


def steer_args(options: dict[str, Any], controller: str, seed: int) -> list[str]:
    """The arguments of ``swarm steer`` that re-run one trial of a sweep alone."""
    args = ["steer", "--headless", "--no-log", "--input", f"autopilot:{controller}"]
    for key in sorted(options):
        if key not in ("input", "seed") and options[key] is not None:
            value = options[key]
            args += [f"--{key}", repr(value) if isinstance(value, float) else str(value)]
    return [*args, "--seed", str(seed)]


def _json_copy(value: Any) -> Any:
    return json.loads(json.dumps(value, allow_nan=False))


def _difference(old: dict, new: dict, prefix: str = "") -> str:
    for key in sorted({*old, *new}, key=str):
        a, b = old.get(key), new.get(key)
        if a != b:
            if isinstance(a, dict) and isinstance(b, dict):
                return _difference(a, b, f"{prefix}{key}.")
            return f"{prefix}{key}: {json.dumps(a)} there, {json.dumps(b)} now"
    return "the same settings"


class SweepDir:
    """The output folder of one sweep; ``open`` it, then ``append`` rows as trials finish."""

    def __init__(self, root: Path, cols: list[str], values: dict[int, dict[str, Any]]):
        self.root, self.columns, self._values = root, cols, values
        self.csv_path = root / CSV_NAME
        self.log_dir = root / LOG_DIR

    @classmethod
    def open(cls, root: str | Path, settings: dict[str, Any], cols: list[str],
             values: dict[int, dict[str, Any]], force: bool = False,
             logs: bool = True) -> SweepDir:
        """Create or resume the folder; ``values``: each point's values (for the rows)."""
        root = Path(root)
        if not cls.same(root, settings, cols, force):
            cls.clear(root)
        manifest = root / MANIFEST
        try:
            root.mkdir(parents=True, exist_ok=True)
            if logs:
                (root / LOG_DIR).mkdir(exist_ok=True)
        except OSError as e:
            raise ParameterError(f"cannot create --out {root}: {e.strerror or e}") from None
        if not manifest.exists():
            doc = {"format": FORMAT, "version": VERSION, "software_version": __version__,
                   "settings": _json_copy(settings), "columns": cols}
            _write_whole(manifest, json.dumps(doc, indent=1, allow_nan=False) + "\n",
                         "the manifest")
        out = cls(root, cols, values)
        if not out.csv_path.exists():
            _write_whole(out.csv_path, _line(cols), "summary")
        return out

    @staticmethod
    def same(root: str | Path, settings: dict[str, Any], cols: list[str] | None = None,
             force: bool = False) -> bool:
        """Whether ``root`` is new or holds this sweep (``cols``: None, not known yet); a
        folder of another sweep is refused unless ``force`` (then False: start it over)."""
        root = Path(root)
        manifest = root / MANIFEST
        try:
            if root.exists() and not root.is_dir():
                raise ParameterError(f"--out {root} is a file; allowed: a folder (new or a "
                                     "sweep's)")
            if not (manifest.exists() or (root / CSV_NAME).exists()):
                return True
        except OSError as e:  # a name too long, a loop of symlinks, a folder not ours
            raise ParameterError(f"cannot use --out {root}: {e.strerror or e}") from None
        settings = _json_copy(settings)
        old = _read_manifest(manifest) if manifest.exists() else {}
        if old.get("settings") == settings and cols in (None, old.get("columns")):
            return True
        if force:
            return False
        why = (_difference(old.get("settings", {}), settings)
               if old.get("settings") != settings else "other columns")
        raise ParameterError(f"--out {root} holds a sweep made with other settings ({why}); "
                             "allowed: the same settings (to resume), another --out, or "
                             "--force to start it over")

    @staticmethod
    def clear(root: Path) -> None:
        """Remove what a sweep wrote into the folder (nothing else)."""
        for name in (MANIFEST, CSV_NAME, JSON_NAME):
            (root / name).unlink(missing_ok=True)
        logs = root / LOG_DIR
        if logs.is_dir():
            for p in [*logs.glob("p*-t*.h5"), *temporaries(logs, "p*-t*.h5")]:
                p.unlink()

    def completed(self) -> dict[tuple[int, int], dict]:
        """The rows on disk by (point, trial); a torn last line is cut off the file."""
        raw = self.csv_path.read_bytes()
        if raw and not raw.endswith(b"\n"):
            keep = raw[:raw.rfind(b"\n") + 1]
            with self.csv_path.open("r+b") as f:
                f.truncate(len(keep))
            raw = keep
        lines = list(csv.reader(io.StringIO(raw.decode("utf-8"))))
        if not lines or lines[0] != self.columns:
            raise ParameterError(f"{self.csv_path}: its header is not this sweep's columns; "
                                 "allowed: a summary.csv written by this sweep (or --force)")
        rows: dict[tuple[int, int], dict] = {}
        for number, fields in enumerate(lines[1:], 2):
            if len(fields) != len(self.columns):
                raise ParameterError(f"{self.csv_path} line {number}: {len(fields)} fields; "
                                     f"allowed: {len(self.columns)} (or --force to start over)")
            row = self._parse(dict(zip(self.columns, fields, strict=True)), number)
            rows.setdefault((row["point"], row["trial"]), row)
        return rows

    def _parse(self, d: dict[str, str], number: int) -> dict:
        try:
            row = {k: int(d[k]) for k in INT_COLUMNS}
            row.update(success_percent=float(d["success_percent"]),
                       duration_s=float(d["duration_s"]), wall_s=float(d["wall_s"]),
                       log=d["log"], goal=d.get("goal", ""),
                       outlets={c[7:]: int(v) for c, v in d.items()
                                if c.startswith("outlet_") and v != ""})
        except ValueError as e:
            raise ParameterError(f"{self.csv_path} line {number}: {e}; allowed: the numbers "
                                 "this sweep wrote (or --force to start over)") from None
        return row

    def append(self, row: dict) -> None:
        """Add one trial's row, whole or not at all: a write that fails (or is cut short by a
        full disk or a file-size limit) is undone, the file cut back to its old size, and the
        failure raised (``DiskFullError`` for want of room)."""
        values = self._values[row["point"]]
        d = {**{k: v for k, v in row.items() if k != "outlets"}, **values}
        for name, count in row["outlets"].items():
            d[f"outlet_{name}"] = count
        fields = [_cell(d.get(c, "")) for c in self.columns]
        data = memoryview(_line(fields).encode("utf-8"))
        try:
            fd = os.open(self.csv_path, os.O_WRONLY | os.O_APPEND)
        except OSError as e:
            raise _write_error("summary", self.csv_path, e, SwarmError) from None
        try:
            size = os.fstat(fd).st_size
            try:
                while data:  # a full disk or a file-size limit may write part of it
                    data = data[os.write(fd, data):]
            except OSError as e:
                os.ftruncate(fd, size)  # as it was: never half a row
                raise _write_error("summary", self.csv_path, e, SwarmError) from None
        finally:
            os.close(fd)

    def write_summary(self, summary: dict) -> Path:
        path = self.root / JSON_NAME
        _write_whole(path, json.dumps(summary, indent=1, allow_nan=False) + "\n", "summary")
        return path

    def drop_summary(self) -> None:
        """Remove summary.json (one that could not be brought up to date: summary.csv is the
        record, and the next run writes summary.json again)."""
        (self.root / JSON_NAME).unlink(missing_ok=True)


def _write_error(what: str, path: Path, e: OSError,
                 other: type[SwarmError] = ParameterError) -> SwarmError:
    """A DiskFullError for want of room, else ``other`` with one line of the failed write."""
    if DiskFullError.matches(e):
        return DiskFullError.of(what, path, e)
    return other(f"cannot write {what} {path}: {e.strerror or e}")


def _write_whole(path: Path, text: str, what: str) -> None:
    """Write ``text`` to ``path`` whole (a temporary renamed), or leave it as it was."""
    with atomic_path(path, f"{what} {path}") as tmp:
        try:
            with open(tmp, "w", encoding="utf-8", newline="") as fh:
                fh.write(text)
        except OSError as e:
            raise _write_error(what, path, e) from None


def rows_on_disk(root: str | Path) -> int:
    """How many whole rows the summary.csv in ``root`` holds (0: none, or unreadable): an
    estimate of the trials done, before the folder is opened and its rows checked."""
    try:
        with open(Path(root) / CSV_NAME, "rb") as f:
            return max(0, sum(1 for line in f if line.endswith(b"\n")) - 1)
    except OSError:
        return 0


def _cell(value: Any) -> str:
    return repr(value) if isinstance(value, float) else str(value)


def _line(fields: list[str]) -> str:
    buf = io.StringIO()
    csv.writer(buf, lineterminator="\n").writerow(fields)
    return buf.getvalue()


def _read_manifest(path: Path) -> dict:
    try:
        doc = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as e:
        raise ParameterError(f"{path} is not a readable sweep manifest ({e}); allowed: a "
                             "folder made by swarm sweep (or --force to start over)") from None
    if not isinstance(doc, dict) or doc.get("format") != FORMAT:
        raise ParameterError(f"{path} is not a swarm sweep manifest")
    if doc.get("version") != VERSION:
        raise ParameterError(f"{path} has sweep format version {doc.get('version')!r}; this "
                             f"swarm reads version {VERSION}")
    return doc


def summarize(plan, rows: dict[tuple[int, int], dict]) -> dict:
    """summary.json: per grid point the mean and SD of success, per-outlet means, trials,
    simulated and wall seconds; the totals and the settings (schemas/sweep-v1.md)."""
    points = []
    for p in plan.points:
        mine = [rows[(p.point.index, i)] for i in range(plan.trials)
                if (p.point.index, i) in rows]
        success = [r["success_percent"] for r in mine]
        outlets = list(mine[0]["outlets"]) if mine else []
        points.append({
            "point": p.point.index, "parameters": p.point.values, "controller": p.controller,
            "trials": len(mine),
            "success_percent": {"mean": _mean(success),
                                "sd": statistics.stdev(success) if len(success) > 1 else None},
            "outlets_mean": {o: _mean([r["outlets"].get(o, 0) for r in mine]) for o in outlets},
            "inlet_mean": _mean([r["inlet"] for r in mine]),
            "in_network_mean": _mean([r["in_network"] for r in mine]),
            "simulated_s": math.fsum(r["duration_s"] for r in mine),
            "wall_s": math.fsum(r["wall_s"] for r in mine),
            "rerun": shlex.join(["swarm", *steer_args(p.options, p.controller, 0)[:-2],
                                 *([] if p.settings.rig is None else p.settings.rig.options_args()),
                                 "--seed", "SEED"]),
        })
    done = sum(pt["trials"] for pt in points)
    return {"format": "swarm-sweep-summary", "version": VERSION,
            "software_version": __version__, "complete": done == plan.total_trials,
            "trials": {"planned": plan.total_trials, "done": done},
            "simulated_s": math.fsum(pt["simulated_s"] for pt in points),
            "wall_s": math.fsum(pt["wall_s"] for pt in points),
            "settings": _json_copy(plan.settings()), "points": points}


def _mean(xs: list[float]) -> float | None:
    return math.fsum(xs) / len(xs) if xs else None
