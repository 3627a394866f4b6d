"""Sweep folders and session logs read into one table of trials (one row per trial).

A sweep folder (schemas/sweep-v1.md) gives one row per line of its summary.csv, with the
settings of the manifest (``fixed``) and the point's values; a session log
(schemas/log-v1.md) gives one row per trial in it, with its ``parameters``, network, start,
goal, flow model, input, participant and trial label. Settings keep the CLI's units (m/s, mT,
mT/m, s). A report takes sweep folders or session logs, not both; ``input_kind`` also
recognises experiment logs (schemas/log-v2.md), which ``report/experiment.py`` reads.
"""

from __future__ import annotations

import csv
import io
import json
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from swarmcli.errors import LogFileError, ParameterError
from swarmcli.fileio import is_hdf5
from swarmcli.sweep import outputs

SWEEP, LOG, EXPERIMENT = "sweep", "log", "experiment"  # experiment logs: report/experiment.py
WHAT = {SWEEP: "sweep folders", LOG: "session logs", EXPERIMENT: "experiment logs"}


@dataclass(frozen=True)
class TrialRow:
    """One trial: where it comes from, its settings (CLI units) and its outcome."""

    source: str  # the sweep folder or the session log
    kind: str  # "sweep" or "log"
    trial: int  # sweep: the trial of its point (0-based); log: the trial number (1-based)
    settings: dict[str, Any]  # setting name -> value (numbers as float, else text)
    goal: str
    success_percent: float
    outlets: dict[str, int]  # chains through each outlet
    inlet: int
    in_network: int
    duration_s: float
    point: int | None = None  # the sweep's grid point
    seed: int | None = None
    participant: str = ""
    label: str = ""  # the log's trial label (swarm steer --trial)
    created_utc: str = ""
    log: Path | None = None  # the trial's session log, if it has one
    goal_exit_s: tuple[float, ...] | None = None  # goal exits, trial clock; None: not read

    @property
    def chains(self) -> int:
        return sum(self.outlets.values()) + self.inlet + self.in_network

    @property
    def time_to_goal_s(self) -> float | None:
        """Mean exit time of the chains through the goal (trial clock); NaN if none did,
        None where the exits are unknown (no log)."""
        if self.goal_exit_s is None:
            return None
        return float(np.mean(self.goal_exit_s)) if self.goal_exit_s else math.nan


@dataclass
class TrialTable:
    """The trials of a report, and where they came from."""

    kind: str  # "sweep" or "log"
    rows: list[TrialRow]
    sources: list[Path]
    axes: list[str] = field(default_factory=list)  # the sweeps' axes, in order

    def parameters(self) -> list[str]:
        """Setting names every row has, the varied ones first (in axis order)."""
        common = set(self.rows[0].settings) if self.rows else set()
        for r in self.rows[1:]:
            common &= set(r.settings)
        varied = [k for k in self.axes if k in common and k in self.varied()]
        varied += sorted(k for k in self.varied() if k in common and k not in varied)
        return varied + sorted(common - set(varied))

    def varied(self) -> set[str]:
        """Settings with more than one value over the rows."""
        seen: dict[str, set] = {}
        for r in self.rows:
            for k, v in r.settings.items():
                seen.setdefault(k, set()).add(_hashable(v))
        return {k for k, vs in seen.items() if len(vs) > 1}

    def numeric(self, name: str) -> bool:
        return all(isinstance(r.settings.get(name), float) for r in self.rows)

    def outlets(self) -> list[str]:
        names: list[str] = []
        for r in self.rows:
            names += [o for o in r.outlets if o not in names]
        return names


def collect(paths: list[str | Path], exit_times: bool = False) -> TrialTable:
    """Read sweep folders or session logs into one table; ``exit_times``: also read the goal
    exits of sweep trials from their logs (session logs always give them)."""
    kind = input_kind(paths)
    kinds = [(Path(p), kind) for p in paths]
    rows: list[TrialRow] = []
    axes: list[str] = []
    for path, _ in kinds:
        if kind == SWEEP:
            mine, names = read_sweep(path, exit_times)
            axes += [a for a in names if a not in axes]
        else:
            mine = read_log(path)
        rows += mine
    if not rows:
        raise ParameterError(f"no trials in {', '.join(str(p) for p, _ in kinds)}; allowed: "
                             "sweep folders with rows in summary.csv, or logs with frames")
    return TrialTable(kind, rows, [p for p, _ in kinds], axes)


