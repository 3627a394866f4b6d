"""What a study keeps on disk: the study's own record (protocol versions, participants), each
participant's record, trials.csv (one wide row per trial) and the measures of a trial's log.

Layout: STUDY/protocol.toml, STUDY/study.json, STUDY/participants/ID/{participant.json,
trials.csv, questionnaires.json, current.json (the trial in progress), the logs}. Every file
is written whole (``fileio.write_atomic``): a crash leaves the last complete version.
"""

from __future__ import annotations

import csv
import hashlib
import io
import json
import math
import re
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

import numpy as np

from swarmcli.errors import ConfigError, ParameterError
from swarmcli.fileio import write_atomic
from swarmcli.study.protocol import Protocol

STUDY_FILE = "study.json"
TRIALS = "trials.csv"
PARTICIPANT = "participant.json"
ANSWERS = "questionnaires.json"
CURRENT = "current.json"  # the trial in progress: present while one runs

TLX_SCALES = ("mental", "physical", "temporal", "performance", "effort", "frustration")
_SAFE_ID = re.compile(r"[A-Za-z0-9][A-Za-z0-9._@+-]{0,63}")
_PSEUDONYM = re.compile(r"[A-Za-z]{0,8}[-_]?[0-9]+[A-Za-z0-9_-]*")


def now_utc() -> str:
    return datetime.now(UTC).isoformat(timespec="seconds")


def check_participant_id(ident: str, allow_id: bool = False) -> str:
    """A participant ID: a pseudonym (letters then digits, e.g. P01, s-017); an e-mail
    address or a name-like ID only with --allow-id; a file name always."""
    if not _SAFE_ID.fullmatch(ident) or ident.strip(".") == "":
        raise ParameterError(f"--participant {ident!r}; allowed: a pseudonym such as P01 "
                             "(letters, digits, - and _, as a folder name)")
    if allow_id:
        return ident
    if "@" in ident:
        raise ParameterError(f"--participant {ident!r} looks like an e-mail address; allowed: "
                             "a pseudonym such as P01 (participant IDs are pseudonyms), or "
                             "--allow-id")
    if not _PSEUDONYM.fullmatch(ident):
        raise ParameterError(f"--participant {ident!r} looks like a name; allowed: a "
                             "pseudonym such as P01 (a few letters, then digits), or --allow-id")
    return ident


def read_json(path: Path, default: Any = None) -> Any:
    try:
        return json.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        return default
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as e:
        raise ConfigError(f"{path}: cannot be read ({e.__class__.__name__}); allowed: the "
                          "file as swarm study wrote it") from None


def write_json(path: Path, value: Any) -> None:
    write_atomic(path, json.dumps(value, indent=2, allow_nan=False) + "\n")


class StudyRecord:
    """STUDY/study.json: the protocol's versions (by the SHA-256 of its parsed content) and
    the participants in the order they joined (their counterbalancing row)."""

    def __init__(self, folder: Path):
        self.path = folder / STUDY_FILE
        self.data = read_json(self.path, {"format": 1, "versions": [], "participants": {}})

    @property
    def version(self) -> int:
        return len(self.data["versions"])

    def check_protocol(self, protocol: Protocol, new_version: bool) -> int:
        """The protocol's version in this study; a protocol that differs from the one the
        study ran with is refused unless ``new_version`` (a new version is then recorded)."""
        versions = self.data["versions"]
        if versions and versions[-1]["sha256"] == protocol.sha256:
            return len(versions)
        if versions and not new_version:
            last = versions[-1]
            raise ConfigError(
                f"protocol {protocol.path} differs from the one this study ran with (version "
                f"{len(versions)}, sha256 {last['sha256'][:12]}, since {last['since_utc']}); "
                f"allowed: that protocol, or --new-version to run it as version "
                f"{len(versions) + 1}")
        versions.append({"version": len(versions) + 1, "sha256": protocol.sha256,
                         "since_utc": now_utc()})
        return len(versions)

    def number(self, participant: str) -> int:
        """The participant's 0-based number (joining them now if new)."""
        people = self.data["participants"]
        if participant not in people:
            people[participant] = {"number": len(people), "joined_utc": now_utc()}
        return int(people[participant]["number"])

    def save(self) -> None:
        write_json(self.path, self.data)


