"""A study's protocol file (TOML): its conditions, repetitions, practice, blocks and breaks,
input, counterbalancing, questionnaires and instructions, read and checked whole.

A condition is a table of the keys of ``swarm steer --config`` (``settings.load_config``
checks each one, so an unknown key or a bad value is refused as steer refuses it) plus
``haptics``; the ``[trial]`` table holds the keys every condition shares (a condition's own
win). The template ``swarm study init`` writes (``template.py``) documents every key.
"""

from __future__ import annotations

import hashlib
import json
import math
import tempfile
import tomllib
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

from swarmcli.errors import ConfigError, ParameterError
from swarmcli.fileio import refuse_special_file
from swarmcli.session.settings import TrialSettings, load_config, resolve
from swarmcli.study.counterbalance import METHODS

FORMAT_VERSION = 1
BLOCKINGS = ("condition", "repetition")
QUESTIONNAIRES = ("nasa-tlx", "likert")
HAPTICS = ("spring", "guide", "off")
SECTIONS = {
    "format": None, "study": {"name", "instructions", "input", "seed", "counterbalance",
                              "repetitions", "blocking"},
    "trial": None, "conditions": None,
    "practice": {"trials", "condition", "in_analysis"},
    "breaks": {"every", "rest_s"},
    "questionnaires": {"after_block", "nasa_tlx_weights"},
    "likert": None,
}
LIKERT_KEYS = {"id", "text", "points", "anchors"}


@dataclass(frozen=True)
class Condition:
    """One condition: its name, its options (steer's config keys, checked: [trial]'s and its
    own) and the trial settings they resolve to."""

    name: str
    options: dict[str, Any]
    settings: TrialSettings
    haptics: str = "spring"


@dataclass(frozen=True)
class LikertItem:
    id: str
    text: str
    points: int = 7
    anchors: tuple[str, str] = ("strongly disagree", "strongly agree")


@dataclass(frozen=True)
class Protocol:
    path: Path
    name: str
    conditions: tuple[Condition, ...]
    repetitions: int
    counterbalance: str = "williams"
    blocking: str = "condition"
    seed: int = 1
    input: str = "keyboard"
    instructions: str = ""
    practice_trials: int = 0
    practice_condition: str | None = None
    practice_in_analysis: bool = False
    break_every: int = 1  # a rest screen after every this many blocks (0: none)
    rest_s: float = 0.0
    questionnaires: tuple[str, ...] = ()
    tlx_weights: bool = False
    likert: tuple[LikertItem, ...] = ()
    sha256: str = ""  # of the parsed file: comments and layout are no change of protocol

    @property
    def folder(self) -> Path:
        return self.path.parent

    def condition(self, name: str) -> Condition:
        return next(c for c in self.conditions if c.name == name)

    def option_keys(self) -> list[str]:
        """Every option any condition sets, in first-seen order (the table's columns)."""
        keys: dict[str, None] = {}
        for c in self.conditions:
            keys.update(dict.fromkeys(c.options))
        return list(keys)


def protocol_path(study: str | Path) -> Path:
    """The protocol of a study: STUDY/protocol.toml, or a .toml file given itself."""
    p = Path(study)
    try:
        folder = p.is_dir()
    except OSError as e:  # a name too long, a loop of links
        raise ConfigError(f"study {study}: cannot be read ({e.strerror or e})") from None
    return p / "protocol.toml" if folder or p.suffix != ".toml" else p


def load_protocol(study: str | Path) -> Protocol:
    path = protocol_path(study)
    where = f"protocol {path}"
    refuse_special_file(path, "protocol", allowed="a protocol TOML file (swarm study init)",
                        error=ConfigError)  # a FIFO would block the read
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise ConfigError(f"{where} does not exist; allowed: a study folder made by swarm "
                          "study init, or its protocol.toml") from None
    except (OSError, UnicodeDecodeError) as e:
        raise ConfigError(f"{where}: cannot be read ({e})") from None
    try:
        raw = tomllib.loads(text)
    except tomllib.TOMLDecodeError as e:
        raise ConfigError(f"{where}: not valid TOML ({str(e).splitlines()[0]})") from None
    return parse_protocol(raw, path)