def input_kind(paths: list[str | Path]) -> str:
    """"sweep" or "log": what every input is (mixing the two is refused)."""
    if not paths:
        raise ParameterError("no inputs; allowed: sweep folders or session logs (.h5)")
    kinds = [(Path(p), _kind(Path(p))) for p in paths]
    found = {k for _, k in kinds}
    if len(found) > 1:
        a, b = [next((p, k) for p, k in kinds if k == kind)
                for kind in (SWEEP, LOG, EXPERIMENT) if kind in found][:2]
        raise ParameterError(f"cannot mix {WHAT[a[1]]} ({a[0]}) and {WHAT[b[1]]} ({b[0]}) "
                             f"in one report; allowed: {WHAT[a[1]]} only, or {WHAT[b[1]]} "
                             "only")
    return found.pop()


def sweep_files(paths: list[str | Path]) -> list[Path]:
    """The files the sweep folders among ``paths`` hold or will hold (schemas/sweep-v1.md:
    manifest, summary.csv, summary.json, sensitivity.json, the trials' logs), there or not:
    no output of a report may be one of them."""
    from swarmcli.sweep.sensitivity import FILE

    out: list[Path] = []
    for p in map(Path, paths):
        if p.is_dir():
            out += [p / name for name in (outputs.MANIFEST, outputs.CSV_NAME,
                                          outputs.JSON_NAME, FILE)]
            logs = p / outputs.LOG_DIR
            if logs.is_dir():
                out += sorted(q for q in logs.iterdir() if q.is_file())
    return out


def _kind(path: Path) -> str:
    if path.is_dir():
        if (path / outputs.MANIFEST).is_file():
            return SWEEP
        raise ParameterError(f"{path} is a folder without {outputs.MANIFEST}; allowed: a "
                             "sweep folder (swarm sweep --out) or a session log (.h5)")
    if not path.exists():
        raise ParameterError(f"{path} does not exist; allowed: a sweep folder or a session log")
    if not is_hdf5(path):
        raise ParameterError(f"{path} is neither a sweep folder nor a session log (not "
                             "HDF5); allowed: a folder made by swarm sweep, or a .h5 log")
    from swarmcli.replay.experiment import is_experiment

    return EXPERIMENT if is_experiment(path) else LOG


# -- sweeps ---------------------------------------------------------------------------------

def read_manifest(root: Path) -> dict:
    path = root / outputs.MANIFEST
    try:
        doc = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as e:
        raise ParameterError(f"{path} is not a readable sweep manifest ({e})") from None
    if not isinstance(doc, dict) or doc.get("format") != outputs.FORMAT:
        raise ParameterError(f"{path} is not a swarm sweep manifest")
    if doc.get("version") != outputs.VERSION:
        raise ParameterError(f"{path} has sweep format version {doc.get('version')!r}; this "
                             f"swarm reads version {outputs.VERSION}")
    if not isinstance(doc.get("settings"), dict) or not isinstance(doc.get("columns"), list):
        raise ParameterError(f"{path} lacks its settings or columns")
    return doc


def read_sweep(root: Path, exit_times: bool = False) -> tuple[list[TrialRow], list[str]]:
    """The rows of a sweep folder's summary.csv and the sweep's axes."""
    doc = read_manifest(root)
    settings = doc["settings"]
    axes = dict(settings.get("axes") or {})
    fixed = {k: _value(v) for k, v in (settings.get("fixed") or {}).items() if v is not None}
    fixed.setdefault("controller", settings.get("controller"))
    fixed["sweep"] = root.name
    text = _read_text(root / outputs.CSV_NAME)
    if text and not text.endswith("\n"):  # a sweep still running (or killed): a torn line
        text = text[:text.rfind("\n") + 1]
    lines = list(csv.reader(io.StringIO(text)))
    if not lines:
        return [], list(axes)
    header = lines[0]
    missing = [c for c in ("point", "trial", "success_percent", "inlet", "in_network")
               if c not in header] + [a for a in axes if a not in header]
    if missing:
        raise ParameterError(f"{root / outputs.CSV_NAME} lacks the columns "
                             f"{', '.join(missing)}; allowed: a summary.csv of swarm sweep")
    rows = []
    for number, fields in enumerate(lines[1:], 2):
        if len(fields) != len(header):
            raise ParameterError(f"{root / outputs.CSV_NAME} line {number}: {len(fields)} "
                                 f"fields; allowed: {len(header)}")
        d = dict(zip(header, fields, strict=True))
        try:
            rows.append(_sweep_row(root, d, axes, fixed, exit_times))
        except ValueError as e:
            raise ParameterError(f"{root / outputs.CSV_NAME} line {number}: {e}") from None
    return rows, list(axes)


