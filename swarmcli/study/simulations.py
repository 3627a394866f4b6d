"""Simulated studies for a power analysis (issue 32, item 6): the protocol run many times by
cohorts of simulated participants, in parallel, each run a study folder of its own.

``swarm study simulate STUDY --participants 8,16,32 --repeats R`` writes OUT (default
STUDY/simulations/):

- ``simulation.json``: what the studies are (the protocol's SHA-256 and conditions, the
  operator population, the seed, the cohort sizes asked for); a rerun with other settings is
  refused unless ``--force`` starts over;
- ``r000/``, ``r001/``, ...: one simulated study per repeat, a study folder as ``swarm study
  run`` makes one (``protocol.toml``, ``study.json``, ``participants/S001/``, ...), of as many
  participants as the largest cohort size; ``repeat.json`` in it once all of them are done.

The cohorts of a repeat are nested: the cohort of 8 is the first 8 participants of the
repeat, the cohort of 16 its first 16 (common random numbers). The first 8 participants of a
cohort of 32 are exactly a cohort of 8 (the same counterbalancing rows and operators), so each
size's cohorts are what running it alone would give, at the cost of the largest size rather
than of all of them; the sizes' powers are then compared on the same people, which makes the
power curve smoother. Every repeat runs the study's protocol as it is (its seed, so its
trials' start configurations and its counterbalancing, are those the real study will have);
only the people differ: each repeat draws its own from the population (``repeat_seed``: the
built-in operators' draws, or a fitted population's). The power is so that of this protocol
with new people, which is what the mixed model's random intercept per participant is about.

Each repeat is one job of ``sweep.executor.run_tasks`` (serially, local processes or Dask, as
``swarm sweep`` runs its trials), writing only into its own folder: no two processes share a
study.json. A rerun skips the finished repeats and resumes the others where they stopped
(``simulate.simulate``: complete participants are left as they are, the interrupted trial is
repeated). Larger sizes or more repeats asked later add participants or repeats to what is
there.

``fit_repeat`` is the other job: the mixed model of ``swarm study analyse`` fitted to each
cohort of one repeat, for ``power.simulated_power``.
"""

from __future__ import annotations

import json
import math
import re
import time
import tomllib
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from swarmcli.errors import ParameterError
from swarmcli.study.records import now_utc, read_json, write_json

MANIFEST = "simulation.json"
REPEAT_DONE = "repeat.json"
FORMAT = 1
DEFAULT_FOLDER = "simulations"
MAX_REPEATS = 10_000
STREAM = 0x524550  # the repeats' seeds
PREFIX = "S"
_REPEAT = re.compile(r"r(\d{3,})")


def repeat_seed(seed: int, repeat: int) -> int:
    """The seed of repeat ``repeat``'s people (31 bits) of a simulation seeded ``seed``."""
    return int(np.random.SeedSequence([int(seed), STREAM, int(repeat)]).generate_state(1)[0]
               >> 1)


def repeat_folder(out: Path, repeat: int) -> Path:
    return out / f"r{repeat:03d}"


def ident(number: int) -> str:
    """Simulated participant ``number`` (1, 2, ...), as ``simulate.simulate`` names them."""
    return f"{PREFIX}{number:03d}"


def protocol_text(protocol) -> str:
    """The protocol's TOML for a repeat's folder: a chain table named relative to the
    protocol is named by its absolute path (comments are not kept)."""
    from swarmcli.study.protocol import _toml

    raw = tomllib.loads(protocol.path.read_text(encoding="utf-8"))
    for table in [raw.get("trial", {}), *raw.get("conditions", {}).values()]:
        for key in ("chain-table", "chain_table"):
            if isinstance(table, dict) and isinstance(table.get(key), str):
                table[key] = str((protocol.folder / table[key]).resolve())
    lines = [f"{json.dumps(k)} = {_toml(v)}" for k, v in raw.items() if not isinstance(v, dict)]
    for name, table in raw.items():
        if isinstance(table, dict):
            lines.append(f"\n[{json.dumps(name)}]")
            lines += [f"{json.dumps(k)} = {_toml(v)}" for k, v in table.items()]
    text = "\n".join(lines) + "\n"
    if tomllib.loads(text) != raw:  # _toml writes every value tomllib reads: never expected
        raise ParameterError(f"protocol {protocol.path}: cannot be copied for the simulated "
                             "studies (a value does not round-trip through TOML)")
    return text


@dataclass(frozen=True)
class RepeatJob:
    """One simulated study: ``participants`` simulated participants in ``folder``."""

    folder: str
    repeat: int
    participants: int
    seed: int  # of its people (repeat_seed)
    population: dict[str, dict[str, float]] | None  # None: the built-in population