def parse_protocol(raw: dict[str, Any], path: Path) -> Protocol:
    where = f"protocol {path}"
    _keys(raw, set(SECTIONS), where)
    if raw.get("format", FORMAT_VERSION) != FORMAT_VERSION:
        raise ConfigError(f"{where}: format = {raw['format']!r}; allowed: {FORMAT_VERSION}")
    sections = {k: _table(raw, k, where) for k, v in SECTIONS.items() if v is not None}
    for key, allowed in SECTIONS.items():
        if allowed is not None:
            _keys(sections[key], allowed, f"{where} [{key}]")
    study, practice = sections["study"], sections["practice"]
    breaks, quest = sections["breaks"], sections["questionnaires"]
    shared = _table(raw, "trial", where)
    conditions = _conditions(raw, shared, path)
    names = [c.name for c in conditions]
    method = _choice(study, "counterbalance", METHODS, "williams", f"{where} [study]")
    practice_condition = practice.get("condition")
    if practice_condition is not None and practice_condition not in names:
        raise ConfigError(f"{where} [practice] condition = {practice_condition!r}; allowed: "
                          f"one of the conditions ({', '.join(names)})")
    after = quest.get("after_block", [])
    if isinstance(after, str):
        after = [after]
    if not isinstance(after, list) or any(a not in QUESTIONNAIRES for a in after):
        raise ConfigError(f"{where} [questionnaires] after_block = {after!r}; allowed: a "
                          f"list of {', '.join(QUESTIONNAIRES)}")
    likert = _likert(raw.get("likert", []), where)
    if "likert" in after and not likert:
        raise ConfigError(f"{where}: [questionnaires] asks for likert but no [[likert]] items "
                          "are given; allowed: at least one [[likert]] item with id and text")
    return Protocol(
        path=path, name=_text(study, "name", path.parent.name, f"{where} [study]"),
        conditions=conditions,
        repetitions=_integer(study, "repetitions", 1, 1, f"{where} [study]"),
        counterbalance=method,
        blocking=_choice(study, "blocking", BLOCKINGS, "condition", f"{where} [study]"),
        seed=_integer(study, "seed", 1, 0, f"{where} [study]"),
        input=_text(study, "input", "keyboard", f"{where} [study]"),
        instructions=_text(study, "instructions", "", f"{where} [study]"),
        practice_trials=_integer(practice, "trials", 0, 0, f"{where} [practice]"),
        practice_condition=practice_condition,
        practice_in_analysis=_flag(practice, "in_analysis", f"{where} [practice]"),
        break_every=_integer(breaks, "every", 1, 0, f"{where} [breaks]"),
        rest_s=_seconds(breaks, "rest_s", f"{where} [breaks]"),
        questionnaires=tuple(dict.fromkeys(after)),
        tlx_weights=_flag(quest, "nasa_tlx_weights", f"{where} [questionnaires]"),
        likert=likert, sha256=fingerprint(raw))


def fingerprint(raw: dict[str, Any]) -> str:
    return hashlib.sha256(json.dumps(raw, sort_keys=True, default=str).encode()).hexdigest()


def _conditions(raw: dict[str, Any], shared: dict[str, Any], path: Path
                ) -> tuple[Condition, ...]:
    where = f"protocol {path}"
    tables = _table(raw, "conditions", where)
    if not tables:
        raise ConfigError(f"{where}: no [conditions.NAME] tables; allowed: at least one "
                          "condition, a table of swarm steer's config keys")
    shared_haptics = _haptics(dict(shared), f"{where} [trial]")
    base = _options(path, "trial", {k: v for k, v in shared.items() if k != "haptics"})
    out: list[Condition] = []
    for name, table in tables.items():
        label = f"conditions.{name}"
        if not isinstance(table, dict):
            raise ConfigError(f"{where}: {label} = {table!r}; allowed: a table of swarm "
                              "steer's config keys")
        haptics = _haptics(table, f"{where} [{label}]") or shared_haptics or "spring"
        own = _options(path, label, {k: v for k, v in table.items() if k != "haptics"})
        merged = {**base, **own}
        try:
            settings = resolve(merged)
        except ParameterError as e:
            raise ConfigError(f"{where} [{label}]: {e}") from None
        condition = Condition(name, merged, settings, haptics)
        for other in out:
            if _same_trial(other, condition):
                raise ConfigError(
                    f"{where}: conditions {other.name!r} and {name!r} are the same trial "
                    "(the same options once defaults are applied); allowed: conditions that "
                    "differ in at least one option")
        out.append(condition)
    return tuple(out)


def _same_trial(a: Condition, b: Condition) -> bool:
    return (a.haptics == b.haptics
            and replace(a.settings, given=frozenset()) == replace(b.settings, given=frozenset()))


def _haptics(table: dict[str, Any], where: str) -> str | None:
    value = table.get("haptics")
    if value is not None and value not in HAPTICS:
        raise ConfigError(f"{where}: haptics = {value!r}; allowed: {', '.join(HAPTICS)}")
    return value