def read_rows(path: Path) -> list[dict[str, str]]:
    try:
        with open(path, encoding="utf-8", newline="") as fh:
            return list(csv.DictReader(fh))
    except FileNotFoundError:
        return []
    except (OSError, UnicodeDecodeError, csv.Error) as e:
        raise ConfigError(f"{path}: cannot be read ({e}); allowed: the table swarm study "
                          "wrote") from None


def write_rows(path: Path, rows: list[dict[str, Any]], columns: list[str]) -> None:
    """The whole table, written at once: a reader (or a crash) sees the old or the new one."""
    header = list(dict.fromkeys([*columns, *(k for r in rows for k in r)]))
    out = io.StringIO()
    writer = csv.DictWriter(out, header, lineterminator="\n")
    writer.writeheader()
    for row in rows:
        writer.writerow({k: cell(row.get(k, "")) for k in header})
    write_atomic(path, out.getvalue(), f"{path}")


def cell(value: Any) -> str:
    if value is None:
        return ""
    if isinstance(value, bool):
        return "1" if value else "0"
    if isinstance(value, float):
        return "" if not math.isfinite(value) else f"{value:.6g}"
    return str(value)


def option_column(key: str) -> str:
    return key.replace("-", "_")


def columns(protocol: Protocol, outlets: list[str]) -> list[str]:
    """trials.csv's columns for a protocol whose networks have these outlets."""
    options = [option_column(k) for k in protocol.option_keys() if k not in ("seed", "input")]
    quest: list[str] = []
    if "nasa-tlx" in protocol.questionnaires:
        quest += [f"tlx_{s}" for s in TLX_SCALES] + ["tlx_raw"]
        if protocol.tlx_weights:
            quest += [f"tlx_weight_{s}" for s in TLX_SCALES] + ["tlx_weighted"]
    if "likert" in protocol.questionnaires:
        quest += [f"likert_{i.id}" for i in protocol.likert]
    if quest:
        quest.append("questionnaire_source")
    return ["participant", "protocol_version", "session", "block", "order", "condition",
            *options, "repetition", "practice", "in_analysis", "attempt", "repeated", "seed",
            "input", "started_utc", "success_percent", *(f"share_{o}_percent" for o in outlets),
            "inlet_percent", "inside_percent", "trial_time_s", "wall_s",
            "input_path_mT_per_m", "input_effort_mT_per_m_s", "device_path_mm", *quest,
            "log", "log_sha256"]


def sha256_of(path: Path) -> str:
    digest = hashlib.sha256()
    with open(path, "rb") as fh:
        for block in iter(lambda: fh.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()


def input_measures(log: Path) -> dict[str, float]:
    """The input's path and effort over the log's frames: the length of the commanded
    gradient's path (mT/m), its integral over time (mT/m s) and the device grip's path (mm;
    NaN without a device)."""
    from swarmcli.replay.reader import LogReader

    times, grads, grips = [], [], []
    with LogReader(log) as r:
        for _, block in r.blocks(names=("time", "gradient", "device_position")):
            times.append(block["time"])
            grads.append(block["gradient"])
            grips.append(block["device_position"])
    t = np.concatenate(times) if times else np.zeros(0)
    g = np.concatenate(grads) if grads else np.zeros((0, 2))
    p = np.concatenate(grips) if grips else np.zeros((0, 3))
    if len(t) < 2:
        return {"input_path_mT_per_m": 0.0, "input_effort_mT_per_m_s": 0.0,
                "device_path_mm": math.nan}
    g = np.nan_to_num(g)
    path = float(np.sum(np.hypot(*np.diff(g, axis=0).T)))
    effort = float(np.sum(np.hypot(*g[:-1].T) * np.diff(t)))
    steps = np.linalg.norm(np.diff(p.astype(float), axis=0), axis=1)
    grip = float(np.nansum(steps)) * 1e3 if np.isfinite(steps).any() else math.nan
    return {"input_path_mT_per_m": path, "input_effort_mT_per_m_s": effort,
            "device_path_mm": grip}


def outcome_cells(outcome) -> dict[str, float]:
    n = max(outcome.particles, 1)
    out = {"success_percent": outcome.success_percent}
    out.update({f"share_{name}_percent": 100.0 * c / n for name, c in outcome.outlets.items()})
    out.update(inlet_percent=100.0 * outcome.inlet / n,
               inside_percent=100.0 * outcome.in_network / n,
               trial_time_s=outcome.duration_s)
    return out
