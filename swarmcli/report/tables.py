"""The numbers behind a report's figure, written as CSV or JSON (``swarm report --table``).

JSON: ``{"format": "swarm-report", "version": 1, "kind", "trials", "sources", "panels":
[{"kind", "title", "x_label", "y_label", "rows": [...], ...extra}]}``. CSV: one header line
``panel,<the union of the panels' columns>``, then one line per row of every panel (empty
cells where a panel lacks a column). Undefined numbers (an SD of one trial) are null / empty.
"""

from __future__ import annotations

import csv
import io
import json
import math
from pathlib import Path
from typing import Any

from swarmcli.errors import ParameterError
from swarmcli.fileio import write_atomic
from swarmcli.report.panels import Report

TABLE_FORMATS = ("csv", "json")


def table_path(figure: Path, kind: str, given: Path | None) -> Path:
    """Where the table goes: the given path, else next to the figure (FIG.csv / FIG.json)."""
    return given if given is not None else figure.with_suffix(f".{kind}")


def to_json(report: Report) -> dict:
    return {"format": "swarm-report", "version": 1, "kind": report.kind,
            "trials": report.trials, "sources": report.sources,
            "panels": [{"kind": p.kind, "title": p.title, "x_label": p.x_label,
                        "y_label": p.y_label, **_clean(p.extra), "rows": _clean(p.rows)}
                       for p in report.panels]}


def to_csv(report: Report) -> str:
    cols: list[str] = []
    for p in report.panels:
        for row in p.rows:
            cols += [k for k in row if k not in cols]
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(["panel", *cols])
    for p in report.panels:
        for row in p.rows:
            w.writerow([p.kind, *(_cell(row.get(c)) for c in cols)])
    return buf.getvalue()


def write_table(report: Report, path: Path, kind: str) -> Path:
    if kind not in TABLE_FORMATS:
        raise ParameterError(f"--table {kind!r} is not known; allowed: csv, json")
    text = (json.dumps(to_json(report), indent=1, allow_nan=False) + "\n" if kind == "json"
            else to_csv(report))
    return write_atomic(path, text, f"the table {path}")


def _clean(value: Any) -> Any:
    if isinstance(value, dict):
        return {str(k): _clean(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_clean(v) for v in value]
    if isinstance(value, float) and not math.isfinite(value):
        return None
    if hasattr(value, "item"):  # numpy scalars
        return _clean(value.item())
    return value


def _cell(v: Any) -> str:
    if v is None or (isinstance(v, float) and not math.isfinite(v)):
        return ""
    return repr(v) if isinstance(v, float) else str(v)