def _sweep_row(root: Path, d: dict[str, str], axes: dict, fixed: dict,
               exit_times: bool) -> TrialRow:
    values = {a: _axis_value(d[a], axes[a]) for a in axes}
    settings = {**fixed, **values}
    goal = d.get("goal") or str(settings.get("goal") or "")
    settings["goal"] = goal
    log = root / d["log"] if d.get("log") else None
    exits = None
    if exit_times and log is not None and log.is_file():
        exits = _sweep_log_exits(log)
    return TrialRow(
        source=str(root), kind=SWEEP, trial=int(d["trial"]), settings=settings, goal=goal,
        success_percent=float(d["success_percent"]),
        outlets={c[7:]: int(v) for c, v in d.items() if c.startswith("outlet_") and v != ""},
        inlet=int(d["inlet"]), in_network=int(d["in_network"]),
        duration_s=float(d.get("duration_s") or "nan"), point=int(d["point"]),
        seed=int(d["seed"]) if d.get("seed") else None, log=log, goal_exit_s=exits)


def _sweep_log_exits(path: Path) -> tuple[float, ...]:
    from swarmcli.replay.reader import LogReader

    with LogReader(path) as r:
        trials = r.trials
        return _goal_exits(r, trials[-1]) if trials else ()


def _axis_value(text: str, values: list) -> Any:
    if values and all(isinstance(v, int | float) and not isinstance(v, bool) for v in values):
        return float(text)
    return text


def _value(v: Any) -> Any:
    if isinstance(v, bool):
        return str(v).lower()
    if isinstance(v, int | float):
        return float(v)
    return v if isinstance(v, str) else json.dumps(v)


def _read_text(path: Path) -> str:
    try:
        return path.read_text(encoding="utf-8")
    except FileNotFoundError:
        return ""
    except (OSError, UnicodeDecodeError) as e:
        raise ParameterError(f"cannot read {path}: {e}") from None


# -- session logs ---------------------------------------------------------------------------

def read_log(path: Path) -> list[TrialRow]:
    """One row per trial of a session log."""
    from swarmcli.replay.reader import LogReader

    try:
        reader = LogReader(path)
    except LogFileError as e:
        raise ParameterError(f"{path} is neither a sweep folder nor a readable session log "
                             f"({e})") from None
    with reader as r:
        a = r.attrs
        base = {k: _value(v) for k, v in r.parameters.items()
                if v is not None and k != "seed"}  # the seed is the row's, not a setting
        base.update(network=str(a.get("network_name", "")), start=str(a.get("start", "")),
                    goal=r.goal, input=str(a.get("input", "")),
                    participant=str(a.get("participant", "")))
        base["flow-model"] = str(a.get("flow_model", ""))
        rows = []
        for t in r.trials:
            rows.append(TrialRow(
                source=str(path), kind=LOG, trial=int(t["trial"]), settings=dict(base),
                goal=r.goal, success_percent=float(t["success_percent"]),
                outlets={k: int(v) for k, v in t["outlets"].items()}, inlet=int(t["inlet"]),
                in_network=int(t["in_network"]), duration_s=float(t["duration_s"]),
                seed=int(a["seed"]) if "seed" in a else None,
                participant=str(a.get("participant", "")), label=str(a.get("trial", "")),
                created_utc=str(a.get("created_utc", "")), log=path,
                goal_exit_s=_goal_exits(r, t)))
        return rows


def _goal_exits(reader, trial: dict) -> tuple[float, ...]:
    """Exit times of the chains through the goal in one trial, on the trial's own clock."""
    if reader.goal not in reader.outlets:
        return ()
    j = reader.outlets.index(reader.goal)
    rows = reader.trial_exits(int(trial["trial"]))
    times = rows["time"][rows["outlet"] == j] - float(trial["start_time_s"])
    return tuple(float(t) for t in np.sort(times))


def _hashable(v: Any) -> Any:
    return json.dumps(v, sort_keys=True) if isinstance(v, dict | list) else v