def run_repeat(job: RepeatJob) -> dict[str, Any]:
    """Run (or go on with) one simulated study; ``repeat.json`` marks it done. In a worker."""
    from swarmcli.study.simulate import simulate

    t0 = time.perf_counter()
    done = simulate(job.folder, job.participants, population=job.population, seed=job.seed,
                    people_seed=job.seed)
    doc = {"repeat": job.repeat, "participants": job.participants, "seed": job.seed,
           "trials_run": sum(d["trials"] for d in done),
           "finished": all(d["finished"] for d in done),
           "wall_s": time.perf_counter() - t0, "ended_utc": now_utc()}
    if doc["finished"]:
        write_json(Path(job.folder) / REPEAT_DONE, doc)
    return doc


@dataclass
class Plan:
    """What a run of ``swarm study simulate`` with cohort sizes does."""

    out: Path
    manifest: dict[str, Any]
    jobs: list[RepeatJob]
    finished: int  # repeats already done, skipped
    trials_per_participant: int


def check_request(sizes: list[int], repeats: int) -> None:
    from swarmcli.study.simulate import MAX_PARTICIPANTS

    if not 1 <= repeats <= MAX_REPEATS:
        raise ParameterError(f"--repeats {repeats}: allowed: 1 to {MAX_REPEATS}")
    if max(sizes) > MAX_PARTICIPANTS:
        raise ParameterError(f"--participants {max(sizes)}: allowed: cohort sizes up to "
                             f"{MAX_PARTICIPANTS}")


def plan(study: str | Path, sizes: list[int], repeats: int, *, out: Path | None = None,
         population: Path | None = None, seed: int = 1, force: bool = False) -> Plan:
    """Check the request and OUT, write OUT's manifest and the repeats' protocols, and list
    the repeats still to run (a finished one with as many participants is skipped)."""
    from swarmcli.fileio import refuse_input_as_output, write_atomic
    from swarmcli.study.plan import sequence
    from swarmcli.study.protocol import load_protocol
    from swarmcli.study.runner import choose_input
    from swarmcli.study.simulate import read_population

    check_request(sizes, repeats)
    protocol = load_protocol(study)
    pop = read_population(population) if population is not None else None
    if pop is None and choose_input(protocol, None, headless=True) is not None:
        raise ParameterError(
            f"protocol {protocol.path}: input = {protocol.input!r} plays every participant "
            "alike, so the simulated studies would all be the same; allowed: a protocol whose "
            "input is a person's (keyboard, falcon, mock: played by simulated operators "
            "drawn per repeat), or --population FIT.json")
    out = protocol.folder / DEFAULT_FOLDER if out is None else Path(out)
    refuse_input_as_output(out, [protocol.folder, protocol.path, population], "--out")
    if out.exists() and not out.is_dir():
        raise ParameterError(f"--out {out} is a file; allowed: a folder for the simulated "
                             "studies")
    if not out.parent.is_dir():
        raise ParameterError(f"--out {out}: folder {out.parent} does not exist")
    manifest = {"format": FORMAT, "kind": "swarm study simulate",
                "protocol": str(protocol.path), "protocol_sha256": protocol.sha256,
                "study": protocol.name, "conditions": [c.name for c in protocol.conditions],
                "population": pop if pop is not None else "built-in",
                "population_file": None if population is None else str(population),
                "seed": int(seed), "sizes": sorted(sizes), "repeats": repeats,
                "created_utc": now_utc()}
    old = _existing(out, force)
    if old is not None:
        same = ("protocol_sha256", "population", "seed")
        differ = [k for k in same if old.get(k) != manifest[k]]
        if differ and not force:
            raise ParameterError(
                f"--out {out} holds simulated studies of other settings ({', '.join(differ)} "
                "differ); allowed: the same protocol, --population and --seed to go on, "
                "--force to start over, or another --out")
        if differ:
            _clear(out)
        else:
            manifest.update(created_utc=old["created_utc"],
                            sizes=sorted(set(old["sizes"]) | set(sizes)),
                            repeats=max(int(old["repeats"]), repeats))
    out.mkdir(exist_ok=True)
    write_json(out / MANIFEST, manifest)
    need = max(sizes)
    jobs, finished = [], 0
    for r in range(repeats):
        folder = repeat_folder(out, r)
        done = read_json(folder / REPEAT_DONE, None)
        if done is not None and int(done["participants"]) >= need:
            finished += 1
            continue
        folder.mkdir(exist_ok=True)
        if not (folder / "protocol.toml").exists():
            write_atomic(folder / "protocol.toml", protocol_text(protocol))
        # absolute: a Dask worker elsewhere does not share this process's folder
        jobs.append(RepeatJob(str(folder.resolve()), r, need, repeat_seed(seed, r), pop))
    return Plan(out, manifest, jobs, finished, len(sequence(protocol, 0)))


