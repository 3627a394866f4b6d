"""Trial settings from defaults, a TOML config file and CLI options, in that order of precedence.

The config file uses the same keys as the CLI options of ``swarm steer`` (``gradient-limit =
500`` or ``gradient_limit = 500``), in the same units; its format is ``schemas/config-v1.md``.
"""

from __future__ import annotations

import tomllib
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from swarmcli.core.model.params import SPEC_BY_KEY, TEXT_PARAMS, Params, check_chain_table
from swarmcli.errors import ConfigError, ParameterError
from swarmcli.fileio import refuse_special_file

TEXT_KEYS = ("network", "goal", "start", "input", "flow-model", "flow-field", "chain-table",
             *TEXT_PARAMS)
DEFAULTS = {"network": "tree5", "start": "clump", "input": "none",
            "flow-model": "navier-stokes"}


@dataclass(frozen=True)
class TrialSettings:
    """Everything that defines one trial, after merging config and options."""

    network: str
    goal: str | None
    start: str
    input: str
    flow_model: str
    params: Params
    flow_field: str | None = None  # a flow-field file to use instead of a solve
    given: frozenset[str] = frozenset()  # keys set by the config file or an option
    backend: str = "cpu"  # where the minor loop runs: cpu | cuda (core.backend)


def known_keys() -> tuple[str, ...]:
    return tuple(sorted({*TEXT_KEYS, *SPEC_BY_KEY}))


def load_config(path: str | Path) -> dict[str, Any]:
    """Read a config file into {key: value}; unknown keys and wrong types are errors."""
    p = Path(path)
    refuse_special_file(p, "config file", allowed="a TOML config file",
                        error=ConfigError)  # a FIFO would block the read
    try:
        raw = tomllib.loads(p.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise ConfigError(f"config file {path} does not exist") from None
    except (OSError, UnicodeDecodeError) as e:
        raise ConfigError(f"config file {path}: cannot be read ({e})") from e
    except tomllib.TOMLDecodeError as e:
        raise ConfigError(f"config file {path}: not valid TOML ({str(e).splitlines()[0]})") from e
    except RecursionError:
        raise ConfigError(f"config file {path}: not usable TOML (nested too deeply)") from None
    out: dict[str, Any] = {}
    for key, value in raw.items():
        norm = key.replace("_", "-")
        if norm not in TEXT_KEYS and norm not in SPEC_BY_KEY:
            raise ConfigError(
                f"config file {path}: unknown key {key!r}; allowed: {', '.join(known_keys())}"
            )
        if norm in out:
            raise ConfigError(f"config file {path}: {norm!r} is given twice ({key!r})")
        if norm in TEXT_KEYS and not isinstance(value, str):
            raise ConfigError(f"config file {path}: {key} = {value!r} must be a string")
        if norm == "chain-table":  # a file named relative to the config file
            value = str(p.parent / value)
        out[norm] = value
    try:
        Params.from_user(params_part(out))
    except ParameterError as e:
        raise ConfigError(f"config file {path}: {e}") from None
    return out


def params_part(values: dict[str, Any]) -> dict[str, Any]:
    """The entries that are physical or numerical parameters (Params.from_user's keys)."""
    out = {k: v for k, v in values.items() if k in SPEC_BY_KEY or k in TEXT_PARAMS}
    if isinstance(values.get("chain-table"), str | Path):
        out["chain-table"] = read_chain_table(values["chain-table"])
    return out


def read_chain_table(path: str | Path) -> list[tuple[float, float]]:
    """A chain table file: CSV rows ``B_mT,n`` (a header line and # comments allowed)."""
    p = Path(path)
    refuse_special_file(p, "--chain-table", allowed="a CSV file of B_mT,n rows")
    try:
        text = p.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as e:
        raise ParameterError(f"--chain-table {path}: cannot be read ({e.__class__.__name__})"
                             ) from None
    rows = []
    for number, line in enumerate(text.splitlines(), 1):
        cells = [c.strip() for c in line.split("#")[0].split(",")]
        if cells == [""]:
            continue
        try:
            if len(cells) != 2:
                raise ValueError
            rows.append((float(cells[0]), float(cells[1])))
        except ValueError:
            if rows or number > 1 or cells[0][:1].isdigit():
                raise ParameterError(f"--chain-table {path} line {number}: {line.strip()!r}; "
                                     "allowed: B_mT,n (two numbers)") from None
    try:
        return list(check_chain_table(rows))
    except ParameterError as e:
        raise ParameterError(f"--chain-table {path}: {e}") from None


def resolve(options: dict[str, Any], config_path: str | Path | None = None) -> TrialSettings:
    """Merge defaults < config file < options (an option of None was not given)."""
    merged: dict[str, Any] = dict(DEFAULTS)
    given: set[str] = set()
    if config_path is not None:
        config = load_config(config_path)
        merged.update(config)
        given.update(config)
    chosen = {k.replace("_", "-"): v for k, v in options.items() if v is not None}
    merged.update(chosen)
    given.update(chosen)
    params = Params.from_user(params_part(merged))
    return TrialSettings(merged["network"], merged.get("goal"), merged["start"],
                         merged["input"], merged["flow-model"], params,
                         merged.get("flow-field"), frozenset(given))