def _options(path: Path, label: str, table: dict[str, Any]) -> dict[str, Any]:
    """A table of steer's config keys, checked by steer's own config reader: written as a
    config file (a chain table named relative to the protocol), read by ``load_config``, its
    errors told against the protocol's table."""
    table = dict(table)
    for key in ("chain-table", "chain_table"):
        if isinstance(table.get(key), str):
            table[key] = str(path.parent / table[key])
    with tempfile.TemporaryDirectory(prefix="swarm-study-") as tmp:
        config = Path(tmp) / "condition.toml"
        config.write_text("".join(f"{json.dumps(k)} = {_toml(v)}\n" for k, v in table.items()),
                          encoding="utf-8")
        try:
            return load_config(config)
        except ConfigError as e:
            raise ConfigError(str(e).replace(f"config file {config}",
                                             f"protocol {path} [{label}]")) from None


def _toml(value: Any) -> str:
    """A TOML value as written (tomllib only reads): the condition's values round-trip."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, int):
        return str(value)
    if isinstance(value, float):
        if math.isnan(value):
            return "nan"
        return repr(value) if math.isfinite(value) else ("inf" if value > 0 else "-inf")
    if isinstance(value, str):
        return json.dumps(value, ensure_ascii=False)
    if isinstance(value, list):
        return "[" + ", ".join(_toml(v) for v in value) + "]"
    if isinstance(value, dict):
        return "{" + ", ".join(f"{json.dumps(k)} = {_toml(v)}" for k, v in value.items()) + "}"
    return value.isoformat()  # dates and times


def _keys(table: dict[str, Any], allowed: set[str], where: str) -> None:
    for key in table:
        if key not in allowed:
            raise ConfigError(f"{where}: unknown key {key!r}; allowed: "
                              f"{', '.join(sorted(allowed))}")


def _table(raw: dict[str, Any], key: str, where: str) -> dict[str, Any]:
    value = raw.get(key, {})
    if not isinstance(value, dict):
        raise ConfigError(f"{where}: {key} = {value!r}; allowed: a table [{key}]")
    return value


def _integer(table: dict[str, Any], key: str, default: int, least: int, where: str) -> int:
    value = table.get(key, default)
    if isinstance(value, bool) or not isinstance(value, int) or value < least:
        raise ConfigError(f"{where}: {key} = {value!r}; allowed: an integer >= {least}")
    return value


def _seconds(table: dict[str, Any], key: str, where: str) -> float:
    value = table.get(key, 0)
    if (isinstance(value, bool) or not isinstance(value, int | float)
            or not 0 <= value <= 3600):
        raise ConfigError(f"{where}: {key} = {value!r}; allowed: seconds from 0 to 3600")
    return float(value)


def _flag(table: dict[str, Any], key: str, where: str) -> bool:
    value = table.get(key, False)
    if not isinstance(value, bool):
        raise ConfigError(f"{where}: {key} = {value!r}; allowed: true or false")
    return value


def _text(table: dict[str, Any], key: str, default: str, where: str) -> str:
    value = table.get(key, default)
    if not isinstance(value, str):
        raise ConfigError(f"{where}: {key} = {value!r}; allowed: a string")
    return value


def _choice(table: dict[str, Any], key: str, allowed: tuple[str, ...], default: str,
            where: str) -> str:
    value = table.get(key, default)
    if value not in allowed:
        raise ConfigError(f"{where}: {key} = {value!r}; allowed: {', '.join(allowed)}")
    return value


def _likert(items: Any, where: str) -> tuple[LikertItem, ...]:
    if not isinstance(items, list) or not all(isinstance(i, dict) for i in items):
        raise ConfigError(f"{where}: likert = {items!r}; allowed: [[likert]] tables")
    out: list[LikertItem] = []
    for k, item in enumerate(items, 1):
        at = f"{where} [[likert]] {k}"
        _keys(item, LIKERT_KEYS, at)
        ident = _text(item, "id", "", at)
        if not ident.isidentifier() or ident in {i.id for i in out}:
            raise ConfigError(f"{at}: id = {ident!r}; allowed: a new name of letters, digits "
                              "and _ (the column likert_ID)")
        text = _text(item, "text", "", at)
        if not text.strip():
            raise ConfigError(f"{at}: text = {text!r}; allowed: the statement to rate")
        points = _integer(item, "points", 7, 2, at)
        if points > 11:
            raise ConfigError(f"{at}: points = {points}; allowed: 2 to 11")
        anchors = item.get("anchors", list(LikertItem.anchors))
        if (not isinstance(anchors, list) or len(anchors) != 2
                or not all(isinstance(a, str) for a in anchors)):
            raise ConfigError(f"{at}: anchors = {anchors!r}; allowed: two strings (the "
                              "lowest and the highest point)")
        out.append(LikertItem(ident, text, points, (anchors[0], anchors[1])))
    return tuple(out)