def _existing(out: Path, force: bool) -> dict[str, Any] | None:
    """OUT's manifest, None for a new or empty folder; a folder of other things is refused,
    --force or not (it is not ours to clear)."""
    if not out.is_dir():
        return None
    doc = read_json(out / MANIFEST, None)
    if doc is None:
        if any(out.iterdir()):
            raise ParameterError(f"--out {out} is a folder that holds no simulated studies "
                                 f"(no {MANIFEST}); allowed: a new or empty folder, or one "
                                 "swarm study simulate wrote")
        return None
    if not isinstance(doc, dict) or doc.get("kind") != "swarm study simulate":
        raise ParameterError(f"--out {out}: {MANIFEST} is not one of swarm study simulate")
    return doc


def _clear(out: Path) -> None:
    """--force: the repeats and the manifest go (nothing else of OUT's)."""
    import shutil

    for child in out.iterdir():
        if child.is_dir() and _REPEAT.fullmatch(child.name):
            shutil.rmtree(child)
    (out / MANIFEST).unlink(missing_ok=True)


# -- reading them back: the power -----------------------------------------------------------

def is_simulation(path: str | Path) -> bool:
    """Whether ``path`` is a folder of simulated studies (it holds simulation.json)."""
    p = Path(path)
    try:
        return p.is_dir() and (p / MANIFEST).is_file()
    except OSError:
        return False


def read_manifest(out: Path) -> dict[str, Any]:
    doc = read_json(Path(out) / MANIFEST, None)
    if not isinstance(doc, dict) or doc.get("kind") != "swarm study simulate":
        raise ParameterError(f"{out}: {MANIFEST} is not one of swarm study simulate")
    return doc


def finished_repeats(out: Path) -> list[tuple[int, Path, int]]:
    """(repeat, folder, participants) of every finished repeat, in order."""
    found = []
    for child in Path(out).iterdir():
        m = _REPEAT.fullmatch(child.name)
        if m is None or not child.is_dir():
            continue
        done = read_json(child / REPEAT_DONE, None)
        if isinstance(done, dict) and done.get("finished"):
            found.append((int(m[1]), child, int(done["participants"])))
    return sorted(found)


@dataclass(frozen=True)
class FitJob:
    """The mixed model of each cohort (its first ``n`` participants, for n in ``sizes``) of
    one simulated study: the contrast ``b`` - ``a``."""

    folder: str
    repeat: int
    sizes: tuple[int, ...]
    a: str
    b: str
    include_practice: bool = False


def fit_repeat(job: FitJob) -> dict[str, Any]:
    """Per cohort size: the mixed model's estimate of ``b`` - ``a`` (pp), its SE and p, or
    why it could not be fitted. In a worker."""
    import pandas as pd

    from swarmcli.study import analysis
    from swarmcli.study.analysis_report import study_trials

    df = analysis.prepared(study_trials(job.folder), job.include_practice)
    levels = [job.a, *sorted(set(df["condition"]) - {job.a})]
    df = df.assign(condition=pd.Categorical(df["condition"], categories=levels))
    rows = []
    for n in job.sizes:
        cohort = df[df["participant"].isin([ident(k) for k in range(1, n + 1)])]
        try:
            fit = analysis.mixed_model(cohort)
        except ParameterError as e:  # a cohort whose success does not vary: nothing to find
            rows.append({"participants": n, "error": str(e)})
            continue
        term = next(r for r in fit.rows if r["term"].endswith(f"[T.{job.b}]"))
        rows.append({"participants": n, "estimate": term["estimate"], "se": term["se"],
                     "p": term["p"], "converged": fit.converged})
    return {"repeat": job.repeat, "fits": rows}


def fit_jobs(out: Path, sizes: list[int], a: str, b: str, include_practice: bool,
             repeats: int | None = None) -> list[FitJob]:
    """One job per finished repeat (the first ``repeats`` of them): the sizes it has, and
    all its participants (for the simulated difference, ``power.simulated_difference``)."""
    return [FitJob(str(folder.resolve()), r,
                   tuple(sorted({n for n in sizes if n <= people} | {people})), a, b,
                   include_practice)
            for r, folder, people in finished_repeats(out)[:repeats]]


def describe_cost(p: Plan) -> str:
    """One line: what this run will do."""
    people = p.jobs[0].participants if p.jobs else max(p.manifest["sizes"])
    trials = len(p.jobs) * people * p.trials_per_participant
    return (f"{len(p.jobs)} simulated studies to run of {people} participants "
            f"({p.trials_per_participant} trials each: {trials:,} trials)"
            + (f"; {p.finished} finished already" if p.finished else ""))


def eta(elapsed_s: float, done: int, total: int) -> str:
    """"; about N min left" at the pace of ``done`` of ``total`` in ``elapsed_s``."""
    if done <= 0 or total <= done:
        return ""
    left = elapsed_s / done * (total - done)
    return f"; about {math.ceil(left / 60)} min left" if left >= 60 else \
        f"; about {left:.0f} s left"
