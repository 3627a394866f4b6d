"""``swarm study status`` and ``swarm study export``: who has done what, how long it took and
what is left; one tidy table of every participant's trials with its data dictionary."""

from __future__ import annotations

import json
import math
from datetime import datetime
from pathlib import Path
from typing import Any

from swarmcli.fileio import atomic_path, check_new_output, write_atomic
from swarmcli.study import records as rec
from swarmcli.study.plan import sequence
from swarmcli.study.protocol import load_protocol


def study_status(study: str | Path) -> dict[str, Any]:
    protocol = load_protocol(study)
    record = rec.StudyRecord(protocol.folder)
    versions = record.data["versions"]
    people = sorted(record.data["participants"].items(), key=lambda kv: kv[1]["number"])
    out = [_person(protocol, ident, int(info["number"])) for ident, info in people]
    return {"study": protocol.name, "protocol": str(protocol.path),
            "protocol_version": len(versions),
            "protocol_changed": bool(versions) and versions[-1]["sha256"] != protocol.sha256,
            "participants": out, "complete": sum(p["left"] == 0 for p in out)}


def _person(protocol, ident: str, number: int) -> dict[str, Any]:
    folder = protocol.folder / "participants" / ident
    plan = sequence(protocol, number)
    rows = rec.read_rows(folder / rec.TRIALS)
    info = rec.read_json(folder / rec.PARTICIPANT, {}) or {}
    current = rec.read_json(folder / rec.CURRENT, None)
    done = {int(r["order"]) for r in rows}
    left = [t for t in plan if t.order not in done]
    sessions = [{"session": s["session"], "started_utc": s["started_utc"],
                 "ended_utc": s["ended_utc"], "trials": s["trials"],
                 "seconds": _seconds(s["started_utc"], s["ended_utc"])}
                for s in info.get("sessions", [])]
    nxt = left[0] if left else None
    return {
        "participant": ident, "number": number, "planned": len(plan), "done": len(done),
        "practice_done": sum(r["practice"] == "1" for r in rows),
        "repeated": sorted(int(r["order"]) for r in rows if r["repeated"] == "1"),
        "interrupted": (None if current is None or int(current["order"]) in done
                        else int(current["order"])),
        "sessions": sessions,
        "seconds": sum(s["seconds"] or 0.0 for s in sessions),
        "trial_seconds": sum(float(r["wall_s"] or 0) for r in rows),
        "left": len(left),
        "next": None if nxt is None else {"order": nxt.order, "block": nxt.block,
                                          "condition": nxt.condition,
                                          "repetition": nxt.repetition,
                                          "practice": nxt.practice},
    }


def _seconds(start: str | None, end: str | None) -> float | None:
    if not start or not end:
        return None
    return (datetime.fromisoformat(end) - datetime.fromisoformat(start)).total_seconds()


def status_lines(status: dict[str, Any]) -> list[str]:
    people = status["participants"]
    lines = [f"study {status['study']} (protocol version {status['protocol_version']}): "
             f"{len(people)} participant{'s' * (len(people) != 1)}, {status['complete']} "
             "complete"]
    if status["protocol_changed"]:
        lines.append("  the protocol has changed since the last run: the next run needs "
                     "--new-version")
    for p in people:
        n = len(p["sessions"])
        what = "done" if p["next"] is None else (
            f"next: trial {p['next']['order']} (block {p['next']['block']}, "
            f"{p['next']['condition']}, "
            f"{'practice' if p['next']['practice'] else 'repetition'} "
            f"{p['next']['repetition']})")
        extra = f", trial {p['interrupted']} interrupted" if p["interrupted"] else ""
        rep = f", repeated {','.join(map(str, p['repeated']))}" if p["repeated"] else ""
        lines.append(f"  {p['participant']:<10} {p['done']:>3}/{p['planned']} trials, {n} "
                     f"session{'s' * (n != 1)}, {_clock(p['seconds'])}{rep}{extra}; {what}")
    return lines


def _clock(seconds: float) -> str:
    s = int(round(seconds))
    return f"{s // 3600}:{s // 60 % 60:02d}:{s % 60:02d}"


# -- export ---------------------------------------------------------------------------------

EXPORT_NAMES = ("trials.csv", "trials.parquet", "data-dictionary.json")
_FIXED: dict[str, tuple[str, str, str]] = {
    "participant": ("text", "", "the participant's pseudonym"),
    "protocol_version": ("integer", "", "version of the protocol the trial ran under"),
    "session": ("integer", "", "the participant's run of swarm study run (a resume is a new "
                "one)"),
    "block": ("integer", "", "block of the sequence (0: practice)"),
    "order": ("integer", "", "the trial's place in the participant's sequence, from 1"),
    "condition": ("text", "", "the condition's name in the protocol"),
    "repetition": ("integer", "", "repetition of the condition (practice: of the practice)"),
    "practice": ("boolean", "", "1: a practice trial (left out of analyses by default)"),
    "in_analysis": ("boolean", "", "1: analyses use the trial (practice: the protocol's "
                    "[practice] in_analysis, false by default)"),
    "attempt": ("integer", "", "attempt of the trial (1 + the interrupted attempts before)"),
    "repeated": ("boolean", "", "1: an earlier attempt was interrupted; this one repeats it"),
    "seed": ("integer", "", "seed of the start positions"),
    "input": ("text", "", "the input (swarm steer --input; the simulated operator's settings)"),
    "started_utc": ("text", "ISO 8601", "when the trial started"),
    "success_percent": ("number", "%", "share of the particles that left through the goal"),
    "inlet_percent": ("number", "%", "share that left back through the inlet"),
    "inside_percent": ("number", "%", "share still in the network at the trial's end"),
    "trial_time_s": ("number", "s", "the trial's simulated duration"),
    "wall_s": ("number", "s", "wall time of the trial (live: with the wait for space)"),
    "input_path_mT_per_m": ("number", "mT/m", "length of the commanded gradient's path"),
    "input_effort_mT_per_m_s": ("number", "mT/m s", "the commanded gradient's size "
                                "integrated over the trial"),
    "device_path_mm": ("number", "mm", "path of the device's grip (empty without one)"),
    "tlx_raw": ("number", "0-100", "NASA-TLX raw score: the mean of the six ratings"),
    "tlx_weighted": ("number", "0-100", "NASA-TLX weighted score (pairwise weights)"),
    "questionnaire_source": ("text", "", "participant (answered) or simulated (headless)"),
    "log": ("text", "", "the trial's session log, in the participant's folder"),
    "log_sha256": ("text", "", "SHA-256 of the log file"),
}


