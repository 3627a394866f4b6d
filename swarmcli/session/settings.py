"""Trial settings from defaults, a TOML config file and CLI options, in that order of precedence.

The config file uses the same keys as the CLI options of ``swarm steer`` (``gradient-limit =
500`` or ``gradient_limit = 500``), in the same units; its format is ``schemas/config-v1.md``.
"""

from __future__ import annotations

import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from swarmcli.core.model.params import SPEC_BY_KEY, TEXT_PARAMS, Params, check_chain_table
from swarmcli.errors import ConfigError, ParameterError
from swarmcli.fileio import refuse_special_file

if TYPE_CHECKING:
    from swarmcli.session.coils import TrialRig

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
    start_from: SeededStart | None = None  # chains seeded from a filmed frame (--start-from)
    rig: TrialRig | None = None  # --rig and its options (session.coils); None: the ideal rig


def is_3d(settings: TrialSettings) -> bool:
    """Whether the trial's network is a 3-D one (a flow-field file brings a 2-D network,
    unless --network names a 3-D one: then the file is a 3-D CFD table)."""
    from swarmcli.core.network.tubes import names_3d

    if settings.flow_field is not None and "network" not in settings.given:
        return False
    return names_3d(settings.network)


SEED_BATCH = 4096  # candidate positions drawn at a time for a seeded start
SEED_ROUNDS = 64  # ... at most this many times (a start mostly inside the lumen needs one)
SEED_CHECK = 4000  # positions drawn (seed 0) to measure the share inside the lumen
MIN_INSIDE_SHARE = 0.5  # a start with less of its particles inside the lumen is refused


@dataclass(frozen=True, eq=False)
class SeededStart:
    """Start positions drawn from what a camera saw (``swarm steer --start-from``, made by
    ``experiment.seed``): pixels of the tracked mask, each a quad in the network's frame
    (``centres_m`` plus ``cells_m`` times a point of the unit square centred on 0), chosen
    with probability ``weights``; or, without a mask, a Gaussian (``centres_m`` its one mean,
    ``cells_m`` the Cholesky factor of its covariance). Each trial draws with its own seed;
    draws outside the lumen are dropped, so every chain starts inside the vessels.
    ``label`` is the start's name in outcomes and logs (it records the source: see
    ``experiment.seed``)."""

    label: str
    centres_m: np.ndarray  # (m, 2) pixel centres, or (1, 2) the Gaussian's mean, m
    cells_m: np.ndarray  # (m, 2, 2) d(x, y)/d(col, row) per pixel, m; or (1, 2, 2) Cholesky
    weights: np.ndarray  # (m,), summing to 1
    gaussian: bool = False
    source: dict[str, Any] = field(default_factory=dict)  # what it came from, for people
    # an unregistered log: its mm per pixel, which a network made by ``swarm network
    # from-image`` from a frame of the same video shares (None: registered to network mm)
    frame_mm_per_px: float | None = None

    def check(self, network) -> None:
        """Refuse a network this start does not belong to: an unregistered log with a network
        not imported from a picture at the log's scale, or a start whose particles lie mostly
        outside the network's lumen (``MIN_INSIDE_SHARE``: a registration gone wrong)."""
        import shapely

        if self.frame_mm_per_px is not None:
            check_shared_frame(f"--start-from {self.label}", self.frame_mm_per_px, network)
        pts = self.candidates(np.random.default_rng(0), SEED_CHECK)
        share = float(np.mean(shapely.contains_xy(network.polygon, pts[:, 0], pts[:, 1])))
        if share < MIN_INSIDE_SHARE:
            raise ParameterError(
                f"--start-from {self.label}: {share:.0%} of the particles lie inside network "
                f"{network.name!r}'s lumen; allowed: at least {MIN_INSIDE_SHARE:.0%} (is the "
                "log registered to this network?)")

    def candidates(self, rng: np.random.Generator, n: int) -> np.ndarray:
        """``n`` positions (m) from the start's distribution, inside the lumen or not."""
        if self.gaussian:
            return self.centres_m[0] + rng.standard_normal((n, 2)) @ self.cells_m[0].T
        k = rng.choice(len(self.weights), size=n, p=self.weights)
        u = rng.random((n, 2)) - 0.5
        return self.centres_m[k] + np.einsum("kij,kj->ki", self.cells_m[k], u)

    def draw(self, raster, n: int, seed: int) -> np.ndarray:
        """``n`` start positions (m) inside the lumen of ``raster``, from ``seed``."""
        rng = np.random.default_rng(seed)
        kept: list[np.ndarray] = []
        have = 0
        for _ in range(SEED_ROUNDS):
            pts = self.candidates(rng, SEED_BATCH)
            pts = pts[raster.contains(pts)]
            kept.append(pts)
            have += len(pts)
            if have >= n:
                return np.concatenate(kept)[:n]
        raise ParameterError(f"--start-from {self.label}: too few positions fall inside the "
                             "network's lumen; allowed: a frame whose particles lie in the "
                             "vessels of a registered network")


def check_shared_frame(what: str, mm_per_px: float, network) -> None:
    """Refuse an unregistered experiment log (mm from the video frame's bottom-left corner at
    ``mm_per_px``) with a network that does not share its frame: one not made by ``swarm
    network from-image`` at the same scale (its description says how it was made; the
    picture must be a whole frame of the same video, which from-image maps as the tracker
    does: pixel centres at (col + 0.5, height - row - 0.5) times the scale)."""
    import json
    import re

    text = json.loads(network.text).get("description") or ""
    m = re.search(r"swarm network from-image from .* \(([-+.\deE]+) um per pixel", str(text))
    um = f"{mm_per_px * 1000:g}"
    if m is None or m[1] != um:
        raise ParameterError(
            f"{what}: the experiment log is not registered (mm from the video frame's corner, "
            f"{um} um per pixel) and network {network.name!r} was not made by swarm network "
            f"from-image at {um} um per pixel; allowed: a log tracked with --register onto the "
            "network's mm, or a network made from a whole frame of the same video")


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