def describe(column: str) -> dict[str, str]:
    """A column's entry in the data dictionary: its type, unit and meaning."""
    from swarmcli.core.model.params import SPEC_BY_KEY

    if column in _FIXED:
        kind, unit, text = _FIXED[column]
    elif column.startswith("share_") and column.endswith("_percent"):
        kind, unit = "number", "%"
        text = f"share of the particles that left through outlet {column[6:-8]}"
    elif column.startswith("tlx_weight_"):
        kind, unit, text = "integer", "0-5", f"NASA-TLX weight of {column[11:]} (pairs won)"
    elif column.startswith("tlx_"):
        kind, unit = "number", "0-100"
        text = (f"NASA-TLX rating of {column[4:]} (0 very low, 100 very high; performance: 0 "
                "perfect, 100 failure), the same on every trial of its block")
    elif column.startswith("likert_"):
        kind, unit, text = "integer", "points", f"Likert item {column[7:]} of the protocol"
    elif (key := column.replace("_", "-")) in SPEC_BY_KEY:
        spec = SPEC_BY_KEY[key]
        kind = "integer" if spec.integer else "number"
        unit, text = spec.unit, f"condition option {key}: {spec.help}"
    else:
        kind, unit, text = "text", "", f"condition option {column.replace('_', '-')}"
    return {"type": kind, "unit": unit, "description": text}


def export_study(study: str | Path, out: Path | None = None, force: bool = False,
                 say=lambda line: None) -> dict[str, Any]:
    """STUDY's trials of every participant as one CSV (and Parquet with pyarrow) in ``out``
    (default STUDY/export), with data-dictionary.json."""
    protocol = load_protocol(study)
    record = rec.StudyRecord(protocol.folder)
    out = protocol.folder / "export" if out is None else Path(out)
    try:
        import pyarrow  # noqa: F401
        parquet = True
    except ImportError:
        parquet = False
        say("swarm: pyarrow is not installed (pip install pyarrow): the CSV only, no Parquet")
    names = EXPORT_NAMES if parquet else (EXPORT_NAMES[0], EXPORT_NAMES[2])
    from swarmcli.errors import ParameterError

    if out.exists() and not out.is_dir():
        raise ParameterError(f"--out {out} is a file; allowed: a folder for {', '.join(names)}")
    people_folder = (protocol.folder / "participants").resolve()
    if out.resolve() == people_folder or people_folder in out.resolve().parents:
        raise ParameterError(f"--out {out} is inside the participants' folder {people_folder}; "
                             "an export never writes among the records it reads, --force or "
                             "not: choose another folder")
    out.mkdir(parents=True, exist_ok=True)
    for name in names:
        check_new_output(out / name, "--out", kind="an export file", force=force)
    rows: list[dict[str, str]] = []
    header: dict[str, None] = {}
    people = sorted(record.data["participants"].items(), key=lambda kv: kv[1]["number"])
    for ident, _ in people:
        folder = protocol.folder / "participants" / ident
        for row in rec.read_rows(folder / rec.TRIALS):
            header.update(dict.fromkeys(row))
            rows.append(row)
    columns = list(header) or rec.columns(protocol, [])
    rec.write_rows(out / "trials.csv", rows, columns)
    described = {c: describe(c) for c in columns}
    dictionary = {"format": 1, "table": "trials.csv", "study": protocol.name,
                  "rows": len(rows), "columns": described}
    write_atomic(out / "data-dictionary.json", json.dumps(dictionary, indent=2) + "\n")
    written = [str(out / "trials.csv"), str(out / "data-dictionary.json")]
    if parquet:
        _parquet(out / "trials.parquet", rows, described)
        written.insert(1, str(out / "trials.parquet"))
    return {"rows": len(rows), "participants": len(people), "columns": len(columns),
            "files": written}


def _parquet(path: Path, rows: list[dict[str, str]], columns: dict[str, dict[str, str]]
             ) -> None:
    import pyarrow as pa
    import pyarrow.parquet as pq

    def typed(kind: str, text: str):
        if text == "":
            return None
        if kind == "integer":
            return int(float(text))
        if kind == "number":
            v = float(text)
            return v if math.isfinite(v) else None
        if kind == "boolean":
            return text == "1"
        return text

    kinds = {"integer": pa.int64(), "number": pa.float64(), "boolean": pa.bool_(),
             "text": pa.string()}
    table = pa.table({c: pa.array([typed(d["type"], r.get(c, "")) for r in rows],
                                  type=kinds[d["type"]]) for c, d in columns.items()})
    with atomic_path(path) as tmp:
        pq.write_table(table, tmp)
